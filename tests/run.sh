#!/usr/bin/env bash
# The project's test command (see README): installs what is missing (the actors' venv and
# its gRPC stubs), then runs every Rust test and the actors' pytest suite against the real
# replay binary. Long learning runs are benchmarks, not tests.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== set-up"
scripts/setup-venv.sh
cargo build --locked --workspace --bins

echo "== rust tests"
cargo test --locked --workspace
cargo check --locked --workspace --benches --quiet

echo "== python tests"
.venv/bin/python -m pytest actor/tests -q -p no:cacheprovider
