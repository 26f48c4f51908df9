#!/usr/bin/env bash
# DDPG updates/s of the learner (burn, flex CPU backend) against the same update in PyTorch
# on this machine, in one run. Installs torch into .bench-venv (large: ~5 GB with its CUDA
# libraries, the only Linux wheels on PyPI) the first time.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
venv=.bench-venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  echo "compare_torch: installing torch into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check torch==2.15.0 numpy
fi
out=$(mktemp)
threads=$(nproc)
cargo bench --locked -p learner --bench ddpg_update --no-run
# The same update on one thread each, then on every core each (burn: rayon's pool).
for n in $(printf '%s\n' 1 "$threads" | sort -un); do
  RAYON_NUM_THREADS=$n cargo bench --locked -p learner --bench ddpg_update 2>/dev/null | grep '^{' >>"$out"
  "$venv/bin/python" learner/bench/torch_ddpg.py --threads "$n" >>"$out"
done
"$venv/bin/python" - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
burn = {(r["threads"], r["batch"]): r["updates_per_s"] for r in rows if r["impl"] == "burn-flex"}
torch = {(r["threads"], r["batch"]): (r["impl"], r["updates_per_s"]) for r in rows if r["impl"] != "burn-flex"}
print(f"{'threads':>7} {'batch':>6} {'burn flex':>10} {'PyTorch':>10} {'burn / PyTorch':>15}   ({next(iter(torch.values()))[0]})")
for key in sorted(burn):
    print(f"{key[0]:>7} {key[1]:>6} {burn[key]:>10.1f} {torch[key][1]:>10.1f} {burn[key] / torch[key][1]:>14.2f}x")
PY
rm -f "$out"
