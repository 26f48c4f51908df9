#!/usr/bin/env bash
# Updates/s of the learner (burn, flex CPU backend) against the same updates in PyTorch on
# this machine, in one run, per algorithm and rows per batch, with each one's GFLOP/s
# against the CPU's peak (learner/bench/compare_table.py). Makes .bench-venv (torch) the
# first time.
#   learner/bench/compare_torch.sh          # the CPU: 1 thread each, then every core each
#   learner/bench/compare_torch.sh --gpu    # burn's Vulkan backend against PyTorch on CUDA
#                                           # (KER_GPU_PEAK_GFLOPS=N for the % of peak)
#   --algos ddpg,sac,tqc (the default)  --rows 256,1280,2560,5120 (default 256,1280)
#   --seconds S (each figure's measured time, default 3)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
venv=.bench-venv
gpu=0
plan=(--algos "ddpg,sac,tqc" --rows "256,1280" --seconds 3)
while [ $# -gt 0 ]; do
  case "$1" in
    --gpu) gpu=1; shift ;;
    --algos) plan[1]=$2; shift 2 ;;
    --rows) plan[3]=$2; shift 2 ;;
    --seconds) plan[5]=$2; shift 2 ;;
    *) echo "compare_torch.sh: unknown argument $1 (--gpu, --algos A,B, --rows N,M, --seconds S)" >&2; exit 2 ;;
  esac
done
learner/bench/setup-bench-venv.sh
out=$(mktemp)
log=$(mktemp)
trap 'rm -f "$out" "$log" "$log.json"' EXIT
threads=$(nproc)
# --workspace: the same dependency features as scripts/run.sh and the tests, so this reuses
# their build instead of compiling the workspace again.
bench=(cargo bench --locked --workspace --bench update)
if [ "$gpu" = 1 ]; then
  bench+=(--features learner/vulkan)
  export LEARNER_BENCH_DEVICE=vulkan
fi
# The burn benchmark's figures (its JSON lines) onto $out, with RAYON_NUM_THREADS=$1 when
# given; its output is shown and the script stops if it fails or prints none.
burn_figures() {
  local run=("${bench[@]}" -- "${plan[@]}")
  [ $# -eq 0 ] || run=(env "RAYON_NUM_THREADS=$1" "${run[@]}")
  if ! "${run[@]}" >"$log.json" 2>"$log" || ! grep '^{' "$log.json" >>"$out"; then
    echo "compare_torch.sh: the burn benchmark failed or printed no figures:" >&2
    tail -n 30 "$log" "$log.json" >&2
    exit 1
  fi
}
"${bench[@]}" --no-run
if [ "$gpu" = 1 ]; then
  burn_figures
  "$venv/bin/python" learner/bench/torch_update.py --threads "$threads" --device cuda "${plan[@]}" >>"$out"
  "$venv/bin/python" learner/bench/compare_table.py "$out" --peak-gflops "${KER_GPU_PEAK_GFLOPS:-0}"
  exit
fi
# The same update on one thread each, then on every core each (burn: rayon's pool).
for n in $(printf '%s\n' 1 "$threads" | sort -un); do
  burn_figures "$n"
  "$venv/bin/python" learner/bench/torch_update.py --threads "$n" "${plan[@]}" >>"$out"
done
"$venv/bin/python" learner/bench/compare_table.py "$out"
