# The uavdc trainer image: the `trainer` binary and the part of libtorch it links (libtorch_cpu,
# libc10, libgomp and, through libtorch_cpu, libcudart and libcupti; no GPU is used) on the same
# Debian bookworm slim base as the env-server image, run as a non-root user.
#
# Build it with `docker/build.sh --trainer`, which builds the binary on the host, stages it as
# bin/trainer with the libraries `ldd` finds for it under lib/, and runs
#   docker build -f docker/trainer.Dockerfile -t uavdc/trainer:latest <staged context>
#
# No ENTRYPOINT: the command is the whole command line (`trainer train …`,
# `trainer experiment e2 --preset paper --job 3 …`), as docker/compose.yaml and the Kubernetes
# Jobs in docker/k8s/ give it. With no --env the trainer starts an env-server of its own inside
# the container.
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}

ARG UAVDC_VERSION=0.1.0
LABEL org.opencontainers.image.title="uavdc trainer" \
      org.opencontainers.image.description="TD3-TDCTM trainer, evaluation and experiments for uavdc env-servers (libtorch CPU)" \
      org.opencontainers.image.version="${UAVDC_VERSION}" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0"

RUN groupadd --system --gid 10001 uavdc \
 && useradd --system --uid 10001 --gid uavdc --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin uavdc \
 && mkdir -p /runs /results && chown 10001:10001 /runs /results

COPY --chown=root:root lib/ /opt/uavdc/lib/
COPY --chown=root:root bin/trainer /usr/local/bin/
COPY --chown=root:root configs/ /opt/uavdc/configs/

# The binary's rpath points at the build host's venv; inside the image the loader finds the
# libraries here instead.
ENV LD_LIBRARY_PATH=/opt/uavdc/lib \
    RUST_LOG=info

USER 10001:10001
WORKDIR /runs
CMD ["trainer", "--help"]
