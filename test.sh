#!/usr/bin/env bash
# The whole test suite, from a fresh machine: installs what it needs, then lints, Rust tests
# (unit, property, determinism, end-to-end over real gRPC) and the Python client's tests against a
# real env-server binary.
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup.sh --python

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --locked --workspace --all-targets -- -D warnings
echo "== cargo build -p uavdc-server (no libtorch needed)"
cargo build --locked --release -p uavdc-server --bins
echo "== cargo test"
cargo test --locked --workspace
echo "== ruff check (client-py, docker/tests, scripts)"
(cd client-py && ../.venv/bin/ruff check . ../docker/tests ../scripts)
echo "== pytest client-py"
(cd client-py && UAVDC_ENV_SERVER="$PWD/../target/release/env-server" ../.venv/bin/python -m pytest -q)
echo "== docker: images, containers, compose and Kubernetes manifests"
docker/build.sh --trainer
.venv/bin/python -m pip install --quiet -r docker/tests/requirements.txt
UAVDC_IMAGE_PREBUILT=1 .venv/bin/python -m pytest -q docker/tests
