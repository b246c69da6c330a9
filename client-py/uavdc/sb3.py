"""A Stable-Baselines3 ``VecEnv`` over one server-side group: ``uavdc.sb3.UavdcVecEnv``.

Install the extra: ``pip install './client-py[sb3]'``. One server call steps every lane; SB3's
autoreset convention holds (an ended lane's ``obs`` is already the next episode's first
observation, ``infos[i]["terminal_observation"]`` the final one, ``infos[i]["TimeLimit.truncated"]``
set when the episode was cut at ``N_max`` without completing), and every ended lane reports
``infos[i]["episode"] = {"r", "l", "t"}`` (return, length, seconds since the env was made) for
SB3's episode statistics, plus the server's ``metrics``.

>>> from stable_baselines3 import TD3
>>> env = UavdcVecEnv(64, address="127.0.0.1:50051", normalize_actions=True, num_nodes=25)
>>> TD3("MlpPolicy", env).learn(100_000)
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as e:  # pragma: no cover - depends on the install
    raise ImportError("uavdc.sb3 needs Stable-Baselines3: pip install './client-py[sb3]'") from e

from .client import Client
from .vector import UavdcVectorEnv

__all__ = ["UavdcVecEnv"]


class UavdcVecEnv(VecEnv):
    """``num_envs`` lanes of one group as an SB3 ``VecEnv``.

    Args:
        num_envs: lanes of the group.
        address, client, timeout, credentials, token, use_session: as for :class:`uavdc.UavdcVectorEnv`.
        normalize_actions: act in ``[-1, 1]^action_dim`` per lane (SB3's recommendation for
            continuous control), mapped as the trainer's actor maps its outputs.
        **scenario: ``Scenario`` fields.

    ``seed(s)`` gives lane ``i`` the episode seed ``s + i`` at the next ``reset()``; without it
    the seeds are drawn at random. Later episodes of a lane take
    :func:`uavdc.next_episode_seed` of the previous one.
    """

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
        normalize_actions: bool = False,
        **scenario: Any,
    ):
        self.venv = UavdcVectorEnv(
            num_envs,
            address,
            client=client,
            timeout=timeout,
            credentials=credentials,
            token=token,
            use_session=use_session,
            normalize_actions=normalize_actions,
            **scenario,
        )
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: bool | None = None
        self._started = time.monotonic()
        self._returns = np.zeros(num_envs, dtype=np.float64)

    @property
    def server_spec(self):
        return self.venv.server_spec

    def describe(self):
        """The group's :class:`uavdc.Description`."""
        return self.venv.describe()

    def reset(self) -> np.ndarray:
        seeds = list(self._seeds)
        obs, info = self.venv.reset(seed=None if all(s is None for s in seeds) else seeds)
        episode_seeds = info.get("episode_seed")
        self.reset_infos = [
            {} if episode_seeds is None else {"episode_seed": int(episode_seeds[i])} for i in range(self.num_envs)
        ]
        self._returns[:] = 0.0
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        # Sent now: the server steps while SB3 does whatever it does before step_wait().
        self.venv.step_async(np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1))
        self._actions = True

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        self._actions = None
        obs, rewards, terminated, truncated, info = self.venv.step_wait()
        self._returns += rewards
        dones = np.logical_or(terminated, truncated)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs, final_mask = info["final_obs"], info["_final_obs"]
            final_info = info["final_info"]
            for i in np.flatnonzero(dones):
                assert final_mask[i], f"lane {i} ended without a final observation"
                # gymnasium batches the per-lane dicts into a dict of arrays.
                metrics = {k: v[i].item() for k, v in final_info["metrics"].items() if not k.startswith("_")}
                infos[i] = {
                    "terminal_observation": np.asarray(final_obs[i], dtype=np.float32),
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "metrics": metrics,
                    "episode_seed": int(final_info["episode_seed"][i]),
                    "episode": {
                        "r": float(self._returns[i]),
                        "l": int(metrics["steps"]),
                        "t": round(time.monotonic() - self._started, 6),
                    },
                }
                self._returns[i] = 0.0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: None | int | Iterable[int]) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    # The lanes of a group share one environment object: attributes and methods are the vector
    # env's, the same for every index.
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]
