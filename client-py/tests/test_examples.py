"""The benchmark script (quick mode) and the example notebook run against a real server."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

CLIENT_PY = Path(__file__).resolve().parent.parent


def test_benchmark_quick(env_server_binary):
    r = subprocess.run(
        [sys.executable, str(CLIENT_PY / "benchmarks" / "bench_client.py"), "--quick",
         "--server", str(env_server_binary), "--lanes", "16"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    for row in ("raw Ping (Session stream)", "raw unary Step, 1 lane", "Group.step, 1 lane (Session)",
                "UavdcEnv.step", "raw unary Step, 16 lanes", "UavdcVectorEnv.step, 16 lanes",
                "2 x UavdcVectorEnv.step, 16 lanes", "2 x step_async/step_wait, 16 lanes"):
        assert row in r.stdout, r.stdout


def test_benchmark_against_address(address):
    r = subprocess.run(
        [sys.executable, str(CLIENT_PY / "benchmarks" / "bench_client.py"), "--quick",
         "--addr", address, "--lanes", "4", "--num-nodes", "5"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"server {address}" in r.stdout


def test_notebook_executes(address, monkeypatch, tmp_path):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("UAVDC_ADDR", address)  # the kernel inherits the environment
    monkeypatch.setenv("UAVDC_MODEL", str(CLIENT_PY.parent / "models" / "quickstart"))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")  # figures as PNG outputs
    nb = nbformat.read(CLIENT_PY / "examples" / "remote_evaluation.ipynb", as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "greedy" in text and "random" in text and "mean completion time" in text
    assert "td3 (shipped)" in text and "completed 25/25" in text
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert images, "the trajectory plot was not rendered"
