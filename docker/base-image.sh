#!/usr/bin/env bash
# Makes the base images the uavdc Dockerfiles build FROM, locally, when no image registry is
# reachable (idempotent: a tag that already exists is left alone, so where the real images were
# pulled from Docker Hub this does nothing).
#
#   debian:bookworm-slim        runtime base of docker/env-server.Dockerfile: a `debootstrap
#                               --variant=minbase bookworm` root file system, trimmed like the
#                               official slim image, `docker import`ed under that tag.
#   rust:1.95-slim-bookworm     (only with --builder) builder base of docker/builder.Dockerfile,
#                               used by `docker/build.sh --in-docker`: the same minbase plus gcc, make
#                               and libc6-dev, with the host's rustup toolchain (rustc, cargo,
#                               rust-std; no docs) under /usr/local/rust and cargo on PATH as in
#                               the official image (CARGO_HOME=/usr/local/cargo).
#
# Usage: docker/base-image.sh [--builder] [--force] [--pull]
#   --builder  also make the Rust builder tag (needs a host toolchain of the same minor version)
#   --force    rebuild even when a tag exists (replaces it)
#   --pull     try `docker pull` for a missing tag first (for machines that reach Docker Hub)
# Environment: UAVDC_BASE_IMAGE (default debian:bookworm-slim), UAVDC_RUST_IMAGE (default
#   rust:1.95-slim-bookworm), DEBIAN_MIRROR (default http://deb.debian.org/debian),
#   UAVDC_DEBOOTSTRAP_CACHE (a folder for downloaded .debs, kept between runs; default
#   /var/cache/uavdc-debootstrap).
# Needs root, debootstrap (installed with apt-get when missing) and a running Docker engine.
set -euo pipefail

BASE_IMAGE=${UAVDC_BASE_IMAGE:-debian:bookworm-slim}
RUST_IMAGE=${UAVDC_RUST_IMAGE:-rust:1.95-slim-bookworm}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
CACHE=${UAVDC_DEBOOTSTRAP_CACHE:-/var/cache/uavdc-debootstrap}
SUITE=bookworm

builder=0 force=0 pull=0
for arg in "$@"; do
  case $arg in
    --builder) builder=1 ;;
    --force) force=1 ;;
    --pull) pull=1 ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "base-image: unknown argument $arg" >&2; exit 2 ;;
  esac
done

log() { echo "base-image: $*" >&2; }

have_image() { docker image inspect "$1" >/dev/null 2>&1; }

# True when TAG must be made here (missing, or --force); tries a pull first with --pull.
need() {
  local tag=$1
  if [[ $force == 0 ]] && have_image "$tag"; then
    log "$tag exists; skipping"
    return 1
  fi
  if [[ $force == 0 && $pull == 1 ]] && timeout 120 docker pull -q "$tag" >/dev/null 2>&1; then
    log "$tag pulled"
    return 1
  fi
  return 0
}

ensure_debootstrap() {
  command -v debootstrap >/dev/null 2>&1 && return
  log "installing debootstrap"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
}

WORK=$(mktemp -d /tmp/uavdc-base-image.XXXXXX)
cleanup() { rm -rf "$WORK"; }
trap cleanup EXIT

# debootstrap DIR [--include=...]
bootstrap() {
  local dir=$1; shift
  ensure_debootstrap
  mkdir -p "$CACHE"
  log "debootstrap --variant=minbase $SUITE $* -> $dir"
  if ! debootstrap --variant=minbase --cache-dir="$CACHE" "$@" "$SUITE" "$dir" "$MIRROR" \
      >"$WORK/debootstrap.log" 2>&1; then
    tail -30 "$WORK/debootstrap.log" >&2
    log "debootstrap failed"
    exit 1
  fi
}

# Trims a root file system the way the official slim image does, and keeps later apt installs slim.
slim() {
  local root=$1
  mkdir -p "$root/etc/dpkg/dpkg.cfg.d" "$root/etc/apt/apt.conf.d"
  cat >"$root/etc/dpkg/dpkg.cfg.d/docker" <<'EOF'
path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/man/*
path-exclude /usr/share/info/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
path-exclude /usr/share/lintian/*
EOF
  cat >"$root/etc/apt/apt.conf.d/docker-clean" <<'EOF'
DPkg::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
APT::Update::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
Dir::Cache::pkgcache "";
Dir::Cache::srcpkgcache "";
EOF
  echo 'APT::Install-Recommends "false";' >"$root/etc/apt/apt.conf.d/docker-no-recommends"
  find "$root/usr/share/doc" -mindepth 2 ! -name copyright ! -type d -delete 2>/dev/null || true
  find "$root/usr/share/doc" -mindepth 1 -type d -empty -delete 2>/dev/null || true
  rm -rf "$root"/usr/share/man/* "$root"/usr/share/info/* "$root"/usr/share/lintian/*
  find "$root/usr/share/locale" -mindepth 1 -maxdepth 1 ! -name locale.alias -exec rm -rf {} + \
    2>/dev/null || true
  rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/archives/*.deb \
    "$root"/var/cache/apt/*.bin "$root"/var/log/*.log "$root"/var/log/apt/* \
    "$root"/var/cache/debconf/*-old "$root"/tmp/* "$root"/root/.bash_history
  # The image's resolver and hostname come from the engine at run time.
  : >"$root/etc/resolv.conf"
  rm -f "$root/etc/hostname"
}

# docker import ROOT TAG [--change ...]
import() {
  local root=$1 tag=$2; shift 2
  log "docker import -> $tag"
  tar --numeric-owner --xattrs -C "$root" -c . |
    docker import \
      --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'LABEL org.opencontainers.image.description="local debootstrap stand-in (docker/base-image.sh)"' \
      "$@" - "$tag" >/dev/null
}

t0=$SECONDS
if need "$BASE_IMAGE"; then
  bootstrap "$WORK/base"
  slim "$WORK/base"
  import "$WORK/base" "$BASE_IMAGE" --change 'CMD ["bash"]'
  rm -rf "$WORK/base"
  log "$BASE_IMAGE made in $((SECONDS - t0)) s"
fi

if [[ $builder == 1 ]] && need "$RUST_IMAGE"; then
  t1=$SECONDS
  command -v rustup >/dev/null 2>&1 || { log "--builder needs rustup on the host"; exit 1; }
  rustc_path=$(rustup which rustc)
  toolchain=$(dirname "$(dirname "$rustc_path")")
  have=$("$rustc_path" --version | awk '{print $2}')
  want=$(sed -E 's/^rust:([0-9]+\.[0-9]+).*/\1/' <<<"$RUST_IMAGE")
  if [[ $have != "$want" && $have != "$want".* ]]; then
    log "host rustc is $have but $RUST_IMAGE wants $want; set UAVDC_RUST_IMAGE or the toolchain"
    exit 1
  fi
  # make: tikv-jemalloc-sys (env-server's allocator) builds jemalloc with configure + make.
  bootstrap "$WORK/rust" --include=gcc,libc6-dev,make
  slim "$WORK/rust"
  log "copying toolchain $toolchain (rustc $have)"
  mkdir -p "$WORK/rust/usr/local/rust" "$WORK/rust/usr/local/cargo/bin"
  tar -C "$toolchain" -c --exclude=./share/doc --exclude=./lib/rustlib/src \
    --exclude='./lib/rustlib/*/analysis' . | tar -C "$WORK/rust/usr/local/rust" -x
  for b in "$WORK"/rust/usr/local/rust/bin/*; do
    ln -s "/usr/local/rust/bin/$(basename "$b")" "$WORK/rust/usr/local/cargo/bin/$(basename "$b")"
  done
  import "$WORK/rust" "$RUST_IMAGE" \
    --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV CARGO_HOME=/usr/local/cargo' \
    --change "ENV RUST_VERSION=$have" \
    --change 'CMD ["bash"]'
  rm -rf "$WORK/rust"
  log "$RUST_IMAGE made in $((SECONDS - t1)) s"
fi
