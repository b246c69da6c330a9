"""``gymnasium.Env`` for one lane of a server-side group (``AUTORESET_DISABLED``)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .client import Client, Group, GroupSpec

__all__ = [
    "UavdcEnv",
    "observation_space",
    "action_space",
    "normalized_action_space",
    "to_env_action",
    "agent_observation_index",
]

_SEED_HIGH = np.iinfo(np.int64).max  # seeds drawn from np_random lie in [0, 2^63)


def _episode_seed(seed: int | None, np_random: np.random.Generator) -> int:
    """The episode seed a ``reset(seed=...)`` runs: ``seed`` itself (refused when negative), or
    one drawn from ``np_random`` when it is ``None``."""
    if seed is None:
        return int(np_random.integers(0, _SEED_HIGH))
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return int(seed)


def observation_space(spec: GroupSpec) -> spaces.Box:
    """The Box of one lane's observation: the spec's per-field bounds, float32."""
    return spaces.Box(low=spec.observation_low, high=spec.observation_high, dtype=np.float32)


def action_space(spec: GroupSpec) -> spaces.Box:
    """The Box of one lane's action, the spec's bounds: ``[0, 2π] × [0, v_max]`` per UAV (and
    ``[h_min, h_max]`` with altitude control), ``(action_dim,)`` float32."""
    return spaces.Box(low=spec.action_low, high=spec.action_high, dtype=np.float32)


def normalized_action_space(shape: int | tuple[int, ...] = (2,)) -> spaces.Box:
    """The normalised action box ``[-1, 1]^d`` (what the trainer's actor outputs), float32: ``d = 2``
    in the paper's model, the spec's ``action_dim`` for a fleet or with altitude control."""
    if isinstance(shape, (int, np.integer)):
        shape = (int(shape),)
    return spaces.Box(low=-1.0, high=1.0, shape=shape, dtype=np.float32)


def agent_observation_index(num_nodes: int, num_uavs: int, per_uav: int, agent: int) -> np.ndarray:
    """Where UAV ``agent``'s own view takes each of its values from the lane's observation.

    The lane's observation is ``[b, c, p_0, …, p_{M-1}, ζ/(K·κ_cov)]`` (``p_m``: UAV m's ``x/D,
    y/D`` and, with altitude control, ``h/h_max``); UAV m's view is the same values with the
    positions taken from its own on, in the fleet's cyclic order: ``[b, c, p_m, p_{m+1}, …,
    p_{M-1}, p_0, …, p_{m-1}, ζ]``. The rotation is what a shared fleet actor (``td3.fleet =
    "shared"``) reads, and what the PettingZoo agents observe: in UAV m's view, the UAV r places
    after it sees m's view rotated by r. With one UAV it is the lane's observation, unchanged
    (the paper's ``2K + 3`` values).
    """
    if not 0 <= agent < num_uavs:
        raise ValueError(f"agent must be in [0, {num_uavs}), got {agent}")
    k2 = 2 * num_nodes
    order = [(agent + r) % num_uavs for r in range(num_uavs)]
    pos = [k2 + m * per_uav + j for m in order for j in range(per_uav)]
    last = k2 + num_uavs * per_uav
    return np.array([*range(k2), *pos, last], dtype=np.intp)


def to_env_action(a: np.ndarray, v_max: float, altitude: tuple[float, float] | None = None) -> np.ndarray:
    """Maps normalised actions in ``[-1, 1]`` to environment actions exactly as the trainer maps
    its actor's tanh outputs, in float32.

    The last axis holds ``[a₀, a₁]`` per UAV (``M × 2`` values), or with ``altitude=(h_min, h_max)``
    ``[a₀, a₁, a₂]`` per UAV (``M × 3``). Each UAV's ``θ = π(a₀ + 1)``, ``v = v_max(a₁ + 1)/2`` and
    ``h = h_min + (h_max − h_min)(a₂ + 1)/2`` clamped to ``[h_min, h_max]``. Pass the bounds as the
    spec sends them (``GroupSpec.altitude_range``). Values outside ``[-1, 1]`` are clipped first;
    non-finite ones pass through for the server to refuse."""
    a = np.asarray(a, dtype=np.float32)
    per = 2 if altitude is None else 3
    d = a.shape[-1] if a.ndim else 0
    if d == 0 or d % per:
        what = "[θ, v]" if altitude is None else "[θ, v, h] (altitude given)"
        raise ValueError(
            f"normalised actions need {per} components ({what}) per UAV on the last axis, got shape {a.shape}"
        )
    a = np.where(np.isfinite(a), np.clip(a, np.float32(-1.0), np.float32(1.0)), a).astype(np.float32)
    u = a.reshape(*a.shape[:-1], d // per, per)
    out = np.empty_like(u)
    one, two = np.float32(1.0), np.float32(2.0)
    out[..., 0] = np.float32(math.pi) * (u[..., 0] + one)
    out[..., 1] = np.float32(v_max) * (u[..., 1] + one) / two
    if altitude is not None:
        lo, hi = np.float32(altitude[0]), np.float32(altitude[1])
        h = lo + (hi - lo) * (u[..., 2] + one) / two
        # Clamped as the trainer does (f32::clamp), against float32 rounding at the ends.
        out[..., 2] = np.where(np.isfinite(u[..., 2]), np.clip(h, lo, hi), u[..., 2])
    return out.reshape(a.shape)


class _GroupEnv:
    """What :class:`UavdcEnv` and :class:`uavdc.UavdcVectorEnv` (and through it
    ``uavdc.sb3.UavdcVecEnv``) share: the client (made from the connection arguments, or the one
    given, which they do not close), the server-side group, the action mapping and the closing."""

    #: The error for a render mode (they have none), formatted with the one asked for.
    _no_render_modes = "this env has no render modes, got render_mode={!r}"

    client: Client
    group: Group
    normalize_actions: bool
    v_max: float
    altitude_range: tuple[float, float] | None

    def _open_group(
        self,
        *,
        num_lanes: int,
        autoreset: bool,
        address: str,
        client: Client | None,
        timeout: float | None,
        credentials,
        token: str | None,
        use_session: bool,
        render_mode: str | None,
        normalize_actions: bool,
        scenario: dict[str, Any],
    ) -> tuple[GroupSpec, spaces.Box, spaces.Box]:
        """Connects (unless ``client`` is given) and creates the group; returns the group's spec
        and one lane's observation and action spaces. A failure closes the client it made."""
        if render_mode is not None:
            raise ValueError(self._no_render_modes.format(render_mode))
        self.normalize_actions = bool(normalize_actions)
        self._own_client = client is None
        self.client = (
            client
            if client is not None
            else Client(address, timeout=timeout, credentials=credentials, use_session=use_session, token=token)
        )
        try:
            self.group = self.client.create_group(num_lanes=num_lanes, autoreset=autoreset, **scenario)
        except BaseException:
            if self._own_client:
                self.client.close()
            raise
        spec = self.group.spec
        self.v_max = spec.v_max
        self.altitude_range = spec.altitude_range
        act_space = normalized_action_space((spec.action_dim,)) if self.normalize_actions else action_space(spec)
        return spec, observation_space(spec), act_space

    def _env_actions(self, actions, n: int) -> np.ndarray:
        """``n`` lanes' actions as ``(n, action_dim)`` float32, mapped from ``[-1, 1]`` when the env
        normalises them; a wrong count per lane raises :class:`ValueError` naming the shape."""
        spec = self.group.spec
        d = spec.action_dim
        a = np.asarray(actions, dtype=np.float32)
        # One lane: any array of its d values; several: one row of d values (or M x 2|3) per lane.
        if a.size != n * d or (n > 1 and a.shape[0] != n):
            names = ", ".join(spec.action_names)
            raise ValueError(f"actions: expected {n} x {d} values ([{names}] per lane), got shape {a.shape}")
        a = a.reshape(n, d)
        if self.normalize_actions:
            a = to_env_action(a, self.v_max, self.altitude_range)
        return a

    def describe(self):
        """The group's :class:`uavdc.Description` (map, nodes, coverage radius, lane state).

        On an env made by ``gymnasium.make`` (wrapped in ``PassiveEnvChecker``/``OrderEnforcing``;
        gymnasium >= 1.0 forwards no attributes through wrappers) call ``env.unwrapped.describe()``
        or ``uavdc.describe(env)``."""
        return self.group.describe()

    def _close_group(self) -> None:
        """Frees the group (if the server still has it) and the client this env made. Idempotent,
        and safe on an env whose construction failed."""
        group = getattr(self, "group", None)
        if group is not None and not group.closed and not self.client._closed:
            try:
                group.close()
            except Exception:  # noqa: BLE001 - the server may already have dropped it
                pass
        if getattr(self, "_own_client", False):
            self.client.close()


class UavdcEnv(_GroupEnv, gym.Env):
    """One UAV data-collection environment (one lane: a UAV, or a fleet), simulated by an ``env-server``.

    Args:
        address: ``host:port``, ``http://host:port`` or ``https://host:port`` (TLS) of the server
            (:class:`uavdc.Client`'s forms; ignored when ``client`` is given).
        client: an existing :class:`uavdc.Client` to use (not closed by :meth:`close`).
        timeout, credentials, token, use_session: passed to :class:`uavdc.Client`.
        normalize_actions: act in ``Box(-1, 1, shape=(action_dim,))`` instead of the physical
            bounds (``[0, 2π] × [0, v_max]`` per UAV, and ``[h_min, h_max]`` with altitude
            control), mapped as the trainer's actor maps its outputs (:func:`uavdc.to_env_action`),
            so that a policy trained here and the shipped TD3 policies speak the same actions. SB3
            and gymnasium's checkers recommend such a box for continuous control.
        **scenario: ``Scenario`` fields (``num_nodes=25``, ``max_steps=200``, ``num_uavs=3``,
            ``altitude_control=True``, ...).

    The spaces follow the server's spec: the observation is ``2K + 3`` values in the paper's
    model, ``2K + 2M + 1`` with ``num_uavs = M`` and ``2K + 3M + 1`` with altitude control; the
    action ``[θ, v]``, or ``[θ_m, v_m(, h_m)]`` for each UAV in turn (``server_spec.action_names``).

    ``reset(seed=s)`` runs the episode with seed ``s`` and reseeds ``np_random``; ``reset()``
    draws the episode seed from ``np_random``. ``step`` returns the per-step details in ``info``
    (``x, y, pheromone, snr_db, los, served_now, hover_time, step_time, step_energy,
    boundary_violation, elapsed_time, energy, steps, served_total``, and ``uavs``: one dict per UAV
    with ``x, y, altitude, hover_time, step_energy, energy, served_now, boundary_violation,
    pheromone, credit``) and,
    on the step that ends the episode, ``info["metrics"]`` (the server's episode metrics) and
    ``info["episode_seed"]``.
    Stepping after the end without a reset raises :class:`uavdc.errors.FailedPreconditionError`.
    """

    metadata = {"render_modes": []}
    _no_render_modes = "UavdcEnv has no render modes, got render_mode={!r}; use uavdc.plot_map"

    def __init__(
        self,
        address: str = "127.0.0.1:50051",
        *,
        client: Client | None = None,
        timeout: float | None = 30.0,
        credentials=None,
        token: str | None = None,
        use_session: bool = True,
        render_mode: str | None = None,
        normalize_actions: bool = False,
        **scenario: Any,
    ):
        self.spec_, self.observation_space, self.action_space = self._open_group(
            num_lanes=1,
            autoreset=False,
            address=address,
            client=client,
            timeout=timeout,
            credentials=credentials,
            token=token,
            use_session=use_session,
            render_mode=render_mode,
            normalize_actions=normalize_actions,
            scenario=scenario,
        )
        self.episode_seed: int | None = None

    # gymnasium reserves `spec` for its EnvSpec; the server's is `server_spec`.
    @property
    def server_spec(self) -> GroupSpec:
        return self.spec_

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode_seed = _episode_seed(seed, self.np_random)
        obs, infos = self.group.reset([episode_seed], want_info=True)
        self.episode_seed = episode_seed
        info = infos[0]
        info["episode_seed"] = episode_seed
        return obs[0], info

    def step(self, action):
        r = self.group.step(self._env_actions(action, 1), want_info=True)
        info = r.infos[0]
        if r.finished:
            end = r.finished[0]
            info["metrics"] = end.metrics
            info["episode_seed"] = end.seed
        return r.obs[0], float(r.rewards[0]), bool(r.terminated[0]), bool(r.truncated[0]), info

    def close(self):
        self._close_group()
        super().close()
