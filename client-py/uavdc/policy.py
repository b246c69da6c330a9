"""Trained TD3-TDCTM policies, loaded from the trainer's policy files with numpy alone.

``trainer`` writes ``policy.safetensors`` into every finished run (and ``trainer export`` /
``trainer experiment --models`` into ``models/<name>/``): the actor's parameters, one tensor each
(weights ``[in, out]``), and in its metadata the run's config and the actor's input layout.
:func:`load_policy` reads it and returns a :class:`TD3Policy` that acts exactly as the trainer's
deterministic policy does (to float32 rounding), for :func:`uavdc.evaluate` or any loop of yours.

The actor's matrix products are small (a few dozen rows): BLAS threads only fight over them, and
on a busy machine slow them down many times over, so :class:`TD3Policy` runs them with
``blas_threads`` (default 1) BLAS threads (threadpoolctl), whatever ``OPENBLAS_NUM_THREADS`` says.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import threading
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import safe_open

from .env import agent_observation_index, to_env_action

__all__ = ["TD3Policy", "load_policy"]

_STATE_KEY = "uavdc.state"
_FORMAT = "uavdc.policy"
_FILE = "policy.safetensors"
_EXPECTED = (
    f"expected a {_FILE} written by `trainer export` or `trainer experiment --models` "
    f"(or a folder holding one, such as models/k25)"
)

_blas = None  # threadpoolctl.ThreadpoolController, made at the first product (False: unavailable)
_blas_lock = threading.Lock()


def _blas_threads(n: int | None):
    """A context in which the BLAS libraries numpy loaded use at most ``n`` threads (``None``: as
    they are). threadpoolctl's controller is made once: a limit then costs a few microseconds."""
    global _blas
    if n is None:
        return contextlib.nullcontext()
    if _blas is None:
        with _blas_lock:
            if _blas is None:
                try:
                    from threadpoolctl import ThreadpoolController

                    _blas = ThreadpoolController()
                except ImportError:  # a dependency of the package; without it, no limit
                    _blas = False
    if _blas is False:
        return contextlib.nullcontext()
    return _blas.limit(limits=n, user_api="blas")


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, np.float32(0.0))


class TD3Policy:
    """The deterministic policy ``π(s)`` of a trained actor.

    Calling it maps one observation ``(2K+3,)`` or a batch ``(n, 2K+3)``, as the server sends
    them, to ``[θ, v]`` actions (``θ = π(a₀+1)``, ``v = v_max(a₁+1)/2``); :meth:`normalized`
    gives the actor's own outputs in ``[-1, 1]²``.

    A fleet policy (MODEL §8: ``num_uavs = M``, ``altitude_control``) reads ``2K + M(2 + alt) + 1``
    values and outputs ``M × 2`` (or ``M × 3``) components, mapped per UAV by
    :func:`uavdc.to_env_action`; with altitude control its ``altitude_range`` (``(h_min, h_max)``,
    from the file or set from the env's ``GroupSpec.altitude_range``) maps the third. The shape
    is read from the policy's metadata (``uavs``/``num_uavs``, ``altitude``/``altitude_control``)
    or its config's scenario; files without them are the paper's model, one UAV at a fixed
    altitude.

    A shared fleet actor (``td3.fleet = "shared"``, ``shared_actor`` in the metadata) reads one
    UAV's own view (:func:`uavdc.agent_observation_index`: the positions from the UAV's own on)
    and outputs that UAV's components; the policy applies it to every UAV's view and returns the
    joint action in the fleet's order, as the trainer does. :meth:`agent_normalized` acts for
    one UAV from its own view (a PettingZoo agent's observation).

    The actor has as many hidden layers as the file holds (``l1`` … ``lN``; two in the paper's
    model); ``hidden`` lists their widths. An actor trained with Fourier features
    (``td3.fourier``) holds their matrix ``fourier.w`` and reads ``sin`` and ``cos`` of the
    positions times it after its other inputs.

    Attributes: ``k`` (nodes), ``num_uavs``, ``altitude_control``, ``altitude_range``, ``v_max``,
    ``information_enhancement`` and ``dimension_spread`` (the tricks that shape the actor's
    input), ``config`` (the run's training config, a dict), ``params`` (name → float32 array),
    ``episodes`` and ``updates`` (how long it trained), ``blas_threads`` (the BLAS threads of its
    matrix products: 1, which is fastest for the batches of a group and does not fight other
    work for the cores; ``None`` leaves numpy's BLAS as it is).
    """

    blas_threads: int | None = 1

    def __init__(self, params: dict[str, np.ndarray], meta: dict[str, Any]):
        self.params = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in params.items()}
        self.meta = meta
        self.config: dict[str, Any] = meta["config"]
        self.k = int(meta["k"])
        self.v_max = float(meta["v_max"])
        self.information_enhancement = bool(meta["information_enhancement"])
        self.dimension_spread = bool(meta["dimension_spread"])
        self.episodes = int(meta.get("episodes", 0))
        self.updates = int(meta.get("updates", 0))
        scenario = self.config.get("scenario") or {}
        uavs = meta.get("uavs", meta.get("num_uavs", scenario.get("num_uavs")))
        self.num_uavs = int(uavs) if uavs is not None else 1
        alt = meta.get("altitude", meta.get("altitude_control", scenario.get("altitude_control")))
        self.altitude_control = bool(alt)
        rng = meta.get("altitude_range")
        self.altitude_range: tuple[float, float] | None = (
            (float(rng[0]), float(rng[1])) if self.altitude_control and rng is not None else None
        )
        per = 3 if self.altitude_control else 2
        self.per_uav = per
        self.action_dim = self.num_uavs * per
        self.shared_actor = bool(meta.get("shared_actor", False)) and self.num_uavs > 1
        # Each UAV's view of a lane observation: row m takes these columns.
        self._views = (
            np.stack([agent_observation_index(self.k, self.num_uavs, per, m) for m in range(self.num_uavs)])
            if self.shared_actor
            else None
        )
        # The paper's model: 2K + 3.
        self.obs_dim = 2 * self.k + self.num_uavs * per + 1
        # The trainer's own actions on 16 observations, when the file carries them:
        # (observations (16, 2K+3), actor outputs (16, 2) in [-1, 1]²).
        self.probe: tuple[np.ndarray, np.ndarray] | None = None
        # The hidden layers l1, l2, … as many as the file holds (two in the paper's model).
        self.layers: list[str] = []
        while f"l{len(self.layers) + 1}.w" in self.params:
            self.layers.append(f"l{len(self.layers) + 1}")
        need = [f"{n}.{p}" for n in [*self.layers, "out"] for p in "wb"]
        if not self.layers:
            need = ["l1.w", *need]
        if self.dimension_spread:
            need = ["spread.w", "spread.b", *need]
        missing = [n for n in need if n not in self.params]
        if missing:
            raise ValueError(f"policy lacks the actor parameter(s) {missing}")
        stray = sorted(
            n for n in self.params if re.fullmatch(r"l\d+\.[wb]", n) and n.split(".")[0] not in self.layers
        )
        if stray:
            raise ValueError(f"policy has the layer parameter(s) {stray} after a missing layer")
        out_dim = self.params["out.w"].shape[-1]
        want = per if self.shared_actor else self.action_dim
        if out_dim != want:
            shared = "a shared actor for each of " if self.shared_actor else "a policy for "
            raise ValueError(
                f"the actor outputs {out_dim} values; {shared}{self.num_uavs} UAV(s)"
                f"{' with altitude control' if self.altitude_control else ''} outputs {want}"
            )

    def __repr__(self) -> str:
        fleet = f", num_uavs={self.num_uavs}" if self.num_uavs != 1 else ""
        fleet += ", shared_actor=True" if self.shared_actor else ""
        alt = ", altitude_control=True" if self.altitude_control else ""
        return (
            f"TD3Policy(k={self.k}{fleet}{alt}, hidden={self.hidden}, "
            f"episodes={self.episodes}, updates={self.updates})"
        )

    @property
    def hidden(self) -> list[int]:
        """The units of each hidden layer, first to last."""
        return [int(self.params[f"{n}.w"].shape[1]) for n in self.layers]

    @property
    def scenario(self) -> dict[str, Any]:
        """The scenario the policy was trained on, as ``Client.create_group`` keywords (reward
        shaping as the run's trick 2 had it)."""
        s = {k: v for k, v in self.config["scenario"].items() if v is not None and k != "map"}
        if self.config["scenario"].get("map") is not None:
            m = self.config["scenario"]["map"]
            s["explicit_map"] = {"buildings": m["buildings"], "nodes": m["nodes"]}
        s["reward_shaping"] = bool(self.config["tricks"]["reward_shaping"])
        # A fleet policy's shape, wherever its file records it (the paper's model sets nothing).
        if self.num_uavs != 1:
            s["num_uavs"] = self.num_uavs
        if self.altitude_control:
            s["altitude_control"] = True
        return s

    @property
    def eval_protocol(self) -> dict[str, int]:
        """``episodes`` and first ``seed`` of the trainer's evaluation of this policy."""
        e = self.config["eval"]
        return {"episodes": int(e["episodes"]), "seed": int(e["seed"])}

    def normalized(self, obs: np.ndarray) -> np.ndarray:
        """The actor's outputs in ``[-1, 1]`` (``action_dim`` of them) for one observation or a batch."""
        o = np.asarray(obs, dtype=np.float32)
        single = o.ndim == 1
        o = o.reshape(-1, o.shape[-1])
        if o.shape[1] != self.obs_dim:
            fleet = f", M = {self.num_uavs}" if self.num_uavs != 1 else ""
            alt = ", altitude control" if self.altitude_control else ""
            raise ValueError(
                f"observations of {o.shape[1]} values; this policy (K = {self.k}{fleet}{alt}) reads {self.obs_dim}"
            )
        if self._views is not None:
            # Every UAV's view, lane by lane (row l·M + m: UAV m's of lane l), through the shared
            # actor: each lane's M rows of outputs are its joint action in the fleet's order.
            a = self._actor(o[:, self._views].reshape(-1, self.obs_dim)).reshape(-1, self.action_dim)
        else:
            a = self._actor(o)
        return a[0] if single else a

    def agent_normalized(self, view: np.ndarray) -> np.ndarray:
        """A shared fleet actor's outputs in ``[-1, 1]`` (one UAV's ``per_uav`` components) for one
        UAV's own view or a batch of them (:func:`uavdc.agent_observation_index`; what a PettingZoo
        agent of :mod:`uavdc.pettingzoo` observes)."""
        if not self.shared_actor:
            raise ValueError(
                "this policy's actor outputs the joint action; agent_normalized needs a shared fleet actor"
            )
        o = np.asarray(view, dtype=np.float32)
        single = o.ndim == 1
        o = o.reshape(-1, o.shape[-1])
        if o.shape[1] != self.obs_dim:
            raise ValueError(f"views of {o.shape[1]} values; this policy's UAVs see {self.obs_dim}")
        a = self._actor(o)
        return a[0] if single else a

    def _actor(self, o: np.ndarray) -> np.ndarray:
        """The actor's network on the rows of ``o`` (float32, ``obs_dim`` values each)."""
        p, k2 = self.params, 2 * self.k
        s = o if self.information_enhancement else o[:, :-1]
        with _blas_threads(self.blas_threads):
            if self.dimension_spread:
                x = np.concatenate([s[:, :k2], _relu(s[:, k2:] @ p["spread.w"] + p["spread.b"])], axis=1)
            else:
                x = s
            w = p.get("fourier.w")
            if w is not None:
                # The actor's Fourier features (td3.fourier): sin and cos of the positions times W.
                z = s[:, k2 : k2 + w.shape[0]] @ w
                x = np.concatenate([x, np.sin(z), np.cos(z)], axis=1)
            h = x
            for n in self.layers:
                h = _relu(h @ p[f"{n}.w"] + p[f"{n}.b"])
            return np.tanh(h @ p["out.w"] + p["out.b"]).astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.altitude_control and self.altitude_range is None:
            raise ValueError(
                "this policy chooses altitudes: set policy.altitude_range = (h_min, h_max), e.g. "
                "from the env's spec (group.spec.altitude_range)"
            )
        return to_env_action(self.normalized(obs), self.v_max, self.altitude_range)


def load_policy(path: str | os.PathLike[str]) -> TD3Policy:
    """Loads a trained policy: a model folder (``models/k25``), a run directory, or a
    ``policy.safetensors`` file itself. Needs numpy and safetensors, not torch.

    >>> policy = uavdc.load_policy("models/k25")
    >>> results = uavdc.evaluate(group, policy, episodes=25, seed=1_000_000, vectorized=True)
    """
    given = Path(path)
    p = given / _FILE if given.is_dir() else given
    if not given.exists():
        raise FileNotFoundError(f"{given}: no such file or folder; {_EXPECTED}")
    if given.is_dir() and not p.is_file():
        hint = ""
        if (p.parent / "checkpoint.safetensors").exists():
            hint = f"; this is a run's folder: write its policy with `trainer export --run-dir {p.parent} --out DIR`"
        raise FileNotFoundError(f"{given}: no policy file ({_FILE}) in this folder; {_EXPECTED}{hint}")
    try:
        f = safe_open(str(p), framework="numpy")
    except Exception as e:  # noqa: BLE001 - safetensors raises SafetensorError or OSError
        raise ValueError(f"{p}: not a policy file (not a safetensors file: {e}); {_EXPECTED}") from e
    with f:
        meta_raw = (f.metadata() or {}).get(_STATE_KEY)
        if meta_raw is None:
            raise ValueError(f"{p}: not a uavdc policy file (no {_STATE_KEY!r} metadata); {_EXPECTED}")
        meta = json.loads(meta_raw)
        if meta.get("format") != _FORMAT:
            raise ValueError(
                f"{p}: a {meta.get('format', 'training checkpoint')!r} file, not a policy file; "
                f"export the run's policy with `trainer export`; {_EXPECTED}"
            )
        absent = [n for n in meta["params"] if f"actor.{n}" not in f.keys()]
        if absent:
            raise ValueError(f"{p}: its metadata lists actor parameter(s) {absent} that it does not hold")
        params = {name: f.get_tensor(f"actor.{name}") for name in meta["params"]}
        policy = TD3Policy(params, meta)
        if "probe.obs" in f.keys():
            policy.probe = (f.get_tensor("probe.obs"), f.get_tensor("probe.actions"))
    return policy
