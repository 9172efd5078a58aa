# uavirs: one learner, N workers. Works with Debian's docker-compose (1.29), the
# `docker compose` plugin (v2) and `docker stack deploy` (Swarm) alike, so it sticks to the
# common subset of the 3.x file format:
#   - `restart:` is what compose uses, `deploy:` what Swarm uses; compose 1.29 also maps
#     `deploy.restart_policy` onto the container (condition any = restart always), so the two
#     say the same thing;
#   - the run config file reaches the learner as a top-level `secrets:` entry (it is not
#     secret): compose bind-mounts it read-only at /run/secrets/uavirs.toml, Swarm ships it
#     to whichever node runs the learner. `configs:` would be the natural key, but Debian's
#     docker-compose 1.29 ignores it entirely. Swarm secrets are immutable: to change the
#     config of a running stack, remove the stack (or rename the secret) and deploy again;
#   - `depends_on` has no `condition:` (3.x and Swarm do not support it): workers retry the
#     connection with back-off until the learner answers.
#
# Single host:   cd deploy && docker-compose up -d --scale worker=3
#                (from elsewhere: -f deploy/docker-compose.yml -f deploy/docker-compose.override.yml;
#                the override file publishes the learner's ports, see there)
# Swarm:         docker node update --label-add uavirs.learner=true <node>
#                docker stack deploy --resolve-image never \
#                    -c deploy/docker-compose.yml -c deploy/swarm.yml uavirs
# Multi-host:    learner host:  cd deploy && UAVIRS_GRPC_ADDR=<interface the workers reach> \
#                               docker-compose up -d learner
#                worker hosts:  cd deploy && LEARNER_ADDR=<learner-host>:50051 \
#                               docker-compose up -d --no-deps --scale worker=4 worker
# First, once per deployment:  openssl rand -hex 32 > deploy/token   (same file on every host)
# Every knob is an environment variable (or a line in .env next to this file); see
# docs/notes/deploy.md for the full list. Ports: 50051 (gRPC, token-protected) must reach the
# workers; 9090 (/metrics, no authentication) should reach only your monitoring, so compose
# publishes it on 127.0.0.1 unless UAVIRS_METRICS_ADDR says otherwise.
version: "3.8"

services:
  learner:
    image: ${UAVIRS_LEARNER_IMAGE:-uavirs-learner}:${UAVIRS_TAG:-latest}
    command:
      - serve
      - --listen=0.0.0.0:50051
      - --metrics-addr=0.0.0.0:9090
      - --config=/run/secrets/uavirs.toml
      # Listening on every interface of the container needs a token: every worker must
      # present the same one (see UAVIRS_AUTH_TOKEN_FILE below).
      - --auth-token-file=/run/secrets/uavirs_token
      - --out=/data/run
      # Resume from the checkpoint on the volume when there is one (a restarted or
      # rescheduled learner carries on), start fresh otherwise.
      - --resume=/data/run
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    # No `ports:` here: where the learner's ports open is the one thing compose and Swarm
    # cannot say alike. docker-compose.override.yml publishes them on host addresses you
    # choose (compose reads it automatically next to this file); swarm.yml publishes them in
    # Swarm's `host` mode (Swarm cannot bind a host address).
    volumes:
      - checkpoints:/data
    secrets:
      - source: uavirs_config
        target: uavirs.toml
      - source: uavirs_token
        target: uavirs_token
    healthcheck:
      # The standard gRPC health service, asked by the learner binary itself (the image has
      # no shell and no curl).
      test: ["CMD", "/usr/local/bin/learner", "health", "--addr", "127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
    restart: always
    # SIGTERM makes the learner write a final checkpoint before it exits.
    stop_grace_period: 30s
    logging: &logging
      # Long runs: cap what the json-file driver keeps per container.
      driver: json-file
      options:
        max-size: "10m"
        max-file: "3"
    deploy:
      replicas: 1
      # Workers find the single learner by DNS (its task's address) rather than a virtual IP,
      # which would also need IPVS. (docker-compose 1.29 warns that it ignores this key.)
      endpoint_mode: dnsrr
      placement:
        # Pin the learner to the node that holds its checkpoint volume:
        #   docker node update --label-add uavirs.learner=true <node>
        constraints:
          - node.labels.uavirs.learner == true
      restart_policy:
        condition: any

  worker:
    image: ${UAVIRS_WORKER_IMAGE:-uavirs-worker}:${UAVIRS_TAG:-latest}
    command:
      - --learner-addr=${LEARNER_ADDR:-learner:50051}
      - --envs=${UAVIRS_WORKER_ENVS:-1}
      - --auth-token-file=/run/secrets/uavirs_token
    # No --config: a worker takes the run config from the learner when it registers, so
    # worker hosts need nothing but the image and the learner's address.
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    secrets:
      - source: uavirs_token
        target: uavirs_token
    depends_on:
      - learner
    restart: always
    logging: *logging
    deploy:
      replicas: ${UAVIRS_WORKERS:-3}
      placement:
        preferences:
          - spread: node.id
      restart_policy:
        condition: any

volumes:
  checkpoints: {}

secrets:
  uavirs_config:
    file: ${UAVIRS_CONFIG:-./config.example.toml}
  # The shared token of learner and workers. Make one per deployment, on the learner host,
  # and copy the same file to every worker host:   openssl rand -hex 32 > deploy/token
  # (deploy/token is git-ignored). Without the file, compose stops with "secret file not found".
  uavirs_token:
    file: ${UAVIRS_AUTH_TOKEN_FILE:-./token}
