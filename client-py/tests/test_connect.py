"""Connecting: the address forms (HOST:PORT, http://, https:// as the trainer takes them), a fast and
clear failure when nothing listens, waiting for a server that comes up a moment later, and where
LocalServer looks for its binary (a source checkout's target/ only in a source checkout)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import pytest
from conftest import tls_files

import uavdc

CLIENT_PY = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_http_url_and_host_port_reach_the_same_server(address):
    port = address.rsplit(":", 1)[1]
    for addr in (address, f"http://{address}", f"http://{address}/", f"HTTP://localhost:{port}"):
        with uavdc.Client(addr, timeout=5) as c, c.create_group(num_lanes=1, num_nodes=4) as g:
            assert g.reset([1]).shape == (1, 11), addr
    env = uavdc.UavdcEnv(f"http://{address}", num_nodes=4, max_steps=3)
    env.close()


@pytest.mark.parametrize(
    ("addr", "why"),
    [
        ("http://127.0.0.1", "no port"),
        ("127.0.0.1", "no port"),
        ("http://:50051", "no host"),
        ("localhost:http", "port 'http' is not a number"),
        ("127.0.0.1:70000", "port '70000' is not a number in 1..65535"),
        ("http://127.0.0.1:50051/uavdc", "no path"),
        ("grpc://127.0.0.1:50051", "unknown scheme 'grpc://'"),
        ("tcp://127.0.0.1:50051", "unknown scheme"),
        ("[::1:50051", "IPv6"),
        ("", "empty"),
    ],
)
def test_malformed_addresses_say_what_is_wrong(addr, why):
    t = time.monotonic()
    with pytest.raises(ValueError, match=why) as e:
        uavdc.Client(addr)
    assert time.monotonic() - t < 1, "refused before connecting"
    assert "http://HOST:PORT" in str(e.value) or "empty" in why


def test_http_with_tls_credentials_is_refused():
    creds = grpc.ssl_channel_credentials()
    with pytest.raises(ValueError, match=r"http:// is plaintext but TLS credentials were given"):
        uavdc.Client("http://127.0.0.1:50051", credentials=creds)


def test_https_url_is_tls(env_server_binary, tmp_path):
    ca, chain, key = tls_files(tmp_path)
    srv = uavdc.LocalServer(env_server_binary, args=["--tls-cert", str(chain), "--tls-key", str(key)]).start()
    try:
        port = srv.address.rsplit(":", 1)[1]
        creds = grpc.ssl_channel_credentials(ca.cert_pem.bytes())
        for addr in (f"https://localhost:{port}", f"localhost:{port}"):
            with uavdc.Client(addr, credentials=creds, timeout=10) as c, c.create_group(num_nodes=4) as g:
                assert g.reset([2]).shape == (1, 11), addr
        # https:// without credentials trusts the system's roots, which do not hold this CA: the
        # handshake fails, reported as such, fast.
        t = time.monotonic()
        with pytest.raises(uavdc.UnavailableError, match=rf"cannot reach a uavdc env-server at https://localhost:{port}"):
            uavdc.Client(f"https://localhost:{port}", timeout=20)
        assert time.monotonic() - t < 5
        # A plaintext client on the TLS port does not get through either.
        with pytest.raises(uavdc.UnavailableError):
            uavdc.Client(f"http://localhost:{port}", timeout=3)
    finally:
        srv.stop()
        srv.cleanup()


def test_nothing_listening_fails_fast_naming_the_address():
    port = free_port()
    for addr in (f"127.0.0.1:{port}", f"http://127.0.0.1:{port}"):
        t = time.monotonic()
        with pytest.raises(uavdc.UnavailableError) as e:
            uavdc.Client(addr)  # the default timeout is 30 s
        took = time.monotonic() - t
        assert took < 3.5, f"{took:.1f} s to report a refused connection"
        msg = str(e.value)
        assert f"cannot reach a uavdc env-server at {addr}" in msg and "Connection refused" in msg, msg
        assert isinstance(e.value, ConnectionError)


def _start_later(binary: Path, port: int, delay: float, procs: list):
    def start():
        procs.append(subprocess.Popen([str(binary), "--addr", f"127.0.0.1:{port}"], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL))

    timer = threading.Timer(delay, start)
    timer.start()
    return timer


def _stop(procs: list) -> None:
    for p in procs:
        p.terminate()
        p.wait(10)


@pytest.mark.parametrize(("delay", "kwargs"), [(0.5, {}), (1.6, {}), (3.5, {"refused_timeout": None})])
def test_waits_for_a_server_that_starts_a_moment_later(env_server_binary, delay, kwargs):
    """Refused at first, listening ``delay`` s later: found within the default 2 s of refusals, and
    after them with ``refused_timeout=None``. With 1.6 s the waiting channel may be in its
    reconnect backoff at 2 s: the last attempt, on a fresh channel, must make a connection of its
    own (it shared the waiting channel's subchannel: the case failed in each of three runs here,
    with 1.6 s and 1.2 s, before it had one, and passed in four after)."""
    port = free_port()
    procs: list = []
    timer = _start_later(env_server_binary, port, delay, procs)
    try:
        t = time.monotonic()
        with uavdc.Client(f"127.0.0.1:{port}", timeout=20, **kwargs) as c:
            took = time.monotonic() - t
            with c.create_group(num_nodes=4) as g:
                assert g.reset([1]).shape == (1, 11)
        assert delay <= took < delay + 3, f"connected after {took:.1f} s, the server started after {delay} s"
    finally:
        timer.cancel()
        timer.join()
        _stop(procs)


def test_refused_timeout_bounds_the_wait_for_a_late_server(env_server_binary):
    port = free_port()
    procs: list = []
    timer = _start_later(env_server_binary, port, 4.0, procs)
    try:
        t = time.monotonic()
        with pytest.raises(uavdc.UnavailableError, match="refused_timeout=None"):
            uavdc.Client(f"127.0.0.1:{port}", timeout=20, refused_timeout=1.0)
        assert time.monotonic() - t < 3
    finally:
        timer.cancel()
        timer.join()
        _stop(procs)


def _find_binary_in(pkg_parent: Path, path_env: str) -> subprocess.CompletedProcess:
    """``uavdc.find_server_binary()`` in a fresh interpreter that imports a copy of the package
    from ``pkg_parent``, with ``PATH=path_env`` and no ``UAVDC_ENV_SERVER``."""
    shutil.copytree(CLIENT_PY / "uavdc", pkg_parent / "uavdc", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "UAVDC_ENV_SERVER"}
    env.update(PATH=path_env, PYTHONPATH=str(pkg_parent))
    code = (
        "import uavdc, uavdc.server as s\n"
        f"assert s.__file__.startswith({str(pkg_parent)!r}), s.__file__\n"
        "try:\n    print('FOUND', uavdc.find_server_binary())\n"
        "except uavdc.server.ServerBinaryNotFound as e:\n    print('NOTFOUND', e)\n"
    )
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60,
                          cwd=pkg_parent)


def test_installed_package_lists_only_places_that_make_sense(tmp_path, env_server_binary):
    site = tmp_path / "venv" / "lib" / "python3.11" / "site-packages"
    site.mkdir(parents=True)
    r = _find_binary_in(site, "/nonexistent")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith("NOTFOUND"), out
    assert "target" not in out and "python3.11" not in out, out
    assert "UAVDC_ENV_SERVER" in out and "PATH" in out and "LocalServer(binary=" in out, out
    # On PATH, it is found there.
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "env-server").symlink_to(env_server_binary)
    r = subprocess.run([sys.executable, "-c", "import uavdc; print(uavdc.LocalServer().binary)"],
                       env={**{k: v for k, v in os.environ.items() if k != "UAVDC_ENV_SERVER"},
                            "PATH": str(bindir), "PYTHONPATH": str(site)},
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == str(bindir / "env-server"), r.stdout + r.stderr


def test_source_checkout_looks_in_its_target(tmp_path, env_server_binary):
    repo = tmp_path / "repo"
    (repo / "client-py").mkdir(parents=True)
    (repo / "Cargo.toml").write_text("[workspace]\n")
    (repo / "client-py" / "pyproject.toml").write_text("[project]\nname = 'uavdc'\n")
    r = _find_binary_in(repo / "client-py", "/nonexistent")
    out = r.stdout
    assert out.startswith("NOTFOUND"), out + r.stderr
    release = repo / "target" / "release" / "env-server"
    assert str(release) in out and str(repo / "target" / "debug" / "env-server") in out, out
    release.parent.mkdir(parents=True)
    release.symlink_to(env_server_binary)
    (repo / "client-py" / "uavdc").rename(tmp_path / "first-copy")  # _find_binary_in copies it again
    r = _find_binary_in(repo / "client-py", "/nonexistent")
    assert r.stdout.strip() == f"FOUND {release}", r.stdout + r.stderr


def test_unreachable_server_is_unavailable_within_the_timeout():
    t = time.monotonic()
    with pytest.raises(uavdc.UnavailableError, match=r"cannot reach .* within 0.5 s"):
        uavdc.Client(f"127.0.0.1:{free_port()}", timeout=0.5)
    assert time.monotonic() - t < 2
