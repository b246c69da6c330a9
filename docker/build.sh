#!/usr/bin/env bash
# Builds the uavdc env-server image (default tag uavdc/env-server:latest) from the source tree.
#
#   docker/build.sh              binaries built on the host with cargo (`cargo release-bins`, a no-op
#                                after test.sh or run.sh; env-server alone when the venv has no
#                                libtorch), then the runtime image. The host must be
#                                glibc-compatible with the base (Debian bookworm, glibc 2.36, or
#                                older); this is what CI uses.
#   docker/build.sh --in-docker  binaries compiled inside the Rust builder image
#                                (docker/builder.Dockerfile) from vendored crates, offline; works
#                                on any host with Docker. Slower (a full release build).
#
# Either way it first runs docker/base-image.sh, which makes the base image tags locally when
# they are missing (no registry needed). Other options:
#   --tag TAG      image tag (default uavdc/env-server:latest; env UAVDC_IMAGE)
#   --trainer      also build the trainer image (uavdc/trainer:latest; env UAVDC_TRAINER_IMAGE)
#                  from the host's release build and the libtorch libraries it links (host
#                  mode only: libtorch comes from the project venv, scripts/setup.sh)
#   --no-base      do not run docker/base-image.sh
# Environment: UAVDC_SRC (source tree to build, default this repository), CARGO (default cargo).
# Staging happens under target/docker/ (ignored by git).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/.." && pwd)
src=$(cd "${UAVDC_SRC:-$repo}" && pwd)
tag=${UAVDC_IMAGE:-uavdc/env-server:latest}
trainer_tag=${UAVDC_TRAINER_IMAGE:-uavdc/trainer:latest}
cargo=${CARGO:-cargo}
mode=host base=1 trainer=0

while [[ $# -gt 0 ]]; do
  case $1 in
    --in-docker) mode=docker ;;
    --tag) tag=$2; shift ;;
    --trainer) trainer=1 ;;
    --no-base) base=0 ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "build: unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done

log() { echo "build: $*" >&2; }
t0=$SECONDS
if [[ $trainer == 1 && $mode != host ]]; then
  echo "build: --trainer builds from the host's release build only (not with --in-docker)" >&2
  exit 2
fi

if [[ $base == 1 ]]; then
  if [[ $mode == docker ]]; then "$here/base-image.sh" --builder; else "$here/base-image.sh"; fi
fi

stage=$src/target/docker
ctx=$stage/context
rm -rf "$ctx"
mkdir -p "$ctx/bin"

# Copies binary $1 to $2 without debug info (keeps symbol names for backtraces).
put() {
  if command -v objcopy >/dev/null 2>&1; then
    objcopy --strip-debug "$1" "$2"
  else
    cp "$1" "$2"
  fi
  chmod 0755 "$2"
}

# Builds image $2 from Dockerfile $1 and staged context $3, labelled with the version binary $4
# reports; logs the time since $5 and the size.
image() {
  local version
  version=$("$4" --version 2>/dev/null | awk '{print $2}' || true)
  log "docker build ($(basename "$1" .Dockerfile)) -> $2${version:+ ($version)}"
  docker build -q -f "$1" --build-arg "UAVDC_VERSION=${version:-0.0.0}" -t "$2" "$3" >/dev/null
  log "$2 built in $((SECONDS - $5)) s; $(docker image inspect -f '{{.Size}}' "$2" |
    awk '{printf "%.1f MB", $1 / 1e6}')"
}

if [[ $mode == host ]]; then
  # With libtorch at hand (the venv scripts/setup.sh makes), the release build run.sh and test.sh
  # make too, so it reuses theirs (why one invocation: the alias's comment, .cargo/config.toml).
  if [[ $trainer == 1 || -d $src/.venv/libtorch ]]; then
    log "cargo release-bins (host) in $src"
    (cd "$src" && "$cargo" release-bins)
  else
    log "cargo build (host, env-server only: no libtorch in $src/.venv) in $src"
    (cd "$src" && "$cargo" build --release --locked -p uavdc-server --bin env-server)
  fi
  "$cargo" build --release --locked --manifest-path "$here/health-probe/Cargo.toml" \
    --target-dir "$src/target/docker-health-probe"
  put "$src/target/release/env-server" "$ctx/bin/env-server"
  put "$src/target/docker-health-probe/release/health-probe" "$ctx/bin/health-probe"
else
  bctx=$stage/builder-context
  log "staging sources and vendored crates in $bctx"
  rm -rf "$bctx/src"
  mkdir -p "$bctx/src"
  tar -C "$src" -c --exclude=./target --exclude=./.venv --exclude=./.git --exclude=./runs \
    --exclude=./results --exclude=./client-py --exclude='*/target' --exclude='./docker/tests' \
    --exclude='__pycache__' . | tar -C "$bctx/src" -x
  # The probe is built from this checkout's docker/ even when UAVDC_SRC points elsewhere.
  rm -rf "$bctx/src/docker/health-probe"
  mkdir -p "$bctx/src/docker"
  tar -C "$here" -c --exclude=./health-probe/target ./health-probe | tar -C "$bctx/src/docker" -x
  # Re-vendor only when a lock file changed (the vendor/ layer is then cached by Docker too).
  sum=$(cat "$bctx/src/Cargo.lock" "$bctx/src/docker/health-probe/Cargo.lock" | sha256sum | cut -c1-64)
  if [[ ! -f $bctx/vendor.sum || $(cat "$bctx/vendor.sum") != "$sum" ]]; then
    rm -rf "$bctx/vendor"
    (cd "$bctx/src" && "$cargo" vendor -q --locked --versioned-dirs \
      --sync docker/health-probe/Cargo.toml "$bctx/vendor" >/dev/null)
    echo "$sum" >"$bctx/vendor.sum"
  fi
  builder_tag=uavdc/env-server-builder:latest
  log "docker build (builder) -> $builder_tag"
  docker build -q -f "$here/builder.Dockerfile" -t "$builder_tag" "$bctx" >/dev/null
  cid=$(docker create "$builder_tag")
  trap 'docker rm -f "$cid" >/dev/null 2>&1 || true' EXIT
  docker cp "$cid:/out/env-server" "$ctx/bin/env-server"
  docker cp "$cid:/out/health-probe" "$ctx/bin/health-probe"
  docker rm -f "$cid" >/dev/null
  trap - EXIT
  chmod 0755 "$ctx/bin/"*
fi

image "$here/env-server.Dockerfile" "$tag" "$ctx" "$ctx/bin/env-server" "$t0"

if [[ $trainer == 1 ]]; then
  t1=$SECONDS
  tctx=$stage/trainer-context
  rm -rf "$tctx"
  mkdir -p "$tctx/bin" "$tctx/lib" "$tctx/configs"
  bin=$src/target/release/trainer # built above by cargo release-bins
  put "$bin" "$tctx/bin/trainer"
  # The libraries the loader resolves for it outside the system's own directories: libtorch's
  # (from the project venv) and the CUDA runtime stubs libtorch_cpu links.
  libs=$(ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// {print $3}' | grep -Ev '^/(usr/)?lib(64)?/' || true)
  if ! grep -q libtorch_cpu <<<"$libs"; then
    echo "build: ldd finds no libtorch_cpu for $bin (is the venv there? scripts/setup.sh)" >&2
    exit 1
  fi
  for lib in $libs; do cp -L "$lib" "$tctx/lib/"; done
  cp "$src"/configs/*.toml "$tctx/configs/"
  image "$here/trainer.Dockerfile" "$trainer_tag" "$tctx" "$tctx/bin/trainer" "$t1"
fi
