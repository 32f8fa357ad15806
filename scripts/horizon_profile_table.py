#!/usr/bin/env python3
"""The table of scripts/horizon_profile.sh (and scripts/identified_model.sh, PRESETS=lab): per
preset and scenario, side A against side B (there: the constant ṡ_ref over the horizon against
the consensus law along it; here: the nominal model against the identified one), from each OUT/PRESET/SCENARIO/sweep.json
that `spfc sweep` wrote (its paired table: medians over the seeds, the median of B − A per seed,
seeds won). The verdict: B is better or equal on a row when its median is <= A's on every
metric shown; it becomes the default only if that holds on every row.

    scripts/horizon_profile_table.py OUT

Standard library only.
"""

import json
import os
import sys

PRESETS = os.environ.get("PRESETS", "hand lab").split()
SCENARIOS = ["triangle", "failure", "six", "twelve"]
# (column, the sweep's metric name)
METRICS = [
    ("formation error plane max, formed (cm)", "formation error (plane) max, formed"),
    ("formation error path max, formed (cm)", "formation error (path) max, formed"),
    ("path error max, formed (cm)", "path error max, formed"),
    ("path error rms, formed (cm)", "path error rms, formed"),
    ("ṡ_ref chatter (mm/s)", "ṡ_ref chatter (rms change per period)"),
    ("v chatter (mm/s)", "v chatter (rms change per period)"),
]


def main():
    out = sys.argv[1]
    print("| preset | scenario | " + " | ".join(c for c, _ in METRICS) + " | B better or equal |")
    print("|---|---|" + "---|" * len(METRICS) + "---|")
    every = True
    for preset in PRESETS:
        for sc in SCENARIOS:
            f = os.path.join(out, preset, sc, "sweep.json")
            with open(f) as fh:
                table = {row["metric"]: row for row in json.load(fh)["table"]}
            cells, ok = [], True
            for _, name in METRICS:
                r = table[name]
                a, b = r["a_median"], r["b_median"]
                ok &= b <= a
                cells.append(
                    f"{a:.2f} → {b:.2f} ({r['median_change']:+.2f}; B {r['b_wins']}/A {r['a_wins']})"
                )
            every &= ok
            print(f"| {preset} | {sc} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |")
    print()
    verdict = os.environ.get("VERDICT", "1") == "1"
    print(
        "Each cell: A median → B median over the seeds (median of B − A per seed; seeds B / A "
        "better)."
        + ((" Verdict: " + ("B is better or equal everywhere: it becomes the default." if every
            else "B is not better or equal everywhere: the default stays the constant reference."))
           if verdict else "")
    )


main()
