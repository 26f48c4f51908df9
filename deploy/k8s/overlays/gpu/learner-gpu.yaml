apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-learner
spec:
  template:
    spec:
      containers:
        - name: learner
          image: ker-server-cuda:latest
          args:
            - learner
            - --replay=http://replay:50051
            - --listen=0.0.0.0:50052
            # A strategic merge replaces the whole list: every flag of the base is repeated
            # here, the plain-text guard's waiver too (reached only through its Service).
            - --insecure-remote
            - --env=$(KER_ENV)
            - --run-dir=/var/lib/ker/runs/default
            - --resume
            - --max-env-steps=$(KER_MAX_ENV_STEPS)
            - --metrics-listen=0.0.0.0:9092
            - --device=cuda
          resources:
            limits: {nvidia.com/gpu: 1, memory: 8Gi}
