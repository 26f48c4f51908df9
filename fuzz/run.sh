#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 600), one after the
# other, on the corpus kept in fuzz/corpus/<target> (new inputs are added there; crashes
# land in fuzz/artifacts/<target>). cargo-fuzz is installed if missing; the stable
# toolchain builds with sanitizers through RUSTC_BOOTSTRAP=1. Prints one line per target.
#   usage: fuzz/run.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(episode requests shm_request restore)
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --version 0.13.2
[ -d corpus/episode ] || ../.venv/bin/python make_corpus.py
export RUSTC_BOOTSTRAP=1
# cargo fuzz builds for the host's triple by default.
triple=$(rustc -vV | sed -n 's/^host: //p')
mkdir -p logs
# Everything is built before the first run, so edits made meanwhile do not reach later ones.
for t in "${targets[@]}"; do
  cargo fuzz build -O "$t" >"logs/$t.build.log" 2>&1 || { echo "$t: build failed, see fuzz/logs/$t.build.log"; exit 1; }
done
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t" "artifacts/$t"
  status=ok
  "target/$triple/release/$t" "corpus/$t" -max_total_time="$seconds" -max_len=65536 -timeout=10 \
    -artifact_prefix="artifacts/$t/" -print_final_stats=1 >"logs/$t.log" 2>&1 || status="FAILED (see fuzz/logs/$t.log, fuzz/artifacts/$t)"
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "logs/$t.log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -o 'cov: [0-9]*' "logs/$t.log" | tail -1 | grep -o '[0-9]*' || echo "?")
  printf '%-12s %6ss %12s runs  cov %6s  corpus %5s files  %s\n' "$t" "$seconds" "$runs" "$cov" "$(find "corpus/$t" -maxdepth 1 -type f | wc -l)" "$status"
done
