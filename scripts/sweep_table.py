#!/usr/bin/env python3
"""The tables of scripts/sweep.sh: per scenario, each goal metric over the seeds, under the
default conditions and under the lab preset, against the scenario goals.

    scripts/sweep_table.py OUT [--scenarios "triangle six"] [--seeds 20]

Reads OUT/{default,lab}/SCENARIO/a/seed-N/metrics.json (written by `spfc sweep`).
Each cell: median / worst over the seeds, and how many seeds met the goal. A lab-safe variant
(NAME-lab) is held to NAME's goals. "After forming" is formed_after (5 s) after the
synchronised start; the start itself (forming) is reported on its own. Standard library only.
"""

import argparse
import json
import math
import os
import statistics

CM = 100.0


def formation(e):
    return max(e["formation_path_max_m"], e["formation_plane_max_m"]) * CM


def finished(m):
    return all(a["finished_s"] is not None for a in m["per_agent"])


# (metric, unit, value(metrics, run), goal as text, met(value)); lower is better for all.
COMMON = [
    ("synchronised start (forming)", "s", lambda m, r: m["forming"]["duration_s"], "≤ 15 s",
     lambda v: v <= 15.0),
    ("every agent finished, no divergence", "", lambda m, r: 0.0 if finished(m)
     and m["worst_all"]["ey_max_m"] < 0.5 else 1.0, "all", lambda v: v == 0.0),
]
GOALS = {
    "triangle": [
        ("path error after forming", "cm", lambda m, r: m["worst_formed"]["ey_max_m"] * CM,
         "≤ 2 cm", lambda v: v <= 2.0),
        ("formation error after forming", "cm", lambda m, r: formation(m["worst_formed"]),
         "≤ 2 cm", lambda v: v <= 2.0),
    ],
    "six": [
        ("path error after forming", "cm", lambda m, r: m["worst_formed"]["ey_max_m"] * CM,
         "≤ 1 cm", lambda v: v <= 1.0),
        ("heading error after forming", "°", lambda m, r: m["worst_formed"]["epsi_max_deg"],
         "≤ 3°", lambda v: v <= 3.0),
        ("formation error after forming", "cm", lambda m, r: formation(m["worst_formed"]),
         "≤ 2 cm", lambda v: v <= 2.0),
    ],
    "twelve": [
        ("path error after forming", "cm", lambda m, r: m["worst_formed"]["ey_max_m"] * CM,
         "≤ 2 cm", lambda v: v <= 2.0),
        ("path error incl. start-up", "cm", lambda m, r: m["worst_all"]["ey_max_m"] * CM,
         "≤ 2 cm", lambda v: v <= 2.0),
        ("formation error after forming", "cm", lambda m, r: formation(m["worst_formed"]),
         "≤ 3 cm", lambda v: v <= 3.0),
        ("steps with an input at a bound", "%", lambda m, r: m["saturated_fraction"] * 100,
         "0 %", lambda v: v == 0.0),
    ],
    "failure": [
        ("others' top speed during the hold", "m/s",
         lambda m, r: m["failure"]["hold_max_speed_mps"], "≤ 0.05 m/s", lambda v: v <= 0.05),
        ("agent 3 back within 2 cm after release", "s",
         lambda m, r: m["failure"]["rejoin_s"] if m["failure"]["rejoin_s"] is not None
         else math.inf, "≤ 5 s", lambda v: v <= 5.0),
    ],
}


def load(out, cond, scenario, seeds):
    runs = []
    for seed in range(1, seeds + 1):
        d = os.path.join(out, cond, scenario, "a", f"seed-{seed}")
        try:
            with open(os.path.join(d, "metrics.json")) as f:
                m = json.load(f)
        except (OSError, ValueError):
            runs.append(None)
            continue
        runs.append((m, None))
    return runs


def cell(runs, value, met, unit):
    vals = [value(m, r) for m, r in (x for x in runs if x is not None)]
    if not vals:
        return "no runs"
    ok = sum(1 for v in vals if met(v))
    missing = sum(1 for x in runs if x is None)
    if unit == "":
        return f"{ok}/{len(runs)}" + (f" ({missing} did not run)" if missing else "")
    fmt = "{:.3f}" if unit == "m/s" else "{:.2f}"
    med, worst = statistics.median(vals), max(vals)
    extra = f", {missing} did not run" if missing else ""
    return f"{fmt.format(med)} / {fmt.format(worst)} ({ok}/{len(runs)}{extra})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--scenarios", default="triangle failure six six-lab twelve twelve-lab")
    ap.add_argument("--seeds", type=int, default=20)
    a = ap.parse_args()
    for sc in a.scenarios.split():
        base = sc[:-4] if sc.endswith("-lab") else sc
        rows = GOALS.get(base, []) + COMMON
        default = load(a.out, "default", sc, a.seeds)
        lab = load(a.out, "lab", sc, a.seeds)
        print(f"### {sc} ({a.seeds} seeds; median / worst (seeds meeting the goal))\n")
        print("| metric | goal | default conditions | lab preset |")
        print("|---|---|---|---|")
        for name, unit, value, goal, met in rows:
            label = f"{name} ({unit})" if unit else name
            print(f"| {label} | {goal} | {cell(default, value, met, unit)} | "
                  f"{cell(lab, value, met, unit)} |")
        print()


if __name__ == "__main__":
    main()
