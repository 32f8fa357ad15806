#!/usr/bin/env bash
# The lab-conditions check: every scenario with `spfc demo` on the emulated lab under the lab
# preset (hand placement σ 5 cm / 10°, wheel bias σ 2 %, mocap 12 ± 4 ms with 5 % dropped
# frames) and, each robot on a host of its own (--netns, root), 10 ± 5 ms and 10 % loss on
# every robot's outgoing link. The clock keys of the preset are the sim's only (the demo says
# so). Writes the table (`spfc results`) into docs/results/demo.md between <!-- results:demo-lab -->.
# Usage: scripts/demo_lab.sh [OUT_DIR]   (default results/demo-lab; SCENARIOS, SEED=1)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=${1:-results/demo-lab}
scenarios=${SCENARIOS:-triangle failure six twelve}
spfc=./target/release/spfc
mkdir -p "$out"
net=()
network=demo-loopback
if [ "$(id -u)" -eq 0 ] && command -v ip >/dev/null; then
  net=(--netns --netem 10,5,10)
  network=demo-netns
else
  echo "demo_lab: not root: on loopback, without the network impairment" >&2
fi
for s in $scenarios; do
  echo "demo_lab: $s" >&2
  $spfc demo --quiet --scenario "$s" --seed "${SEED:-1}" --preset lab "${net[@]}" \
    --out "$out/$s" >"$out/$s.txt" 2>"$out/$s.err" || echo "demo_lab: $s failed (see $out/$s.err)" >&2
done
$spfc results $(for s in $scenarios; do echo "$out/$s"; done) >"$out/table.md" || true
cat "$out/table.md"
scripts/tables.py splice docs/results/demo.md results:demo-lab "$out/table.md"
scripts/tables.py stamp "$network" $(for s in $scenarios; do echo "$out/$s"; done) >"$out/stamp.md"
scripts/tables.py splice docs/results/demo.md results:demo-lab-stamp "$out/stamp.md"
