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
cargo bench --locked -p learner --bench ddpg_update 2>/dev/null | grep '^{' >>"$out"
threads=$(nproc)
"$venv/bin/python" learner/bench/torch_ddpg.py --threads 1 >>"$out"
[ "$threads" -gt 1 ] && "$venv/bin/python" learner/bench/torch_ddpg.py --threads "$threads" >>"$out"
"$venv/bin/python" - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
burn = {r["batch"]: r["updates_per_s"] for r in rows if r["impl"] == "burn-flex"}
print(f"{'implementation':<32} {'batch':>6} {'updates/s':>10} {'burn / this':>12}")
for r in rows:
    print(f"{r['impl']:<32} {r['batch']:>6} {r['updates_per_s']:>10.1f} {burn[r['batch']] / r['updates_per_s']:>11.2f}x")
PY
rm -f "$out"
