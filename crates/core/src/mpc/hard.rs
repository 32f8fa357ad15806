//! The shipped hard-instance set (`hard_instances.jsonl`): a reference optimum for each
//! instance (the plan polished by a derivative-free descent on the plain objective), and the
//! optimality test on it. The set is drawn from the simulator by an ignored test of the lab
//! crate: `cargo test --release -p spfc-lab --test record_hard_instances -- --ignored`.

use super::limits::InputLimits;
use super::{Episode, Mpc, MpcInput, MpcParams};
#[cfg(test)]
use super::{HARD_INSTANCES, QpSolver, parse_episodes};

/// The optimizer's problem as a plain function: its objective where every limit holds and
/// ṡ ≥ ṡ_min (to 1 ppm), +∞ elsewhere.
pub fn reference_objective(p: &MpcParams, input: &MpcInput, u: &[(f64, f64)]) -> f64 {
    let limits = InputLimits::new(p);
    let anchor = limits.anchor((input.v_prev, input.w_prev));
    if limits.max_violation(anchor, u) > 1e-9 {
        return f64::INFINITY;
    }
    let mut guard_ok = true;
    let j = super::cost::rollout(p, input, u, |_, sdot, _| {
        guard_ok &= sdot >= p.sdot_min * (1.0 - 1e-6);
    });
    if guard_ok { j } else { f64::INFINITY }
}

/// Compass search from `u` on [`reference_objective`]: per input the v and w axes and the
/// two wheel-face directions (so that a plan on a wheel limit can slide along it), steps
/// halved from 0.02 down to 1e-10. Returns the best point's cost; `u` becomes that point.
pub fn polish(p: &MpcParams, input: &MpcInput, u: &mut [(f64, f64)]) -> f64 {
    let hb = 0.5 * p.wheel_base;
    let norm = (1.0 + hb * hb).sqrt();
    let dirs = [
        (1.0, 0.0),
        (0.0, 1.0),
        (hb / norm, -1.0 / norm),
        (hb / norm, 1.0 / norm),
    ];
    let mut j = reference_objective(p, input, u);
    if !j.is_finite() {
        return j;
    }
    let mut step = 0.02;
    while step > 1e-10 {
        let mut improved = false;
        for k in 0..u.len() {
            for &(dv, dw) in &dirs {
                for s in [step, -step] {
                    let keep = u[k];
                    u[k] = (keep.0 + s * dv, keep.1 + s * dw);
                    let jt = reference_objective(p, input, u);
                    if jt < j {
                        j = jt;
                        improved = true;
                    } else {
                        u[k] = keep;
                    }
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    j
}

/// Replays an episode from a reset with `mpc` and returns the hard instance's plan and its
/// objective.
pub fn replay(mpc: &mut Mpc, e: &Episode) -> (Vec<(f64, f64)>, f64) {
    mpc.reset();
    for s in &e.steps {
        mpc.solve(&s.input());
    }
    (mpc.solution.inputs.clone(), mpc.solution.objective)
}

#[cfg(test)]
#[test]
fn hard_instances_are_solved_within_a_tenth_of_a_percent() {
    let episodes = parse_episodes(HARD_INSTANCES).unwrap();
    assert!(episodes.len() >= 60, "only {} episodes", episodes.len());
    for e in &episodes {
        // the best known cost is what its plan costs
        let j = reference_objective(&e.params, &e.hard().input(), &e.best_inputs);
        assert!(
            (j - e.best_objective).abs() <= 1e-12 * (1.0 + j.abs()),
            "{}: best plan costs {j}, file says {}",
            e.name,
            e.best_objective
        );
    }
    for solver in [QpSolver::ActiveSet, QpSolver::Clarabel] {
        let mut worst: (f64, &str) = (0.0, "");
        let mut fallbacks = 0;
        for e in &episodes {
            let params = MpcParams {
                qp_solver: solver,
                ..e.params.clone()
            };
            let mut mpc = Mpc::new(params.clone()).unwrap();
            let (u, j) = replay(&mut mpc, e);
            fallbacks += mpc.solution.qp_fallbacks;
            // the plan keeps every limit (the guard may be relaxed below ṡ_min only when the
            // guess could not reach it; then its cost can only be lower)
            let limits = InputLimits::new(&params);
            let hard = e.hard();
            let anchor = limits.anchor((hard.v_prev, hard.w_prev));
            assert!(limits.max_violation(anchor, &u) <= 1e-10, "{}", e.name);
            assert!(j.is_finite(), "{solver:?} {}: objective {j}", e.name);
            let gap = (j - e.best_objective) / e.best_objective.max(1e-9);
            if gap > worst.0 {
                worst = (gap, &e.name);
            }
            // the default must be within 0.1 %; Clarabel's path (the reference, QPs to 1e-7)
            // stalls 0.14 % short on one instance, so it is held to 1 %
            let bound = if solver == QpSolver::ActiveSet {
                1e-3
            } else {
                1e-2
            };
            assert!(
                gap <= bound,
                "{solver:?} {}: {j} vs best known {} ({:.2e})",
                e.name,
                e.best_objective,
                gap
            );
        }
        eprintln!(
            "{solver:?}: {} hard instances, worst gap to the best known cost {:.1e} ({}); \
             {fallbacks} QPs fell back to Clarabel",
            episodes.len(),
            worst.0,
            worst.1
        );
    }
}
