#!/usr/bin/env bash
# One command for the first machine with an NVIDIA GPU: builds the workspace with the
# learner's Vulkan backend (burn's wgpu on Vulkan; from crates.io alone, no download in a
# build script), checks that a Vulkan driver answers, runs the compare table on the GPU
# (burn on Vulkan against PyTorch on CUDA, learner/bench/compare_torch.sh --gpu), then a
# short FetchReach-v4 run with the learner on the GPU, which must reach the success it
# reaches on the CPU. Everything it prints and the run folder go to $OUT (default
# target/gpu-check); it exits non-zero at the first step that fails, naming it.
#   learner/bench/gpu_check.sh
#   KER_GPU_PEAK_GFLOPS=66900 learner/bench/gpu_check.sh   # the card's FP32 peak, for % of peak
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
out=${OUT:-target/gpu-check}
mkdir -p "$out"
step() { echo "== gpu_check: $*" | tee -a "$out/steps.txt"; }
fail() { echo "gpu_check: FAILED: $*" | tee -a "$out/steps.txt" >&2; exit 1; }

step "the GPU"
if command -v nvidia-smi >/dev/null; then
  nvidia-smi | tee "$out/nvidia-smi.txt"
else
  echo "no nvidia-smi: the Vulkan device is whatever the driver offers" | tee "$out/nvidia-smi.txt"
fi
libs=$(ldconfig -p 2>/dev/null || /sbin/ldconfig -p)
grep -q 'libvulkan\.so\.1' <<<"$libs" || fail "no Vulkan loader (libvulkan.so.1): install it (Debian, Ubuntu: apt-get install libvulkan1); NVIDIA's driver brings the ICD, which a container needs mounted (NVIDIA_DRIVER_CAPABILITIES=all, or VK_DRIVER_FILES=/path/to/nvidia_icd.json)"

step "build with --features learner/vulkan"
cargo build --release --locked --workspace --all-targets --features learner/vulkan >"$out/build.txt" 2>&1 \
  || { tail -n 30 "$out/build.txt" >&2; fail "the Vulkan build (see $out/build.txt)"; }
tail -n 3 "$out/build.txt"

step "compare table on the GPU (burn Vulkan, PyTorch CUDA)"
learner/bench/compare_torch.sh --gpu | tee "$out/compare.txt" || fail "the compare table (see $out/compare.txt)"

step "FetchReach-v4, 10,000 env steps, the learner on --device vulkan"
rm -rf "$out/reach"
KER_SKIP_BUILD=1 scripts/run.sh --env FetchReach-v4 --max-env-steps 10000 --eval-every 2000 \
  --final-eval 50 --run-dir "$out/reach" -- --device vulkan >"$out/reach.txt" 2>&1 \
  || fail "the FetchReach run (see $out/reach.txt and $out/reach/*.log)"
success=$(tail -n 1 "$out/reach/final-eval.csv" | awk -F, '{print $6 / $5}')
echo "final policy: $success success over 50 episodes" | tee -a "$out/steps.txt"
awk -v s="$success" 'BEGIN { exit !(s >= 0.9) }' || fail "FetchReach's final success $success < 0.9 (the CPU learner reaches it in 10,000 steps)"
step "PASS: outputs in $out"
