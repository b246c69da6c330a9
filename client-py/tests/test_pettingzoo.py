"""A fleet as a PettingZoo ParallelEnv (issue 42) and the per-UAV credit it rewards with (MODEL §8):
PettingZoo's own API and seed tests, the agents' views of the lane, the credit's arithmetic, and
one UAV unchanged from the gymnasium env."""

from __future__ import annotations

import math

import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import uavdc  # noqa: E402
import uavdc.pettingzoo as upz  # noqa: E402

K = 8
FLEET = {"num_nodes": K, "num_uavs": 3, "max_steps": 30}


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_uavs": 1, "num_nodes": K, "max_steps": 30},
        dict(FLEET),
        {**FLEET, "altitude_control": True, "normalize_actions": True},
        {**FLEET, "num_uavs": 2, "reward": "shared"},
    ],
    ids=["m1", "m3", "m3-altitude-normalized", "m2-shared"],
)
def test_parallel_api_test_passes(address, kwargs):
    env = upz.parallel_env(address=address, **kwargs)
    try:
        parallel_api_test(env, num_cycles=200)
    finally:
        env.close()


def test_parallel_seed_test_passes(address):
    parallel_seed_test(lambda: upz.parallel_env(address=address, **FLEET), num_cycles=60)


def test_agents_spaces_and_views(address):
    env = upz.parallel_env(address=address, altitude_control=True, **FLEET)
    try:
        spec = env.server_spec
        assert env.possible_agents == ["uav_0", "uav_1", "uav_2"] and env.agents == []
        for u, a in enumerate(env.possible_agents):
            assert env.observation_space(a) is env.observation_space(a)
            assert env.observation_space(a).shape == (2 * K + 3 * 3 + 1,)
            act = env.action_space(a)
            assert act.shape == (3,)
            np.testing.assert_array_equal(act.low, spec.action_low[3 * u : 3 * u + 3])
            np.testing.assert_array_equal(act.high, spec.action_high[3 * u : 3 * u + 3])
        with pytest.raises(KeyError, match="unknown agent 'uav_3'"):
            env.observation_space("uav_3")
        with pytest.raises(RuntimeError, match="before reset"):
            env.state()
        obs, infos = env.reset(seed=1_000_000)
        assert env.agents == env.possible_agents and set(infos) == set(env.agents)
        state = env.state()
        assert state in env.state_space and state.shape == (spec.obs_dim,)
        names = spec.observation_names
        for u, a in enumerate(env.agents):
            o = obs[a]
            assert o in env.observation_space(a)
            # The nodes' flags and the pheromone as the lane's; its own position first.
            np.testing.assert_array_equal(o[: 2 * K], state[: 2 * K])
            assert o[-1] == state[-1]
            own = slice(2 * K + 3 * u, 2 * K + 3 * u + 3)
            np.testing.assert_array_equal(o[2 * K : 2 * K + 3], state[own])
            # The others from its own on, in the fleet's cyclic order.
            others = [(u + r) % 3 for r in (1, 2)]
            rest = [state[2 * K + 3 * m : 2 * K + 3 * m + 3] for m in others] + [state[-1:]]
            np.testing.assert_array_equal(o[2 * K + 3 :], np.concatenate(rest))
            view = [names[i] for i in upz.agent_observation_index(K, 3, 3, u)]
            assert sorted(view) == sorted(names) and view[2 * K] == f"x_{u + 1}/D"
            assert infos[a]["x"] == pytest.approx(o[2 * K] * 1000.0, rel=1e-6)
            assert infos[a]["episode_seed"] == 1_000_000
    finally:
        env.close()


def test_bad_actions_name_the_agent_and_change_nothing(address):
    env = upz.parallel_env(address=address, **FLEET)
    try:
        env.reset(seed=3)
        good = {a: np.array([0.5, 10.0], dtype=np.float32) for a in env.agents}
        with pytest.raises(ValueError, match="no action for uav_2"):
            env.step({k: v for k, v in good.items() if k != "uav_2"})
        with pytest.raises(ValueError, match="actions for agents not acting: uav_9"):
            env.step({**good, "uav_9": good["uav_0"]})
        with pytest.raises(ValueError, match=r"actions\['uav_1'\]: expected 2 values"):
            env.step({**good, "uav_1": np.zeros(3, dtype=np.float32)})
        with pytest.raises(uavdc.InvalidArgumentError, match="actions"):
            env.step({**good, "uav_0": np.array([math.nan, 1.0], dtype=np.float32)})
        assert [lane["steps"] for lane in env.describe().lanes] == [0], "a refused step changes nothing"
        env.step(good)
        assert env.describe().lanes[0]["steps"] == 1
        with pytest.raises(ValueError, match="reward must be one of"):
            upz.parallel_env(address=address, reward="team", **FLEET)
        with pytest.raises(ValueError, match="no render modes"):
            upz.parallel_env(address=address, render_mode="human", **FLEET)
    finally:
        env.close()


def _towards_nearest(env, nodes, obs, rng):
    """Each agent heads for the nearest unserved node at full speed, now and then at random."""
    out = {}
    for a in env.agents:
        o = obs[a]
        left = np.flatnonzero(o[K : 2 * K] == 0)
        if len(left) == 0 or rng.random() < 0.2:
            out[a] = env.action_space(a).sample()
            continue
        p = o[2 * K : 2 * K + 2] * 1000.0
        q = nodes[left[np.argmin(np.hypot(*(nodes[left] - p).T))]]
        out[a] = np.array([math.atan2(q[1] - p[1], q[0] - p[0]) % (2 * math.pi), 20.0], dtype=np.float32)
    return out


def test_credit_is_each_uavs_own_pheromone(address):
    kappa_cov, kappa_dis, p_ob = 10.0, 1.0, 1.0 / K
    env = upz.parallel_env(address=address, **FLEET)
    shared = upz.parallel_env(address=address, reward="shared", **FLEET)
    try:
        rng = np.random.default_rng(4)
        for a in env.possible_agents:
            env.action_space(a).seed(11)
        obs, _ = env.reset(seed=21)
        shared.reset(seed=21)
        nodes = env.describe().nodes
        zeta = dict.fromkeys(env.possible_agents, 0.0)
        team = 0.0
        served = set()
        by = set()
        while env.agents:
            acts = _towards_nearest(env, nodes, obs, rng)
            obs, rewards, term, trunc, infos = env.step(acts)
            _, team_rewards, *_ = shared.step(acts)
            n = next(iter(infos.values()))["steps"]
            done = all(term.values())
            bonus = 30 - n if done else 0
            newly = 0
            for a, i in infos.items():
                own = len(i["served_now"])
                newly += own
                served |= set(i["served_now"].tolist())
                if own:
                    by.add(a)
                zeta[a] += own * kappa_cov - kappa_dis - p_ob * i["boundary_violation"]
                assert i["pheromone"] == pytest.approx(zeta[a], abs=1e-9)
                want = 2 / (1 + math.exp(-zeta[a] / (K * kappa_cov))) - 1 + bonus
                assert rewards[a] == i["credit"] == pytest.approx(want, abs=1e-12)
            team += newly * kappa_cov - kappa_dis - p_ob * sum(i["boundary_violation"] for i in infos.values())
            # The agents' pheromones sum to the fleet's, but for the M - 1 extra step costs.
            assert sum(zeta.values()) == pytest.approx(team - 2 * kappa_dis * n, abs=1e-9)
            want_team = 2 / (1 + math.exp(-team / (K * kappa_cov))) - 1 + bonus
            for r in team_rewards.values():
                assert r == pytest.approx(want_team, abs=1e-12)
            if not env.agents:
                assert {i["served_total"] for i in infos.values()} == {len(served)}
                assert all("metrics" in i for i in infos.values())
        # Not vacuous: several UAVs served nodes.
        assert len(served) >= K // 2 and len(by) >= 2, (served, by)
        with pytest.raises(RuntimeError, match="after the episode ended"):
            env.step({})
    finally:
        env.close()
        shared.close()


def test_one_uav_is_the_gymnasium_env_bit_for_bit(address):
    rng = np.random.default_rng(6)
    actions = np.stack([rng.uniform(0, 2 * math.pi, 30), rng.uniform(0, 20, 30)], axis=1).astype(np.float32)
    pz = upz.parallel_env(address=address, num_uavs=1, num_nodes=K, max_steps=30)
    gym_env = uavdc.UavdcEnv(address=address, num_nodes=K, max_steps=30)
    try:
        o1, _ = pz.reset(seed=8)
        o2, _ = gym_env.reset(seed=8)
        assert o1["uav_0"].tobytes() == o2.tobytes()
        for a in actions:
            o1, r1, t1, u1, i1 = pz.step({"uav_0": a})
            o2, r2, t2, u2, i2 = gym_env.step(a)
            assert o1["uav_0"].tobytes() == o2.tobytes()
            assert np.float64(r1["uav_0"]).tobytes() == np.float64(r2).tobytes()
            assert i1["uav_0"]["credit"] == r2 and i1["uav_0"]["pheromone"] == i2["pheromone"]
            assert (t1["uav_0"], u1["uav_0"]) == (t2, u2)
            if t2 or u2:
                assert pz.agents == [] and i1["uav_0"]["metrics"] == i2["metrics"]
                break
    finally:
        pz.close()
        gym_env.close()
