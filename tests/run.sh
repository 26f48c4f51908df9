#!/usr/bin/env bash
# The project's test command (see README): installs what is missing (the actors' venv and
# its gRPC stubs), checks formatting and lints, then runs every Rust test and the actors'
# pytest suite against the real replay binary. Long learning runs are benchmarks, not tests.
set -euo pipefail
cd "$(dirname "$0")/.."
started=$SECONDS
stage() {
  echo "== $1 (at $((SECONDS - started)) s)"
}

stage "set-up"
scripts/setup-venv.sh

stage "formatting and lints: cargo fmt, ruff"
cargo fmt --all --check
(cd fuzz && cargo fmt --check)
.venv/bin/ruff format --check .
.venv/bin/ruff check .

# One optimised build serves the tests, the binaries the Python tests start, and the
# end-to-end run (benches run once each, in test mode).
stage "rust tests"
cargo test --locked --release --workspace --all-targets

# Clippy over every target, with both GPU learners' code in too: one check pass instead
# of a clippy pass and a separate `cargo check` per GPU feature. Building the CUDA feature
# downloads LLVM in tracel-llvm-bundler's build script, which DOCS_RS=1 skips (this
# machine cannot reach it); the Vulkan one builds offline. There is no GPU here to run
# either on. --release shares the build scripts and proc-macros of the build above.
stage "clippy -D warnings (the learner with --features cuda,vulkan too)"
DOCS_RS=1 cargo clippy --locked --release --workspace --all-targets --features learner/cuda,learner/vulkan -- -D warnings

stage "python tests"
KER_SKIP_BUILD=1 .venv/bin/python -m pytest actor/tests tests -q -rs -p no:cacheprovider --durations=15
stage "done"
