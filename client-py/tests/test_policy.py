"""uavdc.load_policy on the trained policies the repository ships (models/<name>/): the numpy
actor acts as the trainer's does, and flies the trainer's evaluation to the same results."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import uavdc

MODELS = Path(__file__).resolve().parents[2] / "models"


def shipped() -> list[Path]:
    found = sorted(p for p in MODELS.glob("*/policy.safetensors"))
    assert found, f"no shipped model under {MODELS}"
    return [p.parent for p in found]


def smallest() -> Path:
    return min(shipped(), key=lambda d: (d / "policy.safetensors").stat().st_size)


@pytest.mark.parametrize("model", shipped(), ids=lambda p: p.name)
def test_numpy_actor_equals_the_trainers_on_its_probe(model):
    policy = uavdc.load_policy(model)
    assert policy.probe is not None
    obs, want = policy.probe
    got = policy.normalized(obs)
    # float32 rounding: the trainer sums its products in another order.
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)
    assert got.dtype == np.float32 and got.shape == (len(obs), 2)
    env = policy(obs)
    np.testing.assert_allclose(env[:, 0], np.pi * (want[:, 0] + 1), atol=1e-4)
    np.testing.assert_allclose(env[:, 1], policy.v_max * (want[:, 1] + 1) / 2, atol=1e-4)
    # One observation gives one action.
    assert policy(obs[0]).shape == (2,)


def test_flies_the_trainers_evaluation(client):
    model = smallest()
    policy = uavdc.load_policy(model)
    report = json.loads((model / "eval.json").read_text())
    proto = policy.eval_protocol
    n = min(proto["episodes"], 5)
    group = client.create_group(num_lanes=n, autoreset=False, **policy.scenario)
    try:
        results = uavdc.evaluate(group, policy, episodes=n, seed=proto["seed"], vectorized=True)
    finally:
        group.close()
    for got, want in zip(results, report["per_episode"][:n], strict=True):
        assert got["seed"] == want["seed"]
        assert got["completed"] == want["completed"]
        assert got["steps"] == want["steps"]
        assert got["completion_time"] == pytest.approx(want["completion_time"], rel=1e-6)


def test_refuses_what_is_not_a_policy(tmp_path):
    with pytest.raises(FileNotFoundError, match="no policy file"):
        uavdc.load_policy(tmp_path)
    bad = tmp_path / "policy.safetensors"
    bad.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}      ")
    with pytest.raises(ValueError, match="not a uavdc policy file"):
        uavdc.load_policy(bad)
    policy = uavdc.load_policy(smallest())
    with pytest.raises(ValueError, match="reads"):
        policy.normalized(np.zeros(3, dtype=np.float32))
