#!/usr/bin/env python3
"""Write the results tables of docs/results/ from real runs' metrics.json.

    scripts/tables.py splice FILE MARKER TABLE_FILE   replace the lines between
        <!-- MARKER --> and <!-- /MARKER --> in FILE by TABLE_FILE's text
    scripts/tables.py sim-sweep DIR                   docs/results/simulation.md's seed table from
        DIR/SCENARIO/seedN/metrics.json (seed 1 and the worst of every seed there)
    scripts/tables.py stamp KIND DIR...               the stamp above a table: date, commit,
        CPUs, and for KIND demo-loopback / demo-netns what the agents' summary.json files in
        DIR/agent*/ say about SCHED_FIFO and CPU pinning; KIND sim for lockstep runs

Called by scripts/results.sh; nothing here invents a number: every cell is read from a file.
"""
import json
import pathlib
import re
import sys

THESIS = {
    ("triangle", "ey"): "7 cm (hardware)",
    ("triangle", "form"): "6.48 cm (hardware)",
    ("six", "ey"): "1.099 cm",
    ("six", "epsi"): "5.3°",
    ("six", "form"): "8 cm",
    ("twelve", "ey_all"): "14 cm",
    ("twelve", "form"): "19.9 cm",
    ("twelve", "sat"): "w saturated on curves",
    ("failure", "hold"): '"slow down"',
    ("failure", "rejoin"): '"quickly rejoins"',
}

# (scenario, measure key, label, unit, goal, pick(metrics) -> value, worse = max)
ROWS = [
    ("triangle", "ey", "path error after forming", "cm", "≤ 2 cm",
     lambda m: m["worst_formed"]["ey_max_m"] * 100),
    ("triangle", "form", "formation error after forming", "cm", "≤ 2 cm",
     lambda m: m["worst_formed"]["formation_plane_max_m"] * 100),
    ("six", "ey", "position error after forming", "cm", "≤ 1 cm",
     lambda m: m["worst_formed"]["ey_max_m"] * 100),
    ("six", "epsi", "heading error after forming", "°", "≤ 3°",
     lambda m: m["worst_formed"]["epsi_max_deg"]),
    ("six", "form", "formation error after forming", "cm", "≤ 2 cm",
     lambda m: m["worst_formed"]["formation_plane_max_m"] * 100),
    ("twelve", "ey_all", "path error incl. start-up", "cm", "≤ 2 cm",
     lambda m: m["worst_all"]["ey_max_m"] * 100),
    ("twelve", "form", "formation error after forming", "cm", "≤ 3 cm",
     lambda m: m["worst_formed"]["formation_plane_max_m"] * 100),
    ("twelve", "sat", "steps with an input at a bound", "%", "0 %",
     lambda m: m["saturated_fraction"] * 100),
    ("failure", "hold", "others' top speed during the hold", "m/s", "≤ 0.05 m/s",
     lambda m: m["failure"]["hold_max_speed_mps"]),
    ("failure", "rejoin", "agent 3 back within 2 cm after release", "s", "≤ 5 s",
     lambda m: m["failure"]["rejoin_s"] if m["failure"]["rejoin_s"] is not None else float("inf")),
]


def fmt(v, unit):
    if v == float("inf"):
        return "never"
    if unit == "m/s":
        return f"{v:.3f} m/s"
    if unit == "°":
        return f"{v:.2f}°"
    if unit == "%":
        return f"{v:.1f} %"
    return f"{v:.2f} {unit}"


def sim_sweep(d):
    d = pathlib.Path(d)
    seeds_seen = set()
    out = ["| scenario | measure | thesis | spfc (seed 1) | worst of seeds {SEEDS} | goal |",
           "|---|---|---|---|---|---|"]
    for scen, key, label, unit, goal, pick in ROWS:
        runs = {}
        for f in sorted((d / scen).glob("seed*/metrics.json")):
            seed = int(f.parent.name[4:])
            m = json.loads(f.read_text())
            if m.get("complete") is False:
                sys.exit(f"{f}: an incomplete run")
            runs[seed] = pick(m)
        if not runs:
            sys.exit(f"{d / scen}: no seed*/metrics.json")
        seeds_seen.update(runs)
        one = fmt(runs[1], unit) if 1 in runs else "-"
        worst = fmt(max(runs.values()), unit)
        out.append(f"| {scen} | {label} | {THESIS[(scen, key)]} | {one} | {worst} | {goal} |")
    seeds = sorted(seeds_seen)
    out[0] = out[0].replace("{SEEDS}", f"{seeds[0]}–{seeds[-1]}")
    print("\n".join(out))


def splice(file, marker, table_file):
    p = pathlib.Path(file)
    text = p.read_text()
    table = pathlib.Path(table_file).read_text().strip("\n")
    pat = re.compile(rf"(<!-- {re.escape(marker)} -->\n).*?(\n<!-- /{re.escape(marker)} -->)", re.S)
    if not pat.search(text):
        sys.exit(f"{file}: no <!-- {marker} --> … <!-- /{marker} --> block")
    p.write_text(pat.sub(lambda m: m.group(1) + table + m.group(2), text, count=1))


def stamp(kind, dirs):
    """One blockquote line saying when, where and how the runs in `dirs` were made."""
    import datetime
    import os
    import subprocess

    def git(*args):
        r = subprocess.run(["git", *args], capture_output=True, text=True)
        return r.stdout.strip() if r.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    # The tables being rewritten do not make the tree "changed"; anything else does.
    changed = [l for l in git("status", "--porcelain").splitlines()
               if not l[3:].startswith(("docs/results/", "results/"))]
    if changed:
        commit += " with uncommitted changes"
    cpus = len(os.sched_getaffinity(0))
    parts = [f"Measured {datetime.date.today().isoformat()} at commit {commit}",
             f"{cpus} CPUs"]
    if kind == "sim":
        parts.append("lockstep on a virtual clock (the numbers do not depend on the computer)")
    elif kind in ("demo-loopback", "demo-netns"):
        agents = granted = pinned = 0
        for d in dirs:
            for f in sorted(pathlib.Path(d).glob("agent*/summary.json")):
                rt = json.loads(f.read_text()).get("realtime", {})
                agents += 1
                granted += bool(rt.get("granted"))
                pinned += any(t.get("cpu") is not None for t in rt.get("threads", []))
        parts.append(f"SCHED_FIFO and memory lock granted to {granted} of {agents} agents")
        parts.append("agents free (no CPU pinning)" if pinned == 0
                     else f"{pinned} of {agents} agents pinned to a CPU")
        parts.append("loopback network" if kind == "demo-loopback"
                     else "each process in a network namespace")
    else:
        sys.exit(f"stamp: unknown kind {kind!r} (demo-loopback, demo-netns, sim)")
    print("> **Stamp.** " + ", ".join(parts) + ".")


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "splice":
        splice(*sys.argv[2:])
    elif len(sys.argv) == 3 and sys.argv[1] == "sim-sweep":
        sim_sweep(sys.argv[2])
    elif len(sys.argv) >= 3 and sys.argv[1] == "stamp":
        stamp(sys.argv[2], sys.argv[3:])
    else:
        sys.exit(__doc__)
