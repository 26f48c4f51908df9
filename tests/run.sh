#!/usr/bin/env bash
# The project's test command (see README): checks formatting, runs every Rust test (clippy
# in their build) while it installs what is missing (the actors' venv and its gRPC stubs),
# then ruff, shellcheck, mypy and the actors' pytest suite against the real replay binary.
# Long learning runs are benchmarks, not tests.
set -euo pipefail
cd "$(dirname "$0")/.."
started=$SECONDS
stage() {
  echo "== $* (at $((SECONDS - started)) s)"
}

# The jobs started in the background here stop with this script, however it ends, and it
# waits for them (the pytest runs tear their fixtures down first: tests/interrupts.py). A
# Ctrl-C or SIGTERM ends the script at once, through the EXIT trap, instead of after
# whatever stage comes next.
background=()
trap 'trap "" INT TERM; for p in ${background[@]+"${background[@]}"}; do kill "$p" 2>/dev/null ||
  true; done; wait' EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
# A job that has been waited for leaves the list, so the trap cannot signal its reused pid.
forget() {
  local keep=() p
  for p in ${background[@]+"${background[@]}"}; do [ "$p" = "$1" ] || keep+=("$p"); done
  background=(${keep[@]+"${keep[@]}"})
}
mkdir -p target
# The venv's set-up (on a fresh machine several GB of wheels, mostly downloads) and the
# container tests' images that need no Rust binaries (a Debian base from debootstrap, the
# actor's wheels: downloads too) are made while the Rust stages keep the cores busy; the
# venv is waited for before ruff, and the tests' own deploy/build-images.sh finds the
# images in Docker's cache.
stage "set-up, beside the Rust stages: the venv (target/test-setup.log) and base images"
setup_log=target/test-setup.log
scripts/setup-venv.sh >"$setup_log" 2>&1 &
setup_pid=$!
background+=("$setup_pid")
images_pid=""
images_log=target/test-images.log
if docker info >/dev/null 2>&1; then
  KER_TAG=test KER_SKIP_BUILD=1 deploy/build-images.sh ker-actor ker-prometheus >"$images_log" 2>&1 &
  images_pid=$!
  background+=("$images_pid")
fi

stage "formatting: cargo fmt"
cargo fmt --all --check
(cd fuzz && cargo fmt --check)

# One optimised build serves the tests, the binaries the Python tests start, and the
# end-to-end run (benches run once each, in test mode). It is clippy's pass too: with
# clippy-driver as the workspace's compiler (what `cargo clippy` runs), the workspace's
# crates compile with clippy's lints and -D warnings, and no separate check pass rebuilds
# the metadata of every dependency. The wrapper is part of the hash of the workspace's
# crates only, so builds without it (scripts/run.sh's) keep their own copies of those
# four crates beside these, and no dependency is built twice. The driver compiles those
# crates as clippy does (`--cfg clippy`, MIR optimisations off; LLVM's are on): the
# binaries tested are those, and scripts/run.sh builds and runs its own.
stage "rust tests, with clippy -D warnings in their build"
if command -v rustup >/dev/null; then
  clippy_driver=$(rustup which clippy-driver) || {
    echo "clippy-driver is missing: install it with \`rustup component add clippy\`" >&2
    exit 1
  }
else
  clippy_driver=$(command -v clippy-driver) || {
    echo "clippy-driver is missing: install clippy with the Rust toolchain" >&2
    exit 1
  }
fi
# CLIPPY_ARGS: how cargo clippy hands its `-- -D warnings` to the driver. That encoding is
# clippy's own, so a canary first: one file with a known lint must fail to compile through
# the same driver and variable, or lints would stop failing the build without a word.
clippy_args="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
canary=$(mktemp -d)
printf 'pub fn empty(v: &[u8]) -> bool {\n    v.len() == 0\n}\n' >"$canary/lib.rs"
if CLIPPY_ARGS="$clippy_args" "$clippy_driver" rustc --edition 2024 --crate-type lib \
  --emit metadata --out-dir "$canary" "$canary/lib.rs" >"$canary/log" 2>&1; then
  rm -rf "$canary"
  echo "clippy-driver compiled a clippy::len_zero violation under CLIPPY_ARGS=$clippy_args:" \
    "this clippy reads its arguments another way; update tests/run.sh" >&2
  exit 1
fi
rm -rf "$canary"
RUSTC_WORKSPACE_WRAPPER="$clippy_driver" CLIPPY_ARGS="$clippy_args" \
  cargo test --locked --release --workspace --all-targets

# The Vulkan learner's check (burn's wgpu backend, the GPU build that needs no download:
# learner/bench/gpu_check.sh builds it) checks every dependency of the learner again, with
# burn's GPU features: the costliest pass left. Its verdict depends only on the toolchain,
# the lock file and the learner's, runtime's and proto crate's files, so it runs only when their
# digest (tests/check-inputs.sh) differs from tests/vulkan-checked.sha256, which a pass
# rewrites (commit it with the change that needed the check; KER_VULKAN_CHECK=1 runs it
# anyway). When it runs, it runs beside the Python tests at a lower priority and its
# verdict is read after them; it writes only check metadata, never the binaries the tests
# run. The CUDA feature's check (its build script downloads LLVM unless DOCS_RS=1) is left
# to docs/testing.md's command.
vulkan_check=(cargo clippy --locked --release -p learner --all-targets --features vulkan --
  -D warnings)
vulkan_record=tests/vulkan-checked.sha256
if ! vulkan_inputs=$(tests/check-inputs.sh "${vulkan_check[@]}"); then
  echo "the Vulkan check's inputs could not be read (above), so it runs"
  vulkan_inputs=""
fi
clippy_pid=""
clippy_log=target/test-vulkan-check.log
vulkan_recorded=$(cat "$vulkan_record" 2>/dev/null || true)
if [ "${KER_VULKAN_CHECK:-0}" = 1 ] || [ -z "$vulkan_inputs" ] ||
  [ "$vulkan_recorded" != "$vulkan_inputs" ]; then
  stage "the Vulkan learner's clippy check, beside the python tests (its inputs changed)"
  nice -n 10 "${vulkan_check[@]}" >"$clippy_log" 2>&1 &
  clippy_pid=$!
  background+=("$clippy_pid")
else
  stage "the Vulkan learner's clippy check: skipped, its inputs are its last pass's" \
    "($vulkan_record)"
fi

stage "the venv's set-up: its verdict; ruff, shellcheck, mypy"
setup_status=0
wait "$setup_pid" || setup_status=$?
forget "$setup_pid"
if [ "$setup_status" != 0 ]; then
  cat "$setup_log"
  echo "scripts/setup-venv.sh failed (above; also in $setup_log)"
  exit 1
fi
cat "$setup_log"
.venv/bin/ruff format --check .
.venv/bin/ruff check .
# Every shell script of the project (results/ holds records of commands, not scripts).
git ls-files -z '*.sh' .ci/run ':!results' | xargs -0 .venv/bin/shellcheck
# The actor package, with its own settings (actor/pyproject.toml).
(cd actor && ../.venv/bin/mypy ker_actor)

stage "python tests"
if [ -n "$images_pid" ] && ! wait "$images_pid"; then
  echo "building the actor and Prometheus images beforehand failed (the container tests build them again and say why); the end of $images_log:"
  tail -n 20 "$images_log"
fi
[ -z "$images_pid" ] || forget "$images_pid"
# The container and cluster tests (compose, swarm, the Kubernetes manifests) spend most of
# their time waiting on Docker, apt and image layers: a second pytest runs them beside the
# rest, writing target/test-side.log, which is printed when both have ended. The two
# longest of the rest, SB3's SAC learning FetchReach and the matrix's resume from a pack,
# go with them, so that both runs end at about the same time.
# tests/interrupts.py makes both runs tear their fixtures down on SIGINT or SIGTERM, though
# both are background jobs, which start with SIGINT ignored (the main one too, so that the
# exit trap can stop it and wait for its teardown). PYTHONPATH finds the plugin; it puts
# tests/ ahead of the standard library for every process the tests start, so no module
# there may take a standard module's name.
pytest_args=(-q -rs -p no:cacheprovider -p interrupts)
export PYTHONPATH="$PWD/tests${PYTHONPATH:+:$PYTHONPATH}"
side_tests=(tests/test_deploy.py tests/test_swarm.py tests/test_matrix.py actor/tests/test_sb3.py)
side_log=target/test-side.log
KER_SKIP_BUILD=1 .venv/bin/python -m pytest "${pytest_args[@]}" --durations=8 \
  "${side_tests[@]}" >"$side_log" 2>&1 &
side_pid=$!
background+=("$side_pid")
KER_SKIP_BUILD=1 .venv/bin/python -m pytest "${pytest_args[@]}" --durations=15 actor/tests tests \
  "${side_tests[@]/#/--ignore=}" &
python_pid=$!
background+=("$python_pid")
python_status=0
wait "$python_pid" || python_status=$?
forget "$python_pid"
stage "the container, matrix and SB3 tests (run beside the rest; also in $side_log)"
side_status=0
wait "$side_pid" || side_status=$?
forget "$side_pid"
cat "$side_log"

clippy_status=0
if [ -n "$clippy_pid" ]; then
  stage "the Vulkan learner's check: its verdict"
  wait "$clippy_pid" || clippy_status=$?
  forget "$clippy_pid"
  if [ "$clippy_status" != 0 ]; then
    cat "$clippy_log"
    echo "the Vulkan learner's clippy check failed (above; also in $clippy_log)"
  elif [ -n "$vulkan_inputs" ] &&
    [ "$(tests/check-inputs.sh "${vulkan_check[@]}")" = "$vulkan_inputs" ]; then
    tail -n 1 "$clippy_log"
    echo "$vulkan_inputs" >"$vulkan_record"
    echo "it passed: $vulkan_record records its inputs; commit it, and CI skips the check" \
      "until they change"
  else
    tail -n 1 "$clippy_log"
    echo "it passed, but its inputs changed while it ran: $vulkan_record is left as it was"
  fi
fi
[ "$python_status" = 0 ] || echo "the python tests failed (above)"
[ "$side_status" = 0 ] ||
  echo "the container, matrix or SB3 tests failed (above; also in $side_log)"
[ "$python_status" = 0 ] && [ "$side_status" = 0 ] && [ "$clippy_status" = 0 ] || exit 1
stage "done"
