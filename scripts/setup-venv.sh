#!/usr/bin/env bash
# Makes the repo's venv (.venv, or $KER_VENV) with the pinned dependencies of
# actor/requirements-dev.txt (the actor's, its build tools, plus test and plotting tools),
# generates the gRPC stubs from proto/ into actor/ker_actor/_proto (actor/build_proto.py,
# what the package's own build runs) and installs the actor package into it, editable.
# Re-running it is cheap: it reinstalls only when the pins change, and regenerates the
# stubs only when a .proto file changed.
# It also installs actor/requirements-sb3.txt (Stable-Baselines3 and torch, for ker_actor.sb3
# and its test: several GB to download (docs/testing.md), since PyPI's Linux torch is a CUDA build whose nvidia-*
# libraries `import torch` needs even on a CPU); KER_NO_SB3=1 leaves it out, and the SB3
# tests are then skipped.
# KER_MUJOCO=VERSION replaces the pinned mujoco with that release (give it its own KER_VENV):
# for comparing physics versions, e.g. scripts/run.sh --mujoco 2.3.7.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${KER_VENV:-$root/.venv}
python=${PYTHON:-$(command -v python3.11 || command -v python3)}

if [ ! -x "$venv/bin/python" ]; then
  echo "setup-venv: creating $venv with $($python --version)"
  "$python" -m venv "$venv"
fi
mujoco=${KER_MUJOCO:-}
no_sb3=${KER_NO_SB3:-}
want=$( (cat "$root"/actor/requirements*.txt "$root/actor/pyproject.toml" "$root/actor/setup.py"; echo "mujoco override: $mujoco"; echo "no sb3: $no_sb3") | sha256sum | cut -d' ' -f1)
stamp="$venv/.ker-requirements"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  # uv installs the pins: it downloads in parallel, which pip does not, and torch's CUDA
  # libraries are many large wheels. Pinned; it installs into this venv only. It reads
  # UV_INDEX_URL / UV_FIND_LINKS, not pip's PIP_* settings or pip.conf.
  "$venv/bin/pip" install --quiet --disable-pip-version-check uv==0.13.15
  install=("$venv/bin/uv" pip install --quiet --python "$venv/bin/python")
  requirements=(-r "$root/actor/requirements-dev.txt")
  if [ -z "$no_sb3" ]; then
    echo "setup-venv: installing actor/requirements-dev.txt and -sb3.txt into $venv (torch with its CUDA libraries: several GB; KER_NO_SB3=1 skips them)"
    requirements+=(-r "$root/actor/requirements-sb3.txt")
  else
    echo "setup-venv: installing actor/requirements-dev.txt into $venv"
  fi
  "${install[@]}" "${requirements[@]}"
  # The build tools are in the venv (requirements-build.txt): no isolated build env to fetch.
  "${install[@]}" --no-deps --no-build-isolation -e "$root/actor"
  if [ -n "$mujoco" ]; then
    echo "setup-venv: replacing the pinned mujoco with mujoco==$mujoco"
    "${install[@]}" "mujoco==$mujoco"
  fi
  echo "$want" > "$stamp"
fi
# ker-actor evaluate --video renders headless through EGL (or OSMesa): Debian's Mesa
# libraries, installed here where they are missing and this runs as root.
# The library list is read whole first: grep -q stopping early would end ldconfig with
# SIGPIPE, which pipefail reports as no match.
libs=$(ldconfig -p 2>/dev/null || /sbin/ldconfig -p 2>/dev/null || true)
if ! grep -E 'libEGL\.so\.1|libOSMesa\.so' <<<"$libs" >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup-venv: installing Mesa's EGL (libegl1 libgl1-mesa-dri) for headless video"
    apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri >/dev/null 2>&1 \
      || { apt-get update >/dev/null && apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri >/dev/null; } \
      || echo "setup-venv: could not install libegl1 libgl1-mesa-dri: ker-actor evaluate --video will not work" >&2
  else
    echo "setup-venv: no EGL or OSMesa library: ker-actor evaluate --video needs one (sudo apt-get install libegl1 libgl1-mesa-dri)" >&2
  fi
fi
# The editable package imports its stubs from the source tree: made here, not by pip.
"$venv/bin/python" "$root/actor/build_proto.py"
