# The replay server: one pod with a stable name and its own volume (the store's
# checkpoints, restored when the pod restarts), reached through the `replay` Service.
apiVersion: v1
kind: Service
metadata:
  name: replay
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: replay}
spec:
  selector: {app.kubernetes.io/name: ker, app.kubernetes.io/component: replay}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: grpc}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: ker-replay
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: replay}
spec:
  serviceName: replay
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: replay}
  template:
    metadata:
      labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: replay}
      # /metrics for a Prometheus that discovers pods by these annotations.
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9091"}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      # The last checkpoint is written on SIGTERM.
      terminationGracePeriodSeconds: 60
      containers:
        - name: replay
          image: ker-server:latest
          args:
            - replay
            - serve
            - --listen=0.0.0.0:50051
            # Reached only through its ClusterIP Service; docs/operations.md, "Access", shows TLS + token.
            - --insecure-remote
            - --capacity=$(KER_REPLAY_CAPACITY)
            - --ker-trajectories=$(KER_TRAJECTORIES)
            - --ker-mirror=$(KER_MIRROR)
            - --ger-copies=$(KER_GER_COPIES)
            - --samples-per-insert=$(KER_SAMPLES_PER_INSERT)
            - --data-dir=/var/lib/ker/replay
            - --checkpoint-interval-s=$(KER_REPLAY_CHECKPOINT_INTERVAL_S)
            - --metrics-listen=0.0.0.0:9091
          envFrom:
            - configMapRef: {name: ker-config}
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9091}
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
          securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true}
          volumeMounts:
            - {name: data, mountPath: /var/lib/ker/replay}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 10Gi}
