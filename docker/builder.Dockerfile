# Compiles env-server and health-probe inside the Rust builder image, offline, from vendored crates:
# used by `docker/build.sh --in-docker` (the binaries then go into docker/env-server.Dockerfile).
# Binaries built here link against bookworm's glibc whatever the host is.
#
# Build context (staged by docker/build.sh, never committed):
#   src/     the workspace sources (no target/, .venv/, .git/)
#   vendor/  `cargo vendor --locked` of the workspace plus docker/health-probe
# On a machine without an image registry, `docker/base-image.sh --builder` makes RUST_IMAGE first.
ARG RUST_IMAGE=rust:1.95-slim-bookworm
FROM ${RUST_IMAGE}

# Vendored crates first: this layer is reused as long as the lock files do not change.
COPY vendor /vendor
COPY src /src
WORKDIR /src

ENV CARGO_NET_OFFLINE=true \
    CARGO_TERM_COLOR=never \
    CARGO_INCREMENTAL=0
# env-server's allocator (tikv-jemalloc-sys) builds jemalloc with make, which the official slim
# image lacks (base-image.sh --builder includes it).
RUN command -v make >/dev/null || { apt-get update -qq \
      && apt-get install -y -qq --no-install-recommends make && rm -rf /var/lib/apt/lists/*; }
RUN set -eux; \
    mkdir -p "$CARGO_HOME"; \
    printf '[source.crates-io]\nreplace-with = "vendored"\n\n[source.vendored]\ndirectory = "/vendor"\n' \
      > "$CARGO_HOME/config.toml"; \
    cargo build --release --locked --offline -p uavdc-server --bin env-server; \
    cargo build --release --locked --offline --manifest-path docker/health-probe/Cargo.toml \
      --target-dir target/docker-health-probe; \
    mkdir -p /out; \
    objcopy --strip-debug target/release/env-server /out/env-server; \
    cp target/docker-health-probe/release/health-probe /out/health-probe; \
    /out/env-server --version; \
    rm -rf target
