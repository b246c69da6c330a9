#!/usr/bin/env bash
# Installs what the project needs on a fresh machine (idempotent): checks the Rust toolchain and
# creates the project venv (.venv) with PyTorch 2.15.0 (libtorch for the trainer, which tch 0.27
# expects; .cargo/config.toml points the build at it) and, with --python, the Python client and
# its test dependencies.
# Usage: scripts/setup.sh [--python]
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install Rust (rustup) first" >&2
  exit 1
fi

PY=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
if [[ "$(.venv/bin/python -c 'import torch; print(torch.__version__.split("+")[0])' 2>/dev/null)" != "2.15.0" ]]; then
  echo "setup: installing torch==2.15.0 into .venv (libtorch for the trainer; ~5 GB, about a minute)"
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet torch==2.15.0
fi
# A fixed path to libtorch for .cargo/config.toml, whatever the venv's Python version.
ln -sfn "$(.venv/bin/python -c 'import os, torch; print(os.path.dirname(torch.__file__))')" .venv/libtorch

if [[ "${1:-}" == "--python" ]]; then
  # Re-install only when the client's metadata changed since the last install.
  stamp=.venv/.uavdc-client-stamp
  want=$(sha256sum client-py/pyproject.toml | cut -d' ' -f1)
  if [[ ! -f $stamp || "$(cat "$stamp")" != "$want" ]]; then
    echo "setup: installing client-py with its test extras into .venv"
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e "./client-py[test]"
    echo "$want" > "$stamp"
  fi
fi
