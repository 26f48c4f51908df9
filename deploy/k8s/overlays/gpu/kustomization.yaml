# The base with the learner on one NVIDIA GPU: an image built with
# `cargo build --release -p learner --features cuda`, `--device=cuda`, and the GPU as a
# resource (needs the NVIDIA device plugin on the cluster). patchesStrategicMerge, not
# `patches`, so that the kustomize inside older kubectl (Debian's 1.20) reads it too.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patchesStrategicMerge:
  - learner-gpu.yaml
