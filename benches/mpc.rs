//! MPC solve-time benchmark: `cargo bench --bench mpc` (add `-- 5` to run only Np = 5), with
//! the default active-set QP solver and with every QP on Clarabel.
//!
//! Instances come from closed-loop runs along a Dubins-like path (left arc π/2, straight 1 m,
//! right arc π, straight 2 m; R = 0.5 m, κ = ±2): three agents in lanes e_y,ref = 0, +0.25,
//! −0.25 m, each starting off its lane and at rest, with a unicycle integrated at 1 ms. For
//! each Np = Nc = 5, 20 and 50 the loop is closed with that controller, then the recorded
//! states are solved again, in order, warm-started as in the executive ("warm"), and each from
//! scratch ("cold").
//!
//! Every instance sequence is solved `PASSES` times. "all" figures are over every timed solve;
//! "best" figures take, per instance, the fastest of its passes first: the same work, with
//! preemption by other processes on a shared machine filtered out.

use spfc_core::mpc::{Mpc, MpcInput, MpcParams, QpSolver};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::time::Instant;

const R: f64 = 0.5;
const PATH_LEN: f64 = R * PI / 2.0 + 1.0 + R * PI + 2.0;
const SDOT_REF: f64 = 0.2;
const PASSES: usize = 7;

/// κ(s) of the path.
fn kappa_at(s: f64) -> f64 {
    let (a1, l1, a2) = (R * PI / 2.0, 1.0, R * PI);
    if s < a1 {
        1.0 / R
    } else if s < a1 + l1 {
        0.0
    } else if s < a1 + l1 + a2 {
        -1.0 / R
    } else {
        0.0
    }
}

#[derive(Clone, Copy)]
struct Sample {
    s: f64,
    ey: f64,
    epsi: f64,
    prev: (f64, f64),
    ey_ref: f64,
}

/// Closed loop with the Np = Nc = `np` controller; returns the state met at every period.
fn record(np: usize, ey_ref: f64, ey0: f64, epsi0: f64) -> Vec<Sample> {
    let p = MpcParams {
        np,
        nc: np,
        ..Default::default()
    };
    let mut mpc = Mpc::new(p.clone()).unwrap();
    let (mut s, mut ey, mut epsi) = (0.0, ey0, epsi0);
    let mut prev = (0.0, 0.0);
    let mut kappa = vec![0.0; p.np];
    let mut out = Vec::new();
    while s < PATH_LEN - 0.6 && out.len() < 2000 {
        for (i, k) in kappa.iter_mut().enumerate() {
            *k = kappa_at(s + i as f64 * p.ds);
        }
        out.push(Sample {
            s,
            ey,
            epsi,
            prev,
            ey_ref,
        });
        let sol = mpc.solve(&MpcInput {
            kappa: &kappa,
            ey,
            epsi,
            v_prev: prev.0,
            w_prev: prev.1,
            sdot_ref: SDOT_REF,
            sdot_ref_profile: &[],
            ey_ref,
        });
        let (v, w) = (sol.v, sol.w);
        for _ in 0..100 {
            let k = kappa_at(s);
            let sdot = v * epsi.cos() / (1.0 - k * ey);
            s += 1e-3 * sdot;
            ey += 1e-3 * v * epsi.sin();
            epsi += 1e-3 * (w - k * sdot);
        }
        prev = (v, w);
    }
    out
}

struct Figures {
    all: (f64, f64, f64),
    best: (f64, f64, f64),
    mean_iter: f64,
    ipm_per_qp: f64,
    statuses: BTreeMap<&'static str, usize>,
}

/// (median, p99, max) of `t`.
fn quantiles(t: &mut [f64]) -> (f64, f64, f64) {
    t.sort_by(|a, b| a.total_cmp(b));
    let n = t.len();
    (t[n / 2], t[(n * 99) / 100], t[n - 1])
}

fn run(np: usize, runs: &[Vec<Sample>], cold: bool, qp_solver: QpSolver) -> Figures {
    let p = MpcParams {
        np,
        nc: np,
        qp_solver,
        ..Default::default()
    };
    let mut mpc = Mpc::new(p.clone()).unwrap();
    let mut kappa = vec![0.0; np];
    let n: usize = runs.iter().map(|r| r.len()).sum();
    let mut best = vec![f64::INFINITY; n];
    let mut all = Vec::with_capacity(n * PASSES);
    let (mut iters, mut ipm) = (0usize, 0usize);
    let mut statuses = BTreeMap::new();
    for pass in 0..PASSES {
        let mut idx = 0;
        for run in runs {
            mpc.reset();
            for x in run {
                for (i, k) in kappa.iter_mut().enumerate() {
                    *k = kappa_at(x.s + i as f64 * p.ds);
                }
                let input = MpcInput {
                    kappa: &kappa,
                    ey: x.ey,
                    epsi: x.epsi,
                    v_prev: x.prev.0,
                    w_prev: x.prev.1,
                    sdot_ref: SDOT_REF,
                    sdot_ref_profile: &[],
                    ey_ref: x.ey_ref,
                };
                if cold {
                    mpc.reset();
                }
                let t = Instant::now();
                let sol = mpc.solve(&input);
                let us = t.elapsed().as_secs_f64() * 1e6;
                all.push(us);
                best[idx] = best[idx].min(us);
                idx += 1;
                if pass == 0 {
                    iters += sol.iterations;
                    ipm += sol.qp_iterations as usize;
                    *statuses.entry(sol.status.as_str()).or_insert(0) += 1;
                }
            }
        }
    }
    Figures {
        all: quantiles(&mut all),
        best: quantiles(&mut best),
        mean_iter: iters as f64 / n as f64,
        ipm_per_qp: ipm as f64 / iters.max(1) as f64,
        statuses,
    }
}

fn main() {
    println!(
        "3 closed-loop runs per Np along a {PATH_LEN:.2} m Dubins-like path, {PASSES} passes \
         over their instances; times in µs"
    );
    println!(
        "{:>4} {:>5} {:>10} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} | {:>8} {:>7}  statuses",
        "Np", "start", "QP", "median", "p99", "max", "median", "p99", "max", "SQP it", "it/QP"
    );
    println!(
        "{:>22} | {:^26} | {:^26} |",
        "", "all solves", "best of passes"
    );
    let only: Option<usize> = std::env::args().skip(1).find_map(|a| a.parse().ok());
    for np in [5, 20, 50] {
        if only.is_some_and(|o| o != np) {
            continue;
        }
        let runs = vec![
            record(np, 0.0, 0.1, 0.1),
            record(np, 0.25, 0.0, 0.0),
            record(np, -0.25, 0.05, -0.1),
        ];
        for (cold, solver) in [false, true]
            .into_iter()
            .flat_map(|c| [(c, QpSolver::ActiveSet), (c, QpSolver::Clarabel)])
        {
            let f = run(np, &runs, cold, solver);
            println!(
                "{np:>4} {:>5} {:>10} | {:>8.1} {:>8.1} {:>8.1} | {:>8.1} {:>8.1} {:>8.1} | {:>8.2} {:>7.2}  {:?}",
                if cold { "cold" } else { "warm" },
                match solver {
                    QpSolver::ActiveSet => "active set",
                    QpSolver::Clarabel => "Clarabel",
                },
                f.all.0,
                f.all.1,
                f.all.2,
                f.best.0,
                f.best.1,
                f.best.2,
                f.mean_iter,
                f.ipm_per_qp,
                f.statuses
            );
        }
    }
}
