# The replay server and the learner (two Rust binaries) on Debian slim; compose and
# Kubernetes pick one by the command. Build context: the repo root, after
# deploy/build-images.sh has put the release binaries, without debug info, in
# target/docker/bin/.
FROM debian:bookworm-slim
RUN groupadd --system --gid 10001 ker \
 && useradd --system --uid 10001 --gid ker --home-dir /var/lib/ker --create-home ker \
 && install -d -o ker -g ker /var/lib/ker/runs /var/lib/ker/replay /tmp/iceoryx2
COPY target/docker/bin/replay target/docker/bin/learner /usr/local/bin/
USER ker
WORKDIR /var/lib/ker
# The learner's run folders and the replay store's checkpoints (volumes in compose and
# Kubernetes; made here so they are ker's).
VOLUME /var/lib/ker/runs /var/lib/ker/replay
# Replay server's gRPC port, learner's policy port.
EXPOSE 50051 50052
CMD ["replay", "serve", "--listen", "0.0.0.0:50051"]
