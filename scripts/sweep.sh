#!/usr/bin/env bash
# The seed sweep: `spfc sim` (release) for every scenario × seeds under the default conditions
# (each scenario's own [realism]) and under the lab preset (`--preset lab`: hand placement
# σ 5 cm / 10°, wheel bias σ 2 %, 10 % loss at 10 ± 5 ms, mocap 12 ± 4 ms with 5 % drops,
# clocks ±20 ms / ±50 ppm, random phases, 0.3 ms from each step to its command), then
# one table per scenario of the goal metrics against the goals (scripts/sweep_table.py).
# "After forming" is the scenario's formed_after (5 s) after the synchronised start.
# Usage: scripts/sweep.sh [OUT_DIR]   (default results/sweep; SCENARIOS, SEEDS=20, JOBS=2)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results/sweep}
scenarios=${SCENARIOS:-triangle failure six six-lab twelve twelve-lab}
seeds=${SEEDS:-20}
jobs=${JOBS:-2}
spfc=./target/release/spfc
mkdir -p "$out"
export OUT="$out" SPFC="$spfc"
for cond in default lab; do
  for s in $scenarios; do
    mkdir -p "$out/$cond/$s"
    for seed in $(seq 1 "$seeds"); do
      echo "$cond $s $seed"
    done
  done
done | xargs -P "$jobs" -n 3 sh -c '
  cond=$1 s=$2 seed=$3
  preset=""; [ "$cond" = lab ] && preset="--preset lab"
  if ! "$SPFC" sim --no-plots --scenario "config/scenarios/$s.toml" --seed "$seed" $preset \
      --out "$OUT/$cond/$s/seed$seed" >/dev/null 2>"$OUT/$cond/$s/seed$seed.err"; then
    echo "sweep: $cond $s seed $seed failed: $(tail -1 "$OUT/$cond/$s/seed$seed.err")" >&2
  fi
' sh
python3 scripts/sweep_table.py "$out" --scenarios "$scenarios" --seeds "$seeds" | tee "$out/table.md"
