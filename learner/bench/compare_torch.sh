#!/usr/bin/env bash
# DDPG updates/s of the learner (burn, flex CPU backend) against the same update in PyTorch
# on this machine, in one run, with each one's GFLOP/s against the CPU's peak
# (learner/bench/compare_table.py). Makes .bench-venv (torch) the first time.
#   learner/bench/compare_torch.sh          # the CPU: 1 thread each, then every core each
#   learner/bench/compare_torch.sh --gpu    # burn's Vulkan backend against PyTorch on CUDA
#                                           # (KER_GPU_PEAK_GFLOPS=N for the % of peak)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
venv=.bench-venv
gpu=0
case "${1:-}" in
  "") ;;
  --gpu) gpu=1 ;;
  *) echo "compare_torch.sh: unknown argument $1 (none, or --gpu)" >&2; exit 2 ;;
esac
learner/bench/setup-bench-venv.sh
out=$(mktemp)
trap 'rm -f "$out"' EXIT
threads=$(nproc)
# --workspace: the same dependency features as scripts/run.sh and the tests, so this reuses
# their build instead of compiling the workspace again.
bench=(cargo bench --locked --workspace --bench ddpg_update)
if [ "$gpu" = 1 ]; then
  bench+=(--features learner/vulkan)
  export LEARNER_BENCH_DEVICE=vulkan
fi
"${bench[@]}" --no-run
if [ "$gpu" = 1 ]; then
  "${bench[@]}" 2>/dev/null | grep '^{' >>"$out"
  "$venv/bin/python" learner/bench/torch_ddpg.py --threads "$threads" --device cuda >>"$out"
  "$venv/bin/python" learner/bench/compare_table.py "$out" --peak-gflops "${KER_GPU_PEAK_GFLOPS:-0}"
  exit
fi
# The same update on one thread each, then on every core each (burn: rayon's pool).
for n in $(printf '%s\n' 1 "$threads" | sort -un); do
  RAYON_NUM_THREADS=$n "${bench[@]}" 2>/dev/null | grep '^{' >>"$out"
  "$venv/bin/python" learner/bench/torch_ddpg.py --threads "$n" >>"$out"
done
"$venv/bin/python" learner/bench/compare_table.py "$out"
