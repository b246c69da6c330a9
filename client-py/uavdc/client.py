"""The gRPC client: :class:`Client` (one channel, one ``Session`` stream) and :class:`Group`.

A :class:`Client` sends ``CreateGroup``/``Reset``/``Step``/``Describe``/``Close`` either over its
``Session`` bidi stream (the default: one long-lived stream, lowest latency, and the server closes
the groups of a stream when it ends, so a client that dies frees what it held) or as unary calls
(``use_session=False``: groups then live until closed or reclaimed by the server's idle timeout).
"""

from __future__ import annotations

import operator
import queue
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import grpc
import numpy as np

from ._proto.uavdc.v1 import env_pb2 as pb
from ._proto.uavdc.v1 import env_pb2_grpc as pb_grpc
from .errors import EnvError, UnavailableError, status_code_from_int

__all__ = [
    "Client",
    "Group",
    "GroupSpec",
    "StepResult",
    "EpisodeEnd",
    "Description",
    "next_episode_seed",
    "build_scenario",
    "SCENARIO_FIELDS",
    "PROPULSION_FIELDS",
]

#: The message size limit of the channel, both directions (the server's default --max-message-bytes).
DEFAULT_MAX_MESSAGE_BYTES = 64 << 20

_MASK64 = (1 << 64) - 1

#: Keyword arguments of :meth:`Client.create_group` that set ``Scenario`` fields.
SCENARIO_FIELDS: tuple[str, ...] = tuple(f.name for f in pb.Scenario.DESCRIPTOR.fields)
#: Keys of the ``propulsion={...}`` dictionary.
PROPULSION_FIELDS: tuple[str, ...] = tuple(f.name for f in pb.Propulsion.DESCRIPTOR.fields)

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


# ---------------------------------------------------------------------------------------------
# Scenario keyword arguments -> proto


def _set_scalar(msg, fd, name: str, value: Any, where: str) -> None:
    try:
        if fd.type == fd.TYPE_BOOL:
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"expected a bool, got {type(value).__name__} {value!r}")
            value = bool(value)
        elif fd.type in (fd.TYPE_DOUBLE, fd.TYPE_FLOAT):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
                raise TypeError(f"expected a number, got {type(value).__name__} {value!r}")
            value = float(value)
        else:  # integer fields
            if isinstance(value, (bool, np.bool_)) or not hasattr(value, "__index__"):
                raise TypeError(f"expected an integer, got {type(value).__name__} {value!r}")
            value = operator.index(value)
            bits = 64 if fd.type in (fd.TYPE_UINT64, fd.TYPE_INT64) else 32
            if not 0 <= value < (1 << bits):
                raise ValueError(f"must be an unsigned {bits}-bit integer, got {value}")
        setattr(msg, name, value)
    except TypeError as e:
        raise TypeError(f"{where}.{name}: {e}") from None
    except ValueError as e:
        raise ValueError(f"{where}.{name}: {e}") from None


def _fill(msg, values: Mapping[str, Any], where: str, what: str) -> None:
    if not isinstance(values, Mapping):
        raise TypeError(f"{where}: expected a dict of {what} fields, got {type(values).__name__}")
    fields = msg.DESCRIPTOR.fields_by_name
    for name, value in values.items():
        fd = fields.get(name)
        if fd is None:
            raise TypeError(f"{where}: unknown field {name!r}; valid fields: {', '.join(fields)}")
        if value is not None:
            _set_scalar(msg, fd, name, value, where)


def _rows(items: Any, keys: tuple[str, ...], where: str) -> list[dict[str, Any]]:
    """Buildings or nodes given as dicts, as sequences in `keys` order, or as an (n, len(keys)) array."""
    if isinstance(items, np.ndarray):
        if items.ndim != 2 or items.shape[1] != len(keys):
            raise ValueError(f"{where}: expected an array of shape (n, {len(keys)}) with columns {keys}, got {items.shape}")
        return [dict(zip(keys, map(float, row))) for row in items]
    out = []
    for i, item in enumerate(items):
        if isinstance(item, Mapping):
            out.append(dict(item))
        else:
            seq = list(item)
            if len(seq) != len(keys):
                raise ValueError(f"{where}[{i}]: expected {len(keys)} values {keys}, got {len(seq)}")
            out.append(dict(zip(keys, seq)))
    return out


def _explicit_map(value: Any) -> pb.ExplicitMap:
    if not isinstance(value, Mapping):
        raise TypeError(f"explicit_map: expected a dict with 'buildings' and 'nodes', got {type(value).__name__}")
    unknown = set(value) - {"buildings", "nodes"}
    if unknown:
        raise TypeError(f"explicit_map: unknown key(s) {sorted(unknown)}; valid keys: 'buildings', 'nodes'")
    m = pb.ExplicitMap()
    for i, b in enumerate(_rows(value.get("buildings", ()), ("x0", "y0", "x1", "y1", "height"), "explicit_map.buildings")):
        _fill(m.buildings.add(), b, f"explicit_map.buildings[{i}]", "Building")
    for i, p in enumerate(_rows(value.get("nodes", ()), ("x", "y"), "explicit_map.nodes")):
        _fill(m.nodes.add(), p, f"explicit_map.nodes[{i}]", "Point")
    return m


def build_scenario(scenario: Mapping[str, Any], caller: str = "create_group") -> pb.Scenario:
    """A ``uavdc.v1.Scenario`` from keyword arguments named like its fields.

    ``propulsion`` is a dict of :data:`PROPULSION_FIELDS`; ``explicit_map`` a dict with
    ``buildings`` (dicts ``{x0, y0, x1, y1, height}``, 5-sequences or an (n, 5) array) and ``nodes``
    (dicts ``{x, y}``, pairs or an (n, 2) array). ``None`` leaves a field unset (model default).
    An unknown name raises :class:`TypeError`, a wrong type :class:`TypeError`, a value the field
    cannot hold :class:`ValueError`; the server validates the rest.
    """
    s = pb.Scenario()
    fields = pb.Scenario.DESCRIPTOR.fields_by_name
    for name, value in scenario.items():
        fd = fields.get(name)
        if fd is None:
            raise TypeError(
                f"{caller}() got an unexpected keyword argument {name!r}; "
                f"scenario fields are: {', '.join(SCENARIO_FIELDS)}"
            )
        if value is None:
            continue
        if name == "propulsion":
            p = value if isinstance(value, pb.Propulsion) else None
            if p is None:
                p = pb.Propulsion()
                _fill(p, value, "propulsion", "Propulsion")
            s.propulsion.CopyFrom(p)
        elif name == "explicit_map":
            s.explicit_map.CopyFrom(value if isinstance(value, pb.ExplicitMap) else _explicit_map(value))
        else:
            _set_scalar(s, fd, name, value, "scenario")
    return s


# ---------------------------------------------------------------------------------------------
# Results


def _obs(buf: bytes, rows: int, obs_dim: int) -> np.ndarray:
    a = np.frombuffer(buf, dtype="<f4")
    if a.size != rows * obs_dim:
        raise EnvError(
            grpc.StatusCode.INTERNAL,
            f"the server sent {a.size} observation values, expected {rows} x {obs_dim}",
        )
    return a.reshape(rows, obs_dim).astype(np.float32, copy=True)


def info_to_dict(info: pb.StepInfo) -> dict[str, Any]:
    """A ``StepInfo`` as a dict: scalars as Python numbers, per-node fields as numpy arrays."""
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
    }


def metrics_to_dict(m: pb.EpisodeMetrics) -> dict[str, Any]:
    """``EpisodeMetrics`` as a dict with the proto's field names."""
    return {k: getattr(m, k) for k in _METRIC_KEYS}


@dataclass(frozen=True)
class GroupSpec:
    """The ``EnvSpec`` of a group."""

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

    @classmethod
    def from_proto(cls, s: pb.EnvSpec) -> "GroupSpec":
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
    lanes: list[dict[str, Any]]  # per lane: active, x, y, steps, seed

    @property
    def area_side(self) -> float:
        return float(self.scenario["area_side"])

    @classmethod
    def from_proto(cls, r: pb.DescribeResponse) -> "Description":
        scenario: dict[str, Any] = {}
        for fd in pb.Scenario.DESCRIPTOR.fields:
            if fd.name == "explicit_map":
                continue
            if fd.name == "propulsion":
                scenario["propulsion"] = {f.name: getattr(r.scenario.propulsion, f.name) for f in pb.Propulsion.DESCRIPTOR.fields}
            elif r.scenario.HasField(fd.name):
                scenario[fd.name] = getattr(r.scenario, fd.name)
        buildings = np.array([[b.x0, b.y0, b.x1, b.y1, b.height] for b in r.buildings], dtype=np.float64).reshape(-1, 5)
        nodes = np.array([[p.x, p.y] for p in r.nodes], dtype=np.float64).reshape(-1, 2)
        lanes = [{"active": s.active, "x": s.x, "y": s.y, "steps": s.steps, "seed": s.seed} for s in r.lanes]
        return cls(GroupSpec.from_proto(r.spec), scenario, buildings, nodes, r.coverage_radius, lanes)


# ---------------------------------------------------------------------------------------------
# Transport


class _Session:
    """One ``Session`` bidi stream: a request queue feeding gRPC and a blocking response iterator."""

    _END = None

    def __init__(self, stub: pb_grpc.EnvStub, address: str):
        self._address = address
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._responses = stub.Session(iter(self._requests.get, self._END))
        self._send_lock = threading.Lock()
        self._recv_lock = threading.Lock()
        self._next_id = 0
        self._early: dict[int, Any] = {}
        self._broken: EnvError | None = None

    def send(self, kind: str, msg, call: str) -> int:
        """Sends one request without waiting for its reply; returns its id for :meth:`receive`."""
        with self._send_lock:
            if self._broken is not None:
                raise self._broken
            self._next_id += 1
            rid = self._next_id
            self._requests.put(pb.SessionRequest(id=rid, **{kind: msg}))
            return rid

    def receive(self, rid: int, kind: str, call: str):
        """The reply to request ``rid``. Replies come in request order: those of earlier requests
        that nobody has asked for yet are kept for their own :meth:`receive`."""
        with self._recv_lock:
            while rid not in self._early:
                if self._broken is not None:
                    raise self._broken
                try:
                    resp = next(self._responses)
                except StopIteration:
                    self._broken = UnavailableError(
                        grpc.StatusCode.UNAVAILABLE, f"the server at {self._address} ended the Session stream", call
                    )
                    raise self._broken from None
                except grpc.RpcError as e:
                    self._broken = EnvError.from_rpc_error(e, call)
                    raise self._broken from None
                if resp.id > self._next_id or resp.id in self._early:
                    self._broken = EnvError(
                        grpc.StatusCode.INTERNAL, f"Session stream: an unexpected reply {resp.id}", call
                    )
                    raise self._broken
                self._early[resp.id] = resp
            resp = self._early.pop(rid)
        which = resp.WhichOneof("kind")
        if which == "error":
            raise EnvError(status_code_from_int(resp.error.code), resp.error.message, call)
        if which != kind.replace("ping", "pong"):
            raise EnvError(grpc.StatusCode.INTERNAL, f"Session stream: a {kind} request got a {which} reply", call)
        return getattr(resp, which)

    def call(self, kind: str, msg, call: str):
        return self.receive(self.send(kind, msg, call), kind, call)

    def close(self) -> None:
        self._requests.put(self._END)
        try:
            self._responses.cancel()
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass


def _first_token(path: str) -> str:
    """The first token of a token file (one a line; blank lines and ``#`` comments skipped)."""
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                return line
    raise ValueError(f"token_file {path}: holds no token")


class _BearerToken(grpc.UnaryUnaryClientInterceptor, grpc.StreamStreamClientInterceptor):
    """Adds ``authorization: Bearer <token>`` to every call."""

    def __init__(self, token: str):
        self._header = ("authorization", f"Bearer {token}")

    def _details(self, d):
        md = list(d.metadata or ()) + [self._header]
        return d._replace(metadata=md) if hasattr(d, "_replace") else _Details(d, md)

    def intercept_unary_unary(self, continuation, client_call_details, request):
        return continuation(self._details(client_call_details), request)

    def intercept_stream_stream(self, continuation, client_call_details, request_iterator):
        return continuation(self._details(client_call_details), request_iterator)


class _Details(grpc.ClientCallDetails):
    def __init__(self, d, metadata):
        self.method = d.method
        self.timeout = d.timeout
        self.metadata = metadata
        self.credentials = d.credentials
        self.wait_for_ready = getattr(d, "wait_for_ready", None)
        self.compression = getattr(d, "compression", None)


class PendingStep:
    """A step sent by :meth:`Group.step_async`; :meth:`wait` returns its :class:`StepResult`."""

    def __init__(self, group: "Group", rid: int | None, req, n: int, want_info: bool):
        self._group, self._rid, self._req, self._n, self._want_info = group, rid, req, n, want_info
        self._result: StepResult | None = None

    def wait(self) -> StepResult:
        if self._result is None:
            g = self._group
            g.client._check_open()
            if self._rid is not None:
                r = g.client._get_session().receive(self._rid, "step", "Step")
            else:
                r = g._call("step", "Step", self._req)
            self._result = g._step_result(r, self._n, self._want_info)
        return self._result


class Client:
    """A connection to an ``env-server``.

    Args:
        address: ``host:port`` of the server.
        timeout: seconds allowed for connecting and for each unary call. Calls on the Session
            stream wait for their reply without a per-call deadline (the stream fails when the
            connection does).
        credentials: a :class:`grpc.ChannelCredentials` for TLS (e.g.
            ``grpc.ssl_channel_credentials(root_pem)``); ``None`` for a plaintext channel.
        token: sent as ``authorization: Bearer <token>`` on every call, for a server started
            with ``--auth-token-file`` (``token_file=`` reads it from the file's first line).
        use_session: send calls over one ``Session`` stream (default) or as unary RPCs.
        wait_ready: fail fast in the constructor if the server cannot be reached within ``timeout``.
        options: extra gRPC channel options.
    """

    def __init__(
        self,
        address: str = "127.0.0.1:50051",
        timeout: float | None = 30.0,
        credentials: grpc.ChannelCredentials | None = None,
        *,
        use_session: bool = True,
        wait_ready: bool = True,
        options: Sequence[tuple[str, Any]] = (),
        token: str | None = None,
        token_file: str | None = None,
    ):
        if token is not None and token_file is not None:
            raise ValueError("give token or token_file, not both")
        if token_file is not None:
            token = _first_token(token_file)
        if token is not None and (not token or any(not 0x21 <= ord(c) <= 0x7E for c in token)):
            raise ValueError("token: printable ASCII without spaces only (it travels in a header)")
        self.address = address
        self.timeout = timeout
        self.use_session = use_session
        opts = [
            ("grpc.max_receive_message_length", DEFAULT_MAX_MESSAGE_BYTES),
            ("grpc.max_send_message_length", DEFAULT_MAX_MESSAGE_BYTES),
            *options,
        ]
        if credentials is None:
            self._channel = grpc.insecure_channel(address, options=opts)
        else:
            self._channel = grpc.secure_channel(address, credentials, options=opts)
        if token is not None:
            self._channel = grpc.intercept_channel(self._channel, _BearerToken(token))
        self._stub = pb_grpc.EnvStub(self._channel)
        self._session: _Session | None = None
        self._session_lock = threading.Lock()
        self._groups: dict[int, Group] = {}
        self._closed = False
        if wait_ready:
            try:
                grpc.channel_ready_future(self._channel).result(timeout=timeout)
            except grpc.FutureTimeoutError:
                self._channel.close()
                self._closed = True
                raise UnavailableError(
                    grpc.StatusCode.UNAVAILABLE,
                    f"cannot reach a uavdc env-server at {address} within {timeout} s",
                    "connect",
                ) from None

    # -- plumbing -------------------------------------------------------------------------

    @property
    def stub(self) -> pb_grpc.EnvStub:
        """The raw generated stub (for calls this client does not wrap)."""
        return self._stub

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"this uavdc.Client ({self.address}) is closed")

    def _get_session(self) -> _Session:
        with self._session_lock:
            if self._session is None:
                self._session = _Session(self._stub, self.address)
            return self._session

    def _call(self, kind: str, call: str, msg, via_session: bool):
        """One request, over the stream or unary; server refusals raise :class:`EnvError`."""
        self._check_open()
        if via_session:
            return self._get_session().call(kind, msg, call)
        try:
            return getattr(self._stub, call)(msg, timeout=self.timeout)
        except grpc.RpcError as e:
            raise EnvError.from_rpc_error(e, call) from None

    # -- API ------------------------------------------------------------------------------

    def create_group(self, num_lanes: int = 1, autoreset: bool = True, **scenario: Any) -> "Group":
        """Creates a group of ``num_lanes`` lanes on one scenario.

        ``autoreset=True`` is ``AUTORESET_SAME_STEP``, ``False`` is ``AUTORESET_DISABLED``. Keyword
        arguments are ``Scenario`` fields (:data:`SCENARIO_FIELDS`); an unknown one raises
        :class:`TypeError`.
        """
        msg = build_scenario(scenario)
        n = operator.index(num_lanes)
        if not 0 <= n < (1 << 32):
            raise ValueError(f"num_lanes must be a non-negative 32-bit integer, got {n}")
        req = pb.CreateGroupRequest(
            scenario=msg,
            num_lanes=n,
            autoreset=pb.AUTORESET_SAME_STEP if autoreset else pb.AUTORESET_DISABLED,
        )
        resp = self._call("create_group", "CreateGroup", req, self.use_session)
        g = Group(self, resp.group_id, GroupSpec.from_proto(resp.spec), self.use_session)
        self._groups[g.id] = g
        return g

    def attach(self, group_id: int) -> "Group":
        """A handle on an existing group (e.g. one another client created); NOT_FOUND if none."""
        d = self._call("describe", "Describe", pb.DescribeRequest(group_id=group_id), self.use_session)
        return Group(self, group_id, GroupSpec.from_proto(d.spec), self.use_session, owned=False)

    def ping(self, payload: bytes = b"") -> bytes:
        """A ``Ping`` over the Session stream; returns the echoed payload."""
        return self._call("ping", "Ping", pb.Ping(payload=payload), True).payload

    def close(self) -> None:
        """Closes the groups this client created, the stream and the channel. Idempotent."""
        if self._closed:
            return
        for g in list(self._groups.values()):
            try:
                g.close()
            except EnvError:
                pass  # already gone (closed elsewhere or reclaimed)
        if self._session is not None:
            self._session.close()
        self._channel.close()
        self._closed = True

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("session" if self.use_session else "unary")
        return f"uavdc.Client({self.address!r}, {state})"


class Group:
    """A group of lanes on the server. Made by :meth:`Client.create_group` or :meth:`Client.attach`."""

    def __init__(self, client: Client, group_id: int, spec: GroupSpec, via_session: bool, owned: bool = True):
        self.client = client
        self.id = group_id
        self.spec = spec
        self._via_session = via_session
        self._owned = owned
        self.closed = False

    # Spec shortcuts.
    num_nodes = property(lambda self: self.spec.num_nodes)
    obs_dim = property(lambda self: self.spec.obs_dim)
    num_lanes = property(lambda self: self.spec.num_lanes)
    max_steps = property(lambda self: self.spec.max_steps)
    observation_names = property(lambda self: self.spec.observation_names)
    observation_low = property(lambda self: self.spec.observation_low)
    observation_high = property(lambda self: self.spec.observation_high)
    action_low = property(lambda self: self.spec.action_low)
    action_high = property(lambda self: self.spec.action_high)
    autoreset = property(lambda self: self.spec.autoreset)

    def _call(self, kind: str, call: str, msg):
        return self.client._call(kind, call, msg, self._via_session)

    def reset(self, seeds: int | Iterable[int], lanes: Iterable[int] | None = None, want_info: bool = False):
        """Resets all lanes, or ``lanes``, with episode seeds.

        ``seeds`` is one seed per reset lane, or an int ``s`` meaning ``s + i`` for the i-th reset
        lane. Returns the observations ``(n, obs_dim)`` float32 in the order of ``lanes``; with
        ``want_info``, ``(obs, infos)`` with one info dict per reset lane.
        """
        lane_list = None if lanes is None else [operator.index(x) for x in lanes]
        n = self.num_lanes if lane_list is None else len(lane_list)
        if isinstance(seeds, (int, np.integer)):
            seed_list = [int(seeds) + i for i in range(n)]
        else:
            seed_list = [operator.index(s) for s in seeds]
        for s in seed_list:
            if not 0 <= s <= _MASK64:
                raise ValueError(f"seeds: an episode seed must be an unsigned 64-bit integer, got {s}")
        for x in lane_list or ():
            if not 0 <= x < (1 << 32):
                raise ValueError(f"lanes: a lane index must be a non-negative 32-bit integer, got {x}")
        req = pb.ResetRequest(group_id=self.id, lanes=lane_list or (), seeds=seed_list, want_info=want_info)
        resp = self._call("reset", "Reset", req)
        obs = _obs(resp.obs, n, self.obs_dim)
        if want_info:
            return obs, [info_to_dict(i) for i in resp.infos]
        return obs

    def _step_request(self, actions: Any, want_info: bool, lanes: Iterable[int] | None):
        lane_list = None if lanes is None else [operator.index(x) for x in lanes]
        n = self.num_lanes if lane_list is None else len(lane_list)
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (n, 2):
            if n == 1 and a.shape == (2,):
                a = a.reshape(1, 2)
            else:
                raise ValueError(
                    f"actions must have shape ({n}, 2) ([theta, v] per stepped lane, {n} lane(s)), got shape {a.shape}"
                )
        for x in lane_list or ():
            if not 0 <= x < (1 << 32):
                raise ValueError(f"lanes: a lane index must be a non-negative 32-bit integer, got {x}")
        req = pb.StepRequest(group_id=self.id, actions=a.ravel().tolist(), want_info=want_info, lanes=lane_list or ())
        return req, n

    def _step_result(self, r, n: int, want_info: bool) -> StepResult:
        d = self.obs_dim
        finished = [
            EpisodeEnd(
                lane=e.lane,
                final_obs=_obs(e.final_obs, 1, d)[0],
                metrics=metrics_to_dict(e.metrics),
                seed=e.seed,
                next_seed=e.next_seed,
                final_info=info_to_dict(e.final_info) if e.HasField("final_info") else None,
            )
            for e in r.finished
        ]
        return StepResult(
            obs=_obs(r.obs, n, d),
            rewards=np.array(r.rewards, dtype=np.float64),
            terminated=np.array(r.terminated, dtype=bool),
            truncated=np.array(r.truncated, dtype=bool),
            finished=finished,
            infos=[info_to_dict(i) for i in r.infos] if want_info else None,
        )

    def step(self, actions: Any, want_info: bool = False, lanes: Iterable[int] | None = None) -> StepResult:
        """Advances every lane (or only ``lanes``, in that order) by one action.

        ``actions`` is ``(n, 2)`` of ``[theta, v]`` for the n stepped lanes (a ``(2,)`` vector is
        accepted when one lane is stepped). The result's per-lane arrays follow the stepped lanes'
        order; ``EpisodeEnd.lane`` is always the group's lane index.
        """
        req, n = self._step_request(actions, want_info, lanes)
        return self._step_result(self._call("step", "Step", req), n, want_info)

    def step_async(self, actions: Any, want_info: bool = False, lanes: Iterable[int] | None = None) -> "PendingStep":
        """Sends a :meth:`step` without waiting for the server: the returned handle's
        :meth:`PendingStep.wait` gives its :class:`StepResult`. Over the Session stream, several
        steps (of this group or others of the client) can be in flight at once, so the network and
        the server work while the caller does; over unary calls the step is made at ``wait()``."""
        req, n = self._step_request(actions, want_info, lanes)
        self.client._check_open()
        if self._via_session:
            rid = self.client._get_session().send("step", req, "Step")
            return PendingStep(self, rid, None, n, want_info)
        return PendingStep(self, None, req, n, want_info)

    def describe(self) -> Description:
        """The resolved scenario, buildings, nodes, coverage radius and each lane's state."""
        return Description.from_proto(self._call("describe", "Describe", pb.DescribeRequest(group_id=self.id)))

    def close(self) -> None:
        """Frees the group on the server. Later calls naming it raise :class:`NotFoundError`."""
        if self.closed:
            return
        self.closed = True
        self.client._groups.pop(self.id, None)
        if not self.client._closed:
            self._call("close", "Close", pb.CloseRequest(group_id=self.id))

    def __enter__(self) -> "Group":
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.close()
        except EnvError:
            if exc[0] is None:
                raise

    def __repr__(self) -> str:
        return f"uavdc.Group(id={self.id}, lanes={self.num_lanes}, K={self.num_nodes}, obs_dim={self.obs_dim})"

