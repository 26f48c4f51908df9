#!/usr/bin/env bash
# Prints the digest of what the Vulkan learner's check (tests/run.sh) depends on: the
# toolchain, the check's command line (the arguments), and the working tree's Cargo.toml,
# Cargo.lock, proto/ and learner/ (tracked files and untracked ones git does not ignore).
# tests/run.sh skips the check while this matches tests/vulkan-checked.sha256.
set -euo pipefail
cd "$(dirname "$0")/.."
{
  rustc -V
  echo "$*"
  git ls-files -z --cached --others --exclude-standard -- Cargo.toml Cargo.lock proto learner \
    2>/dev/null | sort -z | while IFS= read -r -d '' f; do [ ! -f "$f" ] || sha256sum "$f"; done
} | sha256sum | cut -d' ' -f1
