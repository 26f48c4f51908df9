# The base with every gRPC hop over TLS with a bearer token, for a cluster network you do
# not trust: no --insecure-remote. The certificates and the token come from the Secret
# `ker-tls` (keys ca.pem, server.pem, server.key, token), which this overlay does not hold:
#   kubectl create secret generic ker-tls --from-file=ca.pem --from-file=server.pem \
#     --from-file=server.key --from-file=token
# (deploy/tls-files.sh --out DIR replay learner makes such files).
# gRPC probes cannot speak TLS, so replay and learner are probed by `replay health` with
# the CA. patchesStrategicMerge, as the gpu overlay, for older kubectl's kustomize.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patchesStrategicMerge:
  - replay-tls.yaml
  - learner-tls.yaml
  - actors-tls.yaml
