"""The vector env equals N single envs seeded alike, bitwise, across autoresets."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uavdc

N, K, MAX_STEPS, STEPS, SEED = 4, 6, 20, 300, 1234


def actions_at(t: int) -> np.ndarray:
    lanes = np.arange(N)
    theta = np.mod(0.37 * t + 1.1 * lanes, 2 * math.pi)
    v = 4.0 + ((3 * t + 5 * lanes) % 17)
    return np.stack([theta, v], axis=1).astype(np.float32)


def test_vector_matches_single_envs(address):
    with uavdc.Client(address) as c:
        venv = uavdc.UavdcVectorEnv(N, client=c, num_nodes=K, max_steps=MAX_STEPS, want_info=True)
        singles = [uavdc.UavdcEnv(client=c, num_nodes=K, max_steps=MAX_STEPS) for _ in range(N)]
        vobs, vinfo = venv.reset(seed=SEED)
        assert vinfo["episode_seed"].tolist() == [SEED + i for i in range(N)]
        seeds = [SEED + i for i in range(N)]
        for i, env in enumerate(singles):
            obs, _ = env.reset(seed=seeds[i])
            assert obs.tobytes() == vobs[i].tobytes()
        ends = 0
        for t in range(STEPS):
            a = actions_at(t)
            vobs, vrew, vterm, vtrunc, vinfo = venv.step(a)
            for i, env in enumerate(singles):
                obs, rew, term, trunc, info = env.step(a[i])
                assert np.float64(rew).tobytes() == vrew[i].tobytes(), f"reward differs at step {t}, lane {i}"
                assert (term, trunc) == (bool(vterm[i]), bool(vtrunc[i]))
                assert info["x"] == vinfo["x"][i] or term or trunc
                if term or trunc:
                    ends += 1
                    assert vinfo["_final_obs"][i] and vinfo["_final_info"][i]
                    assert obs.tobytes() == vinfo["final_obs"][i].tobytes(), f"final obs differs at step {t}, lane {i}"
                    fi = vinfo["final_info"]
                    assert fi["metrics"]["steps"][i] == info["metrics"]["steps"]
                    assert fi["metrics"]["episode_return"][i] == info["metrics"]["episode_return"]
                    assert fi["x"][i] == info["x"]
                    nxt = uavdc.next_episode_seed(seeds[i])
                    assert int(fi["next_episode_seed"][i]) == nxt and int(fi["episode_seed"][i]) == seeds[i]
                    seeds[i] = nxt
                    obs, _ = env.reset(seed=nxt)
                else:
                    assert "final_obs" not in vinfo or not vinfo["_final_obs"][i]
                assert obs.tobytes() == vobs[i].tobytes(), f"obs differs at step {t}, lane {i}"
        assert ends >= N * (STEPS // MAX_STEPS) - N, "the run crossed many autoresets"
        assert venv.episode_seeds.tolist() == seeds
        venv.close()
        for env in singles:
            env.close()


def test_vector_seed_list_and_reset_mask(address):
    venv = uavdc.UavdcVectorEnv(3, address=address, num_nodes=K)
    try:
        a, _ = venv.reset(seed=[5, 9, 5])
        assert np.array_equal(a[0], a[2]) and not np.array_equal(a[0], a[1])
        b, info = venv.reset(seed=[7, 7, 7], options={"reset_mask": np.array([False, True, False])})
        assert np.array_equal(b[0], a[0]) and np.array_equal(b[2], a[2]) and not np.array_equal(b[1], a[1])
        assert info["_episode_seed"].tolist() == [False, True, False]
        venv.reset(seed=1)
        r1 = venv.reset()[0]
        venv.reset(seed=1)
        assert np.array_equal(r1, venv.reset()[0]), "unseeded vector resets are reproducible"
        o, r, te, tr, info = venv.step(venv.action_space.sample())
        assert o.shape == (3, 2 * K + 3) and r.shape == (3,) and te.dtype == bool and tr.dtype == bool
        assert info == {}, "no per-step infos unless want_info"
    finally:
        venv.close()


def test_pipelined_steps_equal_steps_in_turn(address):
    """Two vector envs on one Session stream: both steps in flight and awaited in either order
    give exactly what stepping them one after the other gives."""
    rng = np.random.default_rng(5)
    actions = [rng.uniform([0, 0], [6.28, 20], size=(3, 2)).astype(np.float32) for _ in range(25)]

    def run(pipelined: bool):
        with uavdc.Client(address) as c:
            a = uavdc.UavdcVectorEnv(3, client=c, num_nodes=5, max_steps=10)
            b = uavdc.UavdcVectorEnv(3, client=c, num_nodes=5, max_steps=10)
            a.reset(seed=10)
            b.reset(seed=20)
            out = []
            for i, act in enumerate(actions):
                if pipelined:
                    a.step_async(act)
                    b.step_async(act[::-1].copy())
                    first, second = (b, a) if i % 2 else (a, b)
                    r1, r2 = first.step_wait(), second.step_wait()
                    ra, rb = (r2, r1) if i % 2 else (r1, r2)
                else:
                    ra, rb = a.step(act), b.step(act[::-1].copy())
                out.append((ra[0], ra[1], rb[0], rb[1]))
            with pytest.raises(RuntimeError, match="without step_async"):
                a.step_wait()
            a.step_async(actions[0])
            with pytest.raises(RuntimeError, match="twice"):
                a.step_async(actions[0])
            a.step_wait()
            a.close()
            b.close()
            return out

    for x, y in zip(run(False), run(True), strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def test_group_step_async_over_unary_calls_too(address):
    with uavdc.Client(address, use_session=False) as c, c.create_group(num_lanes=2, num_nodes=4) as g:
        g.reset([1, 2])
        p = g.step_async(np.array([[0.5, 10.0], [1.0, 5.0]], dtype=np.float32))
        r = p.wait()
        assert r.obs.shape == (2, 11) and p.wait() is r


def test_a_step_sent_and_not_awaited_is_awaited_by_reset(address):
    with uavdc.Client(address) as c:
        v = uavdc.UavdcVectorEnv(2, client=c, num_nodes=4, max_steps=5)
        v.reset(seed=1)
        v.step_async(np.array([[0.5, 10.0], [1.0, 5.0]], dtype=np.float32))
        obs, _ = v.reset(seed=1)
        # The stream is in step again: a fresh step after the reset works and matches a clean run.
        r = v.step(np.array([[0.5, 10.0], [1.0, 5.0]], dtype=np.float32))
        w = uavdc.UavdcVectorEnv(2, client=c, num_nodes=4, max_steps=5)
        np.testing.assert_array_equal(w.reset(seed=1)[0], obs)
        np.testing.assert_array_equal(w.step(np.array([[0.5, 10.0], [1.0, 5.0]], dtype=np.float32))[0], r[0])
        v.close()
        w.close()
