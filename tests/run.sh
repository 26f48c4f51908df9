#!/usr/bin/env bash
# The project's test command (see README): installs what is missing (the actors' venv and
# its gRPC stubs), then runs every Rust test and the actors' pytest suite against the real
# replay binary. Long learning runs are benchmarks, not tests.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== set-up"
scripts/setup-venv.sh

# One optimised build serves the tests, the binaries the Python tests start, and the
# end-to-end run (benches run once each, in test mode).
echo "== rust tests"
cargo test --locked --release --workspace --all-targets

# The CUDA learner (`--features cuda`) is type-checked: building it downloads LLVM from
# GitHub in tracel-llvm-bundler's build script, which DOCS_RS=1 skips (and this machine
# cannot reach); there is no GPU here to run it on.
echo "== the learner with --features cuda type-checks"
DOCS_RS=1 cargo check --locked -p learner --features cuda

echo "== python tests"
KER_SKIP_BUILD=1 .venv/bin/python -m pytest actor/tests tests -q -rs -p no:cacheprovider
