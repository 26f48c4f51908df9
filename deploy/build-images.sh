#!/usr/bin/env bash
# Builds the three images, ker-server (replay + learner), ker-actor and ker-prometheus,
# tagged $KER_TAG (default latest), from the standard Dockerfiles in deploy/docker/. What
# this needs and a registry would normally give, it makes here:
#  - the base image debian:bookworm-slim: pulled if a registry answers, else a Debian
#    bookworm minbase root file system from debootstrap, turned into that tag with
#    `docker import`;
#  - the Rust binaries: `cargo build --release` on the host (KER_SKIP_BUILD=1 skips it),
#    copied without debug info into target/docker/bin/;
#  - the actor's wheels: downloaded on the host into target/docker/wheels/, for the image's
#    Python whatever the host's, and installed in the image without an index (containers
#    here cannot reach PyPI through the host's proxy);
#  - Debian's prometheus package: `apt-get download` on the host into target/docker/debs/
#    (the host's own release's package, which is bookworm's on a bookworm host; on another
#    host put bookworm's .deb there as prometheus.deb).
#
# usage: deploy/build-images.sh [IMAGE...]   (IMAGE: ker-server, ker-actor, ker-prometheus;
# default all three). Only ker-server needs the Rust binaries, so the other two can be built
# while they compile (tests/run.sh does).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
tag=${KER_TAG:-latest}
images=("$@")
[ ${#images[@]} -gt 0 ] || images=(ker-server ker-actor ker-prometheus)
for image in "${images[@]}"; do
  case $image in
    ker-server|ker-actor|ker-prometheus) ;;
    *) echo "build-images: no image $image (ker-server, ker-actor or ker-prometheus)" >&2; exit 2 ;;
  esac
done
wants() { [[ " ${images[*]} " == *" $1 "* ]]; }
base=debian:bookworm-slim
mirror=${KER_DEBIAN_MIRROR:-http://deb.debian.org/debian}

if ! docker info >/dev/null 2>&1; then
  echo "build-images: no Docker engine answers (docker info failed); start dockerd first" >&2
  exit 1
fi

if docker image inspect "$base" >/dev/null 2>&1; then
  echo "== base image $base: present"
elif docker pull "$base" >/dev/null 2>&1; then
  echo "== base image $base: pulled"
else
  echo "== base image $base: no registry; building it with debootstrap from $mirror"
  if ! command -v debootstrap >/dev/null; then
    if [ "$(id -u)" = 0 ]; then
      apt-get install -y --no-install-recommends debootstrap >/dev/null 2>&1 \
        || { apt-get update >/dev/null && apt-get install -y --no-install-recommends debootstrap >/dev/null; }
    else
      echo "build-images: debootstrap is missing: sudo apt-get install debootstrap" >&2
      exit 1
    fi
  fi
  [ "$(id -u)" = 0 ] || { echo "build-images: debootstrap needs root: run this script with sudo" >&2; exit 1; }
  work=$(mktemp -d)
  trap 'rm -rf "$work"' EXIT
  debootstrap --variant=minbase bookworm "$work/rootfs" "$mirror" >"$work/debootstrap.log" 2>&1 \
    || { tail -20 "$work/debootstrap.log" >&2; exit 1; }
  # What the official slim image leaves out too: docs, man pages, locales, apt caches.
  rm -rf "$work"/rootfs/usr/share/{doc,man,info,locale}/* "$work"/rootfs/var/cache/apt/* "$work"/rootfs/var/lib/apt/lists/*
  tar -C "$work/rootfs" -c . | docker import --change 'CMD ["bash"]' --message "debootstrap minbase bookworm" - "$base" >/dev/null
fi

if wants ker-server; then
  if [ "${KER_SKIP_BUILD:-0}" != 1 ]; then
    echo "== release binaries"
    cargo build --release --locked --workspace --all-targets
  fi
  mkdir -p target/docker/bin
  for bin in replay learner; do
    [ -x "target/release/$bin" ] || { echo "build-images: target/release/$bin is missing: run cargo build --release --workspace --all-targets" >&2; exit 1; }
    objcopy --strip-debug "target/release/$bin" "target/docker/bin/$bin"
  done
fi

if wants ker-actor; then
  echo "== actor wheels into target/docker/wheels/"
  mkdir -p target/docker/wheels
  python=${PYTHON:-$(command -v python3.11 || command -v python3)}
  # The image's interpreter, not the host's: bookworm's CPython 3.11 on glibc 2.36. pip
  # does not widen a --platform to the older manylinux tags a glibc also runs, so all are named.
  platforms=(--platform linux_x86_64 --platform manylinux1_x86_64 --platform manylinux2010_x86_64
    --platform manylinux2014_x86_64)
  for minor in $(seq 17 36); do platforms+=(--platform "manylinux_2_${minor}_x86_64"); done
  "$python" -m pip download --quiet --disable-pip-version-check --only-binary=:all: \
    --python-version 3.11 --implementation cp --abi cp311 --abi abi3 --abi none "${platforms[@]}" \
    -r actor/requirements.txt -r actor/requirements-build.txt -d target/docker/wheels
fi

mkdir -p target/docker/debs
if wants ker-prometheus && [ ! -s target/docker/debs/prometheus.deb ]; then
  echo "== Debian's prometheus package into target/docker/debs/"
  command -v apt-get >/dev/null || { echo "build-images: apt-get is missing: put Debian bookworm's prometheus .deb at target/docker/debs/prometheus.deb" >&2; exit 1; }
  debs=target/docker/debs/download
  rm -rf "$debs" && mkdir -p "$debs"
  download() { (cd "$debs" && apt-get download prometheus >/dev/null 2>&1); }
  if ! download; then
    [ "$(id -u)" = 0 ] || { echo "build-images: apt-get download prometheus failed; run apt-get update (as root) and try again" >&2; exit 1; }
    if ! { apt-get update >/dev/null && download; }; then
      echo "build-images: apt-get download prometheus failed" >&2
      exit 1
    fi
  fi
  mv "$debs"/prometheus_*.deb target/docker/debs/prometheus.deb
  rm -rf "$debs"
fi

for image in "${images[@]}"; do
  echo "== $image:$tag"
  args=()
  [ "$image" = ker-actor ] && args=(--build-arg OFFLINE=1)
  docker build --quiet -t "$image:$tag" ${args[@]+"${args[@]}"} -f "deploy/docker/${image#ker-}.Dockerfile" . >/dev/null
done
docker image ls --format '{{.Repository}}:{{.Tag}}  {{.Size}}' | grep -E "^(ker-server|ker-actor|ker-prometheus):$tag "
