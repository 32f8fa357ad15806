#!/usr/bin/env python3
"""Closed-loop quality of two spfc builds side by side: `spfc sim` over a seed sweep.

    scripts/sim_sweep.py BEFORE_BIN AFTER_BIN --scenarios triangle,twelve --seeds 1-20

Runs each binary on every scenario and seed (`sim --no-plots`, one at a time), reads each run's
metrics.json and prints, per scenario, the mean over seeds of the worst-agent metrics after
forming (path error max and rms, heading max, formation errors), the saturated fraction and
the time to finish, with the relative change AFTER vs BEFORE. Standard library only.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

KEYS = [
    ("e_y max formed (cm)", lambda m: m["worst_formed"]["ey_max_m"] * 100),
    ("e_y rms formed (cm)", lambda m: m["worst_formed"]["ey_rms_m"] * 100),
    ("e_psi max formed (deg)", lambda m: m["worst_formed"]["epsi_max_deg"]),
    ("formation path formed (cm)", lambda m: m["worst_formed"]["formation_path_max_m"] * 100),
    ("formation plane formed (cm)", lambda m: m["worst_formed"]["formation_plane_max_m"] * 100),
    ("e_y max incl. start (cm)", lambda m: m["worst_all"]["ey_max_m"] * 100),
    ("saturated (%)", lambda m: m["saturated_fraction"] * 100),
    ("time to finish (s)", lambda m: m["time_to_finish_s"] or float("nan")),
]


def seeds(spec):
    out = []
    for part in spec.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def run(binary, scenario, seed, tmp):
    out = os.path.join(tmp, f"{os.path.basename(binary)}-{scenario}-{seed}")
    subprocess.run([binary, "sim", "--scenario", scenario, "--seed", str(seed), "--no-plots",
                    "--out", out], check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "metrics.json")) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--scenarios", default="triangle,twelve")
    ap.add_argument("--seeds", default="1-5")
    a = ap.parse_args()
    ss = seeds(a.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        for sc in a.scenarios.split(","):
            before = [run(a.before, sc, s, tmp) for s in ss]
            after = [run(a.after, sc, s, tmp) for s in ss]
            print(f"{sc}: {len(ss)} seeds ({a.seeds}), mean over seeds")
            print(f"  {'metric':<30} {'before':>10} {'after':>10} {'change':>8}")
            for name, f in KEYS:
                b = sum(f(m) for m in before) / len(ss)
                c = sum(f(m) for m in after) / len(ss)
                rel = (c - b) / abs(b) * 100 if b else float("nan")
                print(f"  {name:<30} {b:>10.3f} {c:>10.3f} {rel:>+7.2f}%")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
