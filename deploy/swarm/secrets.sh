#!/usr/bin/env bash
# Makes what the swarm stack's TLS and token need (deploy/tls-files.sh) and stores it as
# swarm secrets:
#   PREFIX_tls_ca    the CA certificate the clients verify the servers with
#   PREFIX_tls_cert  a server certificate for the stack's service names (replay, learner,
#                    localhost, 127.0.0.1, and any --name), signed by that CA
#   PREFIX_tls_key   its key
#   PREFIX_token     a random bearer token
# The files stay in --out (mode 700): ca.pem and token are what a client outside the swarm
# needs (`replay stats --addr https://HOST:50051 --tls-ca OUT/ca.pem --token-file OUT/token`).
#
#   deploy/swarm/secrets.sh [--prefix ker] [--out ./ker-swarm-secrets] [--name HOST]...
#   deploy/swarm/secrets.sh --rm [--prefix ker]      # remove the four secrets
#   (deploy/tls-files.sh makes only the files, e.g. for Kubernetes)
#
# Run it on a manager node, before `docker stack deploy` (docs/operations.md, "Docker Swarm").
set -euo pipefail
prefix=${KER_SECRET_PREFIX:-ker}
out=./ker-swarm-secrets
names=(replay learner localhost)
remove=0
while [ $# -gt 0 ]; do
  case $1 in
    --prefix) prefix=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --name) names+=("$2"); shift 2 ;;
    --rm) remove=1; shift ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "secrets.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
secrets=("${prefix}_tls_ca" "${prefix}_tls_cert" "${prefix}_tls_key" "${prefix}_token")

if ! docker info --format '{{.Swarm.ControlAvailable}}' 2>/dev/null | grep -qx true; then
  echo "secrets.sh: this Docker engine is not a swarm manager: run docker swarm init (or run this on a manager)" >&2
  exit 1
fi
if [ "$remove" = 1 ]; then
  for s in "${secrets[@]}"; do
    docker secret rm "$s" >/dev/null 2>&1 && echo "removed secret $s" || true
  done
  exit 0
fi
for s in "${secrets[@]}"; do
  if docker secret inspect "$s" >/dev/null 2>&1; then
    echo "secrets.sh: secret $s exists already: remove the set with --rm, or pick another --prefix" >&2
    exit 1
  fi
done
files=$("$(dirname "$0")/../tls-files.sh" --out "$out" --ca-name "${prefix} swarm CA" "${names[@]}")
cd "$out"

docker secret create "${prefix}_tls_ca" ca.pem >/dev/null
docker secret create "${prefix}_tls_cert" server.pem >/dev/null
docker secret create "${prefix}_tls_key" server.key >/dev/null
docker secret create "${prefix}_token" token >/dev/null
echo "secrets ${secrets[*]} created; $files"
