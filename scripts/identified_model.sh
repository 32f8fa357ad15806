#!/usr/bin/env bash
# The identified-model comparison of docs/results/simulation.md: `spfc sweep` (release) of the
# four scenarios under the lab preset (wheel bias σ 2 % per wheel), 20 seeds paired,
# A = every robot driven as the nominal one, B = each robot identified first (the identify
# excitation on its own simulated wheels, fitted to its mocap poses) and its wheel commands
# divided by its identified gains (`scenario.realism.identified_model = true`).
# Usage: scripts/identified_model.sh [OUT_DIR]   (default results/identified; SEEDS=20, JOBS)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results/identified}
seeds=${SEEDS:-20}
spfc=${CARGO_TARGET_DIR:-./target}/release/spfc
jobs=()
[ -n "${JOBS:-}" ] && jobs=(--jobs "$JOBS")
for s in triangle failure six twelve; do
  echo "lab $s" >&2
  "$spfc" sweep --scenario "config/scenarios/$s.toml" --seeds "1-$seeds" --preset lab \
    --vs scenario.realism.identified_model=true "${jobs[@]}" --out "$out/lab/$s" >/dev/null \
    || echo "sweep: lab $s: some runs failed" >&2
done
PRESETS=lab VERDICT=0 python3 scripts/horizon_profile_table.py "$out" | tee "$out/table.md"
