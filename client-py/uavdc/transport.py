"""The transport under :class:`uavdc.Client`: the gRPC channel (TLS credentials, message size
limits, the bearer token interceptor) and the ``Session`` bidi stream."""

from __future__ import annotations

import queue
import threading
from collections.abc import Sequence
from typing import Any

import grpc

from ._proto.uavdc.v1 import env_pb2 as pb
from ._proto.uavdc.v1 import env_pb2_grpc as pb_grpc
from .errors import EnvError, UnavailableError, status_code_from_int

__all__ = ["DEFAULT_MAX_MESSAGE_BYTES", "resolve_token", "open_channel"]

#: The message size limit of the channel, both directions (the server's default --max-message-bytes).
DEFAULT_MAX_MESSAGE_BYTES = 64 << 20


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


def open_channel(
    address: str,
    credentials: grpc.ChannelCredentials | None,
    token: str | None,
    options: Sequence[tuple[str, Any]] = (),
) -> grpc.Channel:
    """A channel to ``address``: plaintext without ``credentials``, TLS with them; message size
    limits of :data:`DEFAULT_MAX_MESSAGE_BYTES` unless ``options`` say otherwise; every call sends
    ``authorization: Bearer <token>`` when ``token`` is given."""
    opts = [
        ("grpc.max_receive_message_length", DEFAULT_MAX_MESSAGE_BYTES),
        ("grpc.max_send_message_length", DEFAULT_MAX_MESSAGE_BYTES),
        *options,
    ]
    if credentials is None:
        channel = grpc.insecure_channel(address, options=opts)
    else:
        channel = grpc.secure_channel(address, credentials, options=opts)
    if token is not None:
        channel = grpc.intercept_channel(channel, _BearerToken(token))
    return channel
