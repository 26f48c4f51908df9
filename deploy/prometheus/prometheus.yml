# Prometheus for the compose file: scrapes the replay server's and the learner's
# --metrics-listen endpoints on the compose network (service names resolve there).
# Baked into the ker-prometheus image (deploy/docker/prometheus.Dockerfile); the metric
# names are in docs/operations.md, "Prometheus metrics".
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: replay
    static_configs:
      - targets: ["replay:9091"]
  - job_name: learner
    static_configs:
      - targets: ["learner:9092"]
