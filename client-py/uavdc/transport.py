"""The transport under :class:`uavdc.Client`: the gRPC channel (TLS credentials, message size
limits, the bearer token interceptor) and the ``Session`` bidi stream."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import grpc

from ._proto.uavdc.v1 import env_pb2 as pb
from ._proto.uavdc.v1 import env_pb2_grpc as pb_grpc
from .errors import EnvError, UnavailableError, status_code_from_int

__all__ = ["DEFAULT_MAX_MESSAGE_BYTES", "resolve_token", "parse_address", "open_channel", "wait_for_server"]

#: The message size limit of the channel, both directions (the server's default --max-message-bytes).
DEFAULT_MAX_MESSAGE_BYTES = 64 << 20

#: gRPC's own target schemes, passed to gRPC untouched (``dns:///NAME:PORT``, ``unix:/path``, ...).
_GRPC_SCHEMES = ("dns", "unix", "unix-abstract", "ipv4", "ipv6", "vsock", "xds", "google-c2p")

_ACCEPTED = "HOST:PORT, http://HOST:PORT (plaintext), https://HOST:PORT (TLS) or a gRPC target such as dns:///NAME:PORT"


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


def resolve_token(token: str | None, token_file: str | None) -> str | None:
    """The bearer token of ``token=`` or ``token_file=`` (its first token), checked to fit a header."""
    if token is not None and token_file is not None:
        raise ValueError("give token or token_file, not both")
    if token_file is not None:
        token = _first_token(token_file)
    if token is not None and (not token or any(not 0x21 <= ord(c) <= 0x7E for c in token)):
        raise ValueError("token: printable ASCII without spaces only (it travels in a header)")
    return token


def _check_host_port(address: str, hostport: str) -> None:
    """Refuses a ``HOST:PORT`` (``[IPv6]:PORT``) without a host or a port, or with a port that is
    not a number in 1..65535."""
    if hostport.startswith("["):
        host, close, tail = hostport.partition("]")
        if not close or (tail and not tail.startswith(":")):
            raise ValueError(f"address {address!r}: an IPv6 host is written [ADDRESS]:PORT; expected {_ACCEPTED}")
        host, sep, port = host[1:], tail[:1], tail[1:]
    else:
        host, sep, port = hostport.rpartition(":")
    if not sep or not port:
        raise ValueError(f"address {address!r}: no port; expected {_ACCEPTED}")
    if not host:
        raise ValueError(f"address {address!r}: no host; expected {_ACCEPTED}")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address {address!r}: the port {port!r} is not a number in 1..65535; expected {_ACCEPTED}")


def parse_address(
    address: str, credentials: grpc.ChannelCredentials | None
) -> tuple[str, grpc.ChannelCredentials | None]:
    """The gRPC target and the channel credentials (``None``: plaintext) of an address.

    ``HOST:PORT`` is plaintext, or TLS with ``credentials``; ``http://HOST:PORT`` plaintext (with
    ``credentials`` a :class:`ValueError`: the two disagree); ``https://HOST:PORT`` TLS with
    ``credentials``, or with the system's root certificates when none are given (as the trainer's
    ``--env https://…`` without ``--ca``); a gRPC target of gRPC's own schemes (``dns:``,
    ``unix:``, ``ipv4:``, …) goes to gRPC untouched. Anything else raises :class:`ValueError`
    saying what is wrong with it.
    """
    if not isinstance(address, str):
        raise TypeError(f"address must be a str ({_ACCEPTED}), got {type(address).__name__}")
    address = address.strip()
    if not address:
        raise ValueError(f"address is empty; expected {_ACCEPTED}")
    scheme, sep, rest = address.partition("://")
    if sep and scheme.lower() in ("http", "https"):
        tls = scheme.lower() == "https"
        hostport, slash, path = rest.partition("/")
        if path or "?" in hostport or "#" in hostport:
            raise ValueError(f"address {address!r}: a gRPC server address has no path or query; expected {_ACCEPTED}")
        if "@" in hostport:
            raise ValueError(f"address {address!r}: user information in the URL is not supported; use token=")
        _check_host_port(address, hostport)
        if not tls and credentials is not None:
            raise ValueError(
                f"address {address!r}: http:// is plaintext but TLS credentials were given; "
                "use https://HOST:PORT (or HOST:PORT) with credentials"
            )
        if tls and credentials is None:
            credentials = grpc.ssl_channel_credentials()
        return hostport, credentials
    head = address.split(":", 1)[0].lower()
    if head in _GRPC_SCHEMES and ":" in address:
        return address, credentials
    if sep:
        raise ValueError(f"address {address!r}: unknown scheme {scheme + '://'!r}; expected {_ACCEPTED}")
    if "/" in address:
        raise ValueError(f"address {address!r}: a HOST:PORT address has no path; expected {_ACCEPTED}")
    _check_host_port(address, address)
    return address, credentials


def open_channel(
    address: str,
    credentials: grpc.ChannelCredentials | None,
    token: str | None,
    options: Sequence[tuple[str, Any]] = (),
) -> grpc.Channel:
    """A channel to ``address`` (:func:`parse_address`): plaintext without ``credentials``, TLS
    with them or for ``https://``; message size limits of :data:`DEFAULT_MAX_MESSAGE_BYTES` unless
    ``options`` say otherwise; every call sends ``authorization: Bearer <token>`` when ``token``
    is given. A failed connection attempt is retried after 0.2 s, then ×1.6 each time (gRPC's
    default first wait is 1 s), so that a server that starts a moment later is found quickly."""
    address, credentials = parse_address(address, credentials)
    opts = [
        ("grpc.max_receive_message_length", DEFAULT_MAX_MESSAGE_BYTES),
        ("grpc.max_send_message_length", DEFAULT_MAX_MESSAGE_BYTES),
        ("grpc.initial_reconnect_backoff_ms", 200),
        *options,
    ]
    if credentials is None:
        channel = grpc.insecure_channel(address, options=opts)
    else:
        channel = grpc.secure_channel(address, credentials, options=opts)
    if token is not None:
        channel = grpc.intercept_channel(channel, _BearerToken(token))
    return channel


def _connect_error(fresh_channel: Callable[[], grpc.Channel], timeout: float) -> str | None:
    """Why a connection cannot be made, in gRPC's words, from one fresh attempt (a new channel:
    the waiting one may be in its reconnect backoff); ``None`` if the server answers now."""
    channel = fresh_channel()
    try:
        probe = channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=None, response_deserializer=None)
        probe(b"", timeout=max(timeout, 0.1), wait_for_ready=False)
    except grpc.RpcError as e:
        if e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
            return e.details() or e.code().name
    finally:
        channel.close()
    return None  # the server answered (any other status comes from it)


def wait_for_server(
    channel: grpc.Channel,
    address: str,
    timeout: float | None,
    refused_timeout: float | None,
    fresh_channel: Callable[[], grpc.Channel],
) -> None:
    """Waits until ``channel`` connects; raises :class:`UnavailableError` naming ``address``.

    A connection that is refused (or whose name does not resolve, or whose TLS handshake fails:
    gRPC's ``TRANSIENT_FAILURE``) is retried for ``refused_timeout`` seconds and then, after one
    last attempt on a ``fresh_channel()``, given up with gRPC's reason; a connection attempt that
    is still under way (``CONNECTING``), or one refused with ``refused_timeout=None``, is waited
    for up to ``timeout`` (``None``: forever).
    """
    failed = grpc.ChannelConnectivity.TRANSIENT_FAILURE
    start = time.monotonic()
    ready = threading.Event()
    state = [grpc.ChannelConnectivity.IDLE]

    def watch(s: grpc.ChannelConnectivity) -> None:
        state[0] = s
        if s is grpc.ChannelConnectivity.READY:
            ready.set()

    channel.subscribe(watch, try_to_connect=True)
    try:
        while True:
            elapsed = time.monotonic() - start
            timed_out = timeout is not None and elapsed >= timeout
            if timed_out or (refused_timeout is not None and elapsed >= refused_timeout and state[0] is failed):
                if ready.is_set():
                    return
                if state[0] is failed:
                    left = 2.0 if timeout is None else min(2.0, max(timeout - elapsed, 0.5))
                    why = _connect_error(fresh_channel, left)
                    if why is None:
                        if not timed_out:
                            refused_timeout = None  # it is up now: wait for this channel to reconnect
                            continue
                        why = "the server came up just now, after the timeout"
                else:
                    why = f"the connection attempt was still {state[0].name}"
                if timed_out:
                    msg = f"cannot reach a uavdc env-server at {address} within {timeout} s: {why}"
                else:
                    msg = (
                        f"cannot reach a uavdc env-server at {address}: {why} (gave up after {elapsed:.1f} s of "
                        "failed attempts: is an env-server running there, e.g. `env-server --addr HOST:PORT` or "
                        "uavdc.LocalServer? Client(refused_timeout=None) waits the whole timeout for a server that "
                        "is still starting)"
                    )
                raise UnavailableError(grpc.StatusCode.UNAVAILABLE, msg, "connect")
            left = None if timeout is None else timeout - elapsed
            if ready.wait(0.05 if left is None else min(0.05, left)):
                return
    finally:
        channel.unsubscribe(watch)
