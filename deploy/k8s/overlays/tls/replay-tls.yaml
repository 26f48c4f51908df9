apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: ker-replay
spec:
  template:
    spec:
      containers:
        - name: replay
          args:
            - replay
            - serve
            - --listen=0.0.0.0:50051
            # A strategic merge replaces the whole list: every flag of the base is repeated
            # here, with TLS and the token in place of --insecure-remote.
            - --tls-cert=/run/secrets/ker/server.pem
            - --tls-key=/run/secrets/ker/server.key
            - --token-file=/run/secrets/ker/token
            - --capacity=$(KER_REPLAY_CAPACITY)
            - --ker-trajectories=$(KER_TRAJECTORIES)
            - --ker-mirror=$(KER_MIRROR)
            - --ger-copies=$(KER_GER_COPIES)
            - --samples-per-insert=$(KER_SAMPLES_PER_INSERT)
            - --data-dir=/var/lib/ker/replay
            - --checkpoint-interval-s=$(KER_REPLAY_CHECKPOINT_INTERVAL_S)
            - --metrics-listen=0.0.0.0:9091
          readinessProbe:
            grpc: null
            # replay health waits up to 2 s; the default timeout is 1 s.
            timeoutSeconds: 3
            exec:
              command: [replay, health, --addr=https://localhost:50051, --tls-ca=/run/secrets/ker/ca.pem]
          livenessProbe:
            grpc: null
            # replay health waits up to 2 s; the default timeout is 1 s.
            timeoutSeconds: 3
            exec:
              command: [replay, health, --addr=https://localhost:50051, --tls-ca=/run/secrets/ker/ca.pem]
          volumeMounts:
            - {name: tls, mountPath: /run/secrets/ker, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: ker-tls, defaultMode: 0440}
