# Training actors: stateless, so a Deployment whose replicas scale with
# `kubectl scale deployment/ker-actor --replicas=N`; each pod draws its own seed
# and shows in the replay server's per-actor stats by its pod name (the host name).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-actor
  labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: actor}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: actor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: ker, app.kubernetes.io/component: actor}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 20
      containers:
        - name: actor
          image: ker-actor:latest
          args:
            - --env=$(KER_ENV)
            - --replay=replay:50051
            - --learner=learner:50052
            - --envs=$(KER_ACTOR_ENVS)
            - --seed=random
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
