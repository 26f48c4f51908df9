#!/usr/bin/env bash
# Makes what the servers' TLS and token need, as files in a new folder (mode 700):
#   ca.pem, ca.key     a CA; clients verify the servers against ca.pem (--tls-ca)
#   server.pem/.key    a server certificate for 127.0.0.1 and each NAME (host names go in as
#                      DNS entries, addresses as IP entries), signed by that CA
#                      (--tls-cert, --tls-key)
#   token              a random bearer token (--token-file)
# The one generator of these files: the swarm's secrets (deploy/swarm/secrets.sh), the
# Kubernetes TLS overlay and the tests all use it.
#
#   deploy/tls-files.sh --out DIR [--days 825] [--ca-name "ker CA"] [NAME]...
set -euo pipefail
out=
days=825
ca_name="ker CA"
names=()
while [ $# -gt 0 ]; do
  case $1 in
    --out) out=$2; shift 2 ;;
    --days) days=$2; shift 2 ;;
    --ca-name) ca_name=$2; shift 2 ;;
    -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "tls-files.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    *) names+=("$1"); shift ;;
  esac
done
[ -n "$out" ] || { echo "tls-files.sh: --out DIR is required (see --help)" >&2; exit 2; }
[[ $days =~ ^[1-9][0-9]*$ ]] || { echo "tls-files.sh: --days $days is not a whole number of days" >&2; exit 2; }
command -v openssl >/dev/null || { echo "tls-files.sh: openssl is missing (Debian: apt-get install openssl)" >&2; exit 1; }
# A folder of its own: never made private or overwritten if it holds something already.
if [ -e "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  echo "tls-files.sh: --out $out exists and is not empty; pick a new folder" >&2
  exit 1
fi
umask 077
mkdir -p "$out"
chmod 700 "$out"
cd "$out"
san="IP:127.0.0.1"
for n in ${names[@]+"${names[@]}"}; do
  # An address goes in as an IP entry, which is what TLS clients match an address against.
  if [[ $n =~ ^[0-9.]+$ || $n == *:* ]]; then san="$san,IP:$n"; else san="$san,DNS:$n"; fi
done
quiet() { "$@" >/dev/null 2>&1 || { echo "tls-files.sh: failed: $*" >&2; exit 1; }; }
quiet openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days "$days" -subj "/CN=${ca_name}"
quiet openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr -subj "/CN=${names[0]:-127.0.0.1}"
printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n' "$san" >server.ext
quiet openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem -days "$days" -extfile server.ext
rm -f server.csr server.ext ca.srl
openssl rand -hex 32 >token
chmod 644 ca.pem server.pem
echo "the files are in $(pwd) (certificate for: $san)"
