# One eval actor: deterministic policy, 10 episodes per round, paced; its episodes give the
# learner's eval success rate.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-eval-actor
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: eval-actor}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: eval-actor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: eval-actor}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 20
      containers:
        - name: eval-actor
          image: ker-actor:latest
          args:
            - --env=$(KER_ENV)
            - --replay=replay:50051
            - --learner=learner:50052
            - --eval
            - --envs=10
            - --pause=5
            - --seed=100000
            - --actor-id=eval
            - --connect-timeout=120
            - --heartbeat=/tmp/ker-actor.heartbeat
          envFrom:
            - configMapRef: {name: ker-config}
          resources:
            requests: {cpu: "1", memory: 512Mi}
            limits: {memory: 1Gi}
          # The actor's loop refreshes its heartbeat file at least every few seconds, also
          # while it waits for a server; a stale one means a stuck actor, restarted.
          livenessProbe:
            exec:
              command: [/opt/ker/bin/python, -m, ker_actor.cli, health, --heartbeat=/tmp/ker-actor.heartbeat, --max-age-s=60]
            initialDelaySeconds: 60
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true}
          # The heartbeat file's folder: the root filesystem is read-only.
          volumeMounts:
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: tmp
          emptyDir: {}
