"""uavdc.sb3.UavdcVecEnv: SB3's checker and contract, and SB3's TD3 training through it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import uavdc

sb3 = pytest.importorskip("stable_baselines3", reason="the sb3 extra is not installed")
from stable_baselines3.common.env_checker import check_env  # noqa: E402

from uavdc.sb3 import UavdcVecEnv  # noqa: E402

QUICK = dict(num_nodes=5, area_side=500.0, max_steps=20)


def test_sb3_checker_passes_without_warnings_with_normalized_actions(address):
    env = uavdc.UavdcEnv(address=address, normalize_actions=True, **QUICK)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, warn=True)
    finally:
        env.close()


def test_vec_env_follows_sb3s_autoreset_contract(address):
    """Lane for lane equal to a raw group stepped with the same seeds and actions: the observation
    after an end is the next episode's first, terminal_observation the server's final one, and
    TimeLimit.truncated is set on truncation only."""
    n = 4
    env = UavdcVecEnv(n, address=address, normalize_actions=True, **QUICK)
    rng = np.random.default_rng(1)
    with uavdc.Client(address) as c, c.create_group(num_lanes=n, autoreset=True, **QUICK) as raw:
        env.seed(50)
        obs = env.reset()
        assert obs.shape == (n, 13) and obs.dtype == np.float32
        assert [i["episode_seed"] for i in env.reset_infos] == [50, 51, 52, 53]
        np.testing.assert_array_equal(obs, raw.reset([50, 51, 52, 53]))
        ended = truncations = 0
        for _ in range(60):
            a = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
            obs, rewards, dones, infos = env.step(a)
            r = raw.step(uavdc.to_env_action(a, 20.0))
            np.testing.assert_array_equal(obs, r.obs)
            np.testing.assert_array_equal(rewards, r.rewards.astype(np.float32))
            assert rewards.shape == (n,) and dones.shape == (n,) and len(infos) == n
            finished = {e.lane: e for e in r.finished}
            for i in range(n):
                assert dones[i] == (i in finished)
                if i in finished:
                    ended += 1
                    e = finished[i]
                    np.testing.assert_array_equal(infos[i]["terminal_observation"], e.final_obs)
                    assert infos[i]["TimeLimit.truncated"] == bool(r.truncated[i] and not r.terminated[i])
                    truncations += infos[i]["TimeLimit.truncated"]
                    assert infos[i]["episode"]["l"] == e.metrics["steps"]
                    assert infos[i]["episode"]["r"] == pytest.approx(e.metrics["episode_return"], rel=1e-6)
                else:
                    assert "terminal_observation" not in infos[i]
        assert ended >= n and truncations >= 1
    assert env.get_attr("normalize_actions") == [True] * n
    assert env.env_is_wrapped(object) == [False] * n
    env.close()


def test_sb3_td3_trains_through_it(address):
    from stable_baselines3 import TD3

    env = UavdcVecEnv(2, address=address, normalize_actions=True, **QUICK)
    try:
        model = TD3("MlpPolicy", env, learning_starts=50, batch_size=32, seed=0, device="cpu",
                    policy_kwargs=dict(net_arch=[32, 32]))
        model.learn(total_timesteps=200)
        assert model.num_timesteps >= 200
        assert len(model.ep_info_buffer) >= 1
        action, _ = model.predict(env.reset(), deterministic=True)
        assert action.shape == (2, 2) and np.all(np.abs(action) <= 1)
    finally:
        env.close()
