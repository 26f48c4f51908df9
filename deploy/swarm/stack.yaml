# KER/GER on a Docker swarm (`docker stack deploy`), across hosts: the replay server pinned
# to the node labelled ker.replay=true (its store lives in that node's volume), the learner
# restarted on failure, the training actors replicated (`docker service scale
# STACK_actor=N`) with rolling updates, one eval actor, and Prometheus scraping both servers. Every gRPC hop is
# TLS with a bearer token, from swarm secrets (deploy/swarm/secrets.sh makes them): an
# overlay network spans hosts, so nothing runs with --insecure-remote.
#
#   deploy/swarm/secrets.sh                                    # on a manager: CA, cert, key, token
#   docker node update --label-add ker.replay=true NODE        # where the store lives
#   docker stack deploy -c deploy/swarm/stack.yaml ker
#   docker service scale ker_actor=8
#   target/release/replay stats --addr https://NODE:50051 --tls-ca ker-swarm-secrets/ca.pem \
#     --token-file ker-swarm-secrets/token
#   docker stack rm ker                                        # volumes and secrets stay
#
# Images: KER_REGISTRY (empty: images present on every node, as on a single node) and
# KER_TAG. The settings are compose's variables (docs/operations.md, "Docker Compose"),
# plus KER_ACTORS (replicas) and KER_SECRET_PREFIX; the multi-node steps are in
# docs/operations.md, "Docker Swarm".

x-secrets: &secrets
  - source: ker_tls_ca
    target: ker_tls_ca
    uid: "10001"
    mode: 0444
  - source: ker_token
    target: ker_token
    uid: "10001"
    mode: 0400

x-server-secrets: &server-secrets
  - source: ker_tls_ca
    target: ker_tls_ca
    uid: "10001"
    mode: 0444
  - source: ker_token
    target: ker_token
    uid: "10001"
    mode: 0400
  - source: ker_tls_cert
    target: ker_tls_cert
    uid: "10001"
    mode: 0444
  - source: ker_tls_key
    target: ker_tls_key
    uid: "10001"
    mode: 0400

x-actor: &actor
  image: ${KER_REGISTRY:-}ker-actor:${KER_TAG:-latest}
  init: true
  stop_grace_period: 20s
  secrets: *secrets
  networks: [ker]
  healthcheck:
    # The actor's own loop refreshes its heartbeat file at least every few seconds, also
    # while it waits for a server; a stale one means a stuck actor, which swarm replaces.
    test: [CMD, /opt/ker/bin/python, -m, ker_actor.cli, health, --heartbeat=/tmp/ker-actor.heartbeat, --max-age-s=60]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 60s

services:
  replay:
    image: ${KER_REGISTRY:-}ker-server:${KER_TAG:-latest}
    command:
      - replay
      - serve
      - --listen=0.0.0.0:50051
      - --tls-cert=/run/secrets/ker_tls_cert
      - --tls-key=/run/secrets/ker_tls_key
      - --token-file=/run/secrets/ker_token
      - --capacity=${KER_REPLAY_CAPACITY:-1000000}
      - --ker-trajectories=${KER_TRAJECTORIES:-16}
      - --ker-mirror=${KER_MIRROR:-true}
      - --ger-copies=${KER_GER_COPIES:-4}
      - --samples-per-insert=${KER_SAMPLES_PER_INSERT:-204.8}
      - --data-dir=/var/lib/ker/replay
      - --checkpoint-interval-s=${KER_REPLAY_CHECKPOINT_INTERVAL_S:-300}
      # Plain HTTP, reached only on the stack's overlay network (not published).
      - --metrics-listen=0.0.0.0:9091
    environment:
      RUST_LOG: ${KER_LOG:-info}
    secrets: *server-secrets
    volumes:
      - replay-data:/var/lib/ker/replay
    networks: [ker]
    ports:
      # Published on the node that runs it (it is pinned), for clients outside the swarm.
      - target: 50051
        published: ${KER_REPLAY_PORT:-50051}
        mode: host
    healthcheck:
      test: [CMD, replay, health, --addr=https://localhost:50051, --tls-ca=/run/secrets/ker_tls_ca]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 10s
    init: true
    # The last checkpoint is written on SIGTERM.
    stop_grace_period: 60s
    deploy:
      replicas: 1
      # Clients reach the task's own address, not a virtual IP: a VIP needs the kernel's
      # IPVS on every node, and one replica needs no load balancer.
      endpoint_mode: dnsrr
      placement:
        constraints: [node.labels.ker.replay == true]
      restart_policy:
        condition: any
        delay: 2s
      # One store: the old task stops (and checkpoints) before the new one starts.
      update_config:
        order: stop-first

  learner:
    image: ${KER_REGISTRY:-}ker-server:${KER_TAG:-latest}
    command:
      - learner
      - --replay=https://replay:50051
      - --listen=0.0.0.0:50052
      - --tls-cert=/run/secrets/ker_tls_cert
      - --tls-key=/run/secrets/ker_tls_key
      - --token-file=/run/secrets/ker_token
      - --tls-ca=/run/secrets/ker_tls_ca
      - --env=${KER_ENV:-FetchPush-v4}
      - --run-dir=/var/lib/ker/runs/${KER_RUN:-default}
      - --resume
      - --max-env-steps=${KER_MAX_ENV_STEPS:-0}
      - --checkpoint-interval-s=${KER_CHECKPOINT_INTERVAL_S:-300}
      - --metrics-listen=0.0.0.0:9092
    environment:
      RUST_LOG: ${KER_LOG:-info}
    secrets: *server-secrets
    volumes:
      - learner-runs:/var/lib/ker/runs
    networks: [ker]
    ports:
      - target: 50052
        published: ${KER_LEARNER_PORT:-50052}
        mode: host
    healthcheck:
      test: [CMD, replay, health, --addr=https://localhost:50052, --tls-ca=/run/secrets/ker_tls_ca]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 10s
    init: true
    stop_grace_period: 60s
    deploy:
      replicas: 1
      endpoint_mode: dnsrr
      # Its run folder is a volume of the node it runs on: keep it on the replay's node, or
      # label another node and change this.
      placement:
        constraints: [node.labels.ker.replay == true]
      restart_policy:
        condition: any
        delay: 5s
      update_config:
        order: stop-first

  actor:
    <<: *actor
    command:
      - --env=${KER_ENV:-FetchPush-v4}
      - --replay=replay:50051
      - --learner=learner:50052
      - --token-file=/run/secrets/ker_token
      - --tls-ca=/run/secrets/ker_tls_ca
      - --envs=${KER_ACTOR_ENVS:-2}
      - --processes=${KER_ACTOR_PROCESSES:-1}
      - --seed=random
      - --connect-timeout=300
      - --heartbeat=/tmp/ker-actor.heartbeat
    deploy:
      replicas: ${KER_ACTORS:-2}
      endpoint_mode: dnsrr
      restart_policy:
        condition: any
        delay: 2s
      # Rolling: one actor at a time, the next once the new one is healthy.
      update_config:
        parallelism: 1
        delay: 2s
        order: start-first
        failure_action: rollback

  eval-actor:
    <<: *actor
    command:
      - --env=${KER_ENV:-FetchPush-v4}
      - --replay=replay:50051
      - --learner=learner:50052
      - --token-file=/run/secrets/ker_token
      - --tls-ca=/run/secrets/ker_tls_ca
      - --eval
      - --envs=10
      - --pause=${KER_EVAL_PAUSE_S:-5}
      - --seed=100000
      - --actor-id=eval
      - --connect-timeout=300
      - --heartbeat=/tmp/ker-actor.heartbeat
    deploy:
      replicas: 1
      endpoint_mode: dnsrr
      restart_policy:
        condition: any
        delay: 2s

  # Scrapes both servers' /metrics on the overlay (deploy/prometheus/prometheus.yml).
  prometheus:
    image: ${KER_REGISTRY:-}ker-prometheus:${KER_TAG:-latest}
    networks: [ker]
    volumes:
      - prometheus-data:/prometheus
    ports:
      - target: 9090
        published: ${KER_PROMETHEUS_PORT:-9090}
        mode: host
    deploy:
      replicas: 1
      endpoint_mode: dnsrr
      restart_policy:
        condition: any
        delay: 5s

networks:
  # Spans the nodes. The gRPC hops are TLS; `driver_opts: {encrypted: "true"}` would add
  # IPsec between hosts for the metrics' plain HTTP too.
  ker:
    driver: overlay

volumes:
  replay-data:
  learner-runs:
  prometheus-data:

# Made by deploy/swarm/secrets.sh, named PREFIX_* (KER_SECRET_PREFIX, default ker).
secrets:
  ker_tls_ca:
    external: true
    name: ${KER_SECRET_PREFIX:-ker}_tls_ca
  ker_tls_cert:
    external: true
    name: ${KER_SECRET_PREFIX:-ker}_tls_cert
  ker_tls_key:
    external: true
    name: ${KER_SECRET_PREFIX:-ker}_tls_key
  ker_token:
    external: true
    name: ${KER_SECRET_PREFIX:-ker}_token
