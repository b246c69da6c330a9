#!/usr/bin/env bash
# The whole test suite, from a fresh machine: installs what it needs (scripts/setup.sh --python:
# the whole of PyTorch, which Stable-Baselines3 imports, and the Python client), then lints, Rust
# tests (unit, property, determinism, end-to-end over real gRPC) and the Python client's tests
# against a real env-server binary.
set -euo pipefail
cd "$(dirname "$0")"
# Each step prints how long the one before it took, and the total at the end (so a slow CI run
# says where its time went).
step_name="set-up (scripts/setup.sh --python)"
step_start=$SECONDS
step() {
  echo "   (${step_name}: $((SECONDS - step_start)) s)"
  step_name=$1
  step_start=$SECONDS
  echo "== $1"
}
trap 'rc=$?; echo "   (${step_name}: $((SECONDS - step_start)) s)"; echo "== test.sh: $([ $rc = 0 ] && echo passed || echo "failed (exit $rc)") in ${SECONDS} s"' EXIT
scripts/setup.sh --python

step "cargo fmt --check"
cargo fmt --all -- --check
# Every cargo step builds in the release profile, with one set of features (why: the alias's
# comment in .cargo/config.toml).
step "cargo clippy (release profile)"
cargo clippy --locked --release --workspace --all-targets -- -D warnings
step "cargo release-bins (env-server, trainer and env-demo in one release build; .cargo/config.toml)"
# pytest runs this env-server, the Docker step packages it and the trainer (its cargo release-bins
# is then a no-op), and the container tests fly env-demo.
cargo release-bins
step "the Rust client depends on neither the server crate nor libtorch"
if cargo tree --locked -p uavdc-client -e normal --prefix none | grep -E '^(uavdc-server|uavdc-sim|tch|torch-sys) '; then
  echo "uavdc-client (without its embedded feature) must not depend on the crates above" >&2
  exit 1
fi
step "the planners depend on neither the server crate nor libtorch"
if cargo tree --locked -p uavdc-planners -e normal --prefix none | grep -E '^(uavdc-server|tch|torch-sys) '; then
  echo "uavdc-planners must not depend on the crates above" >&2
  exit 1
fi
step "the server library brings no allocator to its dependants, and the trainer does not depend on it directly"
if cargo tree --locked -p uavdc-client --features embedded -e normal --prefix none | grep -E '^tikv-jemalloc'; then
  echo "uavdc-client with the embedded server must not compile jemalloc (the env-server binary's allocator)" >&2
  exit 1
fi
if cargo tree --locked -p uavdc-trainer -e normal --depth 1 --prefix none | grep -E '^uavdc-server '; then
  echo "uavdc-trainer must not depend on uavdc-server directly (only through uavdc-client's embedded feature)" >&2
  exit 1
fi
step "cargo test (release profile)"
cargo test --locked --release --workspace
step "ruff check (client-py, docker/tests, scripts, trainer/bench)"
(cd client-py && ../.venv/bin/ruff check . ../docker/tests ../scripts ../trainer/bench)
step "pytest client-py"
(cd client-py && UAVDC_ENV_SERVER="$PWD/../target/release/env-server" ../.venv/bin/python -m pytest -q --durations=10)
step "docker: images, containers, compose and Kubernetes manifests"
docker/build.sh --trainer
.venv/bin/python -m pip install --quiet -r docker/tests/requirements.txt
UAVDC_IMAGE_PREBUILT=1 .venv/bin/python -m pytest -q --durations=10 docker/tests
