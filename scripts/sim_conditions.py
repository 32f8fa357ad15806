#!/usr/bin/env python3
"""`spfc sim` of one scenario under changed conditions, over a seed sweep.

    scripts/sim_conditions.py BIN SCENARIO --seeds 1-10 [--set realism.wheel_spread=0.02 ...]

Writes a copy of config/scenarios/SCENARIO.toml with each `--set SECTION.KEY=VALUE` replaced
or added in its table (and the formation path made absolute), runs `BIN sim` on it for every
seed, and prints the median and the worst over seeds of: path error after forming (max, rms),
formation error after forming (path, plane), path error including the start, heading error,
saturated steps, whether the run did not finish (1), the failure scenario's hold speed and
rejoin time, and the forming time. `-v` prints every seed.
Standard library only.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

COLUMNS = [
    ("ey_max_formed_cm", lambda m: m["worst_formed"]["ey_max_m"] * 100),
    ("ey_rms_formed_cm", lambda m: m["worst_formed"]["ey_rms_m"] * 100),
    ("formation_path_cm", lambda m: m["worst_formed"]["formation_path_max_m"] * 100),
    ("formation_plane_cm", lambda m: m["worst_formed"]["formation_plane_max_m"] * 100),
    ("ey_max_all_cm", lambda m: m["worst_all"]["ey_max_m"] * 100),
    ("epsi_max_formed_deg", lambda m: m["worst_formed"]["epsi_max_deg"]),
    ("saturated_pct", lambda m: m["saturated_fraction"] * 100),
    ("unfinished", lambda m: 0.0 if m["time_to_finish_s"] is not None else 1.0),
    ("hold_mps", lambda m: (m.get("failure") or {}).get("hold_max_speed_mps", float("nan"))),
    ("rejoin_s", lambda m: (m.get("failure") or {}).get("rejoin_s") or float("nan")),
    ("forming_s", lambda m: (m.get("forming") or {}).get("duration_s", float("nan"))),
]


def seeds(spec):
    out = []
    for part in spec.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def patched(text, sets, scenario_dir):
    lines = text.splitlines()
    out, section = [], ""
    pending = {}
    for s in sets:
        key, _, value = s.partition("=")
        sec, _, k = key.rpartition(".")
        pending.setdefault(sec, {})[k] = value

    def flush(sec):
        for k, v in pending.pop(sec, {}).items():
            out.append(f"{k} = {v}")

    for line in lines:
        stripped = line.strip()
        if stripped.startswith("["):
            flush(section)
            section = stripped.strip("[]")
            out.append(line)
            continue
        k = stripped.partition("=")[0].strip()
        if section == "" and k == "formation":
            rel = stripped.partition("=")[2].strip().strip('"')
            out.append(f'formation = "{os.path.normpath(os.path.join(scenario_dir, rel))}"')
            continue
        if k and k in pending.get(section, {}):
            out.append(f"{k} = {pending[section].pop(k)}")
            continue
        out.append(line)
    flush(section)
    for sec in list(pending):
        out.append(f"[{sec}]")
        flush(sec)
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("scenario")
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args()
    src = os.path.join(ROOT, "config", "scenarios", a.scenario + ".toml")
    with open(src) as f:
        text = patched(f.read(), a.set, os.path.dirname(src))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sc = os.path.join(tmp, a.scenario + ".toml")
        with open(sc, "w") as f:
            f.write(text)
        for s in seeds(a.seeds):
            out = os.path.join(tmp, str(s))
            subprocess.run([a.binary, "sim", "--scenario", sc, "--seed", str(s), "--no-plots",
                            "--out", out], check=True, stdout=subprocess.DEVNULL)
            with open(os.path.join(out, "metrics.json")) as f:
                m = json.load(f)
            rows.append([s] + [c[1](m) for c in COLUMNS])
    if a.v:
        print("seed " + " ".join(c[0] for c in COLUMNS))
        for r in rows:
            print(" ".join([str(r[0])] + [f"{x:.3f}" for x in r[1:]]))
    label = f"{a.scenario} {' '.join(a.set) or '(as shipped)'}, seeds {a.seeds}"
    print(label)
    for i, (name, _) in enumerate(COLUMNS, start=1):
        col = [r[i] for r in rows if r[i] == r[i]]
        if col:
            print(f"  {name:<20} median {statistics.median(col):8.3f}   worst {max(col):8.3f}")


if __name__ == "__main__":
    sys.exit(main())
