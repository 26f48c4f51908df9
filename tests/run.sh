#!/usr/bin/env bash
# The project's test command (see README): installs what is missing (the actors' venv and
# its gRPC stubs), then runs every Rust test and the actors' pytest suite against the real
# replay binary. Long learning runs are benchmarks, not tests.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== set-up"
scripts/setup-venv.sh
# One optimised build serves the binaries, the tests and the end-to-end run.
cargo build --locked --release --workspace --bins

echo "== rust tests"
cargo test --locked --release --workspace
cargo check --locked --release --workspace --benches --quiet

echo "== python tests"
.venv/bin/python -m pytest actor/tests tests -q -p no:cacheprovider
