"""What the server replies, as Python values: :class:`GroupSpec`, :class:`StepResult`,
:class:`EpisodeEnd`, :class:`Description`, the info/metrics dicts, and :func:`next_episode_seed`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import grpc
import numpy as np

from ._proto.uavdc.v1 import env_pb2 as pb
from .errors import EnvError

__all__ = [
    "GroupSpec",
    "StepResult",
    "EpisodeEnd",
    "Description",
    "next_episode_seed",
    "info_to_dict",
    "uav_info_to_dict",
    "metrics_to_dict",
]

_MASK64 = (1 << 64) - 1

_INFO_KEYS = (
    "x",
    "y",
    "pheromone",
    "snr_db",
    "los",
    "served_now",
    "hover_time",
    "step_time",
    "step_energy",
    "boundary_violation",
    "elapsed_time",
    "energy",
    "steps",
    "served_total",
    "uavs",
)
_METRIC_KEYS = tuple(f.name for f in pb.EpisodeMetrics.DESCRIPTOR.fields)


def next_episode_seed(seed: int) -> int:
    """The seed of the episode an autoreset starts after an episode with seed ``seed``.

    The SplitMix64 finaliser of ``seed + 0x9E3779B97F4A7C15`` (mod 2^64), as in ``EnvSpec``.
    """
    z = (int(seed) + 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def _obs(buf: bytes, rows: int, obs_dim: int) -> np.ndarray:
    a = np.frombuffer(buf, dtype="<f4")
    if a.size != rows * obs_dim:
        raise EnvError(
            grpc.StatusCode.INTERNAL,
            f"the server sent {a.size} observation values, expected {rows} x {obs_dim}",
        )
    return a.reshape(rows, obs_dim).astype(np.float32, copy=True)


def uav_info_to_dict(u: pb.UavInfo) -> dict[str, Any]:
    """One ``UavInfo`` as a dict: ``x, y, altitude`` (m), ``hover_time`` (s), ``step_energy`` and
    ``energy`` (J), ``served_now`` (the nodes it served in the step, int64 array),
    ``boundary_violation`` (its move was cancelled), and its credit (MODEL §8): ``pheromone`` (its
    own ζ_m) and ``credit`` (§4's reward from its own ζ_m; the lane's reward with one UAV). A
    server from before the credit sends 0 for both."""
    return {
        "x": u.x,
        "y": u.y,
        "altitude": u.altitude,
        "hover_time": u.hover_time,
        "step_energy": u.step_energy,
        "energy": u.energy,
        "served_now": np.array(u.served_now, dtype=np.int64),
        "boundary_violation": u.boundary_violation,
        "pheromone": u.pheromone,
        "credit": u.credit,
    }


def info_to_dict(info: pb.StepInfo) -> dict[str, Any]:
    """A ``StepInfo`` as a dict: scalars as Python numbers, per-node fields as numpy arrays, and
    ``uavs`` a list with one :func:`uav_info_to_dict` per UAV of the lane (MODEL §8). With a fleet
    the lane-level ``x, y`` are the first UAV's, ``snr_db``/``los`` each node's best link, and the
    times, energies and violation flag the fleet's."""
    return {
        "x": info.x,
        "y": info.y,
        "pheromone": info.pheromone,
        "snr_db": np.array(info.snr_db, dtype=np.float32),
        "los": np.array(info.los, dtype=bool),
        "served_now": np.array(info.served_now, dtype=np.int64),
        "hover_time": info.hover_time,
        "step_time": info.step_time,
        "step_energy": info.step_energy,
        "boundary_violation": info.boundary_violation,
        "elapsed_time": info.elapsed_time,
        "energy": info.energy,
        "steps": info.steps,
        "served_total": info.served_total,
        "uavs": [uav_info_to_dict(u) for u in info.uavs],
    }


def metrics_to_dict(m: pb.EpisodeMetrics) -> dict[str, Any]:
    """``EpisodeMetrics`` as a dict with the proto's field names."""
    return {k: getattr(m, k) for k in _METRIC_KEYS}


@dataclass(frozen=True)
class GroupSpec:
    """The ``EnvSpec`` of a group.

    One lane's action holds ``action_dim`` values named ``action_names``, bounded by
    ``action_low``/``action_high``: ``[theta, v]`` in the paper's model, and with a fleet of
    ``num_uavs = M`` UAVs (and ``altitude_control``) ``[theta_m, v_m(, h_m)]`` for each UAV in turn
    (MODEL §8). :attr:`altitude_range` is ``(h_min, h_max)`` with altitude control, else ``None``.
    """

    protocol_version: int
    num_nodes: int
    max_steps: int
    num_lanes: int
    obs_dim: int
    observation_names: tuple[str, ...]
    observation_low: np.ndarray
    observation_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    autoreset: bool
    autoreset_rule: str
    num_uavs: int = 1
    altitude_control: bool = False
    action_dim: int = 2
    action_names: tuple[str, ...] = ("theta", "v")

    @property
    def uav_action_dim(self) -> int:
        """Action values per UAV: 2 (``theta, v``), or 3 with altitude control (``h``)."""
        return 3 if self.altitude_control else 2

    @property
    def v_max(self) -> float:
        """The speed bound ``v_max`` (m/s), as sent (float32)."""
        return float(self.action_high[1])

    @property
    def altitude_range(self) -> tuple[float, float] | None:
        """``(h_min, h_max)`` in m, as sent (float32 values), with altitude control; else ``None``."""
        if not self.altitude_control:
            return None
        return float(self.action_low[2]), float(self.action_high[2])

    @classmethod
    def from_proto(cls, s: pb.EnvSpec) -> GroupSpec:
        # A server from before MODEL §8 sends none of num_uavs, action_dim, action_names: one UAV.
        num_uavs = s.num_uavs or 1
        action_dim = s.action_dim or len(s.action_low)
        action_names = tuple(s.action_names) or (("theta", "v") if action_dim == 2 else ())
        return cls(
            protocol_version=s.protocol_version,
            num_nodes=s.num_nodes,
            max_steps=s.max_steps,
            num_lanes=s.num_lanes,
            obs_dim=s.obs_dim,
            observation_names=tuple(f.name for f in s.observation),
            observation_low=np.array([f.low for f in s.observation], dtype=np.float32),
            observation_high=np.array([f.high for f in s.observation], dtype=np.float32),
            action_low=np.array(s.action_low, dtype=np.float32),
            action_high=np.array(s.action_high, dtype=np.float32),
            autoreset=s.autoreset == pb.AUTORESET_SAME_STEP,
            autoreset_rule=s.autoreset_rule,
            num_uavs=num_uavs,
            altitude_control=s.altitude_control,
            action_dim=action_dim,
            action_names=action_names,
        )


@dataclass
class EpisodeEnd:
    """One lane's episode that ended in a step (``StepResponse.finished``)."""

    lane: int
    final_obs: np.ndarray
    metrics: dict[str, Any]
    seed: int
    next_seed: int
    final_info: dict[str, Any] | None = None


@dataclass
class StepResult:
    """The outcome of :meth:`Group.step` for every lane."""

    obs: np.ndarray  # (n, obs_dim) float32; after an autoreset, the next episode's first observation
    rewards: np.ndarray  # (n,) float64
    terminated: np.ndarray  # (n,) bool: all nodes served
    truncated: np.ndarray  # (n,) bool: N_max steps without completion
    finished: list[EpisodeEnd] = field(default_factory=list)
    infos: list[dict[str, Any]] | None = None  # per lane when want_info (after any autoreset)

    def __iter__(self):
        """``obs, rewards, terminated, truncated, finished = group.step(a)``."""
        return iter((self.obs, self.rewards, self.terminated, self.truncated, self.finished))


@dataclass
class Description:
    """The reply of :meth:`Group.describe`."""

    spec: GroupSpec
    scenario: dict[str, Any]  # every parameter resolved; propulsion as a nested dict
    buildings: np.ndarray  # (n_buildings, 5): x0, y0, x1, y1, height (m)
    nodes: np.ndarray  # (K, 2): x, y (m)
    coverage_radius: float  # horizontal LoS coverage radius, m
    # Per lane: active, x, y (the first UAV's), steps, seed, and uavs: every UAV's
    # {x, y, altitude} (m), in order (np.array(d) of [[u["x"], u["y"], u["altitude"]] ...] to plot).
    lanes: list[dict[str, Any]]

    @property
    def area_side(self) -> float:
        return float(self.scenario["area_side"])

    @classmethod
    def from_proto(cls, r: pb.DescribeResponse) -> Description:
        scenario: dict[str, Any] = {}
        for fd in pb.Scenario.DESCRIPTOR.fields:
            if fd.name == "explicit_map":
                continue
            if fd.name == "propulsion":
                scenario["propulsion"] = {
                    f.name: getattr(r.scenario.propulsion, f.name) for f in pb.Propulsion.DESCRIPTOR.fields
                }
            elif r.scenario.HasField(fd.name):
                scenario[fd.name] = getattr(r.scenario, fd.name)
        buildings = np.array([[b.x0, b.y0, b.x1, b.y1, b.height] for b in r.buildings], dtype=np.float64).reshape(-1, 5)
        nodes = np.array([[p.x, p.y] for p in r.nodes], dtype=np.float64).reshape(-1, 2)
        lanes = [
            {
                "active": s.active,
                "x": s.x,
                "y": s.y,
                "steps": s.steps,
                "seed": s.seed,
                "uavs": [{"x": u.x, "y": u.y, "altitude": u.altitude} for u in s.uavs],
            }
            for s in r.lanes
        ]
        return cls(GroupSpec.from_proto(r.spec), scenario, buildings, nodes, r.coverage_radius, lanes)
