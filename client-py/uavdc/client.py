"""The gRPC client: :class:`Client` (one channel, one ``Session`` stream) and :class:`Group`.

A :class:`Client` sends ``CreateGroup``/``Reset``/``Step``/``Describe``/``Close`` either over its
``Session`` bidi stream (the default: one long-lived stream, lowest latency, and the server closes
the groups of a stream when it ends, so a client that dies frees what it held) or as unary calls
(``use_session=False``: groups then live until closed or reclaimed by the server's idle timeout).

The scenario arguments are built in :mod:`uavdc.scenario`, the replies decoded in
:mod:`uavdc.results`, the channel and the stream set up in :mod:`uavdc.transport`; their public
names stay importable from here.
"""

from __future__ import annotations

import operator
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import grpc
import numpy as np

from ._proto.uavdc.v1 import env_pb2 as pb
from ._proto.uavdc.v1 import env_pb2_grpc as pb_grpc
from .errors import EnvError
from .results import (
    _MASK64,
    Description,
    EpisodeEnd,
    GroupSpec,
    StepResult,
    _obs,
    info_to_dict,
    metrics_to_dict,
    next_episode_seed,
)
from .scenario import PROPULSION_FIELDS, SCENARIO_FIELDS, build_scenario
from .transport import DEFAULT_MAX_MESSAGE_BYTES as DEFAULT_MAX_MESSAGE_BYTES  # re-exported
from .transport import _Session, open_channel, resolve_token, wait_for_server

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


class PendingStep:
    """A step sent by :meth:`Group.step_async`; :meth:`wait` returns its :class:`StepResult`."""

    def __init__(self, group: Group, rid: int | None, req, n: int, want_info: bool):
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
        address: ``host:port`` of the server (plaintext, or TLS with ``credentials``),
            ``http://host:port`` (plaintext), ``https://host:port`` (TLS: ``credentials`` if given,
            else the system's root certificates; the trainer's ``--env`` URLs), or any gRPC target
            of gRPC's own schemes, e.g. ``dns:///NAME:PORT`` (gRPC's resolver: the client talks to
            one of the name's addresses, and its groups live on that server; the Rust trainer's
            ``--env dns:///…`` spreads lanes over all of them instead). An address of another form
            (no port, a path, an unknown scheme, ``http://`` with ``credentials``) raises
            :class:`ValueError` saying what is wrong.
        timeout: seconds allowed for connecting and for each unary call. Calls on the Session
            stream wait for their reply without a per-call deadline (the stream fails when the
            connection does).
        credentials: a :class:`grpc.ChannelCredentials` for TLS (e.g.
            ``grpc.ssl_channel_credentials(root_pem)``); ``None`` for a plaintext channel (or the
            system's roots for an ``https://`` address).
        token: sent as ``authorization: Bearer <token>`` on every call, for a server started
            with ``--auth-token-file`` (``token_file=`` reads it from the file's first line).
        use_session: send calls over one ``Session`` stream (default) or as unary RPCs.
        wait_ready: connect in the constructor, raising :class:`UnavailableError` (naming the
            address and gRPC's reason) if the server cannot be reached.
        refused_timeout: with ``wait_ready``, seconds after which connections that keep failing
            (refused: nothing listening; a name that does not resolve; a TLS handshake refused)
            are given up, even if ``timeout`` is longer: a server that starts within them is
            found, a missing one reported at once. ``None`` retries them for the whole
            ``timeout`` (a server that is still starting). A connection attempt under way (no
            answer yet) is always waited for up to ``timeout``.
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
        refused_timeout: float | None = 2.0,
    ):
        token = resolve_token(token, token_file)
        self.address = address
        self.timeout = timeout
        self.use_session = use_session
        self._channel = open_channel(address, credentials, token, options)
        self._stub = pb_grpc.EnvStub(self._channel)
        self._session: _Session | None = None
        self._session_lock = threading.Lock()
        self._groups: dict[int, Group] = {}
        self._closed = False
        if wait_ready:
            try:
                wait_for_server(
                    self._channel,
                    address,
                    timeout,
                    refused_timeout,
                    # Its own subchannel: gRPC shares one per target between channels, and the
                    # shared one may be in its reconnect backoff, refusing without a new attempt.
                    lambda: open_channel(
                        address, credentials, token, [*options, ("grpc.use_local_subchannel_pool", 1)]
                    ),
                )
            except BaseException:
                self._channel.close()
                self._closed = True
                raise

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

    def create_group(self, num_lanes: int = 1, autoreset: bool = True, **scenario: Any) -> Group:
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

    def attach(self, group_id: int) -> Group:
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

    def __enter__(self) -> Client:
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
    action_dim = property(lambda self: self.spec.action_dim)
    action_names = property(lambda self: self.spec.action_names)
    num_uavs = property(lambda self: self.spec.num_uavs)
    altitude_control = property(lambda self: self.spec.altitude_control)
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
        spec = self.spec
        d, m, per = spec.action_dim, spec.num_uavs, spec.uav_action_dim
        if a.shape != (n, d):
            if n == 1 and a.shape == (d,):
                a = a.reshape(1, d)
            elif a.shape == (n, m, per):
                a = a.reshape(n, d)
            else:
                names = ", ".join(spec.action_names) or f"{d} values"
                per_uav = f", {m} UAVs x {per}" if m > 1 else ""
                raise ValueError(
                    f"actions must have shape ({n}, {d}) ([{names}] per stepped lane{per_uav}, {n} lane(s)), "
                    f"got shape {a.shape}"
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

        ``actions`` is ``(n, action_dim)`` for the n stepped lanes: ``[theta, v]`` in the paper's
        model, ``[theta_m, v_m(, h_m)]`` for each of the M UAVs in turn with a fleet
        (``spec.action_names``); ``(n, M, 2 or 3)`` is accepted too, and an ``(action_dim,)``
        vector when one lane is stepped. The server refuses an altitude outside ``[h_min, h_max]``
        (:class:`InvalidArgumentError`, the call changes nothing). The result's per-lane arrays
        follow the stepped lanes' order; ``EpisodeEnd.lane`` is always the group's lane index.
        """
        req, n = self._step_request(actions, want_info, lanes)
        return self._step_result(self._call("step", "Step", req), n, want_info)

    def step_async(self, actions: Any, want_info: bool = False, lanes: Iterable[int] | None = None) -> PendingStep:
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

    def __enter__(self) -> Group:
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.close()
        except EnvError:
            if exc[0] is None:
                raise

    def __repr__(self) -> str:
        fleet = f", M={self.num_uavs}" if self.num_uavs != 1 else ""
        alt = ", altitude_control" if self.altitude_control else ""
        return (
            f"uavdc.Group(id={self.id}, lanes={self.num_lanes}, K={self.num_nodes}{fleet}{alt}, obs_dim={self.obs_dim})"
        )

