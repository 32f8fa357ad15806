#!/usr/bin/env bash
# CI fuzz smoke (.ci/run calls it with 5 s): every fuzz target for a few seconds (default
# 10 s each, ~2.5 min in all plus the build). Installs cargo-fuzz when a nightly toolchain is present but cargo-fuzz is not
# (bounded by FUZZ_INSTALL_TIMEOUT, default 900 s); without nightly, scripts/fuzz.sh prints
# "skipped" and this exits 0. Any crash fails the job, with the reproducer in fuzz/artifacts/.
#
#   scripts/fuzz-smoke.sh [SECONDS_PER_TARGET]
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
secs="${1:-10}"

if rustup run nightly rustc --version >/dev/null 2>&1 && ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz-smoke: installing cargo-fuzz"
  if ! timeout "${FUZZ_INSTALL_TIMEOUT:-900}" cargo install cargo-fuzz --locked; then
    echo "fuzz-smoke: skipped: cargo install cargo-fuzz failed or timed out"
    exit 0
  fi
fi
# Each target's build and run are bounded: the build once, then secs per target.
exec "$repo/scripts/fuzz.sh" "$secs"
