"""A fleet as a PettingZoo ``ParallelEnv``: one agent per UAV (``uav_0`` …), each with its own
observation, action and reward, over one lane of a server-side group (``docs/MODEL.md`` §8).

    import uavdc.pettingzoo
    env = uavdc.pettingzoo.parallel_env(address="127.0.0.1:50051", num_uavs=3, num_nodes=40)
    obs, infos = env.reset(seed=1_000_000)
    while env.agents:
        actions = {a: policy(obs[a]) for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

Needs the ``pettingzoo`` extra (``pip install "uavdc[pettingzoo]"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .client import Client
from .env import _episode_seed, _GroupEnv, agent_observation_index, normalized_action_space

__all__ = ["UavdcParallelEnv", "parallel_env", "agent_observation_index"]

#: The rewards an agent can be given.
REWARDS = ("credit", "shared")


class UavdcParallelEnv(_GroupEnv, ParallelEnv):
    """A fleet of ``num_uavs = M`` UAVs as a PettingZoo ``ParallelEnv`` (all agents act at once).

    Args:
        address, client, timeout, credentials, token, use_session: as for :class:`uavdc.UavdcEnv`.
        normalize_actions: each agent acts in ``Box(-1, 1, (d,))`` instead of its physical bounds
            (``[0, 2π] × [0, v_max]``, and ``[h_min, h_max]`` with altitude control), mapped as the
            trainer maps its actor's outputs (:func:`uavdc.to_env_action`).
        reward: ``"credit"`` (the default): each agent gets its UAV's own credit (MODEL §8: §4's
            reward computed from the UAV's own pheromone, its served nodes and its cancelled
            moves, with the fleet's completion bonus); ``"shared"``: every agent gets the fleet's
            reward. With one UAV both are the lane's reward, bit for bit.
        **scenario: ``Scenario`` fields (``num_uavs=3``, ``num_nodes=40``, ``altitude_control=True``, …).

    Agents are ``uav_0 … uav_{M-1}``, UAV ``m + 1`` of the spec's action names being ``uav_m``.
    Each agent observes ``2K + M·d + 1`` values (:func:`agent_observation_index`: the lane's
    observation with the positions from its own on, in the fleet's cyclic order) and acts with ``[θ, v]`` (``d =
    2``) or ``[θ, v, h]`` (``d = 3``). :meth:`state` is the lane's observation (for a centralised
    critic), in :attr:`state_space`. All agents end together: on the step that serves the last
    node (``terminations``) or at ``max_steps`` (``truncations``); ``agents`` is empty after it.

    Each agent's ``info`` is its UAV's per-step dict (``x, y, altitude, hover_time, step_energy,
    energy, served_now, boundary_violation, pheromone, credit``) with the fleet's ``step_time,
    elapsed_time, steps, served_total``; on the last step also ``metrics`` (the episode's, the
    fleet's) and ``episode_seed``. ``reset(seed=s)`` runs the episode with seed ``s`` (the
    evaluation's mission seeds work here); ``reset()`` draws one from the env's generator.
    """

    metadata = {"name": "uavdc_parallel_v0", "render_modes": [], "is_parallelizable": True}
    _no_render_modes = "UavdcParallelEnv has no render modes, got render_mode={!r}; use uavdc.plot_map"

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
        reward: str = "credit",
        **scenario: Any,
    ):
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(map(repr, REWARDS))}, got {reward!r}")
        self.reward = reward
        self.render_mode = render_mode
        spec, state_space, _ = self._open_group(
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
        self.server_spec = spec
        self.state_space = state_space
        m, per = spec.num_uavs, spec.uav_action_dim
        self.possible_agents = [f"uav_{u}" for u in range(m)]
        self.agents: list[str] = []
        self._index = {
            a: agent_observation_index(spec.num_nodes, m, per, u) for u, a in enumerate(self.possible_agents)
        }
        self._obs_spaces = {
            a: spaces.Box(low=spec.observation_low[i], high=spec.observation_high[i], dtype=np.float32)
            for a, i in self._index.items()
        }
        if normalize_actions:
            self._act_spaces = {a: normalized_action_space(per) for a in self.possible_agents}
        else:
            self._act_spaces = {
                a: spaces.Box(
                    low=spec.action_low[u * per : (u + 1) * per],
                    high=spec.action_high[u * per : (u + 1) * per],
                    dtype=np.float32,
                )
                for u, a in enumerate(self.possible_agents)
            }
        self._state: np.ndarray | None = None
        self.np_random, _ = seeding.np_random(None)
        self.episode_seed: int | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        """Agent ``agent``'s observation box (the same object at every call)."""
        return self._obs_spaces[self._agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        """Agent ``agent``'s action box (the same object at every call)."""
        return self._act_spaces[self._agent(agent)]

    def _agent(self, agent: str) -> str:
        if agent not in self._index:
            raise KeyError(f"unknown agent {agent!r}: expected one of {', '.join(self.possible_agents)}")
        return agent

    def state(self) -> np.ndarray:
        """The lane's observation (every UAV's position, the nodes' flags, the pheromone), as a
        copy; a reset must come first."""
        if self._state is None:
            raise RuntimeError("state() before reset()")
        return self._state.copy()

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[self._index[a]] for a in self.agents}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        shared = {k: info[k] for k in ("step_time", "elapsed_time", "steps", "served_total")}
        return {a: {**info["uavs"][u], **shared} for u, a in enumerate(self.possible_agents) if a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        episode_seed = _episode_seed(seed, self.np_random)
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        obs, infos = self.group.reset([episode_seed], want_info=True)
        self.episode_seed = episode_seed
        self.agents = list(self.possible_agents)
        self._state = obs[0]
        out = self._infos(infos[0])
        for i in out.values():
            i["episode_seed"] = episode_seed
        return self._split(obs[0]), out

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"no action for {', '.join(missing)}")
            if unknown:
                parts.append(f"actions for agents not acting: {', '.join(map(str, unknown))}")
            raise ValueError(f"actions: {'; '.join(parts)} (agents: {', '.join(self.agents)})")
        per = self.server_spec.uav_action_dim
        rows = []
        for a in self.agents:
            v = np.asarray(actions[a], dtype=np.float32).reshape(-1)
            if v.size != per:
                raise ValueError(f"actions[{a!r}]: expected {per} values, got shape {np.shape(actions[a])}")
            rows.append(v)
        r = self.group.step(self._env_actions(np.concatenate(rows), 1), want_info=True)
        info = r.infos[0]
        obs = r.obs[0]
        self._state = obs
        observations = self._split(obs)
        infos = self._infos(info)
        if self.reward == "shared":
            rewards = {a: float(r.rewards[0]) for a in self.agents}
        else:
            rewards = {a: float(infos[a]["credit"]) for a in self.agents}
        term, trunc = bool(r.terminated[0]), bool(r.truncated[0])
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        if r.finished:
            end = r.finished[0]
            for i in infos.values():
                i["metrics"] = end.metrics
                i["episode_seed"] = end.seed
        if term or trunc:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        return None

    def close(self):
        self._close_group()


def parallel_env(address: str = "127.0.0.1:50051", **kwargs: Any) -> UavdcParallelEnv:
    """A :class:`UavdcParallelEnv` on the server at ``address`` (PettingZoo's ``parallel_env``
    convention): ``uavdc.pettingzoo.parallel_env(address=..., num_uavs=M, **scenario)``."""
    return UavdcParallelEnv(address, **kwargs)
