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


def _binary(name: str, variable: str, build: str, beside: str | None = None) -> Path:
    """The executable ``name``: ``$variable``, else ``name`` beside ``$beside`` (when given and
    set), else ../target/release/NAME, else ../target/debug/NAME (relative to client-py/)."""
    explicit = os.environ.get(variable)
    if explicit:
        p = Path(explicit)
        if not (p.is_file() and os.access(p, os.X_OK)):
            pytest.fail(f"{variable}={explicit!r} is not an executable file", pytrace=False)
        return p
    if beside and os.environ.get(beside):
        tried = [Path(os.environ[beside]).parent / name]
    else:
        tried = [CLIENT_PY.parent / "target" / profile / name for profile in ("release", "debug")]
    for p in tried:
        if p.is_file() and os.access(p, os.X_OK):
            return p
    pytest.fail(
        f"no {name} binary: build it with {build} or set {variable} (looked at {', '.join(map(str, tried))})",
        pytrace=False,
    )


def server_binary() -> Path:
    return _binary("env-server", "UAVDC_ENV_SERVER", "`cargo build --release -p uavdc-server --bin env-server`")


def trainer_binary() -> Path:
    """The trainer: $UAVDC_TRAINER, else the trainer beside $UAVDC_ENV_SERVER, else
    ../target/release/trainer (relative to client-py/)."""
    return _binary("trainer", "UAVDC_TRAINER", "`cargo release-bins`", beside="UAVDC_ENV_SERVER")


def tls_files(tmp_path: Path):
    """A CA made here (trustme) and a certificate chain and key it signed for localhost and
    127.0.0.1, written into ``tmp_path``: ``(ca, chain, key)``."""
    trustme = pytest.importorskip("trustme")
    ca = trustme.CA()
    cert = ca.issue_cert("localhost", "127.0.0.1")
    tmp_path.mkdir(parents=True, exist_ok=True)
    chain, key = tmp_path / "chain.pem", tmp_path / "key.pem"
    chain.write_bytes(b"".join(blob.bytes() for blob in cert.cert_chain_pems))
    key.write_bytes(cert.private_key_pem.bytes())
    return ca, chain, key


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
