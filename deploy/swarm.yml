# The learner's published ports under Swarm:
#   docker stack deploy --resolve-image never -c deploy/docker-compose.yml -c deploy/swarm.yml uavirs
# Published in `host` mode: the ports open on the learner's node itself, not through the
# routing mesh, which needs the kernel's IPVS (absent on some hosts) and buys nothing for a
# single replica. Swarm cannot bind a host address (moby/moby#32299), so both ports answer on
# every interface of that node: let 50051 through to the worker nodes only and 9090 to your
# monitoring only, with the host's firewall, e.g.
#   iptables -I DOCKER-USER -p tcp --dport 9090 ! -s MONITOR_IP -j DROP
version: "3.8"

services:
  learner:
    ports:
      - target: 50051
        published: ${UAVIRS_GRPC_PORT:-50051}
        protocol: tcp
        mode: host
      - target: 9090
        published: ${UAVIRS_METRICS_PORT:-9090}
        protocol: tcp
        mode: host
