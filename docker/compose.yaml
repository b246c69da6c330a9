# A local uavdc cluster: three env-servers on a private network, published on 127.0.0.1:50051-50053,
# and (profile "trainer", off by default) a trainer spreading its lanes over the three.
#
#   docker/build.sh                                           # makes uavdc/env-server:latest
#   docker-compose -f docker/compose.yaml -p uavdc up -d      # or: docker compose ...
#   docker-compose -f docker/compose.yaml -p uavdc ps         # State shows (healthy)
#   docker-compose -f docker/compose.yaml -p uavdc --profile trainer up trainer
#   docker-compose -f docker/compose.yaml -p uavdc down
#
# Host ports: UAVDC_PORT_1..3 (default 50051..50053); image: UAVDC_IMAGE. Works with Debian's
# docker-compose 1.29 and the Compose v2 plugin. More replicas: add an env-server-4 (next host
# port) and another --env to the trainer, see docker/SCALING.md.

x-env-server: &env-server
  image: ${UAVDC_IMAGE:-uavdc/env-server:latest}
  environment:
    UAVDC_ADDR: 0.0.0.0:50051
    UAVDC_LOG_FORMAT: json
    UAVDC_LOG: ${UAVDC_LOG:-info}
    UAVDC_GRACE_PERIOD: "5"
  # Same probe as the image's HEALTHCHECK, restated so compose files show it.
  healthcheck:
    test: ["CMD", "/usr/local/bin/health-probe", "--timeout", "2"]
    interval: 5s
    timeout: 3s
    retries: 3
    start_period: 10s
  # SIGTERM, then UAVDC_GRACE_PERIOD (5 s) of draining; the engine waits 10 s before SIGKILL.
  stop_signal: SIGTERM
  stop_grace_period: 10s
  restart: unless-stopped
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  networks: [uavdc]

services:
  env-server-1:
    <<: *env-server
    hostname: env-server-1
    ports: ["127.0.0.1:${UAVDC_PORT_1:-50051}:50051"]

  env-server-2:
    <<: *env-server
    hostname: env-server-2
    ports: ["127.0.0.1:${UAVDC_PORT_2:-50052}:50051"]

  env-server-3:
    <<: *env-server
    hostname: env-server-3
    ports: ["127.0.0.1:${UAVDC_PORT_3:-50053}:50051"]

  # Not started by `up` unless `--profile trainer` is given. `docker/build.sh --trainer` builds
  # the image.
  trainer:
    image: ${UAVDC_TRAINER_IMAGE:-uavdc/trainer:latest}
    profiles: [trainer]
    command:
      - trainer
      - train
      - --env
      - http://env-server-1:50051
      - --env
      - http://env-server-2:50051
      - --env
      - http://env-server-3:50051
      - --run-dir
      - /runs/compose
    volumes:
      - runs:/runs
    depends_on:
      env-server-1: {condition: service_healthy}
      env-server-2: {condition: service_healthy}
      env-server-3: {condition: service_healthy}
    networks: [uavdc]
    restart: "no"

networks:
  uavdc: {}

volumes:
  runs: {}
