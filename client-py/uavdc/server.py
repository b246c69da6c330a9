"""Starting a local ``env-server`` binary (tests, benchmarks, notebooks).

>>> with LocalServer() as srv:           # doctest: +SKIP
...     client = uavdc.Client(srv.address)
"""

from __future__ import annotations

import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["find_server_binary", "LocalServer", "ServerBinaryNotFound"]

_LISTENING = re.compile(r"^env-server listening on (\S+):(\d+)\s*$")


class ServerBinaryNotFound(FileNotFoundError):
    """No ``env-server`` binary where we looked."""


def _source_checkout() -> Path | None:
    """The repository root when this package sits in a source checkout (``client-py/uavdc`` in a
    repository with a ``Cargo.toml``: an editable install or ``PYTHONPATH``); ``None`` when it is
    installed (``site-packages/uavdc``), where no ``target/`` folder belongs to it."""
    client_py = Path(__file__).resolve().parent.parent
    root = client_py.parent
    if (client_py / "pyproject.toml").is_file() and (root / "Cargo.toml").is_file():
        return root
    return None


def _candidates() -> list[Path]:
    root = _source_checkout()
    if root is None:
        return []
    return [root / "target" / "release" / "env-server", root / "target" / "debug" / "env-server"]


def _executable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def find_server_binary(explicit: str | os.PathLike | None = None) -> Path:
    """The ``env-server`` to run: ``explicit``, else ``$UAVDC_ENV_SERVER``, else (in a source
    checkout of the repository only) its ``target/release/env-server`` then
    ``target/debug/env-server``, else ``env-server`` on ``PATH``. :class:`ServerBinaryNotFound`
    lists where it looked."""
    source = "argument" if explicit is not None else "UAVDC_ENV_SERVER"
    if explicit is None:
        explicit = os.environ.get("UAVDC_ENV_SERVER") or None
    if explicit is not None:
        p = Path(explicit)
        if not _executable(p):
            why = "does not exist" if not p.exists() else "is not an executable file"
            raise ServerBinaryNotFound(f"env-server binary {str(p)!r} (from the {source}) {why}")
        return p
    tried = _candidates()
    for p in tried:
        if _executable(p):
            return p
    on_path = shutil.which("env-server")
    if on_path:
        return Path(on_path)
    looked = ["no binary argument", "$UAVDC_ENV_SERVER (unset)", *map(str, tried), "env-server on PATH (none)"]
    build = (
        f"build it with `cargo build --release -p uavdc-server --bin env-server` in {_source_checkout()}"
        if tried
        else "build it in a checkout of the repository (`cargo build --release -p uavdc-server --bin env-server`)"
    )
    raise ServerBinaryNotFound(
        f"no env-server binary found; looked at: {', '.join(looked)}. Pass LocalServer(binary=PATH), set "
        f"UAVDC_ENV_SERVER=PATH or put env-server on PATH; {build}"
    )


class LocalServer:
    """An ``env-server`` child process listening on ``host:0`` (a free port).

    ``address`` is ``host:port`` once started. Logs (stderr) go to a temporary file, readable with
    :meth:`log`. :meth:`stop` sends SIGTERM (graceful) and waits.
    """

    def __init__(
        self,
        binary: str | os.PathLike | None = None,
        args: Sequence[str] = (),
        host: str = "127.0.0.1",
        startup_timeout: float = 30.0,
    ):
        self.binary = find_server_binary(binary)
        self.args = list(args)
        self.host = host
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen | None = None
        self.address: str | None = None
        self.port: int | None = None
        self._log = None

    def start(self) -> LocalServer:
        self._log = tempfile.NamedTemporaryFile(prefix="env-server-", suffix=".log", delete=False)
        self.proc = subprocess.Popen(
            [str(self.binary), "--addr", f"{self.host}:0", *self.args],
            stdout=subprocess.PIPE,
            stderr=self._log,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        deadline = time.monotonic() + self.startup_timeout
        assert self.proc.stdout is not None
        line = ""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self.stop()
                raise RuntimeError(
                    f"{self.binary} printed no 'listening' line within {self.startup_timeout} s; log:\n{self.log()}"
                )
            ready, _, _ = select.select([self.proc.stdout], [], [], min(left, 0.5))
            if ready:
                line = self.proc.stdout.readline()
                if line:
                    break
            if self.proc.poll() is not None:
                code = self.proc.returncode
                raise RuntimeError(f"{self.binary} exited with status {code} before listening; log:\n{self.log()}")
        m = _LISTENING.match(line)
        if not m:
            self.stop()
            raise RuntimeError(f"unexpected first stdout line of {self.binary}: {line!r}")
        self.port = int(m.group(2))
        self.address = f"{m.group(1)}:{self.port}"
        return self

    def log(self) -> str:
        """What the server wrote to stderr so far."""
        if self._log is None:
            return ""
        try:
            return Path(self._log.name).read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM, wait up to ``timeout`` s (then SIGKILL); returns the exit status."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        if self._log is not None:
            self._log.close()
        return self.proc.returncode

    def cleanup(self) -> None:
        """Removes the log file."""
        if self._log is not None:
            try:
                os.unlink(self._log.name)
            except OSError:
                pass

    def __enter__(self) -> LocalServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        self.cleanup()
