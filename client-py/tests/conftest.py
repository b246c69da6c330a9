"""Fixtures: a real env-server binary, started once per test session.

The binary is $UAVDC_ENV_SERVER, else ../target/release/env-server, else
../target/debug/env-server (relative to client-py/).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from uavdc.server import LocalServer

CLIENT_PY = Path(__file__).resolve().parent.parent


def server_binary() -> Path:
    explicit = os.environ.get("UAVDC_ENV_SERVER")
    if explicit:
        p = Path(explicit)
        if not (p.is_file() and os.access(p, os.X_OK)):
            pytest.fail(f"UAVDC_ENV_SERVER={explicit!r} is not an executable file", pytrace=False)
        return p
    tried = [CLIENT_PY.parent / "target" / profile / "env-server" for profile in ("release", "debug")]
    for p in tried:
        if p.is_file() and os.access(p, os.X_OK):
            return p
    pytest.fail(
        "no env-server binary: build it with `cargo build --release -p uavdc-server --bin env-server` "
        f"or set UAVDC_ENV_SERVER (looked at {', '.join(map(str, tried))})",
        pytrace=False,
    )


@pytest.fixture(scope="session")
def env_server_binary() -> Path:
    return server_binary()


@pytest.fixture(scope="session")
def server(env_server_binary):
    srv = LocalServer(env_server_binary).start()
    yield srv
    code = srv.stop()
    log = srv.log()
    srv.cleanup()
    # SIGTERM is a graceful shutdown: exit status 0.
    assert code == 0, f"env-server exited with {code} after SIGTERM; log:\n{log}"


@pytest.fixture(scope="session")
def address(server) -> str:
    return server.address


@pytest.fixture
def client(address):
    import uavdc

    with uavdc.Client(address) as c:
        yield c


@pytest.fixture
def start_server(env_server_binary):
    """Starts extra servers with custom flags; all are stopped at the end of the test."""
    started = []

    def start(*args: str) -> LocalServer:
        srv = LocalServer(env_server_binary, args=args).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.stop()
        srv.cleanup()
