# KER/GER on Kubernetes: replay server (StatefulSet + Service), learner (Deployment +
# Service), training actors (Deployment: `kubectl scale deployment/ker-actor --replicas=N`)
# and one eval actor. Render with `kubectl kustomize deploy/k8s/base`; point the images at
# your registry with `kustomize edit set image ker-server=REGISTRY/ker-server:TAG` (and
# ker-actor) in an overlay. Settings: the ker-config literals below.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - replay.yaml
  - learner.yaml
  - actor.yaml
  - eval-actor.yaml
configMapGenerator:
  - name: ker-config
    literals:
      # Task (the actors' env and the learner's table).
      - KER_ENV=FetchPush-v4
      # KER: trajectories stored per real episode, the real one included, half of them
      # θ = 0 mirrors (the authors': 16); 1 turns KER off.
      - KER_TRAJECTORIES=16
      - KER_MIRROR=true
      # GER: jittered goals per sampled transition (paper: 4); 0 with KER_TRAJECTORIES=1 is
      # plain HER.
      - KER_GER_COPIES=4
      # Rate limiter: sampled per real inserted transition (paper: 40 x 256 / 50 = 204.8).
      - KER_SAMPLES_PER_INSERT=204.8
      # Transitions the replay table holds, KER copies included (DDPG+HER: 1e6).
      - KER_REPLAY_CAPACITY=1000000
      # Seconds between replay checkpoints (also written on shutdown; 0 = only then).
      - KER_REPLAY_CHECKPOINT_INTERVAL_S=300
      # Learner stops after this many real env steps (0 = never).
      - KER_MAX_ENV_STEPS=0
      # Envs per actor pod.
      - KER_ACTOR_ENVS=2
      - RUST_LOG=info
