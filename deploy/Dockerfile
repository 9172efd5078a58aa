# The learner and worker images, built by deploy/build-images.sh from a staged context
# (target/deploy/context: the release binaries, the shared libraries `ldd` lists for them and
# a minimal /etc). No base image is pulled, so this builds with no registry at all, with the
# legacy builder as well as BuildKit. Registry users: see deploy/Dockerfile.debian.
#
#   docker build --target learner -t uavirs-learner target/deploy/context
#   docker build --target worker  -t uavirs-worker  target/deploy/context

FROM scratch AS base
COPY rootfs/ /
# The checkpoint volume's mount point: a fresh named volume copies this ownership, so the
# unprivileged user can write checkpoints without any chown at start-up.
COPY --chown=10001:10001 data/ /data/
USER 10001:10001
WORKDIR /data
ENV RUST_LOG=info

FROM base AS learner
COPY bin/learner /usr/local/bin/learner
# 50051: gRPC (workers connect here); 9090: Prometheus /metrics.
EXPOSE 50051 9090
ENTRYPOINT ["/usr/local/bin/learner"]
CMD ["serve", "--listen", "0.0.0.0:50051", "--metrics-addr", "0.0.0.0:9090", "--out", "/data/run"]

FROM base AS worker
COPY bin/worker /usr/local/bin/worker
ENTRYPOINT ["/usr/local/bin/worker"]
CMD ["--learner-addr", "learner:50051"]
