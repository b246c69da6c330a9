#!/usr/bin/env bash
# The whole test suite, from a fresh machine: installs what it needs (scripts/setup.sh --python:
# the whole of PyTorch, which Stable-Baselines3 imports, and the Python client), then lints, Rust
# tests (unit, property, determinism, end-to-end over real gRPC) and the Python client's tests
# against a real env-server binary.
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup.sh --python

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --locked --workspace --all-targets -- -D warnings
echo "== cargo build -p uavdc-server, and the client's env-demo (no libtorch needed)"
cargo build --locked --release -p uavdc-server --bins
cargo build --locked --release -p uavdc-client --features embedded --example env-demo
echo "== the Rust client depends on neither the server crate nor libtorch"
if cargo tree --locked -p uavdc-client -e normal --prefix none | grep -E '^(uavdc-server|uavdc-sim|tch|torch-sys) '; then
  echo "uavdc-client (without its embedded feature) must not depend on the crates above" >&2
  exit 1
fi
echo "== the planners depend on neither the server crate nor libtorch"
if cargo tree --locked -p uavdc-planners -e normal --prefix none | grep -E '^(uavdc-server|tch|torch-sys) '; then
  echo "uavdc-planners must not depend on the crates above" >&2
  exit 1
fi
echo "== cargo test"
cargo test --locked --workspace
echo "== ruff check (client-py, docker/tests, scripts, trainer/bench)"
(cd client-py && ../.venv/bin/ruff check . ../docker/tests ../scripts ../trainer/bench)
echo "== pytest client-py"
(cd client-py && UAVDC_ENV_SERVER="$PWD/../target/release/env-server" ../.venv/bin/python -m pytest -q)
echo "== docker: images, containers, compose and Kubernetes manifests"
docker/build.sh --trainer
.venv/bin/python -m pip install --quiet -r docker/tests/requirements.txt
UAVDC_IMAGE_PREBUILT=1 .venv/bin/python -m pytest -q docker/tests
