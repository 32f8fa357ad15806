#!/usr/bin/env python3
"""SciPy SLSQP on the hard MPC instances, for `cargo bench --bench mpc_hard`.

Reads the episode file (crates/core/src/mpc/hard_instances.jsonl, one JSON object per line) and solves
each episode's hard instance (its last step) with scipy.optimize.minimize(method="SLSQP") on
the same problem spfc solves: the unwrapped cost of docs/concepts/method.md §5 along the Euler spatial
unicycle (crates/core/src/mpc/model.rs), the v and w boxes as bounds, the wheel polytope
|v ± w·b/2| ≤ wheel_speed_max as linear inequalities, and the ṡ guard ṡ_i ≥ ṡ_min as nonlinear
inequalities. The start is the last applied input held over the horizon (clipped to the
boxes), as a controller without spfc's warm start would use. SciPy's defaults otherwise
(ftol 1e-6, 100 iterations).

Prints one JSON object per episode: {"name", "us": [REPEATS wall times in µs], "objective",
"feasible", "nit", "success"}; "objective" is the same cost spfc reports as `objective`.
"""

import json
import sys
import time

import numpy as np
from scipy.optimize import minimize

REPEATS = 5
OUT_OF_DOMAIN = 1e6


def rollout(p, inst, x):
    """(cost, [ṡ_i]) of the plan x = [v0, w0, v1, w1, ...]; cost OUT_OF_DOMAIN outside it."""
    np_, nc, ds = p["np"], p["nc"], p["ds"]
    ey, epsi = inst["ey"], inst["epsi"]
    j = 0.0
    sdots = []
    for i in range(np_):
        k = min(i, nc - 1)
        v, w = x[2 * k], x[2 * k + 1]
        kappa = inst["kappa"][i]
        a = 1.0 - kappa * ey
        c = np.cos(epsi)
        if not (a > 0.0 and c > 0.0 and v > 0.0):
            return OUT_OF_DOMAIN, [0.0] * np_
        sdot = v * c / a
        if sdot <= 1e-9:
            return OUT_OF_DOMAIN, [0.0] * np_
        ey, epsi = ey + ds * a * np.tan(epsi), epsi + ds * (w / sdot - kappa)
        sdots.append(sdot)
        j += (p["w_ey"] * (inst["ey_ref"] - ey) ** 2 + p["w_epsi"] * epsi**2
              + p["w_sdot"] * (sdot - inst["sdot_ref"]) ** 2)
    pv, pw = inst["v_prev"], inst["w_prev"]
    for k in range(nc):
        v, w = x[2 * k], x[2 * k + 1]
        j += p["w_du"] * ((v - pv) ** 2 + (w - pw) ** 2)
        pv, pw = v, w
    return j, sdots


def solve(p, inst):
    nc = p["nc"]
    bounds = [(p["v_min"], p["v_max"]), (p["w_min"], p["w_max"])] * nc
    cons = []
    vw = p.get("wheel_speed_max")
    if vw is not None:
        hb = 0.5 * p["wheel_base"]
        rows = []
        for k in range(nc):
            for sv, sw in ((1, 1), (-1, -1), (1, -1), (-1, 1)):
                r = np.zeros(2 * nc)
                r[2 * k], r[2 * k + 1] = -sv, -sw * hb
                rows.append(r)
        a = np.array(rows)
        cons.append({"type": "ineq", "fun": lambda x, a=a: vw + a @ x, "jac": lambda x, a=a: a})
    if p["sdot_min"] > 0.0:
        cons.append({"type": "ineq",
                     "fun": lambda x: np.array(rollout(p, inst, x)[1]) - p["sdot_min"]})
    v0 = min(max(inst["v_prev"], p["v_min"]), p["v_max"])
    w0 = min(max(inst["w_prev"], p["w_min"]), p["w_max"])
    x0 = np.array([v0, w0] * nc)
    return minimize(lambda x: rollout(p, inst, x)[0], x0, method="SLSQP", bounds=bounds,
                    constraints=cons)


def feasible(p, inst, x):
    ok = all(p["v_min"] - 1e-6 <= x[2 * k] <= p["v_max"] + 1e-6
             and p["w_min"] - 1e-6 <= x[2 * k + 1] <= p["w_max"] + 1e-6 for k in range(p["nc"]))
    vw = p.get("wheel_speed_max")
    if vw is not None:
        hb = 0.5 * p["wheel_base"]
        ok &= all(abs(x[2 * k]) + abs(x[2 * k + 1] * hb) <= vw + 1e-6 for k in range(p["nc"]))
    j, sdots = rollout(p, inst, x)
    ok &= j < OUT_OF_DOMAIN and all(s >= p["sdot_min"] * (1 - 1e-6) for s in sdots)
    return bool(ok)


def main():
    path = sys.argv[1]
    with open(path) as f:
        episodes = [json.loads(line) for line in f if line.strip()]
    for e in episodes:
        p, inst = e["params"], e["steps"][-1]
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            r = solve(p, inst)
            times.append((time.perf_counter() - t0) * 1e6)
        j = rollout(p, inst, r.x)[0]
        print(json.dumps({"name": e["name"], "us": times, "objective": j,
                          "feasible": feasible(p, inst, r.x), "nit": int(r.nit),
                          "success": bool(r.success)}), flush=True)


if __name__ == "__main__":
    main()
