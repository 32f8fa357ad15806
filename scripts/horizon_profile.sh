#!/usr/bin/env bash
# The reference-along-the-horizon comparison of docs/results/simulation.md: `spfc sweep` (release)
# of the four scenarios under the hand-placement and lab presets, 20 seeds each, A = the
# constant ṡ_ref over the horizon (predict_neighbours = false, the thesis) against
# B = the consensus law evaluated along the horizon (predict_neighbours = true), seed-paired;
# then one table (scripts/horizon_profile_table.py) and the verdict: B becomes the default only
# if its median is better or equal on formation error, path error and both chatters on every
# scenario under both presets.
# Usage: scripts/horizon_profile.sh [OUT_DIR]   (default results/horizon; SEEDS=20, JOBS=all CPUs)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results/horizon}
seeds=${SEEDS:-20}
spfc=${CARGO_TARGET_DIR:-./target}/release/spfc
jobs=()
[ -n "${JOBS:-}" ] && jobs=(--jobs "$JOBS")
for preset in hand lab; do
  for s in triangle failure six twelve; do
    echo "$preset $s" >&2
    "$spfc" sweep --scenario "config/scenarios/$s.toml" --seeds "1-$seeds" --preset "$preset" \
      --set formation.predict_neighbours=false --vs formation.predict_neighbours=true \
      "${jobs[@]}" --out "$out/$preset/$s" >/dev/null \
      || echo "sweep: $preset $s: some runs failed" >&2
  done
done
python3 scripts/horizon_profile_table.py "$out" | tee "$out/table.md"
