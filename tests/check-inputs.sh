#!/usr/bin/env bash
# Prints the digest of what the Vulkan learner's check (tests/run.sh) depends on: the
# toolchain (`rustc -vV`: version, host, LLVM), the check's command line (the arguments),
# the environment variables that change how cargo and clippy compile, and the working
# tree's Cargo.toml, Cargo.lock, proto/, runtime/, learner/ and any cargo, toolchain or clippy
# configuration (tracked files and untracked ones git does not ignore). tests/run.sh skips
# the check while this matches tests/vulkan-checked.sha256. A failure (no git, a tree git
# refuses) exits non-zero, and the check then runs.
set -euo pipefail
export LC_ALL=C # one file order whatever the locale
cd "$(dirname "$0")/.."
files=(Cargo.toml Cargo.lock proto runtime learner .cargo rust-toolchain rust-toolchain.toml
  clippy.toml .clippy.toml)
listing=$(git ls-files -z --cached --others --exclude-standard -- "${files[@]}" | tr '\0' '\n')
{
  rustc -vV
  echo "$*"
  env | grep -E '^(RUSTFLAGS|CARGO_ENCODED_RUSTFLAGS|CARGO_PROFILE_|CARGO_BUILD_|CLIPPY_CONF_DIR)' |
    sort || true
  sort <<<"$listing" | while IFS= read -r f; do [ -z "$f" ] || [ ! -f "$f" ] || sha256sum "$f"; done
} | sha256sum | cut -d' ' -f1
