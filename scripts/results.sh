#!/usr/bin/env bash
# Regenerate the README's results table: every scenario in real time on the emulated lab
# (one after another: each is a whole lab), then the table from their metrics.json.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results}
for s in ${SCENARIOS:-triangle failure six twelve}; do
  ./target/release/spfc demo --quiet --scenario "$s" --out "$out/$s" >/dev/null
done
./target/release/spfc results $(for s in ${SCENARIOS:-triangle failure six twelve}; do echo "$out/$s"; done)
