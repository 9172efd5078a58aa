# The learner's published ports under docker-compose (1.29) and `docker compose` (v2), on the
# host addresses you choose. Compose reads this file automatically when it runs in deploy/
# without -f; from elsewhere pass both files:
#   docker-compose -f deploy/docker-compose.yml -f deploy/docker-compose.override.yml up -d
# Swarm cannot bind a host address and uses swarm.yml instead.
#
# What to expose:
#   - gRPC (50051) must reach every worker host. It needs the shared token and can serve TLS
#     (docs/notes/deploy.md). Default: every interface (0.0.0.0); on a single host, or when the
#     workers reach the learner over one private interface, name that address instead.
#   - /metrics (9090) has no authentication and tells anyone who reads it about the run.
#     Default: loopback only; set UAVIRS_METRICS_ADDR to the interface your Prometheus reaches.
version: "3.8"

services:
  learner:
    ports:
      - "${UAVIRS_GRPC_ADDR:-0.0.0.0}:${UAVIRS_GRPC_PORT:-50051}:50051"
      - "${UAVIRS_METRICS_ADDR:-127.0.0.1}:${UAVIRS_METRICS_PORT:-9090}:9090"
