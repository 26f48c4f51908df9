#!/usr/bin/env bash
# Makes .bench-venv, the PyTorch venv of the learner's benchmarks (compare_torch.sh) and of
# its learning reference (reference_her.py): torch (large with its CUDA libraries, the
# only Linux wheels on PyPI: docs/testing.md gives the size) and the actor's pinned env
# packages. Re-running it is cheap: it installs only when the pins change.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
venv=$root/.bench-venv
torch_pin=torch==2.15.0
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
want=$( (echo "$torch_pin"; cat "$root/actor/requirements.txt") | sha256sum | cut -d' ' -f1)
stamp="$venv/.ker-bench-requirements"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup-bench-venv: installing $torch_pin and actor/requirements.txt into $venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check "$torch_pin" -r "$root/actor/requirements.txt"
  echo "$want" > "$stamp"
fi
