apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-learner
spec:
  template:
    spec:
      containers:
        - name: learner
          args:
            - learner
            - --replay=https://replay:50051
            - --listen=0.0.0.0:50052
            # Every flag of the base, with TLS and the token in place of --insecure-remote.
            - --tls-cert=/run/secrets/ker/server.pem
            - --tls-key=/run/secrets/ker/server.key
            - --token-file=/run/secrets/ker/token
            - --tls-ca=/run/secrets/ker/ca.pem
            - --env=$(KER_ENV)
            - --run-dir=/var/lib/ker/runs/default
            - --resume
            - --max-env-steps=$(KER_MAX_ENV_STEPS)
            - --metrics-listen=0.0.0.0:9092
          readinessProbe:
            grpc: null
            # replay health waits up to 2 s; the default timeout is 1 s.
            timeoutSeconds: 3
            exec:
              command: [replay, health, --addr=https://localhost:50052, --tls-ca=/run/secrets/ker/ca.pem]
          livenessProbe:
            grpc: null
            # replay health waits up to 2 s; the default timeout is 1 s.
            timeoutSeconds: 3
            exec:
              command: [replay, health, --addr=https://localhost:50052, --tls-ca=/run/secrets/ker/ca.pem]
          volumeMounts:
            - {name: tls, mountPath: /run/secrets/ker, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: ker-tls, defaultMode: 0440}
