"""The Client/Group API against the real server: specs, reset/step/describe, autoreset, errors."""

from __future__ import annotations

import math

import grpc
import numpy as np
import pytest

import uavdc


def test_spec_fields(client):
    with client.create_group(num_lanes=3, num_nodes=7, max_steps=30) as g:
        assert (g.num_nodes, g.num_lanes, g.max_steps, g.obs_dim) == (7, 3, 30, 2 * 7 + 3)
        names = g.observation_names
        assert names[:7] == tuple(f"b_{i}" for i in range(1, 8))
        assert names[7:14] == tuple(f"c_{i}" for i in range(1, 8))
        assert names[14:] == ("x/D", "y/D", "zeta/(K*kappa_cov)")
        assert g.observation_low.dtype == np.float32 and g.observation_low.shape == (17,)
        assert np.all(g.observation_low[:16] == 0) and np.all(g.observation_high[:16] == 1)
        np.testing.assert_allclose(g.action_low, [0, 0])
        np.testing.assert_allclose(g.action_high, [2 * math.pi, 20.0], rtol=1e-6)
        assert g.autoreset is True and "next_episode_seed" in g.spec.autoreset_rule


def test_reset_step_shapes_and_determinism(client):
    with client.create_group(num_lanes=4, num_nodes=6) as g:
        obs = g.reset([10, 11, 12, 13])
        assert obs.shape == (4, 15) and obs.dtype == np.float32
        assert np.array_equal(g.reset(10), obs), "an int seed s means s + i per lane"
        r = g.step(np.tile([1.0, 15.0], (4, 1)))
        assert r.obs.shape == (4, 15) and r.obs.dtype == np.float32
        assert r.rewards.shape == (4,) and r.rewards.dtype == np.float64
        assert r.terminated.dtype == bool and r.truncated.dtype == bool
        assert r.infos is None and r.finished == []
        # Lane 2 reset alone with lane 0's seed starts exactly where lane 0 started.
        again = g.reset([10], lanes=[2])
        assert again.shape == (1, 15) and np.array_equal(again[0], obs[0])
        obs2, infos = g.reset([7, 8, 9, 10], want_info=True)
        assert len(infos) == 4 and infos[0]["steps"] == 0 and infos[0]["snr_db"].shape == (6,)
        assert np.isclose(obs2[0, 12], infos[0]["x"] / 1000.0, atol=1e-6)


def test_step_info_and_autoreset(client):
    with client.create_group(num_lanes=2, num_nodes=5, max_steps=5) as g:
        g.reset([100, 200])
        for t in range(4):
            r = g.step(np.array([[0.5, 10.0], [2.0, 20.0]]), want_info=True)
            assert not r.finished and [i["steps"] for i in r.infos] == [t + 1, t + 1]
            info = r.infos[0]
            for key in ("x", "y", "pheromone", "snr_db", "los", "served_now", "hover_time", "step_time",
                        "step_energy", "boundary_violation", "elapsed_time", "energy", "steps", "served_total"):
                assert key in info
            assert info["step_time"] >= 2.5 and info["los"].dtype == bool
        r = g.step(np.array([[0.5, 10.0], [2.0, 20.0]]), want_info=True)
        assert r.truncated.tolist() == [True, True] and r.terminated.tolist() == [False, False]
        assert sorted(e.lane for e in r.finished) == [0, 1]
        e0 = next(e for e in r.finished if e.lane == 0)
        assert e0.seed == 100 and e0.next_seed == uavdc.next_episode_seed(100)
        assert e0.metrics["steps"] == 5 and e0.metrics["completed"] is False
        assert set(e0.metrics) >= {"completion_time", "flight_energy", "path_length", "boundary_violations",
                                   "los_service_ratio", "episode_return", "served"}
        assert e0.final_obs.shape == (13,) and e0.final_info["steps"] == 5
        # Same step: obs is already the next episode's first observation, infos after the reset.
        assert [i["steps"] for i in r.infos] == [0, 0]
        fresh = g.reset([e0.next_seed], lanes=[1])  # lane 1 started like lane 0's next episode
        assert np.array_equal(fresh[0], r.obs[0])
        lanes = g.describe().lanes
        assert lanes[0]["seed"] == e0.next_seed and lanes[0]["steps"] == 0 and lanes[0]["active"]


def test_describe(client):
    with client.create_group(num_nodes=9, scenario_seed=3) as g:
        d = g.describe()
        assert d.buildings.shape == (144, 5)  # 12 x 12 lattice per km^2
        assert d.nodes.shape == (9, 2) and np.all((d.nodes >= 0) & (d.nodes <= 1000))
        assert d.coverage_radius == pytest.approx(187, abs=2)  # MODEL §2: ~187 m at H = 95 m
        assert d.scenario["altitude"] == 95 and d.scenario["scenario_seed"] == 3 and d.area_side == 1000
        assert d.scenario["propulsion"]["blade_power"] == pytest.approx(79.8563)
        lane = d.lanes[0]
        want = {"active": False, "x": lane["x"], "y": lane["y"], "steps": 0, "seed": 0, "uavs": lane["uavs"]}
        assert d.lanes == [want]
        # One UAV (MODEL §8): the lane's position is its position.
        assert len(lane["uavs"]) == 1 and (lane["uavs"][0]["x"], lane["uavs"][0]["y"]) == (lane["x"], lane["y"])
        with client.create_group(num_nodes=9, scenario_seed=4) as other:
            assert not np.array_equal(other.describe().nodes, d.nodes)


def test_explicit_map_and_propulsion(client):
    buildings = [{"x0": 100, "y0": 100, "x1": 200, "y1": 200, "height": 40}, (300, 300, 350, 380, 25.5)]
    nodes = np.array([[50.0, 50.0], [250.0, 250.0], [400.0, 100.0]])
    with client.create_group(area_side=500, explicit_map={"buildings": buildings, "nodes": nodes},
                             propulsion={"blade_power": 80.0}, reward_shaping=False) as g:
        assert g.num_nodes == 3
        d = g.describe()
        np.testing.assert_array_equal(d.buildings, [[100, 100, 200, 200, 40], [300, 300, 350, 380, 25.5]])
        np.testing.assert_array_equal(d.nodes, nodes)
        assert d.scenario["propulsion"]["blade_power"] == 80.0 and d.scenario["reward_shaping"] is False
        g.reset([1])
        r = g.step([0.0, 0.0])
        assert r.rewards[0] == 0.0 or r.terminated[0], "sparse reward: 0 unless completed"


def test_unary_and_session_agree(address):
    with uavdc.Client(address, use_session=False) as unary, uavdc.Client(address) as stream:
        a = unary.create_group(num_lanes=2, num_nodes=5)
        b = stream.create_group(num_lanes=2, num_nodes=5)
        assert np.array_equal(a.reset([5, 6]), b.reset([5, 6]))
        for t in range(10):
            act = np.array([[0.1 * t, 12.0], [3.0, 20.0]], dtype=np.float32)
            ra, rb = a.step(act), b.step(act)
            assert np.array_equal(ra.obs, rb.obs) and np.array_equal(ra.rewards, rb.rewards)
        assert stream.ping(b"abc") == b"abc"


def test_a_dns_target_reaches_the_server_behind_the_name(server):
    # gRPC's own resolver: `dns:///localhost:PORT` resolves to the loopback address the server
    # listens on (and possibly ::1, where nothing listens; pick_first tries the next).
    port = server.address.rsplit(":", 1)[1]
    named_address = f"dns:///localhost:{port}"
    with uavdc.Client(server.address, timeout=10) as direct, uavdc.Client(named_address, timeout=10) as named:
        a = direct.create_group(num_lanes=2, num_nodes=5)
        b = named.create_group(num_lanes=2, num_nodes=5)
        assert np.array_equal(a.reset([5, 6]), b.reset([5, 6]))
        act = np.array([[0.5, 12.0], [3.0, 20.0]], dtype=np.float32)
        assert np.array_equal(a.step(act).obs, b.step(act).obs)


# ---------------------------------------------------------------------------------------------
# Errors


def test_unknown_keyword_is_type_error(client):
    with pytest.raises(TypeError, match="unexpected keyword argument 'num_node'"):
        client.create_group(num_node=5)
    with pytest.raises(TypeError, match="propulsion: unknown field 'blade'"):
        client.create_group(propulsion={"blade": 1.0})
    with pytest.raises(TypeError, match=r"scenario\.num_nodes: expected an integer"):
        client.create_group(num_nodes=2.5)
    with pytest.raises(ValueError, match=r"scenario\.max_steps: must be an unsigned 32-bit integer"):
        client.create_group(max_steps=-1)
    with pytest.raises(TypeError, match="explicit_map: unknown key"):
        client.create_group(explicit_map={"buildings": [], "node": []})


@pytest.mark.parametrize("use_session", [True, False])
def test_num_nodes_zero_is_invalid_argument(address, use_session):
    with uavdc.Client(address, use_session=use_session) as c:
        with pytest.raises(uavdc.EnvError) as ei:
            c.create_group(num_nodes=0)
        e = ei.value
        assert isinstance(e, uavdc.InvalidArgumentError) and isinstance(e, ValueError)
        assert e.code == grpc.StatusCode.INVALID_ARGUMENT
        assert "scenario.num_nodes" in e.message
        # The stream (or channel) is still usable after a refusal.
        with c.create_group(num_nodes=3) as g:
            assert g.reset([0]).shape == (1, 9)


def test_bad_actions(client):
    with client.create_group(num_lanes=2, num_nodes=4) as g:
        g.reset([1, 2])
        with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\).*got shape \(2,\)"):
            g.step([0.0, 1.0])
        with pytest.raises(ValueError, match=r"shape \(2, 2\).*got shape \(2, 3\)"):
            g.step(np.zeros((2, 3)))
        before = g.describe().lanes
        with pytest.raises(uavdc.InvalidArgumentError) as ei:
            g.step(np.array([[0.0, 1.0], [0.0, np.nan]]))
        assert ei.value.code == grpc.StatusCode.INVALID_ARGUMENT and "actions" in ei.value.message
        with pytest.raises(uavdc.InvalidArgumentError, match="actions"):
            g.step(np.array([[np.inf, 1.0], [0.0, 1.0]]))
        assert g.describe().lanes == before, "a refused step changes no state"


def test_closed_group_is_not_found(client):
    g = client.create_group(num_nodes=4)
    g.reset([0])
    g.close()
    with pytest.raises(uavdc.NotFoundError) as ei:
        g.step([0.0, 1.0])
    assert ei.value.code == grpc.StatusCode.NOT_FOUND and str(g.id) in ei.value.message
    with pytest.raises(uavdc.NotFoundError):
        g.reset([0])
    with pytest.raises(uavdc.NotFoundError):
        client.attach(g.id)


def test_preconditions_and_limits(client):
    with client.create_group(num_nodes=4) as g:
        with pytest.raises(uavdc.FailedPreconditionError) as ei:
            g.step([0.0, 1.0])
        assert ei.value.code == grpc.StatusCode.FAILED_PRECONDITION
        with pytest.raises(uavdc.InvalidArgumentError, match="seeds"):
            g.reset([1, 2])
    with client.create_group(num_nodes=4, max_steps=2, autoreset=False) as g:
        g.reset([3])
        g.step([0.0, 1.0])
        r = g.step([0.0, 1.0])
        assert r.truncated[0] and r.finished[0].metrics["steps"] == 2
        with pytest.raises(uavdc.FailedPreconditionError, match="reset"):
            g.step([0.0, 1.0])
    with pytest.raises(uavdc.ResourceExhaustedError) as ei:
        client.create_group(num_lanes=100_000)
    assert ei.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED and "--max-lanes" in ei.value.message


def test_unreachable_server_is_unavailable():
    with pytest.raises(uavdc.UnavailableError, match="cannot reach"):
        uavdc.Client("127.0.0.1:1", timeout=0.5)


def test_closed_client_refuses(address):
    c = uavdc.Client(address)
    g = c.create_group(num_nodes=3)
    c.close()
    assert g.closed, "closing a client closes its groups"
    with pytest.raises(RuntimeError, match="closed"):
        c.create_group(num_nodes=3)


def test_next_episode_seed_reference_values():
    # SplitMix64 of 0 (the first output of a SplitMix64 generator seeded with 0).
    assert uavdc.next_episode_seed(0) == 0xE220A8397B1DCDAF
    assert uavdc.next_episode_seed(2**64 - 1) == uavdc.next_episode_seed(-1 % 2**64)


def test_step_subset_of_lanes(client):
    with client.create_group(num_lanes=3, num_nodes=5) as a, client.create_group(num_lanes=3, num_nodes=5) as b:
        a.reset([1, 2, 3])
        b.reset([1, 2, 3])
        act = np.array([[0.5, 20.0], [1.5, 10.0], [3.0, 15.0]], dtype=np.float32)
        ra = a.step(act[[2, 0]], lanes=[2, 0], want_info=True)
        rb = b.step(act)
        assert ra.obs.shape == (2, 13) and len(ra.infos) == 2
        assert np.array_equal(ra.obs, rb.obs[[2, 0]]) and np.array_equal(ra.rewards, rb.rewards[[2, 0]])
        assert [s["steps"] for s in a.describe().lanes] == [1, 0, 1], "unlisted lanes are untouched"
        with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
            a.step(act, lanes=[0, 1])
        with pytest.raises(uavdc.InvalidArgumentError, match="lanes"):
            a.step(act[:2], lanes=[0, 0])


def test_grpcio_reflections_v1alpha_client_lists_the_services(address):
    from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase

    with grpc.insecure_channel(address) as ch:
        services = ProtoReflectionDescriptorDatabase(ch).get_services()
    assert "uavdc.v1.Env" in services and "grpc.health.v1.Health" in services
