#!/usr/bin/env bash
# The seed sweep of docs/results/simulation.md: `spfc sweep` (release) for every scenario under
# the default conditions (each scenario's own [realism]) and under the lab preset (`--preset
# lab`: hand placement σ 5 cm / 10°, wheel bias σ 2 %, 10 % loss at 10 ± 5 ms, mocap 12 ± 4 ms
# with 5 % drops, clocks ±20 ms / ±50 ppm, random phases, 0.3 ms from each step to its
# command), then one table per scenario of the goal metrics against the goals
# (scripts/sweep_table.py). "After forming" is the scenario's formed_after (5 s) after the
# synchronised start.
# Usage: scripts/sweep.sh [OUT_DIR]   (default results/sweep; SCENARIOS, SEEDS=20, JOBS=all CPUs)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results/sweep}
scenarios=${SCENARIOS:-triangle failure six six-lab twelve twelve-lab}
seeds=${SEEDS:-20}
spfc=./target/release/spfc
jobs=()
[ -n "${JOBS:-}" ] && jobs=(--jobs "$JOBS")
mkdir -p "$out/default" "$out/lab"
for cond in default lab; do
  preset=()
  [ "$cond" = lab ] && preset=(--preset lab)
  for s in $scenarios; do
    echo "$cond $s" >&2
    # A run that fails is reported by spfc sweep and left out of the table ("did not run").
    "$spfc" sweep --scenario "config/scenarios/$s.toml" --seeds "1-$seeds" "${preset[@]}" \
      "${jobs[@]}" --out "$out/$cond/$s" >/dev/null || echo "sweep: $cond $s: some runs failed" >&2
  done
done
python3 scripts/sweep_table.py "$out" --scenarios "$scenarios" --seeds "$seeds" | tee "$out/table.md"
