"""Notebook helpers: simple policies, rollouts, evaluation and a map plot."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from .client import Description, Group, GroupSpec, next_episode_seed
from .env import _GroupEnv
from .missions import mission_set as _mission_set
from .policy import TD3Policy
from .vector import UavdcVectorEnv

__all__ = ["GreedyNearestPolicy", "RandomPolicy", "rollout", "evaluate", "plot_map", "describe"]

Policy = Callable[[np.ndarray], Any]


def _group_of(obj) -> Group | None:
    """The :class:`Group` of a group, a uavdc env or any gymnasium wrapper of one; else ``None``."""
    if isinstance(obj, Group):
        return obj
    base = getattr(obj, "unwrapped", obj)
    return base.group if isinstance(base, _GroupEnv) else None


def describe(env_or_group) -> Description:
    """The :class:`uavdc.Description` of a :class:`uavdc.Group`, a :class:`uavdc.UavdcEnv` /
    :class:`uavdc.UavdcVectorEnv`, or any gymnasium wrapper of one (``gymnasium.make`` wraps the
    env in ``PassiveEnvChecker``/``OrderEnforcing``, and gymnasium >= 1.0 forwards no attributes
    through wrappers: ``env.describe()`` works on the env itself, ``env.unwrapped.describe()`` or
    ``uavdc.describe(env)`` on a wrapped one)."""
    group = _group_of(env_or_group)
    if group is None:
        raise TypeError(
            f"uavdc.describe: {type(env_or_group).__name__} is not a uavdc Group, UavdcEnv or UavdcVectorEnv, "
            "nor a gymnasium wrapper of one"
        )
    return group.describe()


def _description(d) -> Description:
    """A :class:`Description` as it is, or that of a group/env/wrapper (:func:`describe`)."""
    if isinstance(d, Description):
        return d
    if _group_of(d) is None:
        raise TypeError(
            f"expected a uavdc.Description (group.describe(), env.unwrapped.describe() or uavdc.describe(env)), "
            f"or a uavdc group/env/wrapper, got {type(d).__name__}"
        )
    return describe(d)


class RandomPolicy:
    """Uniform random actions ``[theta, v]`` in ``[0, 2pi) x [0, v_max]`` for each of ``num_uavs``
    UAVs (and ``h`` in ``altitude_range = (h_min, h_max)`` when given: altitude control); works on
    one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``. :meth:`for_spec` reads all three
    from a :class:`uavdc.GroupSpec`."""

    def __init__(
        self,
        v_max: float = 20.0,
        seed: int | None = None,
        *,
        num_uavs: int = 1,
        altitude_range: tuple[float, float] | None = None,
    ):
        self.v_max = float(v_max)
        self.num_uavs = int(num_uavs)
        self.altitude_range = altitude_range
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_spec(cls, spec: GroupSpec, seed: int | None = None) -> RandomPolicy:
        return cls(spec.v_max, seed, num_uavs=spec.num_uavs, altitude_range=spec.altitude_range)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        per = 2 if self.altitude_range is None else 3
        shape = obs.shape[:-1] + (self.num_uavs, per)
        a = self.rng.random(shape, dtype=np.float32)
        a[..., 0] *= np.float32(2 * math.pi)
        a[..., 1] *= np.float32(self.v_max)
        if self.altitude_range is not None:
            lo, hi = np.float32(self.altitude_range[0]), np.float32(self.altitude_range[1])
            a[..., 2] = np.clip(lo + a[..., 2] * (hi - lo), lo, hi)
        return a.reshape(obs.shape[:-1] + (self.num_uavs * per,))


class GreedyNearestPolicy:
    """Flies at up to ``v_max`` towards the nearest node not yet served (``c_k = 0`` in the
    observation), slowing down to stop on it; hovers when every node is served.

    With a fleet (``num_uavs = M``), UAV by UAV, each takes the nearest unserved node that no
    earlier UAV has taken (the nearest unserved one when none is left); with altitude control
    every UAV flies at the scenario's ``altitude`` (clipped to ``[h_min, h_max]``).

    Built from a :class:`uavdc.Description` (``group.describe()`` / ``env.describe()``; through
    gymnasium's wrappers ``env.unwrapped.describe()``), or from the group or (wrapped) env itself,
    since the observation carries the UAV positions (``x/D, y/D``) and the served flags but not
    the node positions. Works on one observation or a batch.
    """

    def __init__(self, description: Description | Any):
        description = _description(description)
        self.nodes = np.asarray(description.nodes, dtype=np.float64)
        self.k = len(self.nodes)
        self.area_side = description.area_side
        self.v_max = float(description.scenario["max_speed"])
        self.flight_time = float(description.scenario["flight_time"])
        spec = description.spec
        self.num_uavs = spec.num_uavs
        self.altitude: np.float32 | None = None
        if spec.altitude_range is not None:
            lo, hi = np.float32(spec.altitude_range[0]), np.float32(spec.altitude_range[1])
            self.altitude = np.clip(np.float32(description.scenario["altitude"]), lo, hi)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        o = obs.reshape(-1, obs.shape[-1])
        k, m = self.k, self.num_uavs
        per_obs = 2 if self.altitude is None else 3
        served = o[:, k : 2 * k] > 0.5
        rows = np.arange(len(o))
        taken = np.zeros_like(served)
        out = []
        for u in range(m):
            at = 2 * k + u * per_obs
            pos = o[:, at : at + 2] * self.area_side
            delta = self.nodes[None, :, :] - pos[:, None, :]  # (n, K, 2)
            dist = np.hypot(delta[..., 0], delta[..., 1])
            free = np.where(served | taken, np.inf, dist)
            # Every unserved node taken by an earlier UAV: the nearest unserved one.
            dist = np.where(np.isfinite(free).any(axis=1, keepdims=True), free, np.where(served, np.inf, dist))
            target = np.argmin(dist, axis=1)
            left = dist[rows, target]
            taken[rows[np.isfinite(left)], target[np.isfinite(left)]] = True
            d = delta[rows, target]
            theta = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * math.pi)
            # Every node served: no target (infinite distance), hover.
            v = np.minimum(self.v_max, np.where(np.isfinite(left), left, 0.0) / self.flight_time)
            cols = [theta.astype(np.float32), v.astype(np.float32)]
            if self.altitude is not None:
                cols.append(np.full(len(o), self.altitude, dtype=np.float32))
            out.extend(cols)
        a = np.stack(out, axis=1).astype(np.float32)
        return a[0] if single else a


def _base(env):
    return getattr(env, "unwrapped", env)


def _positions(info: dict[str, Any], fleet: bool):
    if not fleet:
        return (info["x"], info["y"])
    return [(u["x"], u["y"], u["altitude"]) for u in info["uavs"]]


def rollout(env, policy: Policy, seed: int | None = None) -> dict[str, Any]:
    """Runs one episode of a :class:`uavdc.UavdcEnv` (possibly wrapped) with ``policy``.

    Returns ``trajectory`` (positions in m, start first: ``(steps+1, 2)`` in the paper's model,
    ``(steps+1, M, 3)`` with ``x, y, altitude`` of every UAV for a fleet or with altitude
    control), ``rewards``, ``served`` (bool per node at the end), ``metrics`` (the server's
    episode metrics), ``seed`` and ``infos`` (the per-step info dicts).
    """
    base = _base(env)
    spec = base.server_spec
    k = spec.num_nodes
    fleet = spec.num_uavs != 1 or spec.altitude_control
    obs, info = env.reset(seed=seed)
    traj = [_positions(info, fleet)]
    rewards, infos = [], []
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        traj.append(_positions(info, fleet))
        rewards.append(r)
        infos.append(info)
        if terminated or truncated:
            break
    return {
        "trajectory": np.array(traj, dtype=np.float64),
        "rewards": np.array(rewards, dtype=np.float64),
        "served": np.asarray(obs[k : 2 * k]) > 0.5,
        "metrics": info.get("metrics", {}),
        "seed": info.get("episode_seed", seed),
        "infos": infos,
    }


def evaluate(
    env_or_group,
    policy: Policy,
    episodes: int | None = None,
    seed: int | None = None,
    vectorized: bool = False,
    *,
    mission_set: str | None = None,
    per_uav: bool = False,
) -> list[dict[str, Any]]:
    """Runs ``episodes`` episodes (default 10) and returns one metrics dict per episode (the
    server's ``EpisodeMetrics`` fields plus ``seed``, and ``lane`` for a group).

    ``mission_set="paper"|"validation"|"test"`` flies a named set's missions instead (its episode
    seeds, :data:`uavdc.MISSION_SETS`; the same as ``trainer eval --set``), and then takes no
    ``episodes`` or ``seed``: episode ``e`` has seed ``first_seed + e``, also on a group (lane ``i``
    flies episodes ``i, i + n, ...``), results ordered by seed.

    Otherwise ``env_or_group`` is a :class:`uavdc.UavdcEnv` (or a gymnasium wrapper of one): episode
    ``e`` has seed ``seed + e`` (default ``seed`` 0). Or a :class:`uavdc.Group` /
    :class:`uavdc.UavdcVectorEnv`: lane ``i`` starts with seed ``seed + i`` and runs
    ``episodes // n`` (+1 for the first ``episodes % n`` lanes) episodes, each next seed being
    :func:`uavdc.next_episode_seed` of the previous; results are ordered by lane, then episode.
    ``policy`` maps one observation to one action, or with ``vectorized=True`` a batch ``(n,
    obs_dim)`` to ``(n, action_dim)`` actions (groups only).

    ``per_uav=True`` adds ``served_by_uav`` to every episode: the nodes each UAV served, a list of
    M ints in the fleet's order whose sum is ``served`` (counted from every step's info, which
    each step then asks for: slower). It says how a fleet shared a mission's nodes out.

    A :class:`uavdc.TD3Policy` evaluated on a scenario other than its own (another
    ``scenario_seed``, i.e. another map, or another ``num_nodes``) draws a :class:`UserWarning`:
    create the group from ``policy.scenario``.
    """
    group = None
    if isinstance(env_or_group, Group):
        group = env_or_group
    elif isinstance(_base(env_or_group), UavdcVectorEnv):
        group = _base(env_or_group).group
    if vectorized and group is None:
        raise ValueError("vectorized=True needs a Group or a UavdcVectorEnv")
    if isinstance(policy, TD3Policy):
        _warn_if_not_its_scenario(policy, _group_of(env_or_group))
    if mission_set is not None:
        if episodes is not None or seed is not None:
            raise ValueError(
                f"mission_set={mission_set!r} sets the missions: pass no episodes or seed with it"
            )
        seeds = _mission_set(mission_set).seeds
        if group is None:
            return [_rollout_metrics(env_or_group, policy, s, per_uav) for s in seeds]
        n = group.num_lanes
        out = _evaluate_group(group, policy, [seeds[i::n] for i in range(n)], vectorized, per_uav)
        return sorted(out, key=lambda m: m["seed"])
    episodes = 10 if episodes is None else episodes
    seed = 0 if seed is None else seed
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if group is None:
        return [_rollout_metrics(env_or_group, policy, seed + e, per_uav) for e in range(episodes)]
    n = group.num_lanes
    plan = []
    for i in range(n):
        chain = []
        s = seed + i
        for _ in range(episodes // n + (1 if i < episodes % n else 0)):
            chain.append(s)
            s = next_episode_seed(s)
        plan.append(chain)
    return _evaluate_group(group, policy, plan, vectorized, per_uav)


def _warn_if_not_its_scenario(policy: TD3Policy, group: Group | None) -> None:
    """Warns when ``group``'s scenario has another ``num_nodes`` or (the policy's map generated,
    not explicit) another ``scenario_seed`` than the one ``policy`` was trained on (one Describe;
    its resolved scenario does not say whether the group's own map is explicit)."""
    mine = policy.config.get("scenario") or {}
    if group is None or not mine:
        return
    r = group.describe().scenario
    diffs = []
    if mine.get("num_nodes") is not None and r.get("num_nodes") != int(mine["num_nodes"]):
        diffs.append(f"num_nodes={r.get('num_nodes')} (the policy's: {mine['num_nodes']})")
    seed = mine.get("scenario_seed")
    if mine.get("map") is None and seed is not None and r.get("scenario_seed", 0) != int(seed):
        diffs.append(f"scenario_seed={r.get('scenario_seed', 0)}, another map (the policy's: {mine['scenario_seed']})")
    if diffs:
        warnings.warn(
            f"uavdc.evaluate: this TD3Policy was trained on another scenario than the one it is evaluated on: "
            f"{'; '.join(diffs)}. Its results are not those of the trainer's evaluation; create the group "
            "or env with **policy.scenario to fly its own",
            UserWarning,
            stacklevel=3,
        )


def _served_now(info: dict[str, Any]) -> list[int]:
    """How many nodes each UAV served in the step of ``info``."""
    return [len(u["served_now"]) for u in info["uavs"]]


def _rollout_metrics(env, policy: Policy, seed: int, per_uav: bool = False) -> dict[str, Any]:
    run = rollout(env, policy, seed=seed)
    m = dict(run["metrics"])
    m["seed"] = seed
    if per_uav:
        m["served_by_uav"] = np.sum([_served_now(i) for i in run["infos"]], axis=0, dtype=np.int64).tolist()
    return m


def _evaluate_group(
    group: Group, policy: Policy, plan: list[list[int]], vectorized: bool, per_uav: bool = False
) -> list[dict[str, Any]]:
    """Flies lane ``i`` through the episode seeds ``plan[i]`` (a lane with none flies an episode
    that is not recorded, as the group steps every lane); results ordered by lane, then episode.
    With ``per_uav``, counts every UAV's served nodes from the step infos (a finished lane's from
    its episode's final info: its info is then the next episode's start)."""
    n = group.num_lanes
    results: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    first = next(p[0] for p in plan if p)
    obs = group.reset([p[0] if p else first for p in plan])
    served = np.zeros((n, group.spec.num_uavs), dtype=np.int64)
    while any(len(results[i]) < len(plan[i]) for i in range(n)):
        actions = policy(obs) if vectorized else np.stack([np.asarray(policy(o), dtype=np.float32) for o in obs])
        r = group.step(actions, want_info=per_uav)
        obs = r.obs
        if per_uav:
            assert r.infos is not None
            ended = {end.lane: end.final_info for end in r.finished}
            for lane in range(n):
                info = ended[lane] if lane in ended else r.infos[lane]
                if info is None:
                    raise RuntimeError(f"lane {lane}'s episode ended without its final info: per_uav cannot count it")
                served[lane] += _served_now(info)
        again_lanes, again_seeds = [], []
        for end in r.finished:
            lane = end.lane
            if len(results[lane]) < len(plan[lane]):
                m = dict(end.metrics)
                m["seed"] = end.seed
                m["lane"] = lane
                if per_uav:
                    m["served_by_uav"] = served[lane].tolist()
                results[lane].append(m)
            served[lane] = 0
            done = len(results[lane])
            want = plan[lane][done] if done < len(plan[lane]) else None
            # Autoreset restarts a lane with next_episode_seed; a plan that wants another seed
            # resets the lane itself.
            if not group.autoreset:
                again_lanes.append(lane)
                again_seeds.append(next_episode_seed(end.seed) if want is None else want)
            elif want is not None and want != next_episode_seed(end.seed):
                again_lanes.append(lane)
                again_seeds.append(want)
        if again_lanes:
            obs[again_lanes] = group.reset(again_seeds, lanes=again_lanes)
    return [m for lane in results for m in lane]


# Path colours of a fleet (matplotlib's tab10 without the greys and the node colours' green/red).
_UAV_COLORS = ("tab:orange", "tab:purple", "tab:cyan", "tab:brown", "tab:pink", "tab:olive", "tab:blue")


def _paths(trajectory: Any) -> list[np.ndarray]:
    """Each UAV's path, ``(T, 2)`` or ``(T, 3)``, from a ``(T, 2|3)`` or ``(T, M, 2|3)`` trajectory."""
    t = np.asarray(trajectory, dtype=np.float64)
    if t.ndim == 3 and t.shape[2] in (2, 3):
        return [t[:, m, :] for m in range(t.shape[1])]
    if t.ndim == 2 and t.shape[1] in (2, 3):
        return [t]
    if t.ndim == 1 and t.size % 2 == 0:
        return [t.reshape(-1, 2)]
    raise ValueError(
        f"trajectory: expected shape (T, 2), (T, 3), (T, M, 2) or (T, M, 3) (x, y[, altitude] in m), got {t.shape}"
    )


def plot_map(
    description: Description | Any,
    trajectory: np.ndarray | None = None,
    ax=None,
    served: np.ndarray | None = None,
    show_coverage: bool = False,
    colorbar: bool = True,
    cmap: str = "Greys",
    title: str | None = None,
):
    """Draws the map of ``description`` (from ``describe()``, or a group or (wrapped) env to describe):
    buildings shaded by height, nodes
    (green served / red unserved when ``served`` is given, else blue), and the UAV paths of
    ``trajectory`` (metres) with their starts (triangles) and ends (squares). Returns the axes.

    ``trajectory`` is one UAV's path ``(T, 2)`` (or ``(T, 3)`` with its altitude), or a fleet's
    ``(T, M, 2)`` / ``(T, M, 3)`` (``x, y, altitude``, as :func:`uavdc.rollout` returns): one
    coloured path per UAV, named in the legend (with the altitudes it flew at, when given)."""
    try:
        import matplotlib.pyplot as plt
        from matplotlib.collections import PatchCollection
        from matplotlib.patches import Circle, Rectangle
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError("uavdc.plot_map needs matplotlib: pip install 'uavdc[plot]'") from e
    description = _description(description)

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6))
    side = description.area_side
    b = np.asarray(description.buildings).reshape(-1, 5)
    if len(b):
        rects = [Rectangle((x0, y0), x1 - x0, y1 - y0) for x0, y0, x1, y1, _ in b]
        pc = PatchCollection(rects, cmap=cmap, edgecolor="none", alpha=0.85)
        pc.set_array(b[:, 4])
        pc.set_clim(0.0, max(float(b[:, 4].max()), 1.0))
        ax.add_collection(pc)
        if colorbar:
            ax.figure.colorbar(pc, ax=ax, label="building height (m)", fraction=0.046, pad=0.04)
    nodes = np.asarray(description.nodes).reshape(-1, 2)
    if served is None:
        ax.scatter(nodes[:, 0], nodes[:, 1], c="tab:blue", s=28, zorder=3, label="node")
    else:
        s = np.asarray(served, dtype=bool)
        ax.scatter(nodes[s, 0], nodes[s, 1], c="tab:green", s=28, zorder=3, label=f"served ({s.sum()})")
        ax.scatter(
            nodes[~s, 0], nodes[~s, 1], c="tab:red", marker="x", s=36, zorder=3, label=f"unserved ({(~s).sum()})"
        )
    if show_coverage:
        for x, y in nodes:
            ax.add_patch(Circle((x, y), description.coverage_radius, fill=False, lw=0.5, ls=":", color="tab:blue"))
    if trajectory is not None:
        paths = _paths(trajectory)
        one = len(paths) == 1
        for m, t in enumerate(paths):
            color = "tab:orange" if one else _UAV_COLORS[m % len(_UAV_COLORS)]
            label = "UAV path" if one else f"UAV {m + 1}"
            if t.shape[1] == 3 and len(t):
                lo, hi = float(t[:, 2].min()), float(t[:, 2].max())
                label += f" ({lo:.0f} m)" if round(lo) == round(hi) else f" ({lo:.0f}–{hi:.0f} m)"
            ax.plot(t[:, 0], t[:, 1], "-", color=color, lw=1.6, zorder=4, label=label)
            first = m == 0
            ax.plot(t[0, 0], t[0, 1], "^", color=color, mec="k", ms=10, zorder=5, label="start" if first else None)
            ax.plot(t[-1, 0], t[-1, 1], "s", color=color, mec="k", ms=7, zorder=5, label="end" if first else None)
    ax.set_xlim(0, side)
    ax.set_ylim(0, side)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    return ax
