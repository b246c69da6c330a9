# Token authentication for the compose cluster of compose.yaml: every env-server reads its tokens
# from a secret mounted as a file (/run/secrets/uavdc_tokens), and the trainer sends the first one.
# The healthchecks need no token (grpc.health.v1 stays open).
#
#   printf '%s\n' "$(head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n')" > docker/tokens.txt
#   chmod 0644 docker/tokens.txt            # the containers run as uid 10001
#   docker-compose -f docker/compose.yaml -f docker/compose.auth.yaml -p uavdc up -d
#
# The secret's file: UAVDC_TOKENS (default docker/tokens.txt, next to this file). Clients on the
# host send a token: `trainer --token-file docker/tokens.txt`, `uavdc.Client(addr, token_file=...)`.
# Edit the file and `docker kill -s HUP <container>` to change the tokens without a restart.
secrets:
  uavdc_tokens:
    file: ${UAVDC_TOKENS:-./tokens.txt}

services:
  env-server-1:
    secrets: [uavdc_tokens]
    environment:
      UAVDC_AUTH_TOKEN_FILE: /run/secrets/uavdc_tokens
  env-server-2:
    secrets: [uavdc_tokens]
    environment:
      UAVDC_AUTH_TOKEN_FILE: /run/secrets/uavdc_tokens
  env-server-3:
    secrets: [uavdc_tokens]
    environment:
      UAVDC_AUTH_TOKEN_FILE: /run/secrets/uavdc_tokens
  trainer:
    secrets: [uavdc_tokens]
    environment:
      UAVDC_TOKEN_FILE: /run/secrets/uavdc_tokens
