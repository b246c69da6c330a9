"""The gymnasium envs: check_env, spaces, seeding, registration, info contents."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import uavdc

INFO_KEYS = {"x", "y", "pheromone", "snr_db", "los", "served_now", "hover_time", "step_time", "step_energy",
             "boundary_violation", "elapsed_time", "energy", "steps", "served_total"}


def test_check_env_passes(address):
    env = uavdc.UavdcEnv(address=address, num_nodes=6, max_steps=30)
    try:
        with warnings.catch_warnings():
            # gymnasium recommends a [-1, 1] action box; ours is the physical [0, 2pi] x [0, v_max].
            warnings.filterwarnings("ignore", message=".*symmetric and normalized space.*")
            check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_spaces_and_episode(address):
    with uavdc.Client(address) as c:
        env = uavdc.UavdcEnv(client=c, num_nodes=5, max_steps=8)
        assert env.observation_space.shape == (13,) and env.observation_space.dtype == np.float32
        assert env.action_space.dtype == np.float32
        np.testing.assert_allclose(env.action_space.high, [2 * math.pi, 20.0], rtol=1e-6)
        obs, info = env.reset(seed=4)
        assert obs in env.observation_space and INFO_KEYS <= set(info) and info["episode_seed"] == 4
        for t in range(8):
            obs, r, term, trunc, info = env.step(np.array([0.25, 20.0], dtype=np.float32))
            assert INFO_KEYS <= set(info) and info["steps"] == t + 1 and isinstance(r, float)
            assert obs in env.observation_space
            assert ("metrics" in info) == (t == 7)
        assert trunc and not term
        assert info["metrics"]["steps"] == 8 and info["metrics"]["completed"] is False
        with pytest.raises(uavdc.FailedPreconditionError):
            env.step(np.array([0.0, 1.0]))
        env.close()
        assert env.group.closed
        # A shared client stays open.
        with c.create_group(num_nodes=2):
            pass


def test_seeding(address):
    env = uavdc.UavdcEnv(address=address, num_nodes=5)
    try:
        a, _ = env.reset(seed=42)
        b, _ = env.reset(seed=42)
        assert np.array_equal(a, b)
        # After one seeded reset, unseeded resets are reproducible.
        env.reset(seed=7)
        run1 = [env.reset()[1]["episode_seed"] for _ in range(3)]
        env.reset(seed=7)
        run2 = [env.reset()[1]["episode_seed"] for _ in range(3)]
        assert run1 == run2 and len(set(run1)) == 3
        o1, _ = env.reset(seed=run1[0])
        env.reset(seed=7)
        o2, _ = env.reset()
        assert np.array_equal(o1, o2), "reset() plays the episode of the seed drawn from np_random"
    finally:
        env.close()


def test_gymnasium_make_and_make_vec(address):
    env = gym.make("uavdc/Uavdc-v0", address=address, num_nodes=4, max_steps=10)
    try:
        assert isinstance(env.unwrapped, uavdc.UavdcEnv) and env.unwrapped.server_spec.num_nodes == 4
        obs, _ = env.reset(seed=1)
        assert obs.shape == (11,)
        env.step(env.action_space.sample())
    finally:
        env.close()
    venv = gym.make_vec("uavdc/Uavdc-v0", num_envs=3, address=address, num_nodes=4)
    try:
        assert isinstance(venv, uavdc.UavdcVectorEnv) and venv.num_envs == 3
        assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        assert venv.observation_space.shape == (3, 11) and venv.single_observation_space.shape == (11,)
        assert venv.action_space.shape == (3, 2) and venv.single_action_space.shape == (2,)
        obs, _ = venv.reset(seed=0)
        assert obs in venv.observation_space
    finally:
        venv.close()
    # The "module:id" form registers on the fly.
    e = gym.make("uavdc:uavdc/Uavdc-v0", address=address, num_nodes=3)
    e.close()


def test_describe_through_gymnasium_wrappers(address):
    """gymnasium >= 1.0 forwards no attributes through wrappers, so gym.make's env has no
    describe(); env.unwrapped.describe(), uavdc.describe(env) and the helpers that take a
    description (given the env itself) work through any wrapper."""
    import matplotlib

    matplotlib.use("Agg")
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("uavdc/Uavdc-v0", address=address, num_nodes=5, max_steps=20))
    try:
        want = env.unwrapped.describe()
        got = uavdc.describe(env)
        assert np.array_equal(got.nodes, want.nodes) and got.nodes.shape == (5, 2)
        assert np.array_equal(env.get_wrapper_attr("describe")().nodes, want.nodes)
        greedy = uavdc.GreedyNearestPolicy(env)
        assert np.array_equal(greedy.nodes, want.nodes)
        ms = uavdc.evaluate(env, greedy, episodes=1, seed=2)
        assert ms[0]["seed"] == 2
        ax = uavdc.plot_map(env)
        assert len(ax.collections) >= 2
    finally:
        env.close()
    venv = gym.make_vec("uavdc/Uavdc-v0", num_envs=2, address=address, num_nodes=4)
    try:
        assert uavdc.describe(venv).nodes.shape == (4, 2)
    finally:
        venv.close()
    with uavdc.Client(address) as c, c.create_group(num_nodes=3) as g:
        assert uavdc.describe(g).nodes.shape == (3, 2)
        assert uavdc.GreedyNearestPolicy(g).k == 3
    other = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="not a uavdc Group, UavdcEnv or UavdcVectorEnv"):
        uavdc.describe(other)
    with pytest.raises(TypeError, match=r"env.unwrapped.describe\(\)"):
        uavdc.GreedyNearestPolicy(other)
    other.close()


def test_unknown_scenario_kwarg_through_make(address):
    with pytest.raises(TypeError, match="num_nodez"):
        gym.make("uavdc/Uavdc-v0", address=address, num_nodez=4)


def test_evaluate_and_plot(address):
    import matplotlib

    matplotlib.use("Agg")
    env = uavdc.UavdcEnv(address=address, num_nodes=6, max_steps=60)
    try:
        greedy = uavdc.GreedyNearestPolicy(env.describe())
        ms = uavdc.evaluate(env, greedy, episodes=2, seed=3)
        assert [m["seed"] for m in ms] == [3, 4] and all(m["steps"] <= 60 for m in ms)
        assert ms == uavdc.evaluate(env, greedy, episodes=2, seed=3), "evaluation is reproducible"
        rnd = uavdc.evaluate(env, uavdc.RandomPolicy(seed=0), episodes=2, seed=3)
        assert sum(m["served"] for m in ms) > sum(m["served"] for m in rnd), "greedy serves more than random"
        ro = uavdc.rollout(env, greedy, seed=3)
        assert ro["trajectory"].shape == (ro["metrics"]["steps"] + 1, 2) and ro["served"].shape == (6,)
        assert ro["metrics"] == {k: v for k, v in ms[0].items() if k != "seed"}
        ax = uavdc.plot_map(env.describe(), ro["trajectory"], served=ro["served"], show_coverage=True)
        assert len(ax.collections) >= 3 and len(ax.lines) == 3
    finally:
        env.close()
    with uavdc.Client(address) as c, c.create_group(num_lanes=3, num_nodes=6, max_steps=60) as g:
        ms = uavdc.evaluate(g, uavdc.GreedyNearestPolicy(g.describe()), episodes=5, seed=3, vectorized=True)
        assert [m["lane"] for m in ms] == [0, 0, 1, 1, 2]
        assert ms[0]["seed"] == 3 and ms[1]["seed"] == uavdc.next_episode_seed(3)
    with uavdc.Client(address) as c, c.create_group(num_lanes=2, num_nodes=6, max_steps=60, autoreset=False) as g:
        ms2 = uavdc.evaluate(g, uavdc.GreedyNearestPolicy(g.describe()), episodes=3, seed=3)
        assert [m["seed"] for m in ms2] == [3, uavdc.next_episode_seed(3), 4]


def test_normalized_actions_pass_the_checker_without_warnings(address):
    env = uavdc.UavdcEnv(address=address, num_nodes=6, max_steps=30, normalize_actions=True)
    try:
        assert env.action_space.shape == (2,)
        np.testing.assert_array_equal(env.action_space.low, [-1, -1])
        np.testing.assert_array_equal(env.action_space.high, [1, 1])
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_normalized_actions_map_as_the_trainers_actor(address):
    """The same episode flown with [θ, v] and with the normalised actions that map to them."""
    rng = np.random.default_rng(0)
    norm = rng.uniform(-1, 1, size=(12, 2)).astype(np.float32)
    norm[0] = [-1, -1]
    norm[1] = [1, 1]
    phys = uavdc.to_env_action(norm, 20.0)
    np.testing.assert_allclose(phys[0], [0.0, 0.0])
    np.testing.assert_allclose(phys[1], [2 * math.pi, 20.0], rtol=1e-6)
    # Outside the box: clipped to it.
    np.testing.assert_array_equal(uavdc.to_env_action(np.array([3.0, -7.0], dtype=np.float32), 20.0), phys[1] * [1, 0])
    with uavdc.Client(address) as c:
        a = uavdc.UavdcEnv(client=c, num_nodes=5, max_steps=12)
        b = uavdc.UavdcEnv(client=c, num_nodes=5, max_steps=12, normalize_actions=True)
        oa, _ = a.reset(seed=3)
        ob, _ = b.reset(seed=3)
        for n, p in zip(norm, phys, strict=True):
            ra, rb = a.step(p), b.step(n)
            np.testing.assert_array_equal(ra[0], rb[0])
            assert ra[1:4] == rb[1:4]
            if ra[2] or ra[3]:
                break
        a.close()
        b.close()
    v = uavdc.UavdcVectorEnv(3, address=address, num_nodes=5, max_steps=12, normalize_actions=True)
    try:
        assert v.single_action_space.shape == (2,) and float(v.single_action_space.high[0]) == 1.0
        v.reset(seed=3)
        obs, *_ = v.step(norm[:3])
        assert obs.shape == (3, 13)
    finally:
        v.close()


def test_gym_make_passes_normalize_actions(address):
    env = gym.make("uavdc/Uavdc-v0", address=address, num_nodes=4, max_steps=5, normalize_actions=True)
    try:
        assert float(env.action_space.high[1]) == 1.0
    finally:
        env.close()
