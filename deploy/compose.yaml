# KER/GER on one host: the replay server, the learner, N training actors, one eval actor.
#
#   deploy/build-images.sh                  # ker-server, ker-actor, ker-prometheus images
#   docker-compose -f deploy/compose.yaml -p ker up -d --scale actor=4
#   target/release/replay stats --addr http://127.0.0.1:50051
#   curl -s http://127.0.0.1:9090/api/v1/targets              # Prometheus, scraping both
#   docker-compose -f deploy/compose.yaml -p ker down       # add -v to drop the volumes
#
# Written for the Compose Specification without a `version:` key, which docker-compose
# 1.29 (this machine's) and Docker Compose v2 both read. Every setting below comes from an
# environment variable (or a file of KEY=value lines passed with --env-file); the defaults
# are the paper's (see docs/operations.md, "Docker Compose").

x-actor: &actor
  image: ker-actor:${KER_TAG:-latest}
  restart: on-failure
  depends_on:
    replay:
      condition: service_healthy
  init: true
  stop_grace_period: 20s

services:
  replay:
    image: ker-server:${KER_TAG:-latest}
    command:
      - replay
      - serve
      - --listen=0.0.0.0:50051
      # Only this project's containers share the compose network, and the port is published
      # on the host's loopback (KER_BIND); docs/operations.md, "Access", shows TLS and a token.
      - --insecure-remote
      - --capacity=${KER_REPLAY_CAPACITY:-1000000}
      - --ker-trajectories=${KER_TRAJECTORIES:-16}
      - --ker-mirror=${KER_MIRROR:-true}
      - --ger-copies=${KER_GER_COPIES:-4}
      - --samples-per-insert=${KER_SAMPLES_PER_INSERT:-204.8}
      # Shared memory beside gRPC, for the shm profile's actors (idle, it costs nothing).
      - --shm
      # The store survives restarts: checkpointed here on an interval and at shutdown.
      - --data-dir=/var/lib/ker/replay
      - --checkpoint-interval-s=${KER_REPLAY_CHECKPOINT_INTERVAL_S:-300}
      # Scraped by the prometheus service over the compose network (not published).
      - --metrics-listen=0.0.0.0:9091
    environment:
      RUST_LOG: ${KER_LOG:-info}
    # iceoryx2 keeps segments in /dev/shm and bookkeeping in /tmp/iceoryx2: both are
    # volumes shared with the shm actors, so that they outlive a restart of either side.
    volumes:
      - replay-data:/var/lib/ker/replay
      - iceoryx2-shm:/dev/shm
      - iceoryx2:/tmp/iceoryx2
    ports:
      - ${KER_BIND:-127.0.0.1}:${KER_REPLAY_PORT:-50051}:50051
    healthcheck:
      test: [CMD, replay, health, --addr=http://127.0.0.1:50051]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 5s
    restart: on-failure
    init: true
    # The last checkpoint is written on SIGTERM.
    stop_grace_period: 60s

  learner:
    image: ker-server:${KER_TAG:-latest}
    command:
      - learner
      - --replay=http://replay:50051
      - --listen=0.0.0.0:50052
      - --insecure-remote
      - --env=${KER_ENV:-FetchPush-v4}
      - --run-dir=/var/lib/ker/runs/${KER_RUN:-default}
      - --resume
      - --max-env-steps=${KER_MAX_ENV_STEPS:-0}
      - --checkpoint-interval-s=${KER_CHECKPOINT_INTERVAL_S:-300}
      - --metrics-listen=0.0.0.0:9092
    environment:
      RUST_LOG: ${KER_LOG:-info}
    volumes:
      - learner-runs:/var/lib/ker/runs
    ports:
      - ${KER_BIND:-127.0.0.1}:${KER_LEARNER_PORT:-50052}:50052
    depends_on:
      replay:
        condition: service_healthy
    healthcheck:
      test: [CMD, replay, health, --addr=http://127.0.0.1:50052]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 5s
    restart: on-failure
    init: true
    # The learner writes its checkpoint on SIGTERM.
    stop_grace_period: 60s

  actor:
    <<: *actor
    command:
      - --env=${KER_ENV:-FetchPush-v4}
      - --replay=replay:50051
      - --learner=learner:50052
      - --envs=${KER_ACTOR_ENVS:-2}
      - --processes=${KER_ACTOR_PROCESSES:-1}
      - --seed=random
      - --connect-timeout=120

  # `--profile shm`: actors on this host that hand episodes over iceoryx2 shared memory
  # (scale with --scale actor-shm=N), through the replay server's two iceoryx2 volumes.
  actor-shm:
    <<: *actor
    profiles: [shm]
    volumes:
      - iceoryx2-shm:/dev/shm
      - iceoryx2:/tmp/iceoryx2
    command:
      - --env=${KER_ENV:-FetchPush-v4}
      - --transport=shm
      - --learner=learner:50052
      - --envs=${KER_ACTOR_ENVS:-2}
      - --processes=${KER_ACTOR_PROCESSES:-1}
      - --seed=random
      - --connect-timeout=120

  eval-actor:
    <<: *actor
    command:
      - --env=${KER_ENV:-FetchPush-v4}
      - --replay=replay:50051
      - --learner=learner:50052
      - --eval
      - --envs=10
      - --pause=${KER_EVAL_PAUSE_S:-5}
      - --seed=100000
      - --actor-id=eval
      - --connect-timeout=120

  # Scrapes the replay server and the learner (deploy/prometheus/prometheus.yml); its UI
  # and HTTP API on the host's loopback, e.g. /api/v1/targets, /api/v1/query.
  prometheus:
    image: ker-prometheus:${KER_TAG:-latest}
    volumes:
      - prometheus-data:/prometheus
    ports:
      - ${KER_BIND:-127.0.0.1}:${KER_PROMETHEUS_PORT:-9090}:9090
    depends_on:
      - replay
      - learner
    restart: on-failure
    init: true

volumes:
  replay-data:
  learner-runs:
  prometheus-data:
  iceoryx2:
  # A tmpfs of its own (not the host's /dev/shm), sized by KER_SHM_SIZE.
  iceoryx2-shm:
    driver_opts:
      type: tmpfs
      device: tmpfs
      o: size=${KER_SHM_SIZE:-1g},mode=1777
