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
    assert got.dtype == np.float32 and got.shape == (len(obs), policy.action_dim)
    env = policy(obs)
    # Each UAV's [θ, v] (and its altitude, with altitude control) from its outputs in [-1, 1].
    per = 3 if policy.altitude_control else 2
    assert policy.action_dim == policy.num_uavs * per
    for u in range(policy.num_uavs):
        a, e = want[:, u * per :], env[:, u * per :]
        np.testing.assert_allclose(e[:, 0], np.pi * (a[:, 0] + 1), atol=1e-4)
        np.testing.assert_allclose(e[:, 1], policy.v_max * (a[:, 1] + 1) / 2, atol=1e-4)
        if policy.altitude_control:
            lo, hi = policy.altitude_range
            np.testing.assert_allclose(e[:, 2], lo + (hi - lo) * (a[:, 2] + 1) / 2, atol=1e-3)
    # One observation gives one action.
    assert policy(obs[0]).shape == (policy.action_dim,)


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


EXPECTED = "expected a policy.safetensors written by `trainer export` or `trainer experiment --models`"


def test_refuses_what_is_not_a_policy(tmp_path):
    with pytest.raises(FileNotFoundError, match="no policy file") as e:
        uavdc.load_policy(tmp_path)
    assert str(tmp_path) in str(e.value) and EXPECTED in str(e.value)
    missing = tmp_path / "models" / "k99"
    with pytest.raises(FileNotFoundError, match="no such file or folder") as e:
        uavdc.load_policy(missing)
    assert str(e.value).startswith(str(missing)) and EXPECTED in str(e.value)
    # A file of the model folder that is not the policy (a JSON report): no raw SafetensorError.
    report = smallest() / "eval.json"
    with pytest.raises(ValueError, match="not a policy file") as e:
        uavdc.load_policy(report)
    assert type(e.value) is ValueError and str(e.value).startswith(str(report)) and EXPECTED in str(e.value)
    bad = tmp_path / "policy.safetensors"
    bad.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}      ")
    with pytest.raises(ValueError, match="not a uavdc policy file") as e:
        uavdc.load_policy(bad)
    assert EXPECTED in str(e.value)
    with pytest.raises(ValueError, match="not a uavdc policy file"):
        uavdc.load_policy(tmp_path)  # the folder holding it
    policy = uavdc.load_policy(smallest())
    with pytest.raises(ValueError, match="reads"):
        policy.normalized(np.zeros(3, dtype=np.float32))


def test_reads_any_number_of_hidden_layers(tmp_path):
    from safetensors.numpy import save_file

    k, rng = 3, np.random.default_rng(1)
    shapes = {"spread.w": (3, 6), "spread.b": (6,), "l1.w": (12, 8), "l1.b": (8,), "l2.w": (8, 5), "l2.b": (5,),
              "l3.w": (5, 7), "l3.b": (7,), "out.w": (7, 2), "out.b": (2,)}
    p = {n: rng.uniform(-0.5, 0.5, s).astype(np.float32) for n, s in shapes.items()}
    meta = {"format": "uavdc.policy", "version": 1, "params": list(shapes), "k": k, "information_enhancement": True,
            "dimension_spread": True, "v_max": 20.0, "episodes": 1, "updates": 1,
            "config": {"scenario": {"num_nodes": k}, "tricks": {"reward_shaping": True},
                       "eval": {"episodes": 5, "seed": 0}}}

    def write(params, name, listed=None):
        path = tmp_path / name
        save_file({f"actor.{n}": v for n, v in params.items()}, str(path),
                  metadata={"uavdc.state": json.dumps({**meta, "params": listed or list(params)})})
        return path

    policy = uavdc.load_policy(write(p, "deep.safetensors"))
    assert policy.hidden == [8, 5, 7]
    assert "hidden=[8, 5, 7]" in repr(policy)
    obs = rng.random((4, 2 * k + 3), dtype=np.float32)

    def relu(v):
        return np.maximum(v, 0)

    x = np.concatenate([obs[:, :6], relu(obs[:, 6:] @ p["spread.w"] + p["spread.b"])], axis=1)
    h = relu(relu(relu(x @ p["l1.w"] + p["l1.b"]) @ p["l2.w"] + p["l2.b"]) @ p["l3.w"] + p["l3.b"])
    np.testing.assert_allclose(policy.normalized(obs), np.tanh(h @ p["out.w"] + p["out.b"]), rtol=1e-5, atol=1e-6)
    gap = {n: v for n, v in p.items() if not n.startswith("l2.")}
    with pytest.raises(ValueError, match=r"after a missing layer"):
        uavdc.load_policy(write(gap, "gap.safetensors"))
    with pytest.raises(ValueError, match=r"lists actor parameter\(s\) \['l2.w', 'l2.b'\] that it does not hold"):
        uavdc.load_policy(write(gap, "listed.safetensors", listed=list(p)))
    none = {n: v for n, v in p.items() if not n.startswith("l")}
    with pytest.raises(ValueError, match=r"lacks the actor parameter\(s\) \['l1.w'\]"):
        uavdc.load_policy(write(none, "none.safetensors"))


class _Recording(np.ndarray):
    """A bias that records the BLAS threads in effect when the actor adds it (after its product)."""

    seen: list[int] = []

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        from threadpoolctl import threadpool_info

        _Recording.seen.append(max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"))
        inputs = tuple(np.asarray(x) if isinstance(x, _Recording) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)


def test_actor_products_run_on_one_blas_thread():
    from threadpoolctl import threadpool_info, threadpool_limits

    policy = uavdc.load_policy(smallest())
    obs, want = policy.probe
    policy.params["out.b"] = policy.params["out.b"].view(_Recording)
    _Recording.seen = []
    with threadpool_limits(limits=2, user_api="blas"):
        got = policy.normalized(obs)
        assert max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas") == 2, "restored after"
        assert _Recording.seen == [1], "the actor's products ran with more than one BLAS thread"
        policy.blas_threads = None
        _Recording.seen = []
        policy.normalized(obs)
        assert _Recording.seen == [2], "blas_threads=None leaves BLAS as it is"
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)


def test_evaluate_warns_on_another_scenario(client):
    import warnings

    policy = uavdc.load_policy(smallest())
    own = {**policy.scenario, "max_steps": 3}
    with client.create_group(num_lanes=2, autoreset=False, **own) as g, warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(uavdc.evaluate(g, policy, episodes=2, seed=1, vectorized=True)) == 2
    seed = policy.config["scenario"]["scenario_seed"]
    other = {**own, "scenario_seed": seed + 1}
    with client.create_group(num_lanes=2, autoreset=False, **other) as g:
        with pytest.warns(UserWarning, match=rf"scenario_seed={seed + 1}, another map \(the policy's: {seed}\)"):
            uavdc.evaluate(g, policy, episodes=2, seed=1, vectorized=True)
    env = uavdc.UavdcEnv(client=client, **other)
    try:
        with pytest.warns(UserWarning, match="trained on another scenario"):
            uavdc.evaluate(env, policy, episodes=1, seed=1)
    finally:
        env.close()
    # Greedy and random policies know no scenario: no warning.
    with client.create_group(num_lanes=1, autoreset=False, **other) as g, warnings.catch_warnings():
        warnings.simplefilter("error")
        uavdc.evaluate(g, uavdc.RandomPolicy(seed=0), episodes=1, seed=1)
