"""``gymnasium.vector.VectorEnv`` over one server-side group of N lanes (``AUTORESET_SAME_STEP``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .client import Client, GroupSpec
from .env import _SEED_HIGH, _GroupEnv

__all__ = ["UavdcVectorEnv"]


def _vector_info(info: dict[str, Any]) -> dict[str, Any]:
    """``served_now`` varies in length between lanes: batch it as an object array of tuples; and
    ``uavs`` as an object array holding each lane's tuple of per-UAV dicts."""
    if "served_now" in info or "uavs" in info:
        info = dict(info)
        if "served_now" in info:
            info["served_now"] = tuple(int(i) for i in info["served_now"])
        if "uavs" in info:
            info["uavs"] = tuple(info["uavs"])
    return info


class UavdcVectorEnv(_GroupEnv, VectorEnv):
    """N lanes stepped by one server call per step.

    Autoreset is gymnasium's ``SAME_STEP`` mode (the server's ``AUTORESET_SAME_STEP``): when lane
    ``i`` ends in a step, that step's reward/terminated/truncated belong to the ending episode, the
    returned ``obs[i]`` is already the first observation of the next episode, and the info holds
    ``info["final_obs"][i]`` (object array; ``info["_final_obs"]`` the mask) and
    ``info["final_info"]`` (a vector info dict with ``metrics``, ``episode_seed``,
    ``next_episode_seed``, and with ``want_info`` the final step's details;
    ``info["_final_info"]`` the mask). With ``want_info``, per-node arrays are batched to
    ``(num_envs, K)``, ``served_now`` (its length varies) is an object array of tuples and
    ``uavs`` an object array of each lane's tuple of per-UAV dicts. The next episode's seed is
    :func:`uavdc.next_episode_seed` of the ended one.

    Args:
        num_envs: lanes of the group.
        address, client, timeout, credentials, token, use_session: as for :class:`uavdc.UavdcEnv`.
        want_info: also return the per-step details of every lane in ``info`` (bigger replies).
        normalize_actions: act in ``[-1, 1]^action_dim`` per lane, as for :class:`uavdc.UavdcEnv`.
        **scenario: ``Scenario`` fields.

    ``reset(seed=s)`` gives lane ``i`` the seed ``s + i``; ``reset(seed=[s0, s1, ...])`` one seed per
    lane (``None`` entries drawn from ``np_random``); ``reset()`` draws every seed from
    ``np_random``. ``options={"reset_mask": mask}`` resets only the masked lanes.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}
    _no_render_modes = "UavdcVectorEnv has no render modes, got render_mode={!r}"

    def __init__(
        self,
        num_envs: int = 1,
        address: str = "127.0.0.1:50051",
        *,
        client: Client | None = None,
        timeout: float | None = 30.0,
        credentials=None,
        token: str | None = None,
        use_session: bool = True,
        want_info: bool = False,
        render_mode: str | None = None,
        normalize_actions: bool = False,
        **scenario: Any,
    ):
        self.server_spec: GroupSpec
        self.server_spec, self.single_observation_space, self.single_action_space = self._open_group(
            num_lanes=num_envs,
            autoreset=True,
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
        self.num_envs = num_envs
        self.want_info = want_info
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.episode_seeds = np.zeros(num_envs, dtype=np.uint64)
        self._obs = np.zeros((num_envs, self.server_spec.obs_dim), dtype=np.float32)

    def _lane_infos(self, infos: dict[str, Any], per_lane: list[dict[str, Any]], lanes: list[int]) -> dict[str, Any]:
        for lane, info in zip(lanes, per_lane, strict=False):
            infos = self._add_info(infos, _vector_info(info), lane)
        return infos

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        # A step sent and never awaited is awaited now, so its reply does not linger on the stream.
        pending, self._pending = getattr(self, "_pending", None), None
        if pending is not None:
            pending.wait()
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds: list[int | None] = [int(seed) + i for i in range(self.num_envs)]
        elif seed is None:
            super().reset(seed=None)
            seeds = [None] * self.num_envs
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds (one per lane), got {len(seeds)}")
            super().reset(seed=None)
        seeds = [int(self.np_random.integers(0, _SEED_HIGH)) if s is None else int(s) for s in seeds]
        if any(s < 0 for s in seeds):
            raise ValueError(f"seed: episode seeds must be >= 0, got {seeds}")

        lanes = list(range(self.num_envs))
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
            lanes = [int(i) for i in np.flatnonzero(mask)]
        reset_seeds = [seeds[i] for i in lanes]
        obs, per_lane = self.group.reset(reset_seeds, lanes=None if mask is None else lanes, want_info=True)
        self._obs[lanes] = obs
        self.episode_seeds[lanes] = np.array(reset_seeds, dtype=np.uint64)
        infos: dict[str, Any] = {}
        if self.want_info:
            infos = self._lane_infos(infos, per_lane, lanes)
        infos = self._lane_infos(infos, [{"episode_seed": np.uint64(s)} for s in reset_seeds], lanes)
        return self._obs.copy(), infos

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions) -> None:
        """Sends the step of every lane without waiting (over the Session stream): the server
        steps while the caller does something else, e.g. steps another vector env of the same
        client. :meth:`step_wait` returns what :meth:`step` would."""
        if getattr(self, "_pending", None) is not None:
            raise RuntimeError("step_async() twice without step_wait()")
        self._pending = self.group.step_async(self._env_actions(actions, self.num_envs), want_info=self.want_info)

    def step_wait(self):
        pending = getattr(self, "_pending", None)
        if pending is None:
            raise RuntimeError("step_wait() without step_async()")
        self._pending = None
        r = pending.wait()
        self._obs = r.obs
        infos: dict[str, Any] = {}
        if r.infos is not None:
            infos = self._lane_infos(infos, r.infos, list(range(self.num_envs)))
        for end in r.finished:
            final_info: dict[str, Any] = _vector_info(end.final_info) if end.final_info is not None else {}
            final_info["metrics"] = end.metrics
            final_info["episode_seed"] = np.uint64(end.seed)
            final_info["next_episode_seed"] = np.uint64(end.next_seed)
            infos = self._add_info(infos, {"final_obs": end.final_obs, "final_info": final_info}, end.lane)
            self.episode_seeds[end.lane] = np.uint64(end.next_seed)
        return r.obs.copy(), r.rewards, r.terminated, r.truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self._close_group()
