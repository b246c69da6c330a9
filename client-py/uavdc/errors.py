"""Server errors as Python exceptions.

Every refusal of the server (a unary call's gRPC status, or an in-band ``SessionResponse.error`` on
the stream) becomes an :class:`EnvError` whose ``code`` is the :class:`grpc.StatusCode` and whose
``message`` is the server's own text (it names the offending field). The subclass tells the kind:
``InvalidArgumentError``, ``NotFoundError``, ``FailedPreconditionError``,
``ResourceExhaustedError``, ``UnavailableError`` (server gone or shutting down), and
``DeadlineExceededError`` (the client's timeout ran out).
"""

from __future__ import annotations

import grpc

__all__ = [
    "EnvError",
    "InvalidArgumentError",
    "NotFoundError",
    "FailedPreconditionError",
    "ResourceExhaustedError",
    "UnavailableError",
    "DeadlineExceededError",
    "status_code_from_int",
]

_BY_NUMBER = {sc.value[0]: sc for sc in grpc.StatusCode}


def status_code_from_int(code: int) -> grpc.StatusCode:
    """The :class:`grpc.StatusCode` of a numeric gRPC status (``UNKNOWN`` for an unknown number)."""
    return _BY_NUMBER.get(int(code), grpc.StatusCode.UNKNOWN)


class EnvError(Exception):
    """A request the server refused (or could not be reached for).

    Attributes:
        code: the :class:`grpc.StatusCode`.
        message: the server's message (for ``INVALID_ARGUMENT`` it starts with the field name,
            e.g. ``"scenario.num_nodes: ..."``).
        call: the call that failed (``"CreateGroup"``, ``"Step"``, ...), when known.
    """

    code: grpc.StatusCode = grpc.StatusCode.UNKNOWN

    def __new__(cls, code: grpc.StatusCode, message: str, call: str | None = None):
        # EnvError(code, message) picks the subclass that matches the code.
        if cls is EnvError:
            cls = _SUBCLASS.get(code, EnvError)
        return super().__new__(cls)

    def __init__(self, code: grpc.StatusCode, message: str, call: str | None = None):
        self.code = code
        self.message = message
        self.call = call
        where = f"{call}: " if call else ""
        self._text = f"{where}{code.name}: {message}"
        super().__init__(self._text)
        self.args = (self._text,)  # OSError-based subclasses set args in __new__, not __init__

    def __str__(self) -> str:
        return self._text

    def __reduce__(self):
        return (EnvError, (self.code, self.message, self.call))

    @classmethod
    def from_rpc_error(cls, err: grpc.RpcError, call: str | None = None) -> EnvError:
        """Converts a :class:`grpc.RpcError` raised by a call or a stream."""
        code = err.code() if hasattr(err, "code") else grpc.StatusCode.UNKNOWN
        details = err.details() if hasattr(err, "details") else str(err)
        return EnvError(code or grpc.StatusCode.UNKNOWN, details or "", call)


class InvalidArgumentError(EnvError, ValueError):
    """``INVALID_ARGUMENT``: a malformed request; the message names the field."""


class NotFoundError(EnvError, LookupError):
    """``NOT_FOUND``: the group does not exist (never created, closed, or reclaimed when idle)."""


class FailedPreconditionError(EnvError):
    """``FAILED_PRECONDITION``: e.g. stepping a lane that was never reset or already finished."""


class ResourceExhaustedError(EnvError):
    """``RESOURCE_EXHAUSTED``: a server limit (the message names the flag that sets it)."""


class UnavailableError(EnvError, ConnectionError):
    """``UNAVAILABLE``: the server cannot be reached or is shutting down."""


class DeadlineExceededError(EnvError, TimeoutError):
    """``DEADLINE_EXCEEDED``: the call took longer than the client's timeout."""


class UnauthenticatedError(EnvError, PermissionError):
    """``UNAUTHENTICATED``: the server wants a token (``Client(token=...)``) and got none or a wrong one."""


_SUBCLASS = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgumentError,
    grpc.StatusCode.NOT_FOUND: NotFoundError,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPreconditionError,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhaustedError,
    grpc.StatusCode.UNAVAILABLE: UnavailableError,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceededError,
    grpc.StatusCode.UNAUTHENTICATED: UnauthenticatedError,
}
