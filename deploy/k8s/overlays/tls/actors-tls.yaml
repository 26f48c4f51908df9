# The training and eval actors dial both servers over TLS with the token; fsGroup makes the
# mounted Secret readable by the image's user.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-actor
spec:
  template:
    spec:
      securityContext: {fsGroup: 10001}
      containers:
        - name: actor
          args:
            - --env=$(KER_ENV)
            - --replay=replay:50051
            - --learner=learner:50052
            - --token-file=/run/secrets/ker/token
            - --tls-ca=/run/secrets/ker/ca.pem
            - --envs=$(KER_ACTOR_ENVS)
            - --seed=random
            - --connect-timeout=120
            - --heartbeat=/tmp/ker-actor.heartbeat
          volumeMounts:
            - {name: tls, mountPath: /run/secrets/ker, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: ker-tls, defaultMode: 0440}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ker-eval-actor
spec:
  template:
    spec:
      securityContext: {fsGroup: 10001}
      containers:
        - name: eval-actor
          args:
            - --env=$(KER_ENV)
            - --replay=replay:50051
            - --learner=learner:50052
            - --token-file=/run/secrets/ker/token
            - --tls-ca=/run/secrets/ker/ca.pem
            - --eval
            - --envs=10
            - --pause=5
            - --seed=100000
            - --actor-id=eval
            - --connect-timeout=120
            - --heartbeat=/tmp/ker-actor.heartbeat
          volumeMounts:
            - {name: tls, mountPath: /run/secrets/ker, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: ker-tls, defaultMode: 0440}
