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
# The container tests' images that need no Rust binaries (a Debian base from debootstrap,
# the actor's wheels: mostly downloads) are built while the Rust stages keep the cores
# busy; the tests' own deploy/build-images.sh then finds them in Docker's cache.
# The jobs started in the background here stop with this script, however it ends.
background=()
trap 'for p in ${background[@]+"${background[@]}"}; do kill "$p" 2>/dev/null || true; done; wait' EXIT
mkdir -p target
images_pid=""
images_log=target/test-images.log
if docker info >/dev/null 2>&1; then
  KER_TAG=test KER_SKIP_BUILD=1 deploy/build-images.sh ker-actor ker-prometheus >"$images_log" 2>&1 &
  images_pid=$!
  background+=("$images_pid")
fi

stage "formatting and lints: cargo fmt, ruff"
cargo fmt --all --check
(cd fuzz && cargo fmt --check)
.venv/bin/ruff format --check .
.venv/bin/ruff check .

# One optimised build serves the tests, the binaries the Python tests start, and the
# end-to-end run (benches run once each, in test mode).
stage "rust tests"
cargo test --locked --release --workspace --all-targets

# Clippy over every target, with the Vulkan learner's code in too (burn's wgpu backend, the
# GPU build that needs no download: learner/bench/gpu_check.sh builds it): one check pass
# instead of a clippy pass and a separate `cargo check`. The CUDA feature's check (its
# build script downloads LLVM unless DOCS_RS=1) is left to docs/testing.md's command: it
# checks cubecl's CUDA compiler and its LLVM bundler for the few lines that pick the
# device. --release shares the build scripts and proc-macros of the build above. It runs
# beside the Python tests, at a lower priority, in the time they leave idle (waiting on
# containers, downloads and servers); its verdict is read after them. It writes only check
# metadata, never the binaries the tests run.
stage "clippy -D warnings, beside the python tests (the learner with --features vulkan too)"
clippy_log=target/test-clippy.log
nice -n 10 cargo clippy --locked --release --workspace --all-targets \
  --features learner/vulkan -- -D warnings >"$clippy_log" 2>&1 &
clippy_pid=$!
background+=("$clippy_pid")

stage "python tests"
if [ -n "$images_pid" ] && ! wait "$images_pid"; then
  echo "building the actor and Prometheus images beforehand failed (the container tests build them again and say why); the end of $images_log:"
  tail -n 20 "$images_log"
fi
# The container and cluster tests (compose, swarm, the Kubernetes manifests) spend most of
# their time waiting on Docker, apt and image layers: a second pytest runs them beside the
# rest, writing target/test-containers.log, which is printed when both have ended.
# tests/interrupts.py makes both runs tear their fixtures down on SIGINT or SIGTERM, even the
# background one, which starts with SIGINT ignored.
pytest_args=(-q -rs -p no:cacheprovider -p interrupts)
export PYTHONPATH="$PWD/tests${PYTHONPATH:+:$PYTHONPATH}"
container_tests=(tests/test_deploy.py tests/test_swarm.py)
containers_log=target/test-containers.log
KER_SKIP_BUILD=1 .venv/bin/python -m pytest "${pytest_args[@]}" --durations=5 \
  "${container_tests[@]}" >"$containers_log" 2>&1 &
containers_pid=$!
background+=("$containers_pid")
python_status=0
KER_SKIP_BUILD=1 .venv/bin/python -m pytest "${pytest_args[@]}" --durations=15 actor/tests tests \
  "${container_tests[@]/#/--ignore=}" || python_status=$?
stage "the container tests (run beside the rest; also in $containers_log)"
containers_status=0
wait "$containers_pid" || containers_status=$?
cat "$containers_log"

stage "clippy's verdict"
clippy_status=0
wait "$clippy_pid" || clippy_status=$?
# Every background job has ended and been waited for: nothing is left for the trap.
background=()
if [ "$clippy_status" != 0 ]; then
  cat "$clippy_log"
  echo "clippy -D warnings failed (above; also in $clippy_log)"
else
  tail -n 1 "$clippy_log"
fi
[ "$python_status" = 0 ] || echo "the python tests failed (above)"
[ "$containers_status" = 0 ] || echo "the container tests failed (above; also in $containers_log)"
[ "$python_status" = 0 ] && [ "$containers_status" = 0 ] && [ "$clippy_status" = 0 ] || exit 1
stage "done"
