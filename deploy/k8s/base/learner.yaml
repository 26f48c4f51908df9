# The learner: one pod (Recreate: two learners must never share a run folder), its run
# folder (progress.csv, checkpoints) on a volume so a rescheduled pod resumes, and the
# `learner` Service the actors fetch policies from.
apiVersion: v1
kind: Service
metadata:
  name: learner
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
spec:
  selector: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
  ports:
    - {name: grpc, port: 50052, targetPort: grpc, appProtocol: grpc}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: learner-runs
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 5Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-learner
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
  template:
    metadata:
      labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: learner}
      # /metrics for a Prometheus that discovers pods by these annotations.
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9092"}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      # The learner writes its checkpoint on SIGTERM.
      terminationGracePeriodSeconds: 60
      containers:
        - name: learner
          image: ker-server:latest
          args:
            - learner
            - --replay=http://replay:50051
            - --listen=0.0.0.0:50052
            # Reached only through its ClusterIP Service; docs/operations.md, "Access", shows TLS + token.
            - --insecure-remote
            - --env=$(KER_ENV)
            - --run-dir=/var/lib/ker/runs/default
            - --resume
            - --max-env-steps=$(KER_MAX_ENV_STEPS)
            - --metrics-listen=0.0.0.0:9092
          envFrom:
            - configMapRef: {name: ker-config}
          ports:
            - {name: grpc, containerPort: 50052}
            - {name: metrics, containerPort: 9092}
          readinessProbe:
            grpc: {port: 50052}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50052}
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {memory: 4Gi}
          securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true}
          volumeMounts:
            - {name: runs, mountPath: /var/lib/ker/runs}
      volumes:
        - name: runs
          persistentVolumeClaim: {claimName: learner-runs}
