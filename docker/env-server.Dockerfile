# The uavdc env-server runtime image: the env-server binary and a tiny gRPC health probe on a
# Debian bookworm slim base, run as a non-root user.
#
# Build it with docker/build.sh, which makes the binaries (on the host, or with --in-docker in the
# Rust builder image of docker/builder.Dockerfile), stages them in a small build context as
# bin/env-server and bin/health-probe, and runs
#   docker build -f docker/env-server.Dockerfile -t uavdc/env-server:latest <staged context>
# On a machine without an image registry, docker/base-image.sh makes BASE_IMAGE first.
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}

ARG UAVDC_VERSION=0.1.0
LABEL org.opencontainers.image.title="uavdc env-server" \
      org.opencontainers.image.description="uavdc gRPC simulation environment server (UAV data collection from IoT nodes)" \
      org.opencontainers.image.version="${UAVDC_VERSION}" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0"

# A fixed, unprivileged uid/gid (Kubernetes' runAsNonRoot checks a numeric uid).
RUN groupadd --system --gid 10001 uavdc \
 && useradd --system --uid 10001 --gid uavdc --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin uavdc

# (Modes come from the staged context: 0755. No --chmod: the classic builder lacks it.)
COPY --chown=root:root bin/env-server bin/health-probe /usr/local/bin/

# Every flag of env-server has an environment variable (`env-server --help`); these are the
# container defaults. UAVDC_GRACE_PERIOD must stay below the engine's stop timeout (docker stop
# -t, default 10 s; Kubernetes terminationGracePeriodSeconds, default 30 s).
# UAVDC_METRICS_ADDR: Prometheus metrics, plain HTTP at :9090/metrics without a token (publish
# or scrape it only inside the cluster's network).
ENV UAVDC_ADDR=0.0.0.0:50051 \
    UAVDC_METRICS_ADDR=0.0.0.0:9090 \
    UAVDC_LOG_FORMAT=json \
    UAVDC_LOG=info \
    UAVDC_GRACE_PERIOD=5

USER 10001:10001
# gRPC; Prometheus metrics (GET /metrics).
EXPOSE 50051/tcp 9090/tcp

# grpc.health.v1 Check on the server's own port (health-probe derives it from UAVDC_ADDR).
# Kubernetes ignores HEALTHCHECK and uses its native gRPC probes (docker/k8s/).
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=3 \
  CMD ["/usr/local/bin/health-probe", "--timeout", "2"]

# Exec form: env-server is PID 1 and gets SIGTERM itself; it drains open calls for
# UAVDC_GRACE_PERIOD seconds and exits 0.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/env-server"]
