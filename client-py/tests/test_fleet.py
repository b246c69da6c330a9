"""A fleet of UAVs and flight in three dimensions (MODEL §8, issue 15) through the client: spaces
that follow the spec, per-UAV infos, bad actions, the normalised action map, and the paper's
model (M = 1, fixed altitude) unchanged."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uavdc
from uavdc._proto.uavdc.v1 import env_pb2 as pb
from uavdc.scenario import build_scenario

K = 8
FLEET = {"num_nodes": K, "num_uavs": 3, "altitude_control": True, "max_steps": 40}
UAV_KEYS = {"x", "y", "altitude", "hover_time", "step_energy", "energy", "served_now", "boundary_violation"}
UAV_KEYS |= {"pheromone", "credit"}


def names(m: int, alt: bool) -> tuple[str, ...]:
    per = ("theta", "v", "h") if alt else ("theta", "v")
    return tuple(f"{c}_{u}" for u in range(1, m + 1) for c in per)


# -- scenario -------------------------------------------------------------------------------------


def test_scenario_fields_are_typed():
    s = build_scenario(
        {"num_uavs": 3, "min_separation": 25, "altitude_control": True, "altitude_min": 80.0,
         "altitude_max": 150.0, "climb_rate": 4, "propulsion": {"weight": 25.0}}
    )
    assert (s.num_uavs, s.min_separation, s.altitude_control) == (3, 25.0, True)
    assert (s.altitude_min, s.altitude_max, s.climb_rate, s.propulsion.weight) == (80.0, 150.0, 4.0, 25.0)
    assert not build_scenario({"num_uavs": None}).HasField("num_uavs")
    for bad, err in [({"num_uavs": 2.0}, TypeError), ({"num_uavs": True}, TypeError), ({"num_uavs": -1}, ValueError),
                     ({"altitude_control": 1}, TypeError), ({"min_separation": "10"}, TypeError),
                     ({"propulsion": {"weight": "heavy"}}, TypeError)]:
        with pytest.raises(err, match=next(iter(bad)) if "propulsion" not in bad else "weight"):
            build_scenario(bad)
    for f in ("num_uavs", "min_separation", "altitude_control", "altitude_min", "altitude_max", "climb_rate"):
        assert f in uavdc.SCENARIO_FIELDS
    assert "weight" in uavdc.PROPULSION_FIELDS


def test_describe_resolves_the_fleet_scenario(client):
    with client.create_group(num_lanes=2, propulsion={"weight": 30.0}, min_separation=20.0, **FLEET) as g:
        d = g.describe()
        s = d.scenario
        assert s["num_uavs"] == 3 and s["altitude_control"] is True and s["min_separation"] == 20.0
        assert s["propulsion"]["weight"] == 30.0 and s["altitude_max"] == 200.0 and s["climb_rate"] == 5.0
        lo, hi = g.spec.altitude_range
        assert lo == pytest.approx(s["altitude_min"]) and hi == pytest.approx(s["altitude_max"])
        # Not reset yet: each lane still reports every UAV.
        g.reset([5, 6])
        for lane in g.describe().lanes:
            assert len(lane["uavs"]) == 3 and all(set(u) == {"x", "y", "altitude"} for u in lane["uavs"])
            assert (lane["x"], lane["y"]) == (lane["uavs"][0]["x"], lane["uavs"][0]["y"])
            assert [u["altitude"] for u in lane["uavs"]] == [s["altitude"]] * 3


# -- spaces -------------------------------------------------------------------------------------


@pytest.mark.parametrize("m,alt", [(1, True), (2, False), (3, True)])
def test_spaces_follow_the_spec(address, m, alt):
    with uavdc.Client(address) as c:
        env = uavdc.UavdcEnv(client=c, num_nodes=K, num_uavs=m, altitude_control=alt, max_steps=10)
        try:
            spec = env.server_spec
            per = 3 if alt else 2
            assert (spec.num_uavs, spec.altitude_control, spec.action_dim) == (m, alt, m * per)
            assert spec.obs_dim == 2 * K + m * per + 1 == env.observation_space.shape[0]
            want = names(m, alt) if m > 1 else (("theta", "v", "h") if alt else ("theta", "v"))
            assert spec.action_names == want
            assert env.action_space.shape == (m * per,) and env.action_space.dtype == np.float32
            low = env.action_space.low.reshape(m, per)
            high = env.action_space.high.reshape(m, per)
            np.testing.assert_array_equal(low[:, :2], 0.0)
            np.testing.assert_allclose(high[:, :2], [[2 * math.pi, 20.0]] * m, rtol=1e-6)
            if alt:
                assert spec.altitude_range == (float(low[0, 2]), float(high[0, 2]))
                np.testing.assert_array_equal(high[:, 2], 200.0)
                assert np.all(low[:, 2] == low[0, 2]) and 0 < low[0, 2] < 200
            else:
                assert spec.altitude_range is None
            # The observation layout: b, c, each UAV's x/D, y/D (and h/h_max), zeta.
            uav_fields = spec.observation_names[2 * K : -1]
            assert len(uav_fields) == m * per and spec.observation_names[-1].startswith("zeta")
            obs, info = env.reset(seed=3)
            assert obs in env.observation_space and len(info["uavs"]) == m
            obs, *_ = env.step(env.action_space.sample())
            assert obs in env.observation_space
        finally:
            env.close()
        n = uavdc.UavdcEnv(client=c, normalize_actions=True, num_nodes=K, num_uavs=m, altitude_control=alt)
        try:
            assert n.action_space.shape == (m * per,)
            np.testing.assert_array_equal(n.action_space.low, -1.0)
            np.testing.assert_array_equal(n.action_space.high, 1.0)
        finally:
            n.close()
    v = uavdc.UavdcVectorEnv(3, address=address, num_nodes=K, num_uavs=m, altitude_control=alt)
    try:
        assert v.single_action_space.shape == (m * per,) and v.action_space.shape == (3, m * per)
        assert v.single_observation_space.shape == (2 * K + m * per + 1,)
        v.reset(seed=1)
        obs, *_ = v.step(v.action_space.sample())
        assert obs.shape == (3, 2 * K + m * per + 1)
    finally:
        v.close()


def test_sb3_vec_env_spaces(address):
    pytest.importorskip("stable_baselines3")
    from uavdc.sb3 import UavdcVecEnv

    env = UavdcVecEnv(2, address=address, normalize_actions=True, **FLEET)
    try:
        assert env.action_space.shape == (9,) and env.observation_space.shape == (2 * K + 10,)
        env.seed(4)
        env.reset()
        env.step_async(np.zeros((2, 9), dtype=np.float32))
        obs, rewards, dones, infos = env.step_wait()
        assert obs.shape == (2, 2 * K + 10) and rewards.shape == (2,)
    finally:
        env.close()


def test_check_env_on_a_fleet_with_normalized_actions(address):
    env = uavdc.UavdcEnv(address=address, normalize_actions=True, **FLEET)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=True)
    finally:
        env.close()


# -- bad actions --------------------------------------------------------------------------------


def test_wrong_action_count_names_the_field(client):
    with client.create_group(num_lanes=2, **FLEET) as g:
        g.reset([1, 2])
        good = np.tile([0.5, 10.0, 120.0], (2, 3)).astype(np.float32)
        # The client refuses a wrong shape before sending it...
        with pytest.raises(ValueError, match=r"actions must have shape \(2, 9\).*theta_1, v_1, h_1"):
            g.step(good[:, :8])
        with pytest.raises(ValueError, match=r"actions must have shape"):
            g.step(np.zeros((2, 3, 2), dtype=np.float32))
        # ... and (n, M, 3) is the same action.
        g.step(good.reshape(2, 3, 3))
        # The server refuses it too (a client that does not check).
        for count in (8, 10, 2 * 2):
            req = pb.StepRequest(group_id=g.id, actions=[1.0] * count)
            with pytest.raises(uavdc.InvalidArgumentError, match="actions"):
                g._call("step", "Step", req)
        assert [lane["steps"] for lane in g.describe().lanes] == [1, 1], "a refused step changes nothing"
    env = uavdc.UavdcEnv(client=client, **FLEET)
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match=r"actions: expected 1 x 9 values"):
            env.step(np.zeros(6, dtype=np.float32))
    finally:
        env.close()


def test_altitude_outside_the_range_names_the_field(client):
    with client.create_group(num_lanes=2, **FLEET) as g:
        g.reset([1, 2])
        lo, hi = g.spec.altitude_range
        before = g.describe().lanes
        a = np.tile([0.5, 10.0, (lo + hi) / 2], (2, 3)).astype(np.float32)
        for bad in (np.float32(hi) + np.float32(0.5), np.float32(lo) - np.float32(0.5), 0.0, np.nan):
            b = a.copy()
            b[1, 5] = bad  # lane 1, UAV 2's altitude
            with pytest.raises(uavdc.InvalidArgumentError, match=r"actions\[14\].*h_2") as e:
                g.step(b)
            assert "lane 1" in str(e.value)
        after = g.describe().lanes
        assert after == before, "a refused step changes nothing"
        # The bounds themselves, as sent (float32), are allowed.
        a[0, 2], a[1, 5] = lo, hi
        g.step(a)


def test_max_uavs_is_a_server_limit(client, start_server):
    with client.create_group(num_uavs=16, num_nodes=4):
        pass
    with pytest.raises(uavdc.EnvError, match="max-uavs"):
        client.create_group(num_uavs=17, num_nodes=4)
    srv = start_server("--max-uavs", "2")
    with uavdc.Client(srv.address) as c:
        with c.create_group(num_uavs=2, num_nodes=4):
            pass
        with pytest.raises(uavdc.EnvError, match="max-uavs"):
            c.create_group(num_uavs=3, num_nodes=4)


# -- per-UAV infos ------------------------------------------------------------------------------


def test_per_uav_infos_are_consistent(client):
    m = 3
    with client.create_group(num_lanes=2, num_nodes=12, num_uavs=m, altitude_control=True, max_steps=60) as g:
        d = g.describe()
        side, lo, hi = d.area_side, *g.spec.altitude_range
        k_up = d.scenario["max_served_per_step"]
        climb = d.scenario["climb_rate"] * d.scenario["flight_time"]
        greedy = uavdc.GreedyNearestPolicy(d)
        rng = np.random.default_rng(0)
        obs, infos = g.reset([11, 12], want_info=True)
        prev = [np.array([[u["x"], u["y"], u["altitude"]] for u in i["uavs"]]) for i in infos]
        served_any = 0
        for _ in range(60):
            a = greedy(obs).reshape(2, m, 3)
            a[..., 2] = rng.uniform(lo, hi, size=(2, m)).astype(np.float32)
            r = g.step(a, want_info=True)
            for lane, info in enumerate(r.infos):
                if info["steps"] == 0:  # autoreset in this step
                    prev[lane] = np.array([[u["x"], u["y"], u["altitude"]] for u in info["uavs"]])
                    continue
                uavs = info["uavs"]
                assert len(uavs) == m and all(set(u) == UAV_KEYS for u in uavs)
                served = [set(u["served_now"].tolist()) for u in uavs]
                assert all(len(s) <= k_up for s in served)
                assert sum(map(len, served)) == len(set().union(*served)), "a node served by two UAVs"
                assert set().union(*served) == set(info["served_now"].tolist())
                served_any += len(info["served_now"])
                # The lane's fields: UAV 1's position; the fleet's hover time, energy, violation.
                assert (info["x"], info["y"]) == (uavs[0]["x"], uavs[0]["y"])
                assert info["hover_time"] == pytest.approx(max(u["hover_time"] for u in uavs))
                assert info["step_energy"] == pytest.approx(sum(u["step_energy"] for u in uavs))
                assert info["energy"] == pytest.approx(sum(u["energy"] for u in uavs))
                assert info["boundary_violation"] == any(u["boundary_violation"] for u in uavs)
                pos = np.array([[u["x"], u["y"], u["altitude"]] for u in uavs])
                assert np.all((pos[:, :2] >= 0) & (pos[:, :2] <= side))
                assert np.all((pos[:, 2] >= lo - 1e-3) & (pos[:, 2] <= hi + 1e-3))
                assert np.all(np.abs(pos[:, 2] - prev[lane][:, 2]) <= climb + 1e-6)
                # The observation holds each UAV's x/D, y/D, h/h_max.
                o = r.obs[lane, 2 * g.num_nodes : -1].reshape(m, 3)
                np.testing.assert_allclose(o[:, :2], pos[:, :2] / side, atol=1e-6)
                np.testing.assert_allclose(o[:, 2], pos[:, 2] / hi, atol=1e-6)
                prev[lane] = pos
            obs = r.obs
        assert served_any > 0
        lanes = g.describe().lanes
        for lane, state in enumerate(lanes):
            np.testing.assert_array_equal([[u["x"], u["y"], u["altitude"]] for u in state["uavs"]], prev[lane])


def test_min_separation_cancels_closing_moves(client):
    sep, m = 150.0, 4
    with client.create_group(num_lanes=6, num_nodes=10, num_uavs=m, altitude_control=True, min_separation=sep,
                             max_steps=100) as g:
        lo, hi = g.spec.altitude_range
        rng = np.random.default_rng(0)

        def positions(info):
            return np.array([[u["x"], u["y"], u["altitude"]] for u in info["uavs"]])

        _, infos = g.reset(list(range(6)), want_info=True)
        prev = [positions(i) for i in infos]
        cancelled = 0
        for _ in range(60):
            a = np.stack([rng.uniform(0, 2 * math.pi, (6, m)), rng.uniform(0, 20, (6, m)),
                          rng.uniform(lo, hi, (6, m))], axis=-1).astype(np.float32)
            r = g.step(a, want_info=True)
            for lane, info in enumerate(r.infos):
                p = positions(info)
                if info["steps"] > 0:
                    d0 = np.linalg.norm(prev[lane][:, None] - prev[lane][None], axis=-1)
                    d1 = np.linalg.norm(p[:, None] - p[None], axis=-1)
                    # No pair ends closer than the separation and closer than it was (3D).
                    assert not np.any((d1 < sep) & (d1 < d0 - 1e-9))
                    cancelled += sum(u["boundary_violation"] for u in info["uavs"])
                prev[lane] = p
        assert cancelled > 0


def test_vector_env_batches_uav_infos(address):
    v = uavdc.UavdcVectorEnv(2, address=address, want_info=True, **FLEET)
    try:
        _, info = v.reset(seed=0)
        assert info["uavs"].dtype == object and [len(u) for u in info["uavs"]] == [3, 3]
        _, _, _, _, info = v.step(v.action_space.sample())
        assert [len(u) for u in info["uavs"]] == [3, 3] and set(info["uavs"][1][2]) == UAV_KEYS
    finally:
        v.close()


def test_evaluate_counts_the_nodes_each_uav_served(address):
    """per_uav=True adds served_by_uav (summing to served) and changes nothing else; a group
    (autoreset, so a finished lane's count comes from its final info) and an env agree per seed;
    the fleet's Greedy shares the nodes out; one UAV serves them all."""
    fleet = {"num_nodes": K, "num_uavs": 2, "max_steps": 60}
    with uavdc.Client(address) as c, c.create_group(num_lanes=3, **fleet) as g:
        greedy = uavdc.GreedyNearestPolicy(g.describe())
        plain = uavdc.evaluate(g, greedy, episodes=5, seed=11, vectorized=True)
        counted = uavdc.evaluate(g, greedy, episodes=5, seed=11, vectorized=True, per_uav=True)
    assert all(sum(m["served_by_uav"]) == m["served"] and len(m["served_by_uav"]) == 2 for m in counted)
    assert [{k: v for k, v in m.items() if k != "served_by_uav"} for m in counted] == plain
    assert all(min(m["served_by_uav"]) > 0 for m in counted), "the fleet's Greedy shares the nodes out"
    env = uavdc.UavdcEnv(address=address, **fleet)
    try:
        alone = uavdc.evaluate(env, uavdc.GreedyNearestPolicy(env.describe()), episodes=3, seed=11, per_uav=True)
    finally:
        env.close()
    by_seed = {m["seed"]: m["served_by_uav"] for m in counted}
    assert [m["served_by_uav"] for m in alone] == [by_seed[s] for s in (11, 12, 13)]
    one = uavdc.UavdcEnv(address=address, num_nodes=K, max_steps=60)
    try:
        ms = uavdc.evaluate(one, uavdc.GreedyNearestPolicy(one.describe()), episodes=2, seed=11, per_uav=True)
    finally:
        one.close()
    assert all(m["served_by_uav"] == [m["served"]] for m in ms)


# -- the normalised action map --------------------------------------------------------------------


def reference_map(a: np.ndarray, v_max: float, lo: float, hi: float) -> np.ndarray:
    """The trainer's ActionMap, component by component in float32 (learner/src/td3.rs)."""
    f = np.float32
    out = np.empty_like(a, dtype=np.float32)
    for idx in np.ndindex(a.shape[:-1]):
        for u in range(a.shape[-1] // 3):
            x0, x1, x2 = (f(min(max(c, -1.0), 1.0)) for c in a[idx][3 * u : 3 * u + 3])
            out[idx][3 * u] = f(math.pi) * (x0 + f(1))
            out[idx][3 * u + 1] = f(v_max) * (x1 + f(1)) / f(2)
            h = f(lo) + (f(hi) - f(lo)) * (x2 + f(1)) / f(2)
            out[idx][3 * u + 2] = min(max(h, f(lo)), f(hi))
    return out


def test_to_env_action_for_a_fleet_with_altitude():
    lo, hi = np.float32(85.0), np.float32(200.0)
    rng = np.random.default_rng(1)
    a = rng.uniform(-1.2, 1.2, size=(40, 9)).astype(np.float32)
    a[0], a[1] = -1, 1
    got = uavdc.to_env_action(a, 20.0, (lo, hi))
    assert got.dtype == np.float32 and got.shape == (40, 9)
    np.testing.assert_array_equal(got, reference_map(a, 20.0, lo, hi))
    np.testing.assert_array_equal(got[0].reshape(3, 3), [[0, 0, lo]] * 3)
    np.testing.assert_allclose(got[1].reshape(3, 3), [[2 * math.pi, 20, hi]] * 3, rtol=1e-7)
    assert np.all((got[:, 2::3] >= lo) & (got[:, 2::3] <= hi))
    # Per UAV, the same map as the paper's [θ, v].
    per_uav = uavdc.to_env_action(a.reshape(40, 3, 3)[..., :2], 20.0)
    np.testing.assert_array_equal(got.reshape(40, 3, 3)[..., :2], per_uav)
    # A fleet without altitude control: M x 2.
    np.testing.assert_array_equal(uavdc.to_env_action(a[:, :6], 20.0).reshape(40, 3, 2),
                                  uavdc.to_env_action(a[:, :6].reshape(40, 3, 2), 20.0))
    with pytest.raises(ValueError, match="3 components"):
        uavdc.to_env_action(a[:, :8], 20.0, (lo, hi))
    with pytest.raises(ValueError, match="2 components"):
        uavdc.to_env_action(a[:, :3], 20.0)
    # Non-finite values pass through for the server to refuse.
    assert np.isnan(uavdc.to_env_action(np.array([0, 0, np.nan], dtype=np.float32), 20.0, (lo, hi))[2])


def test_normalized_fleet_actions_fly_as_the_mapped_ones(address):
    rng = np.random.default_rng(2)
    norm = rng.uniform(-1, 1, size=(15, 9)).astype(np.float32)
    norm[0], norm[1] = -1, 1
    with uavdc.Client(address) as c:
        a = uavdc.UavdcEnv(client=c, **FLEET)
        b = uavdc.UavdcEnv(client=c, normalize_actions=True, **FLEET)
        try:
            rng_ = a.server_spec.altitude_range
            assert b.altitude_range == rng_
            phys = uavdc.to_env_action(norm, a.server_spec.v_max, rng_)
            np.testing.assert_array_equal(phys, reference_map(norm, 20.0, *rng_))
            oa, _ = a.reset(seed=9)
            ob, _ = b.reset(seed=9)
            np.testing.assert_array_equal(oa, ob)
            for n, p in zip(norm, phys, strict=True):
                ra, rb = a.step(p), b.step(n)
                np.testing.assert_array_equal(ra[0], rb[0])
                assert ra[1:4] == rb[1:4]
                assert [u["altitude"] for u in ra[4]["uavs"]] == [u["altitude"] for u in rb[4]["uavs"]]
                if ra[2] or ra[3]:
                    break
        finally:
            a.close()
            b.close()
    v = uavdc.UavdcVectorEnv(3, address=address, normalize_actions=True, **FLEET)
    w = uavdc.UavdcVectorEnv(3, address=address, **FLEET)
    try:
        assert v.single_action_space.shape == (9,) and float(v.single_action_space.high[2]) == 1.0
        np.testing.assert_array_equal(v.reset(seed=3)[0], w.reset(seed=3)[0])
        ov, *_ = v.step(norm[:3])
        ow, *_ = w.step(phys[:3])
        np.testing.assert_array_equal(ov, ow)
    finally:
        v.close()
        w.close()


# -- the paper's model, unchanged -----------------------------------------------------------------


def _fly(env, seed: int, actions: np.ndarray):
    obs, info = env.reset(seed=seed)
    out = [obs]
    rewards, infos = [], [info]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.stack(out), np.array(rewards), infos


def test_the_paper_model_is_bit_identical_with_explicit_defaults(client):
    rng = np.random.default_rng(5)
    actions = np.stack([rng.uniform(0, 2 * math.pi, 40), rng.uniform(0, 20, 40)], axis=1).astype(np.float32)
    base = {"num_nodes": 10, "max_steps": 40, "scenario_seed": 2}
    old = uavdc.UavdcEnv(client=client, **base)
    new = uavdc.UavdcEnv(client=client, num_uavs=1, altitude_control=False, min_separation=None, **base)
    try:
        for env in (old, new):
            spec = env.server_spec
            assert spec.action_names == ("theta", "v") and spec.action_dim == 2
            assert (spec.num_uavs, spec.altitude_control, spec.obs_dim) == (1, False, 2 * 10 + 3)
            assert spec.observation_names[20:] == ("x/D", "y/D", "zeta/(K*kappa_cov)")
            np.testing.assert_allclose(spec.action_high, [2 * math.pi, 20.0], rtol=1e-6)
            assert env.action_space.shape == (2,)
        o1, r1, i1 = _fly(old, 7, actions)
        o2, r2, i2 = _fly(new, 7, actions)
        assert o1.tobytes() == o2.tobytes() and r1.tobytes() == r2.tobytes()
        for a, b in zip(i1, i2, strict=True):
            assert a.keys() == b.keys()
            for key in a:
                if key == "uavs":
                    continue
                assert np.array_equal(a[key], b[key]), key
            # One UAV: its info is the lane's.
            (u,) = a["uavs"]
            assert (u["x"], u["y"], u["altitude"]) == (a["x"], a["y"], 95.0)
            assert (u["hover_time"], u["boundary_violation"]) == (a["hover_time"], a["boundary_violation"])
            assert u["step_energy"] == a["step_energy"] and u["energy"] == a["energy"]
            assert np.array_equal(u["served_now"], a["served_now"])
        # The same over a group with the old (n, 2) actions, and the Describe lane state.
        with client.create_group(num_lanes=2, **base) as g:
            obs = g.reset([7, 8])
            np.testing.assert_array_equal(obs[0], o1[0])
            for t in range(5):
                obs = g.step(np.stack([actions[t], actions[t]])).obs
            np.testing.assert_array_equal(obs[0], o1[5])
            lane = g.describe().lanes[0]
            assert lane["uavs"] == [{"x": i1[5]["x"], "y": i1[5]["y"], "altitude": 95.0}]
    finally:
        old.close()
        new.close()


# Digests of 300 steps of 4 lanes on each case (random-ish actions, every third step towards the
# nearest unserved node), recorded with the env-server from before MODEL §8 (commit cfb7c4d) and
# the client of that commit; today's client and server must reproduce them bit for bit.
PAPER_DIGESTS = {
    "default": "9e6fd473172aaae74217bc2e",
    "k10": "b9461d02fe8dc71154ee552b",
    "params": "e6c8d78affe9f8ec96f110e5",
    "explicit": "7e1f01799e2630286aa026e8",
}

# The StepInfo fields of the paper's model (before MODEL §8 added `uavs`).
PAPER_INFO_KEYS = ("x", "y", "pheromone", "snr_db", "los", "served_now", "hover_time", "step_time", "step_energy",
                   "boundary_violation", "elapsed_time", "energy", "steps", "served_total")
PAPER_CASES = {
    "default": {"num_nodes": 25},
    "k10": {"num_nodes": 10, "scenario_seed": 3, "max_steps": 60},
    "params": {"num_nodes": 15, "altitude": 120.0, "max_served_per_step": 2, "eta_nlos": 15.0, "kappa_cov": 5.0,
               "boundary_penalty": 3.0, "propulsion": {"blade_power": 80.0}, "reward_shaping": False, "max_steps": 50},
    "explicit": {"area_side": 500.0, "max_steps": 40, "explicit_map": {
        "buildings": [(100, 100, 200, 200, 40), (300, 300, 350, 380, 25.5)],
        "nodes": [(50, 50), (250, 250), (400, 100), (450, 450)]}},
}


def _feed(h, v) -> None:
    h.update(repr(v).encode() if isinstance(v, (bool, int, float)) else np.ascontiguousarray(v).tobytes())


def _info(h, info) -> None:
    for k in PAPER_INFO_KEYS:
        _feed(h, info[k])


def paper_digests(client, steps: int = 300) -> dict[str, str]:
    out = {}
    for name, scenario in PAPER_CASES.items():
        h = hashlib.sha256()
        with client.create_group(num_lanes=4, **scenario) as g:
            d = g.describe()
            _feed(h, d.buildings)
            _feed(h, d.nodes)
            _feed(h, d.coverage_radius)
            obs, infos = g.reset([1, 2, 3, 4], want_info=True)
            _feed(h, obs)
            for i in infos:
                _info(h, i)
            lanes, k, side = np.arange(4), len(d.nodes), d.area_side
            for t in range(steps):
                if t % 3 == 2:  # towards the nearest unserved node
                    pos = obs[:, 2 * k : 2 * k + 2].astype(np.float64) * side
                    delta = d.nodes[None] - pos[:, None]
                    dist = np.where(obs[:, k : 2 * k] > 0.5, np.inf, np.hypot(delta[..., 0], delta[..., 1]))
                    j = np.argmin(dist, axis=1)
                    to = delta[lanes, j]
                    left = dist[lanes, j]
                    a = np.stack([np.mod(np.arctan2(to[:, 1], to[:, 0]), 2 * math.pi),
                                  np.minimum(20.0, np.where(np.isfinite(left), left, 0.0) / 2.5)], axis=1)
                else:
                    a = np.stack([np.mod(0.37 * t + 1.3 * lanes + 0.1 * (t // 7), 2 * math.pi),
                                  np.mod(3.1 * t + 5.0 * lanes, 24.0)], axis=1)
                r = g.step(a.astype(np.float32), want_info=True)
                obs = r.obs
                for v in (r.obs, r.rewards, r.terminated, r.truncated):
                    _feed(h, v)
                for i in r.infos:
                    _info(h, i)
                for e in r.finished:
                    for v in (e.lane, e.final_obs, e.seed, e.next_seed):
                        _feed(h, v)
                    h.update(repr(sorted(e.metrics.items())).encode())
                    _info(h, e.final_info)
            for lane in g.describe().lanes:
                h.update(repr([lane[k] for k in ("active", "x", "y", "steps", "seed")]).encode())
        out[name] = h.hexdigest()[:24]
    return out


def test_the_paper_model_reproduces_the_pre_fleet_server(client):
    assert paper_digests(client) == PAPER_DIGESTS


def test_plot_map_draws_every_uav(address):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = uavdc.UavdcEnv(address=address, num_nodes=6, num_uavs=3, altitude_control=True, max_steps=25)
    try:
        d = env.describe()
        ro = uavdc.rollout(env, uavdc.GreedyNearestPolicy(d), seed=2)
        steps = ro["metrics"]["steps"]
        assert ro["trajectory"].shape == (steps + 1, 3, 3)
        ax = uavdc.plot_map(d, ro["trajectory"], served=ro["served"])
        assert len(ax.lines) == 9  # path, start, end for each UAV
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert [x.split(" (")[0] for x in labels if x.startswith("UAV")] == ["UAV 1", "UAV 2", "UAV 3"]
        assert "start" in labels and "end" in labels
        assert len({ln.get_color() for ln in ax.lines}) == 3
        plt.close(ax.figure)
        # (T, M, 2) too, and the old single path (T, 2).
        ax = uavdc.plot_map(d, ro["trajectory"][..., :2])
        assert len(ax.lines) == 9
        plt.close(ax.figure)
        ax = uavdc.plot_map(d, ro["trajectory"][:, 0, :2])
        assert len(ax.lines) == 3 and "UAV path" in [t.get_text() for t in ax.get_legend().get_texts()]
        plt.close(ax.figure)
        with pytest.raises(ValueError, match="trajectory"):
            uavdc.plot_map(d, np.zeros((4, 2, 5)))
        # Random fleet actions within the spec's bounds.
        rnd = uavdc.RandomPolicy.for_spec(env.server_spec, seed=0)
        a = rnd(np.zeros((4, env.server_spec.obs_dim), dtype=np.float32))
        assert a.shape == (4, 9) and all(a[i] in env.action_space for i in range(4))
    finally:
        env.close()


# -- fleet policies -------------------------------------------------------------------------------


def _write_policy(
    path, k: int, m: int, alt: bool, out_dim: int | None = None, in_config: bool = False, shared: bool = False
):
    """A policy file shaped as the trainer writes them, for a fleet (random weights); ``shared``:
    one actor for every UAV (``td3.fleet = "shared"``), outputting one UAV's components."""
    from safetensors.numpy import save_file

    per = 3 if alt else 2
    rng = np.random.default_rng(0)
    hidden, low = 16, m * per + 1
    out_dim = out_dim or (per if shared else None)
    shapes = {"spread.w": (low, 2 * k), "spread.b": (2 * k,), "l1.w": (4 * k, hidden), "l1.b": (hidden,),
              "l2.w": (hidden, hidden), "l2.b": (hidden,), "out.w": (hidden, out_dim or m * per),
              "out.b": (out_dim or m * per,)}
    tensors = {f"actor.{n}": rng.uniform(-0.5, 0.5, s).astype(np.float32) for n, s in shapes.items()}
    scenario = {"num_nodes": k, "max_steps": 30}
    meta = {"format": "uavdc.policy", "version": 1, "params": list(shapes), "k": k, "information_enhancement": True,
            "dimension_spread": True, "v_max": 20.0, "episodes": 1, "updates": 1,
            "config": {"scenario": scenario, "tricks": {"reward_shaping": True}, "eval": {"episodes": 5, "seed": 0}}}
    if shared:
        meta["shared_actor"] = True
    if in_config:
        scenario.update(num_uavs=m, altitude_control=alt)
    else:
        meta.update(num_uavs=m, altitude_control=alt)
    save_file(tensors, str(path), metadata={"uavdc.state": json.dumps(meta)})
    return path


@pytest.mark.parametrize("in_config", [False, True])
def test_load_policy_reads_a_fleet_shape(tmp_path, client, in_config):
    p = _write_policy(tmp_path / "policy.safetensors", k=4, m=2, alt=True, in_config=in_config)
    policy = uavdc.load_policy(p)
    assert (policy.num_uavs, policy.altitude_control, policy.action_dim, policy.obs_dim) == (2, True, 6, 15)
    obs = np.random.default_rng(3).random((5, 15), dtype=np.float32)
    norm = policy.normalized(obs)
    assert norm.shape == (5, 6) and np.all(np.abs(norm) <= 1)
    with pytest.raises(ValueError, match="altitude_range"):
        policy(obs)
    assert policy.scenario["num_uavs"] == 2 and policy.scenario["altitude_control"] is True
    with client.create_group(num_lanes=5, autoreset=False, **policy.scenario) as g:
        policy.altitude_range = g.spec.altitude_range
        acts = policy(obs)
        np.testing.assert_array_equal(acts, uavdc.to_env_action(norm, 20.0, g.spec.altitude_range))
        ms = uavdc.evaluate(g, policy, episodes=5, seed=0, vectorized=True)
        assert len(ms) == 5
    with pytest.raises(ValueError, match="reads 15"):
        policy.normalized(np.zeros(11, dtype=np.float32))
    bad = _write_policy(tmp_path / "bad.safetensors", k=4, m=2, alt=True, out_dim=4)
    with pytest.raises(ValueError, match="outputs 4 values"):
        uavdc.load_policy(bad)


def test_a_shared_fleet_actor_acts_on_every_uavs_own_view(tmp_path, client):
    k, m = 4, 3
    policy = uavdc.load_policy(_write_policy(tmp_path / "shared.safetensors", k=k, m=m, alt=False, shared=True))
    assert policy.shared_actor and (policy.action_dim, policy.obs_dim) == (6, 15)
    assert "shared_actor=True" in repr(policy)
    obs = np.random.default_rng(4).random((5, 15), dtype=np.float32)
    joint = policy.normalized(obs)
    assert joint.shape == (5, 6)
    for u in range(m):
        # UAV u's components are the actor's on its own view: the positions from its own on.
        view = obs[:, uavdc.agent_observation_index(k, m, 2, u)]
        # (To float32 rounding: 15 rows' products sum in another order than 5 rows'.)
        np.testing.assert_allclose(joint[:, 2 * u : 2 * u + 2], policy.agent_normalized(view), rtol=0, atol=1e-6)
        pos = view[:, 2 * k : 2 * k + 6].reshape(5, 3, 2)
        np.testing.assert_array_equal(pos[:, 0], obs[:, 2 * k + 2 * u : 2 * k + 2 * u + 2])
        nxt = (u + 1) % m
        np.testing.assert_array_equal(pos[:, 1], obs[:, 2 * k + 2 * nxt : 2 * k + 2 * nxt + 2])
    assert policy.agent_normalized(obs[0]).shape == (2,)
    with client.create_group(num_lanes=2, autoreset=False, **policy.scenario) as g:
        assert len(uavdc.evaluate(g, policy, episodes=2, seed=0, vectorized=True)) == 2
    # An actor with the joint action's outputs is not a shared one.
    with pytest.raises(ValueError, match="a shared actor for each of 3 UAV"):
        uavdc.load_policy(_write_policy(tmp_path / "bad.safetensors", k=k, m=m, alt=False, out_dim=6, shared=True))
    joint_policy = uavdc.load_policy(_write_policy(tmp_path / "joint.safetensors", k=k, m=m, alt=False))
    with pytest.raises(ValueError, match="needs a shared fleet actor"):
        joint_policy.agent_normalized(obs)


def test_the_trainers_shared_fleet_policy_acts_alike_here(tmp_path, client):
    """A shared fleet actor trained by the real trainer: the numpy policy reproduces its probe
    (the trainer's joint actions), and acts for each PettingZoo agent from the agent's view."""
    from conftest import trainer_binary

    run = tmp_path / "run"
    cfg = tmp_path / "shared.toml"
    cfg.write_text(
        f'run_dir = "{run}"\nepisodes = 3\nlanes = 1\nthreads = 1\ncheckpoint_every = 0\n'
        "[scenario]\nnum_nodes = 4\nnum_uavs = 2\narea_side = 400.0\nmax_steps = 20\n"
        '[td3]\nhidden = 16\nbatch_size = 16\nlearning_starts = 20\nbackend = "reference"\nfleet = "shared"\n'
    )
    out = subprocess.run([str(trainer_binary()), "train", "--config", str(cfg)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    shipped = tmp_path / "model"
    out = subprocess.run(
        [str(trainer_binary()), "export", "--run-dir", str(run), "--out", str(shipped)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    policy = uavdc.load_policy(shipped)
    assert policy.shared_actor and policy.num_uavs == 2 and policy.params["out.w"].shape[1] == 2
    obs, want = policy.probe
    np.testing.assert_allclose(policy.normalized(obs), want, rtol=0, atol=2e-5)
    for u in range(2):
        view = obs[:, uavdc.agent_observation_index(4, 2, 2, u)]
        np.testing.assert_allclose(policy.agent_normalized(view), want[:, 2 * u : 2 * u + 2], rtol=0, atol=2e-5)
    with client.create_group(num_lanes=2, autoreset=False, **policy.scenario) as g:
        assert len(uavdc.evaluate(g, policy, episodes=2, seed=0, vectorized=True)) == 2
