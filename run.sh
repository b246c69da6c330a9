#!/usr/bin/env bash
# The main job on the embedded default: builds everything it needs, starts an env-server for you
# and runs a scripted session on SPEC's default scenario, printing episode metrics.
# Extra arguments go to env-demo (see `./run.sh --help`).
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup.sh
cargo build --release --locked -p uavdc-server --bins
exec target/release/env-demo "$@"
