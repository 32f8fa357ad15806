#!/usr/bin/env bash
# Regenerate the results tables from real runs and write them into docs/results/ (between
# their <!-- results:… --> markers):
#   - docs/results/demo.md "demo": every scenario in real time on the emulated lab, one after
#     another (each is a whole lab), then `spfc results`;
#   - docs/results/simulation.md "sim": the same scenarios lockstep, seed 1;
#   - docs/results/simulation.md "sim-seeds": every scenario lockstep for seeds 1..SEEDS
#     (default 10).
# Each table's stamp (date, commit, CPUs, SCHED_FIFO and pinning from the agents' summary.json,
# loopback) is rewritten with it (`scripts/tables.py stamp`).
# Usage: scripts/results.sh [OUT_DIR]   (default results/; SCENARIOS, SEEDS, SKIP_DEMO=1)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results}
scenarios=${SCENARIOS:-triangle failure six twelve}
seeds=${SEEDS:-10}
spfc=./target/release/spfc
mkdir -p "$out"
if [ -z "${SKIP_DEMO:-}" ]; then
  for s in $scenarios; do
    echo "results: demo $s" >&2
    $spfc demo --quiet --scenario "$s" --out "$out/demo/$s" >/dev/null
  done
  $spfc results $(for s in $scenarios; do echo "$out/demo/$s"; done) >"$out/demo.md"
  scripts/tables.py splice docs/results/demo.md results:demo "$out/demo.md"
  scripts/tables.py stamp demo-loopback $(for s in $scenarios; do echo "$out/demo/$s"; done) >"$out/demo-stamp.md"
  scripts/tables.py splice docs/results/demo.md results:demo-stamp "$out/demo-stamp.md"
fi
for s in $scenarios; do
  for seed in $(seq 1 "$seeds"); do
    echo "results: sim $s seed $seed" >&2
    $spfc sim --no-plots --scenario "$s" --seed "$seed" --out "$out/sim/$s/seed$seed" >/dev/null
  done
done
$spfc results $(for s in $scenarios; do echo "$out/sim/$s/seed1"; done) >"$out/sim.md"
scripts/tables.py splice docs/results/simulation.md results:sim "$out/sim.md"
scripts/tables.py sim-sweep "$out/sim" >"$out/sim-seeds.md"
scripts/tables.py splice docs/results/simulation.md results:sim-seeds "$out/sim-seeds.md"
scripts/tables.py stamp sim >"$out/sim-stamp.md"
scripts/tables.py splice docs/results/simulation.md results:sim-stamp "$out/sim-stamp.md"
scripts/tables.py splice docs/results/simulation.md results:sim-seeds-stamp "$out/sim-stamp.md"
echo "results: docs/results/demo.md and docs/results/simulation.md rewritten from $out/" >&2
