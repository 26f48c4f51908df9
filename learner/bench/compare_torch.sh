#!/usr/bin/env bash
# DDPG updates/s of the learner (burn, flex CPU backend) against the same update in PyTorch
# on this machine, in one run. Makes .bench-venv (torch) the first time.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
venv=.bench-venv
learner/bench/setup-bench-venv.sh
out=$(mktemp)
threads=$(nproc)
# --workspace: the same dependency features as scripts/run.sh and the tests, so this reuses
# their build instead of compiling the workspace again.
cargo bench --locked --workspace --bench ddpg_update --no-run
# The same update on one thread each, then on every core each (burn: rayon's pool).
for n in $(printf '%s\n' 1 "$threads" | sort -un); do
  RAYON_NUM_THREADS=$n cargo bench --locked --workspace --bench ddpg_update 2>/dev/null | grep '^{' >>"$out"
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
