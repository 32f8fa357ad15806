//! Hard MPC instances, both QP solvers and SciPy's SLSQP in one run:
//! `cargo bench --bench mpc_hard`.
//!
//! The instances are the shipped set `src/mpc/hard_instances.jsonl`, drawn from `spfc sim`
//! runs (w or a wheel at its limit, the failure scenario's held agent, heading errors near the
//! align threshold, curvature changes within the horizon; see `src/mpc/hard.rs`). Each episode
//! is replayed from a reset so that its hard instance gets the warm start it had in the closed
//! loop ("warm"), and the hard instance is also solved alone from a reset ("cold"). Only the
//! hard instance is timed, `PASSES` times; "best" takes per instance the fastest pass first (the
//! same work with preemption by other processes filtered out), "all" is every timed solve.
//! "gap" is the objective's excess over the best known cost, relative.
//!
//! SLSQP (`scripts/slsqp_hard.py`) solves the same problem on the same instances when a Python
//! with SciPy is found: `$SPFC_PYTHON`, else `target/slsqp-venv/bin/python`, else `python3`.

use spfc_core::mpc::{Episode, HARD_INSTANCES, Mpc, MpcParams, QpSolver, parse_episodes};
use std::process::Command;
use std::time::Instant;

const PASSES: usize = 7;

/// (median, p99, max).
fn quantiles(t: &mut [f64]) -> (f64, f64, f64) {
    t.sort_by(|a, b| a.total_cmp(b));
    let n = t.len();
    (t[n / 2], t[((n * 99) / 100).min(n - 1)], t[n - 1])
}

struct Row {
    best: Vec<f64>,
    all: Vec<f64>,
    sqp: Vec<usize>,
    qp: Vec<u32>,
    fallbacks: u32,
    gaps: Vec<f64>,
}

fn run(episodes: &[Episode], solver: QpSolver, max_iterations: Option<usize>, cold: bool) -> Row {
    let mut mpcs: Vec<Mpc> = episodes
        .iter()
        .map(|e| {
            let mut p = MpcParams {
                qp_solver: solver,
                ..e.params.clone()
            };
            if let Some(m) = max_iterations {
                p.max_iterations = m;
            }
            Mpc::new(p).unwrap()
        })
        .collect();
    let n = episodes.len();
    let mut row = Row {
        best: vec![f64::INFINITY; n],
        all: Vec::with_capacity(n * PASSES),
        sqp: vec![0; n],
        qp: vec![0; n],
        fallbacks: 0,
        gaps: vec![0.0; n],
    };
    for pass in 0..PASSES {
        for (i, (e, mpc)) in episodes.iter().zip(&mut mpcs).enumerate() {
            mpc.reset();
            if !cold {
                for s in &e.steps[..e.steps.len() - 1] {
                    mpc.solve(&s.input());
                }
            }
            let input = e.hard().input();
            let t = Instant::now();
            let sol = mpc.solve(&input);
            let us = t.elapsed().as_secs_f64() * 1e6;
            row.all.push(us);
            row.best[i] = row.best[i].min(us);
            if pass == 0 {
                row.sqp[i] = sol.iterations;
                row.qp[i] = sol.qp_iterations;
                row.fallbacks += sol.qp_fallbacks;
                row.gaps[i] = (sol.objective - e.best_objective) / e.best_objective.max(1e-9);
            }
        }
    }
    row
}

/// SLSQP on one episode.
struct Slsqp {
    /// Wall time of each repeat, µs.
    us: Vec<f64>,
    objective: f64,
    feasible: bool,
    nit: u32,
}

/// SLSQP's figures per episode, or why there are none.
fn slsqp(n: usize) -> Result<Vec<Slsqp>, String> {
    let root = env!("CARGO_MANIFEST_DIR");
    let venv = format!("{root}/target/slsqp-venv/bin/python");
    let python = std::env::var("SPFC_PYTHON").unwrap_or_else(|_| {
        if std::path::Path::new(&venv).exists() {
            venv
        } else {
            "python3".into()
        }
    });
    let out = Command::new(&python)
        .arg(format!("{root}/scripts/slsqp_hard.py"))
        .arg(format!("{root}/src/mpc/hard_instances.jsonl"))
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{python} scripts/slsqp_hard.py: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<_> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).map_err(|e| e.to_string())?;
            let us = v["us"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            Ok(Slsqp {
                us,
                objective: v["objective"].as_f64().unwrap_or(f64::NAN),
                feasible: v["feasible"].as_bool().unwrap_or(false),
                nit: v["nit"].as_u64().unwrap_or(0) as u32,
            })
        })
        .collect::<Result<_, String>>()?;
    if rows.len() != n {
        return Err(format!("{} results for {n} episodes", rows.len()));
    }
    Ok(rows)
}

fn print_row(name: &str, start: &str, r: &mut Row) {
    let b = quantiles(&mut r.best.clone());
    let a = quantiles(&mut r.all);
    let mean_sqp = r.sqp.iter().sum::<usize>() as f64 / r.sqp.len() as f64;
    let mean_qp = r.qp.iter().sum::<u32>() as f64 / r.qp.len() as f64;
    let worst_gap = r.gaps.iter().fold(f64::NEG_INFINITY, |m, &g| m.max(g));
    println!(
        "{name:<22} {start:>5} | {:>7.1} {:>7.1} {:>7.1} | {:>7.1} {:>7.1} {:>7.1} | {:>5.2} {:>4} | {:>6.1} {:>5} | {:>4} | {:>9.1e}",
        b.0,
        b.1,
        b.2,
        a.0,
        a.1,
        a.2,
        mean_sqp,
        r.sqp.iter().max().unwrap_or(&0),
        mean_qp,
        r.qp.iter().max().unwrap_or(&0),
        r.fallbacks,
        worst_gap
    );
}

fn main() {
    let episodes = parse_episodes(HARD_INSTANCES).expect("the shipped hard set parses");
    let n = episodes.len();
    let mut count = std::collections::BTreeMap::new();
    for e in &episodes {
        for l in &e.labels {
            *count.entry(l.as_str()).or_insert(0) += 1;
        }
    }
    println!("{n} hard instances {count:?}, {PASSES} passes; times in µs");
    println!(
        "{:<22} {:>5} | {:^23} | {:^23} | {:^10} | {:^12} | {:>4} | {:>9}",
        "solver", "start", "best of passes", "all solves", "SQP it", "QP it", "fb", "worst gap"
    );
    println!(
        "{:<28} | {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7} | {:>5} {:>4} | {:>6} {:>5} |",
        "", "median", "p99", "max", "median", "p99", "max", "mean", "max", "mean", "max"
    );
    let mut ours_warm = None;
    for (name, solver, budget) in [
        ("active set", QpSolver::ActiveSet, None),
        ("Clarabel", QpSolver::Clarabel, None),
        ("active set, 1 QP (RTI)", QpSolver::ActiveSet, Some(1)),
        ("active set, ≤ 3 QPs", QpSolver::ActiveSet, Some(3)),
    ] {
        for cold in [false, true] {
            let mut r = run(&episodes, solver, budget, cold);
            print_row(name, if cold { "cold" } else { "warm" }, &mut r);
            if solver == QpSolver::ActiveSet && budget.is_none() && !cold {
                ours_warm = Some(r.best.clone());
            }
        }
    }
    match slsqp(n) {
        Ok(rows) => {
            let mut best: Vec<f64> = rows
                .iter()
                .map(|r| r.us.iter().copied().fold(f64::INFINITY, f64::min))
                .collect();
            let mut all: Vec<f64> = rows.iter().flat_map(|r| r.us.iter().copied()).collect();
            let b = quantiles(&mut best.clone());
            let a = quantiles(&mut all);
            let infeasible = rows.iter().filter(|r| !r.feasible).count();
            let gaps: Vec<f64> = rows
                .iter()
                .zip(&episodes)
                .filter(|(r, _)| r.feasible)
                .map(|(r, e)| (r.objective - e.best_objective) / e.best_objective.max(1e-9))
                .collect();
            let worst = gaps.iter().fold(f64::NEG_INFINITY, |m, &g| m.max(g));
            let mean_nit = rows.iter().map(|r| r.nit as f64).sum::<f64>() / n as f64;
            println!(
                "{:<22} {:>5} | {:>7.0} {:>7.0} {:>7.0} | {:>7.0} {:>7.0} {:>7.0} | {:>5.1} {:>4} | {:>6} {:>5} | {:>4} | {:>9.1e}  ({infeasible} infeasible)",
                "SciPy SLSQP",
                "held",
                b.0,
                b.1,
                b.2,
                a.0,
                a.1,
                a.2,
                mean_nit,
                rows.iter().map(|r| r.nit).max().unwrap_or(0),
                "-",
                "-",
                "-",
                worst
            );
            if let Some(ours) = ours_warm {
                let mut ratio: Vec<f64> = best.iter().zip(&ours).map(|(s, o)| s / o).collect();
                let r = quantiles(&mut ratio);
                let ob = quantiles(&mut ours.clone());
                println!(
                    "SLSQP / active set (warm, best of passes): median of medians {:.0}×; \
                     per instance median {:.0}×, worst (smallest) {:.0}×",
                    quantiles(&mut best).0 / ob.0,
                    r.0,
                    ratio.iter().copied().fold(f64::INFINITY, f64::min)
                );
            }
        }
        Err(why) => println!("SLSQP: SKIPPED: {why}"),
    }
}
