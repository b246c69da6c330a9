"""uavdc: the Python client of the uavdc environment server.

- :class:`Client` / :class:`Group`: the gRPC API (groups of lanes, batched reset/step/describe).
- :class:`UavdcEnv`: a ``gymnasium.Env`` for one lane; :class:`UavdcVectorEnv`: a
  ``gymnasium.vector.VectorEnv`` over one group (``SAME_STEP`` autoreset).
- ``gymnasium.make("uavdc/Uavdc-v0", address=..., num_nodes=...)`` and
  ``gymnasium.make_vec("uavdc/Uavdc-v0", num_envs=N, address=...)`` once ``uavdc`` is imported.
- :func:`evaluate`, :func:`rollout`, :func:`plot_map`, :func:`describe`, :class:`GreedyNearestPolicy`,
  :class:`RandomPolicy`: notebook helpers (:func:`describe` also through gymnasium's wrappers,
  which forward no ``env.describe``).
- :data:`MISSION_SETS` / :func:`mission_set`: the named sets of missions (``paper``,
  ``validation``, ``test``) that ``evaluate(..., mission_set=...)`` and ``trainer eval --set`` fly.
- :func:`load_policy` / :class:`TD3Policy`: a trained TD3-TDCTM policy from the trainer's policy
  file (``models/<name>/``), numpy only.
- :class:`LocalServer`: start an ``env-server`` binary as a child process.

A fleet of UAVs and flight in three dimensions (``num_uavs=M``, ``altitude_control=True``;
``docs/MODEL.md`` §8) are scenario keywords like the others: the spaces, actions and infos follow
the group's spec (``GroupSpec.num_uavs``, ``action_dim``, ``action_names``, ``altitude_range``).
"""

from ._registration import ENV_ID, register_envs
from .client import (
    PROPULSION_FIELDS,
    SCENARIO_FIELDS,
    Client,
    Description,
    EpisodeEnd,
    Group,
    GroupSpec,
    StepResult,
    next_episode_seed,
)
from .env import UavdcEnv, agent_observation_index, to_env_action
from .errors import (
    DeadlineExceededError,
    EnvError,
    FailedPreconditionError,
    InvalidArgumentError,
    NotFoundError,
    ResourceExhaustedError,
    UnauthenticatedError,
    UnavailableError,
)
from .helpers import GreedyNearestPolicy, RandomPolicy, describe, evaluate, plot_map, rollout
from .missions import MISSION_SETS, MissionSet, mission_set
from .policy import TD3Policy, load_policy
from .server import LocalServer, find_server_binary
from .vector import UavdcVectorEnv

__version__ = "0.1.0"

__all__ = [
    "agent_observation_index",
    "ENV_ID",
    "PROPULSION_FIELDS",
    "SCENARIO_FIELDS",
    "Client",
    "DeadlineExceededError",
    "Description",
    "EnvError",
    "EpisodeEnd",
    "FailedPreconditionError",
    "GreedyNearestPolicy",
    "Group",
    "GroupSpec",
    "InvalidArgumentError",
    "MISSION_SETS",
    "MissionSet",
    "LocalServer",
    "NotFoundError",
    "RandomPolicy",
    "ResourceExhaustedError",
    "StepResult",
    "TD3Policy",
    "UavdcEnv",
    "UnauthenticatedError",
    "UavdcVectorEnv",
    "UnavailableError",
    "describe",
    "evaluate",
    "find_server_binary",
    "mission_set",
    "load_policy",
    "to_env_action",
    "next_episode_seed",
    "plot_map",
    "register_envs",
    "rollout",
]

register_envs()
