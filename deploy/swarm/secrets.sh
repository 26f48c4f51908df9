#!/usr/bin/env bash
# Makes what the swarm stack's TLS and token need and stores it as swarm secrets:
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
#   deploy/swarm/secrets.sh --files-only --out DIR   # only the files (e.g. for Kubernetes)
#
# Run it on a manager node, before `docker stack deploy` (docs/operations.md, "Docker Swarm").
set -euo pipefail
prefix=${KER_SECRET_PREFIX:-ker}
out=./ker-swarm-secrets
names=(replay learner localhost)
remove=0
files_only=0
while [ $# -gt 0 ]; do
  case $1 in
    --prefix) prefix=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --name) names+=("$2"); shift 2 ;;
    --rm) remove=1; shift ;;
    --files-only) files_only=1; shift ;;
    -h|--help) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "secrets.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
secrets=("${prefix}_tls_ca" "${prefix}_tls_cert" "${prefix}_tls_key" "${prefix}_token")

if [ "$files_only" = 0 ] && ! docker info --format '{{.Swarm.ControlAvailable}}' 2>/dev/null | grep -qx true; then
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
  if [ "$files_only" = 0 ] && docker secret inspect "$s" >/dev/null 2>&1; then
    echo "secrets.sh: secret $s exists already: remove the set with --rm, or pick another --prefix" >&2
    exit 1
  fi
done
command -v openssl >/dev/null || { echo "secrets.sh: openssl is missing (Debian: apt-get install openssl)" >&2; exit 1; }

# A folder of its own: never made private or overwritten if it holds something already.
if [ -e "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  echo "secrets.sh: --out $out exists and is not empty; pick a new folder" >&2
  exit 1
fi
umask 077
mkdir -p "$out"
chmod 700 "$out"
cd "$out"
san="IP:127.0.0.1"
for n in "${names[@]}"; do
  # An address goes in as an IP entry, which is what TLS clients match an address against.
  if [[ $n =~ ^[0-9.]+$ || $n == *:* ]]; then san="$san,IP:$n"; else san="$san,DNS:$n"; fi
done
quiet() { "$@" >/dev/null 2>&1 || { echo "secrets.sh: failed: $*" >&2; exit 1; }; }
quiet openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 825 -subj "/CN=${prefix} swarm CA"
quiet openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr -subj "/CN=replay"
printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n' "$san" >server.ext
quiet openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem -days 825 -extfile server.ext
rm -f server.csr server.ext ca.srl
openssl rand -hex 32 >token
chmod 644 ca.pem server.pem
if [ "$files_only" = 1 ]; then
  echo "the files are in $(pwd) (certificate for: $san)"
  exit 0
fi

docker secret create "${prefix}_tls_ca" ca.pem >/dev/null
docker secret create "${prefix}_tls_cert" server.pem >/dev/null
docker secret create "${prefix}_tls_key" server.key >/dev/null
docker secret create "${prefix}_token" token >/dev/null
echo "secrets ${secrets[*]} created; the files are in $(pwd) (certificate for: $san)"
