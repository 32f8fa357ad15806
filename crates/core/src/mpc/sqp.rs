//! Sequential quadratic programming on the spatial MPC problem, globalised by a backtracking
//! line search on the exact (unwrapped) nonlinear cost.
//!
//! Each iteration linearises the model of `model.rs` along the current input sequence ū and
//! solves the Gauss–Newton QP in the deviations z = (δu_0..δu_{Nc−1}, δx_1..δx_Np):
//!
//! ```text
//! minimise   ½ ‖r̄ + R z‖²                     (R: Jacobian of the least-squares residuals)
//! subject to δx_{k+1} = F_x,k δx_k + F_u,k δu_{j(k)}     (linearised dynamics, δx_0 = 0)
//!            ū_k + δu_k within boxes, wheel polytope, rate limits   (exact: they are linear)
//!            ṡ̄_i + ∇ṡ_i · z ≥ min(ṡ_floor,i, ṡ̄_i)                (the ṡ guard, linearised)
//! ```
//!
//! with j(k) = min(k, Nc−1). By default (`QpSolver::ActiveSet`, 2·Nc ≤ 64) the states are
//! eliminated (`condensed.rs`) and the dense QP in δu goes to the dual active set of
//! `active_set.rs`; Clarabel takes this banded form (an iteration O(Np)) when chosen, for long
//! control horizons, and for any QP the active set fails on. The residuals are
//! √W_ey (e_y,k − e_y,ref), √W_eψ e_ψ,k (k = 1..Np), √W_ṡ (ṡ_i − ṡ_ref) (i = 0..Np−1) and
//! √W_du Δv_k, √W_du Δw_k (k = 0..Nc−1), exactly the thesis's terms.
//!
//! Every trial point ū + α δu is first made exactly feasible (`make_feasible`: projected onto
//! the linear limits, v raised where a predicted ṡ would fall below its floor), then accepted
//! when it satisfies the Armijo condition on the true cost; after a full step the line search
//! also tries 2δu, 4δu, 8δu while they keep lowering the cost (Gauss–Newton's full steps fall
//! short by a steady factor in the large-residual regime). Every accepted step therefore
//! lowers the exact cost and keeps every constraint. The iteration stops when the QP predicts
//! a decrease below `tolerance`·(1 + J) and the full step achieved at least half of it, when no
//! step length is accepted (`Stalled`), or on the iteration budget.
//!
//! The ṡ guard (docs/concepts/method.md §9.8): ṡ_floor,i = min(ṡ_min, ṡ_i of the initial guess). When the
//! guess satisfies ṡ ≥ ṡ_min (the normal case) the guard is the hard bound ṡ ≥ ṡ_min (to
//! 1 ppm); when it cannot (starting from rest under a rate limit) it only forbids braking
//! further.
//!
//! Warm start: the previous plan advanced by the distance covered since (ṡ_0·period), and by
//! the whole steps either side, each with w corrected to steer back onto the states that plan
//! predicted; the best of these, or the cold guess when none satisfies the guard.

use super::active_set::AsOutcome;
use super::condensed::Condensed;
use super::cost;
use super::limits::InputLimits;
use super::model::{self, State, StepJacobian};
use super::qp::{PatternRecorder, Qp, QpOutcome, QpSettings, QpSink};
use super::{MpcError, MpcInput, MpcParams, MpcSolution, MpcStatus, Plan, PredictedStep, QpSolver};

/// Armijo sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
/// Halvings of the step before the line search gives up (α ≥ 2⁻²⁰).
const MAX_BACKTRACK: usize = 20;
/// Doublings of the step beyond the full QP step at most (α ≤ 2³).
const MAX_EXTRAPOLATION: usize = 3;
/// Relative slack on the ṡ floor in the line search: `make_feasible` aims at the floor plus
/// `GUARD_MARGIN`, in a few fixed-point passes, and lands within this.
const GUARD_SLACK: f64 = 1e-6;
const GUARD_MARGIN: f64 = 1e-7;
/// Clarabel's settings for the SQP's QPs: the line search judges every step on the true
/// cost, so a 1e-7 solution is plenty, and iterative refinement (a third of the QP time) buys
/// nothing measurable here (the optimality test passes identically without it).
const QP_SETTINGS: QpSettings = QpSettings {
    max_iter: 50,
    tol: 1e-7,
    refine: false,
};
/// Damping added to the input block of the Gauss–Newton Hessian, so that it stays positive
/// definite with W_du = 0.
pub(super) const INPUT_DAMPING: f64 = 1e-9;
/// The condensed QP's Hessian is dense in 2·Nc variables (O(Nc²) memory, O(Nc³) to factor);
/// beyond this many Clarabel's banded form takes the QPs (`cargo bench --bench mpc`: at
/// 2·Nc = 40 the active set is 3× faster than Clarabel, at 100 it is 1.1–1.3× slower).
pub const ACTIVE_SET_MAX_VARS: usize = 64;

/// The optimizer: its QP, its iterate and every buffer, sized once.
pub(crate) struct Sqp {
    p: MpcParams,
    limits: InputLimits,
    /// Clarabel on the sparse QP: the reference, and the fallback of the active set.
    qp: Qp,
    /// The condensed QP for the active set (`None`: Clarabel takes every QP).
    dense: Option<Condensed>,
    /// The QP's step in the inputs, δu_0..δu_{Nc−1} as (δv, δw) pairs flattened.
    dz: Vec<f64>,
    /// The iterate ū, the line search's base point and its trial point.
    u: Vec<(f64, f64)>,
    base: Vec<(f64, f64)>,
    trial: Vec<(f64, f64)>,
    /// Linearisation along ū: Jacobians of step i, and the state x_i it starts from.
    lin: Vec<StepJacobian>,
    xs: Vec<State>,
    /// ṡ along the trial point; the floors of the guard.
    trial_sdot: Vec<f64>,
    floor: Vec<f64>,
    /// The last returned plan and its ṡ_0, for the warm start and the shifted fallback.
    prev: Vec<(f64, f64)>,
    /// The states that plan predicted, at steps 0..=Np (NaN when unknown).
    prev_x: Vec<State>,
    prev_sdot0: f64,
    has_prev: bool,
}

/// What the QP is built from (`input: None`: the all-zero data of the pattern pass).
pub(super) struct Data<'a> {
    pub(super) p: &'a MpcParams,
    pub(super) limits: &'a InputLimits,
    pub(super) input: Option<&'a MpcInput<'a>>,
    pub(super) u: &'a [(f64, f64)],
    pub(super) lin: &'a [StepJacobian],
    pub(super) xs: &'a [State],
    pub(super) floor: &'a [f64],
    pub(super) anchor: (f64, f64),
}

/// One QP's answer as the SQP uses it.
struct QpStep {
    /// The model's predicted decrease of J and J's slope along the step.
    predicted: f64,
    slope: f64,
}

impl Sqp {
    pub(crate) fn new(p: MpcParams) -> Result<Self, MpcError> {
        p.validate()?;
        let limits = InputLimits::new(&p);
        let (np, nc) = (p.np, p.nc);
        let u = vec![(p.v_min, 0.0); nc];
        let lin = vec![StepJacobian::default(); np];
        let xs = vec![State::zeros(); np + 1];
        let floor = vec![0.0; np];
        let mut rec = PatternRecorder::default();
        let data = Data {
            p: &p,
            limits: &limits,
            input: None,
            u: &u,
            lin: &lin,
            xs: &xs,
            floor: &floor,
            anchor: (p.v_min, 0.0),
        };
        let n_ineq = assemble(&data, &mut rec) - 2 * np;
        let qp =
            Qp::new(2 * nc + 2 * np, 2 * np, n_ineq, rec, QP_SETTINGS).map_err(MpcError::Solver)?;
        let dense =
            (p.qp_solver == QpSolver::ActiveSet && 2 * nc <= ACTIVE_SET_MAX_VARS).then(|| {
                let mut planes = [super::limits::HalfPlane {
                    a: [0.0; 2],
                    c: 0.0,
                }; super::limits::MAX_PLANES];
                let per_input = limits.planes(Some((p.v_min, 0.0)), &mut planes) - 4;
                Condensed::new(np, nc, per_input)
            });
        Ok(Sqp {
            dense,
            dz: vec![0.0; 2 * nc],
            trial: u.clone(),
            base: u.clone(),
            prev: u.clone(),
            u,
            lin,
            xs,
            trial_sdot: vec![0.0; np],
            floor,
            prev_x: vec![State::repeat(f64::NAN); np + 1],
            prev_sdot0: 0.0,
            has_prev: false,
            limits,
            qp,
            p,
        })
    }

    pub(crate) fn params(&self) -> &MpcParams {
        &self.p
    }

    /// Whether the next solve starts from a previous plan.
    pub(crate) fn has_prev(&self) -> bool {
        self.has_prev
    }

    /// Forgets the previous plan: the next solve starts cold.
    pub(crate) fn reset(&mut self) {
        self.has_prev = false;
    }

    /// Solves one instance into `out` (sized for these parameters). Never panics; allocates
    /// nothing outside Clarabel.
    pub(crate) fn solve(&mut self, input: &MpcInput, out: &mut MpcSolution) {
        out.iterations = 0;
        out.qp_iterations = 0;
        out.qp_fallbacks = 0;
        out.guess_cost = f64::NAN;
        out.guess_objective = f64::NAN;
        if !input_is_valid(&self.p, input) {
            return self.fallback(input, None, MpcStatus::InvalidInput, out);
        }
        let anchor = self.limits.anchor((input.v_prev, input.w_prev));
        let Some(j_guess) = self.initial_guess(input, anchor) else {
            return self.fallback(input, Some(anchor), MpcStatus::OutOfDomain, out);
        };
        out.guess_objective = j_guess;
        out.guess_cost = cost::thesis_cost(&self.p, input, &self.u);
        {
            // the guard's floors come from the guess's ṡ, now in trial_sdot
            let sdot_min = self.p.sdot_min;
            for (f, &s) in self.floor.iter_mut().zip(&self.trial_sdot) {
                *f = sdot_min.min(s);
            }
        }
        let mut j = j_guess;
        let mut status = MpcStatus::BudgetExhausted;

        for _ in 0..self.p.max_iterations {
            if !self.linearise(input) {
                // cannot happen for an accepted iterate (its cost was finite)
                return self.fallback(input, Some(anchor), MpcStatus::SolverFailedShifted, out);
            }
            out.iterations += 1;
            let Some(QpStep { predicted, slope }) = self.solve_qp(input, anchor, out) else {
                return self.fallback(input, Some(anchor), MpcStatus::SolverFailedShifted, out);
            };
            let small = predicted <= self.p.tolerance * (1.0 + j);
            if predicted.is_nan() || predicted <= 1e-14 * (1.0 + j) {
                // nothing left to gain (or a QP answer not worth following)
                status = if small {
                    MpcStatus::Solved
                } else {
                    MpcStatus::Stalled
                };
                break;
            }
            match self.line_search(input, anchor, j, slope) {
                Some((j_new, alpha)) => {
                    let achieved = j - j_new;
                    j = j_new;
                    // converged: the model predicted little and the full step delivered it
                    if small && alpha >= 1.0 && achieved >= 0.5 * predicted {
                        status = MpcStatus::Solved;
                        break;
                    }
                }
                None => {
                    status = if small {
                        MpcStatus::Solved
                    } else {
                        MpcStatus::Stalled
                    };
                    break;
                }
            }
        }
        self.finish(input, status, out);
    }

    /// Solves the QP along the current linearisation into `dz`: the active set on the
    /// condensed form when it is on, Clarabel when it is off or fails. `None` when no solver
    /// has an answer.
    fn solve_qp(
        &mut self,
        input: &MpcInput,
        anchor: (f64, f64),
        out: &mut MpcSolution,
    ) -> Option<QpStep> {
        let data = Data {
            p: &self.p,
            limits: &self.limits,
            input: Some(input),
            u: &self.u,
            lin: &self.lin,
            xs: &self.xs,
            floor: &self.floor,
            anchor,
        };
        // ½zᵀPz + qᵀz = ½(‖r̄ + Rz‖² − ‖r̄‖²): the model's decrease of J = ‖r‖² is
        // −2·objective, and J's slope along z is 2·qᵀz = 2·(objective − ½zᵀPz).
        if let Some(c) = &mut self.dense {
            c.build(&data);
            let outcome = c.qp.solve();
            out.qp_iterations += c.qp.iterations();
            if outcome == AsOutcome::Solved {
                let z = c.qp.x();
                self.dz.copy_from_slice(z);
                return Some(QpStep {
                    predicted: -2.0 * c.qp.objective(z),
                    slope: 2.0 * c.qp.linear_term(z),
                });
            }
            out.qp_fallbacks += 1;
        }
        let mut w = self.qp.writer();
        assemble(&data, &mut w);
        if !w.finish() || self.qp.solve() == QpOutcome::Failed {
            out.qp_iterations += self.qp.iterations();
            return None;
        }
        out.qp_iterations += self.qp.iterations();
        let z = self.qp.x();
        self.dz.copy_from_slice(&z[..2 * self.p.nc]);
        Some(QpStep {
            predicted: -2.0 * self.qp.objective(z),
            slope: 2.0 * self.qp.linear_term(z),
        })
    }

    /// Puts the initial guess into `u` and its ṡ into `trial_sdot`; returns its objective,
    /// or `None` when no guess stays inside the model's domain. The warm guess (the previous
    /// plan shifted) is used when it can be made to satisfy the limits and ṡ ≥ ṡ_min;
    /// otherwise the better of it and the cold guess.
    fn initial_guess(&mut self, input: &MpcInput, anchor: (f64, f64)) -> Option<f64> {
        self.floor.fill(self.p.sdot_min);
        let mut best: Option<(f64, f64)> = None; // (guard shortfall, objective), kept in `base`
        if self.has_prev {
            // The plan moved on by ṡ_0·period; but when κ is sampled at points, the problem
            // itself only moves when a sample crosses a change of curvature, so the whole
            // steps either side are tried too (a rollout each).
            let sigma = self.prev_sdot0 * self.p.period / self.p.ds;
            let sigma = if sigma.is_finite() {
                sigma.clamp(0.0, self.p.nc as f64 - 1.0)
            } else {
                0.0
            };
            for (n, steps) in [sigma, sigma.floor(), sigma.ceil()].into_iter().enumerate() {
                if n > 0 && steps == sigma {
                    continue;
                }
                self.warm_guess(input, anchor, steps);
                self.make_feasible(input, anchor);
                let j = self.eval(input, true);
                if j.is_finite() {
                    let c = (self.guard_shortfall(), j);
                    if best.is_none_or(|b| c < b) {
                        best = Some(c);
                        self.base.copy_from_slice(&self.trial);
                    }
                }
            }
        }
        if !best.is_some_and(|b| b.0 == 0.0) {
            cold_guess(&self.p, &self.limits, input, anchor, &mut self.trial);
            self.make_feasible(input, anchor);
            let j = self.eval(input, true);
            if j.is_finite() {
                let c = (self.guard_shortfall(), j);
                if best.is_none_or(|b| c < b) {
                    best = Some(c);
                    self.base.copy_from_slice(&self.trial);
                }
            }
        }
        let (_, j) = best?;
        self.u.copy_from_slice(&self.base);
        self.eval(input, false); // trial_sdot ← the guess's ṡ
        Some(j)
    }

    /// A warm guess, into `trial`: the previous plan advanced by `steps`, with w corrected to steer back onto the states that plan predicted
    /// (the same critically damped law as the cold guess). Without the correction an
    /// open-loop plan over a long horizon drifts far from the new optimum: a 0.01 rad heading
    /// difference is 5 cm after 5 m.
    fn warm_guess(&mut self, input: &MpcInput, anchor: (f64, f64), steps: f64) {
        shift(&self.prev, steps, &mut self.trial);
        let l = GUESS_SETTLE;
        let mut x = State::new(input.ey, input.epsi);
        let mut before = anchor;
        for k in 0..self.p.nc {
            let kappa = input.kappa[k];
            let target = interpolate_state(&self.prev_x, k as f64 + steps);
            let (v, mut w) = self.trial[k];
            let a = 1.0 - kappa * x[0];
            let c = x[1].cos();
            if a > 0.0 && c > 0.0 && target.iter().all(|t| t.is_finite()) {
                let sdot = v * c / a;
                w += sdot * (-(x[0] - target[0]) / (l * l) - 2.0 * (x[1] - target[1]) / l);
            }
            let u = self.limits.project((v, w), Some(before));
            self.trial[k] = u;
            before = u;
            match model::step(&x, u.0, u.1, kappa, self.p.ds) {
                Some(st) => x = st.next,
                None => {
                    // the rest cannot be predicted: keep the shifted inputs, made feasible
                    for r in k + 1..self.p.nc {
                        let u = self.limits.project(self.trial[r], Some(before));
                        self.trial[r] = u;
                        before = u;
                    }
                    return;
                }
            }
        }
    }

    /// Objective of `u` (or of `trial`), with its ṡ into `trial_sdot`.
    fn eval(&mut self, input: &MpcInput, trial: bool) -> f64 {
        let seq = if trial { &self.trial } else { &self.u };
        let sd = &mut self.trial_sdot;
        cost::rollout(&self.p, input, seq, |i, s, _| sd[i] = s)
    }

    /// Σ max(0, ṡ_min − ṡ_i) over `trial_sdot`.
    fn guard_shortfall(&self) -> f64 {
        let m = self.p.sdot_min;
        self.trial_sdot.iter().map(|&s| (m - s).max(0.0)).sum()
    }

    /// Fills `lin` and `xs` along `u`; false if the prediction leaves the domain.
    fn linearise(&mut self, input: &MpcInput) -> bool {
        let (np, nc) = (self.p.np, self.p.nc);
        let mut x = State::new(input.ey, input.epsi);
        self.xs[0] = x;
        for i in 0..np {
            let (v, w) = self.u[i.min(nc - 1)];
            match model::step_jacobian(&x, v, w, input.kappa[i], self.p.ds) {
                Some(l) => {
                    self.lin[i] = l;
                    x = l.next;
                    self.xs[i + 1] = x;
                }
                None => return false,
            }
        }
        true
    }

    /// Backtracking from the full QP step, or extrapolating beyond it while that keeps
    /// lowering the cost (in the large-residual regime Gauss–Newton overestimates the
    /// curvature and its full steps fall short by a steady factor). On success `u` is the
    /// accepted point and its objective is returned.
    fn line_search(
        &mut self,
        input: &MpcInput,
        anchor: (f64, f64),
        j: f64,
        slope: f64,
    ) -> Option<(f64, f64)> {
        self.base.copy_from_slice(&self.u);
        let mut alpha = 1.0;
        let mut best = None;
        for _ in 0..=MAX_BACKTRACK {
            let jt = self.try_step(input, anchor, alpha);
            if jt <= j + ARMIJO * alpha * slope {
                std::mem::swap(&mut self.u, &mut self.trial);
                best = Some(jt);
                break;
            }
            alpha *= 0.5;
        }
        let mut best = best?;
        if alpha == 1.0 {
            let mut longer = alpha;
            for _ in 0..MAX_EXTRAPOLATION {
                longer *= 2.0;
                let jt = self.try_step(input, anchor, longer);
                if jt.is_nan() || jt >= best {
                    break;
                }
                std::mem::swap(&mut self.u, &mut self.trial);
                (best, alpha) = (jt, longer);
            }
        }
        Some((best, alpha))
    }

    /// Objective of `trial` = `base` + α·δu made feasible; +∞ if it leaves the model's
    /// domain or breaks the ṡ guard.
    fn try_step(&mut self, input: &MpcInput, anchor: (f64, f64), alpha: f64) -> f64 {
        {
            let z = &self.dz;
            for (k, t) in self.trial.iter_mut().enumerate() {
                let (v, w) = self.base[k];
                *t = (v + alpha * z[2 * k], w + alpha * z[2 * k + 1]);
            }
        }
        // the QP's constraints hold only to its tolerance, the guard only to first order
        self.make_feasible(input, anchor);
        let jt = self.eval(input, true);
        let guard_ok = self
            .trial_sdot
            .iter()
            .zip(&self.floor)
            .all(|(&s, &f)| s >= f * (1.0 - GUARD_SLACK));
        if jt.is_finite() && guard_ok {
            jt
        } else {
            f64::INFINITY
        }
    }

    /// Makes `trial` satisfy the linear limits exactly and, where it can, the ṡ guard: input
    /// by input, project onto the limits given its predecessor, then raise v just enough for
    /// every step that uses it to run at ṡ ≥ its floor (a secant search on v: ṡ is linear in
    /// v for a given state, nearly so once the state's dependence on v is included), within
    /// the limits. A feasible trial is left unchanged.
    fn make_feasible(&mut self, input: &MpcInput, anchor: (f64, f64)) {
        let (np, nc, ds) = (self.p.np, self.p.nc, self.p.ds);
        let guard = self.p.sdot_min > 0.0;
        let floor = &self.floor;
        let mut x = State::new(input.ey, input.epsi);
        let mut prev = anchor;
        for k in 0..nc {
            let steps = if k + 1 < nc { k..k + 1 } else { k..np };
            // min over the steps using u of ṡ_i / floor_i (0 if the prediction ends)
            let ratio = |u: (f64, f64)| {
                let mut r = f64::INFINITY;
                let mut xi = x;
                for i in steps.clone() {
                    match model::step(&xi, u.0, u.1, input.kappa[i], ds) {
                        Some(st) => {
                            if floor[i] > 0.0 {
                                r = r.min(st.sdot / floor[i]);
                            }
                            xi = st.next;
                        }
                        None => return 0.0,
                    }
                }
                r
            };
            let mut u = self.limits.project(self.trial[k], Some(prev));
            if guard {
                let target = 1.0 + GUARD_MARGIN;
                let mut lo = (u, ratio(u));
                if lo.1 > 0.0 && lo.1 < 1.0 {
                    // first a fixed-point step (exact if the states did not depend on v),
                    // then secant steps on v
                    let mut v_next = u.0 * target / lo.1;
                    for _ in 0..8 {
                        let cand = self.limits.project((v_next, u.1), Some(prev));
                        if cand.0.is_nan() || cand.0 <= lo.0.0 {
                            break; // the limits forbid raising v
                        }
                        let hi = (cand, ratio(cand));
                        if hi.1.is_nan() || hi.1 <= lo.1 {
                            break; // raising v does not help here
                        }
                        u = cand;
                        if hi.1 >= 1.0 {
                            break;
                        }
                        v_next = hi.0.0 + (target - hi.1) * (hi.0.0 - lo.0.0) / (hi.1 - lo.1);
                        lo = hi;
                    }
                }
            }
            self.trial[k] = u;
            prev = u;
            for i in steps {
                match model::step(&x, u.0, u.1, input.kappa[i], ds) {
                    Some(st) => x = st.next,
                    None => return, // the line search rejects this trial
                }
            }
        }
    }

    /// Writes the accepted iterate into `out` and remembers it as the plan.
    fn finish(&mut self, input: &MpcInput, status: MpcStatus, out: &mut MpcSolution) {
        out.status = status;
        out.plan = Plan::Optimized;
        self.report(input, out);
        self.remember(input, out);
        self.has_prev = true;
    }

    /// Writes `u`, its prediction, its thesis cost and its objective into `out`.
    fn report(&self, input: &MpcInput, out: &mut MpcSolution) {
        out.inputs.copy_from_slice(&self.u);
        (out.v, out.w) = self.u[0];
        out.cost = cost::thesis_cost(&self.p, input, &self.u);
        let pred = &mut out.predicted;
        out.objective = cost::rollout(&self.p, input, &self.u, |i, sdot, x| {
            pred[i] = PredictedStep {
                e_y: x[0],
                e_psi: x[1],
                sdot,
            }
        });
    }

    /// Keeps `u` and its prediction in `out` as the plan the next warm start shifts.
    fn remember(&mut self, input: &MpcInput, out: &MpcSolution) {
        self.prev.copy_from_slice(&self.u);
        self.prev_x[0] = State::new(input.ey, input.epsi);
        for (x, p) in self.prev_x[1..].iter_mut().zip(&out.predicted) {
            *x = State::new(p.e_y, p.e_psi);
        }
        if out.predicted[0].sdot.is_finite() {
            self.prev_sdot0 = out.predicted[0].sdot;
        }
    }

    /// The plan when there is no optimised one: the previous plan shifted, or a stop.
    fn fallback(
        &mut self,
        input: &MpcInput,
        anchor: Option<(f64, f64)>,
        status: MpcStatus,
        out: &mut MpcSolution,
    ) {
        let nan = PredictedStep {
            e_y: f64::NAN,
            e_psi: f64::NAN,
            sdot: f64::NAN,
        };
        out.predicted.fill(nan);
        out.objective = f64::NAN;
        out.cost = f64::NAN;
        if self.has_prev {
            let steps = self.prev_sdot0 * self.p.period / self.p.ds;
            shift(&self.prev, steps, &mut self.u);
            if let Some(a) = anchor {
                self.limits.repair(a, &mut self.u);
            }
            out.plan = Plan::Shifted;
            out.status = status;
            out.inputs.copy_from_slice(&self.u);
            if input_is_valid(&self.p, input) {
                self.report(input, out);
            }
            self.remember(input, out);
        } else {
            out.plan = Plan::Stop;
            out.status = match status {
                MpcStatus::SolverFailedShifted => MpcStatus::SolverFailedStop,
                s => s,
            };
            out.inputs.fill((0.0, 0.0));
        }
        (out.v, out.w) = out.inputs[0];
    }
}

/// Finite numbers everywhere and κ long enough.
fn input_is_valid(p: &MpcParams, input: &MpcInput) -> bool {
    input.kappa.len() >= p.np
        && input.kappa[..p.np].iter().all(|k| k.is_finite())
        && [
            input.ey,
            input.epsi,
            input.v_prev,
            input.w_prev,
            input.sdot_ref,
            input.ey_ref,
        ]
        .iter()
        .all(|x| x.is_finite())
        && input.sdot_ref_profile.iter().all(|x| x.is_finite())
}

/// The state sequence `xs` read at fractional step `t`, held at its end.
fn interpolate_state(xs: &[State], t: f64) -> State {
    let last = xs.len() - 1;
    let i = t.floor() as usize;
    if i >= last {
        xs[last]
    } else {
        let f = t - i as f64;
        xs[i] + (xs[i + 1] - xs[i]) * f
    }
}

/// `out[k]` = the plan `prev` read `steps` (fractional) steps further on, held at its end.
fn shift(prev: &[(f64, f64)], steps: f64, out: &mut [(f64, f64)]) {
    let last = prev.len() - 1;
    let steps = if steps.is_finite() {
        steps.clamp(0.0, last as f64)
    } else {
        0.0
    };
    for (k, o) in out.iter_mut().enumerate() {
        let t = k as f64 + steps;
        let i = t.floor() as usize;
        *o = if i >= last {
            prev[last]
        } else {
            let f = t - i as f64;
            let (a, b) = (prev[i], prev[i + 1]);
            (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1))
        };
    }
}

/// Settling distance of the cold guess's return to the lane, metres.
const GUESS_SETTLE: f64 = 0.4;

/// The cold-start guess: path speed max(ṡ_ref, ṡ_min), lowered where the curve is too tight
/// to follow within the w bounds, and w = ṡ·(κ + c), where κ alone would hold e_ψ and
/// c = −(e_y − e_y,ref)/L² − 2 e_ψ/L steers back to the lane, critically damped over
/// L = `GUESS_SETTLE` of path (so that long horizons stay inside the model's domain). Each
/// input is projected onto the limits given its predecessor.
fn cold_guess(
    p: &MpcParams,
    limits: &InputLimits,
    input: &MpcInput,
    anchor: (f64, f64),
    out: &mut [(f64, f64)],
) {
    let mut x = State::new(input.ey, input.epsi);
    let mut prev = anchor;
    for k in 0..out.len() {
        let cruise = input.sdot_ref_at(k).max(p.sdot_min);
        let kappa = input.kappa[k];
        let w_room = if kappa > 0.0 { p.w_max } else { -p.w_min };
        let target = if kappa != 0.0 {
            cruise.min(w_room / kappa.abs()).max(p.sdot_min)
        } else {
            cruise
        };
        let a = 1.0 - kappa * x[0];
        let c = x[1].cos();
        let inside = a > 0.0 && c > 0.0;
        let v = if inside { target * a / c } else { p.v_max };
        // w at the ṡ the limits allow
        let vl = limits.project((v, prev.1), Some(prev)).0;
        let sdot = if inside { vl * c / a } else { target };
        let l = GUESS_SETTLE;
        let turn = kappa - (x[0] - input.ey_ref) / (l * l) - 2.0 * x[1] / l;
        let u = limits.project((vl, turn * sdot), Some(prev));
        out[k] = u;
        prev = u;
        match model::step(&x, u.0, u.1, kappa, p.ds) {
            Some(s) => x = s.next,
            None => {
                // the rest cannot be predicted: hold this input
                out[k + 1..].fill(u);
                return;
            }
        }
    }
}

/// Variable indices: δv_k, δw_k at 2k, 2k+1; δe_y,k, δe_ψ,k (k = 1..Np) after the inputs.
#[inline]
fn iv(k: usize) -> usize {
    2 * k
}
#[inline]
fn ix(nc: usize, k: usize) -> usize {
    2 * nc + 2 * (k - 1)
}

/// One least-squares residual r + Σ e_a z_a: adds its Gauss–Newton terms to P and q.
#[inline]
fn residual<S: QpSink>(s: &mut S, r: f64, e: &[(usize, f64)]) {
    for (a, &(ia, va)) in e.iter().enumerate() {
        s.q(ia, r * va);
        for &(ib, vb) in &e[a..] {
            s.p(ia, ib, va * vb);
        }
    }
}

/// Emits the whole QP (see the module doc) and returns the number of rows. The sequence of
/// positions depends only on the parameters, never on the data.
fn assemble<S: QpSink>(d: &Data, s: &mut S) -> usize {
    let p = d.p;
    let (np, nc) = (p.np, p.nc);
    let (ey_ref, prev) = match d.input {
        Some(i) => (i.ey_ref, (i.v_prev, i.w_prev)),
        None => (0.0, (0.0, 0.0)),
    };
    let sdot_ref = |i: usize| d.input.map_or(0.0, |inp| inp.sdot_ref_at(i));
    // -- linearised dynamics: rows 2k (e_y,k+1) and 2k+1 (e_ψ,k+1)
    for k in 0..np {
        let l = &d.lin[k];
        let j = k.min(nc - 1);
        let (ry, rp) = (2 * k, 2 * k + 1);
        let (y1, p1) = (ix(nc, k + 1), ix(nc, k + 1) + 1);
        s.a(ry, y1, 1.0);
        s.a(rp, p1, 1.0);
        if k > 0 {
            let (y0, p0) = (ix(nc, k), ix(nc, k) + 1);
            s.a(ry, y0, -l.dnext_dx[(0, 0)]);
            s.a(ry, p0, -l.dnext_dx[(0, 1)]);
            s.a(rp, y0, -l.dnext_dx[(1, 0)]);
            s.a(rp, p0, -l.dnext_dx[(1, 1)]);
        }
        s.a(rp, iv(j), -l.dnext_du[(1, 0)]);
        s.a(rp, iv(j) + 1, -l.dnext_du[(1, 1)]);
    }
    let mut row = 2 * np;
    // -- input constraints, a·(ū_k + δu_k) ≤ c
    let mut planes = [super::limits::HalfPlane {
        a: [0.0; 2],
        c: 0.0,
    }; super::limits::MAX_PLANES];
    let n_static = d.limits.planes(None, &mut planes);
    for k in 0..nc {
        let (v, w) = d.u[k];
        for h in &planes[..n_static] {
            if h.a[0] != 0.0 {
                s.a(row, iv(k), h.a[0]);
            }
            if h.a[1] != 0.0 {
                s.a(row, iv(k) + 1, h.a[1]);
            }
            s.b(row, h.c - h.a[0] * v - h.a[1] * w);
            row += 1;
        }
        let before = if k == 0 { d.anchor } else { d.u[k - 1] };
        for (c, lim, cur, was) in [(0, d.limits.dv, v, before.0), (1, d.limits.dw, w, before.1)] {
            if let Some(r) = lim {
                for sign in [1.0, -1.0] {
                    s.a(row, iv(k) + c, sign);
                    if k > 0 {
                        s.a(row, iv(k - 1) + c, -sign);
                    }
                    s.b(row, r - sign * (cur - was));
                    row += 1;
                }
            }
        }
    }
    // -- the ṡ guard: −∇ṡ_i·z ≤ ṡ̄_i − min(floor_i, ṡ̄_i)
    if p.sdot_min > 0.0 {
        for i in 0..np {
            let l = &d.lin[i];
            s.a(row, iv(i.min(nc - 1)), -l.dsdot_dv);
            if i > 0 {
                s.a(row, ix(nc, i), -l.dsdot_dx[0]);
                s.a(row, ix(nc, i) + 1, -l.dsdot_dx[1]);
            }
            s.b(row, l.sdot - d.floor[i].min(l.sdot));
            row += 1;
        }
    }
    // -- cost
    let (sy, sp, ss, su) = (
        p.w_ey.sqrt(),
        p.w_epsi.sqrt(),
        p.w_sdot.sqrt(),
        p.w_du.sqrt(),
    );
    for k in 1..=np {
        let x = d.xs[k];
        residual(s, sy * (x[0] - ey_ref), &[(ix(nc, k), sy)]);
        residual(s, sp * x[1], &[(ix(nc, k) + 1, sp)]);
    }
    for i in 0..np {
        let l = &d.lin[i];
        let r = ss * (l.sdot - sdot_ref(i));
        let v = (iv(i.min(nc - 1)), ss * l.dsdot_dv);
        if i == 0 {
            residual(s, r, &[v]);
        } else {
            let y = (ix(nc, i), ss * l.dsdot_dx[0]);
            let e = (ix(nc, i) + 1, ss * l.dsdot_dx[1]);
            residual(s, r, &[v, y, e]);
        }
    }
    for k in 0..nc {
        let (v, w) = d.u[k];
        if k == 0 {
            residual(s, su * (v - prev.0), &[(iv(0), su)]);
            residual(s, su * (w - prev.1), &[(iv(0) + 1, su)]);
        } else {
            let (pv, pw) = d.u[k - 1];
            residual(s, su * (v - pv), &[(iv(k), su), (iv(k - 1), -su)]);
            residual(s, su * (w - pw), &[(iv(k) + 1, su), (iv(k - 1) + 1, -su)]);
        }
        s.p(iv(k), iv(k), INPUT_DAMPING);
        s.p(iv(k) + 1, iv(k) + 1, INPUT_DAMPING);
    }
    row
}

#[cfg(test)]
mod tests {
    use super::super::{Mpc, MpcInput, MpcParams, MpcStatus, Plan, objective, thesis_cost};
    use super::*;

    /// splitmix64: reproducible instances without a dependency.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
    }

    /// κ along a left-straight-right Dubins shape with R = 0.5 m (κ = ±2), from `s0`.
    fn dubins_kappa(s0: f64, ds: f64, out: &mut [f64]) {
        for (i, k) in out.iter_mut().enumerate() {
            let s = s0 + i as f64 * ds;
            *k = if s < 0.8 {
                2.0
            } else if s < 1.6 {
                0.0
            } else if s < 2.4 {
                -2.0
            } else {
                0.0
            };
        }
    }

    /// A random instance near a Dubins path.
    #[derive(Debug)]
    struct Instance {
        kappa: Vec<f64>,
        ey: f64,
        epsi: f64,
        prev: (f64, f64),
        sdot_ref: f64,
        ey_ref: f64,
    }
    impl Instance {
        fn random(rng: &mut Rng, np: usize) -> Self {
            let mut kappa = vec![0.0; np];
            dubins_kappa(rng.uniform(0.0, 3.0), 0.1, &mut kappa);
            let refs = [0.0, 0.1, -0.1, 0.25, -0.25];
            Instance {
                kappa,
                ey: rng.uniform(-0.2, 0.2),
                epsi: rng.uniform(-0.4, 0.4),
                prev: (rng.uniform(0.0, 0.5), rng.uniform(-0.5, 0.5)),
                sdot_ref: rng.uniform(0.05, 0.5),
                ey_ref: refs[(rng.next() * 5.0) as usize % 5],
            }
        }
        fn input(&self) -> MpcInput<'_> {
            MpcInput {
                kappa: &self.kappa,
                ey: self.ey,
                epsi: self.epsi,
                v_prev: self.prev.0,
                w_prev: self.prev.1,
                sdot_ref: self.sdot_ref,
                sdot_ref_profile: &[],
                ey_ref: self.ey_ref,
            }
        }
    }

    fn straight(kappa: &[f64], ey: f64, sdot_ref: f64) -> MpcInput<'_> {
        MpcInput {
            kappa,
            ey,
            epsi: 0.0,
            v_prev: sdot_ref,
            w_prev: 0.0,
            sdot_ref,
            sdot_ref_profile: &[],
            ey_ref: 0.0,
        }
    }

    #[test]
    fn straight_path_optimum_is_sdot_ref_and_no_turn() {
        let mut mpc = Mpc::new(MpcParams::default()).unwrap();
        let k = [0.0; 5];
        for sdot_ref in [0.05, 0.2, 0.9] {
            mpc.reset();
            let s = mpc.solve(&straight(&k, 0.0, sdot_ref));
            assert_eq!(s.status, MpcStatus::Solved);
            for &(v, w) in &s.inputs {
                assert!(
                    (v - sdot_ref).abs() < 1e-6 && w.abs() < 1e-6,
                    "{:?}",
                    s.inputs
                );
            }
            assert!(s.cost.abs() < 1e-10, "cost {}", s.cost);
        }
    }

    #[test]
    fn lateral_offset_turns_towards_the_path() {
        let mut mpc = Mpc::new(MpcParams::default()).unwrap();
        let k = [0.0; 5];
        // left of the path (e_y > 0): turn right (w < 0), and the mirror image
        for (ey, sign) in [(0.1, -1.0), (-0.1, 1.0), (0.02, -1.0)] {
            mpc.reset();
            let s = mpc.solve(&straight(&k, ey, 0.2));
            assert_eq!(s.status, MpcStatus::Solved);
            assert!(s.w * sign > 1e-3, "e_y = {ey}: w = {}", s.w);
            assert!(s.cost < s.guess_cost);
        }
        // on the path but assigned a lane 0.1 m to the left: turn left
        mpc.reset();
        let s = mpc.solve(&MpcInput {
            ey_ref: 0.1,
            ..straight(&k, 0.0, 0.2)
        });
        assert!(s.w > 1e-3, "w = {}", s.w);
    }

    fn create_params() -> MpcParams {
        MpcParams {
            wheel_speed_max: Some(0.3),
            accel_max: Some(0.5),
            yaw_accel_max: Some(2.0),
            w_min: -1.5,
            w_max: 1.5,
            ..Default::default()
        }
    }

    #[test]
    fn every_returned_input_satisfies_every_constraint() {
        let mut rng = Rng(1);
        for params in [MpcParams::default(), create_params()] {
            let limits = InputLimits::new(&params);
            let mut mpc = Mpc::new(params.clone()).unwrap();
            for n in 0..300 {
                let inst = Instance::random(&mut rng, params.np);
                if n % 3 == 0 {
                    mpc.reset(); // mix cold and warm starts
                }
                let s = mpc.solve(&inst.input());
                assert_ne!(s.plan, Plan::Stop, "instance {n}: {:?}", s.status);
                let anchor = limits.anchor(inst.prev);
                let viol = limits.max_violation(anchor, &s.inputs);
                // exact up to rounding (the projection accepts 1e-12·(1 + |bound|))
                assert!(
                    viol <= 1e-10,
                    "instance {n}: violation {viol}, {:?}",
                    s.inputs
                );
            }
        }
    }

    #[test]
    fn guard_holds_when_the_guess_satisfies_it() {
        // without rate limits the cold guess runs at ≥ ṡ_min, so the plan must too
        let mut rng = Rng(2);
        let params = MpcParams {
            sdot_min: 0.05,
            ..Default::default()
        };
        let mut mpc = Mpc::new(params.clone()).unwrap();
        for n in 0..200 {
            let inst = Instance::random(&mut rng, params.np);
            mpc.reset();
            let s = mpc.solve(&inst.input());
            for p in &s.predicted {
                assert!(
                    p.sdot >= 0.05 * (1.0 - GUARD_SLACK),
                    "instance {n}: ṡ = {}",
                    p.sdot
                );
            }
        }
    }

    #[test]
    fn returned_cost_never_exceeds_the_initial_guess() {
        let mut rng = Rng(3);
        let mut checked = 0;
        for params in [
            MpcParams::default(),
            create_params(),
            MpcParams {
                max_iterations: 1,
                ..Default::default()
            },
        ] {
            let mut mpc = Mpc::new(params.clone()).unwrap();
            for n in 0..300 {
                let inst = Instance::random(&mut rng, params.np);
                if n % 2 == 0 {
                    mpc.reset();
                }
                let s = mpc.solve(&inst.input());
                assert_eq!(
                    s.plan,
                    Plan::Optimized,
                    "instance {n}: {:?} {inst:?} {params:?}",
                    s.status
                );
                assert!(s.objective <= s.guess_objective, "instance {n}");
                // the thesis's cost is the same sum while no predicted |e_ψ| reaches π (the
                // wrap only lowers it); compare it where the guess does not wrap
                if (s.guess_cost - s.guess_objective).abs() <= 1e-9 * s.guess_cost {
                    assert!(
                        s.cost <= s.guess_cost + 1e-12,
                        "instance {n}: {} > {}",
                        s.cost,
                        s.guess_cost
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 850, "only {checked} of 900 instances compared");
    }

    #[test]
    fn non_finite_input_returns_a_status_not_a_panic() {
        let mut mpc = Mpc::new(MpcParams::default()).unwrap();
        let k = [0.0; 5];
        let bad = [
            MpcInput {
                ey: f64::NAN,
                ..straight(&k, 0.0, 0.2)
            },
            MpcInput {
                epsi: f64::INFINITY,
                ..straight(&k, 0.0, 0.2)
            },
            MpcInput {
                v_prev: f64::NAN,
                ..straight(&k, 0.0, 0.2)
            },
            MpcInput {
                sdot_ref: f64::NEG_INFINITY,
                ..straight(&k, 0.0, 0.2)
            },
            MpcInput {
                kappa: &[0.0, f64::NAN, 0.0, 0.0, 0.0],
                ..straight(&k, 0.0, 0.2)
            },
            MpcInput {
                kappa: &[0.0; 4],
                ..straight(&k, 0.0, 0.2)
            },
        ];
        for b in &bad {
            // no previous plan: stop
            mpc.reset();
            let s = mpc.solve(b);
            assert_eq!(
                (s.status, s.plan, s.v, s.w),
                (MpcStatus::InvalidInput, Plan::Stop, 0.0, 0.0)
            );
            // after a good solve: the plan shifted
            mpc.solve(&straight(&k, 0.05, 0.2));
            let s = mpc.solve(b);
            assert_eq!((s.status, s.plan), (MpcStatus::InvalidInput, Plan::Shifted));
            assert!(s.v > 0.0 && s.v.is_finite());
        }
        // a state the model cannot predict: facing across the path
        mpc.reset();
        let s = mpc.solve(&MpcInput {
            epsi: 1.7,
            ..straight(&k, 0.0, 0.2)
        });
        assert_eq!((s.status, s.plan), (MpcStatus::OutOfDomain, Plan::Stop));
    }

    #[test]
    fn the_phantom_full_turn_is_not_taken() {
        // docs/concepts/method.md §9.8: at v = v_min one 0.1 m step takes 10 s, and w = 0.5 turns the
        // heading by 5 rad, which the thesis's wrap sees as −1.28 rad. From a 0.2 m offset the
        // wrapped cost of spinning is lower than that of driving back, the unwrapped is not.
        let params = MpcParams::default();
        let mut mpc = Mpc::new(params.clone()).unwrap();
        let k = [0.0; 5];
        let inp = MpcInput {
            v_prev: 0.01,
            w_prev: -0.5,
            ..straight(&k, 0.2, 0.2)
        };
        let s = mpc.solve(&inp);
        assert_eq!(s.status, MpcStatus::Solved);
        assert!(
            s.predicted
                .iter()
                .all(|p| p.sdot >= 0.02 * (1.0 - GUARD_SLACK))
        );
        let spin = [(0.01, -0.5); 5];
        let spin_wrapped = thesis_cost(&params, &inp, &spin);
        assert!(objective(&params, &inp, &spin) > 10.0 * s.objective);
        assert!(spin_wrapped.is_finite());
    }

    #[test]
    fn clarabel_takes_over_the_qps_the_active_set_fails_on() {
        // an active set allowed no iteration fails every QP with a violated constraint; the
        // hard set's plans must then come from Clarabel, as good as Clarabel's own
        let episodes = super::super::parse_episodes(super::super::HARD_INSTANCES).unwrap();
        let mut fallbacks = 0;
        for e in episodes.iter().step_by(5) {
            let mut mpc = Mpc::new(e.params.clone()).unwrap();
            mpc.sqp.dense.as_mut().unwrap().qp.set_max_iterations(0);
            mpc.reset();
            for s in &e.steps {
                let sol = mpc.solve(&s.input());
                assert_eq!(sol.plan, Plan::Optimized, "{}: {:?}", e.name, sol.status);
                fallbacks += sol.qp_fallbacks;
            }
            let gap = (mpc.solution.objective - e.best_objective) / e.best_objective;
            assert!(gap <= 1e-2, "{}: gap {gap}", e.name);
        }
        assert!(fallbacks > 10, "only {fallbacks} QPs fell back");
    }

    // ---- brute-force reference for the optimality test (test code only) ----

    /// The optimizer's problem restated independently in plain f64: the unwrapped cost, or
    /// ∞ outside the model's domain or below the ṡ guard.
    fn reference_cost(p: &MpcParams, inp: &MpcInput, u: &[(f64, f64)]) -> f64 {
        let (mut y, mut e) = (inp.ey, inp.epsi);
        let mut j = 0.0;
        for i in 0..p.np {
            let (v, w) = u[i.min(u.len() - 1)];
            let k = inp.kappa[i];
            let a = 1.0 - k * y;
            let sdot = v * e.cos() / a;
            if !(a > 0.0 && e.cos() > 0.0 && sdot >= p.sdot_min) {
                return f64::INFINITY;
            }
            y += p.ds * a * e.tan();
            e += p.ds * (w / sdot - k);
            j += p.w_ey * (inp.ey_ref - y).powi(2)
                + p.w_epsi * e * e
                + p.w_sdot * (sdot - inp.sdot_ref_at(i)).powi(2);
        }
        let mut prev = (inp.v_prev, inp.w_prev);
        for &x in u {
            j += p.w_du * ((x.0 - prev.0).powi(2) + (x.1 - prev.1).powi(2));
            prev = x;
        }
        j
    }

    /// Global minimum over the box for Nc = 2: an 11⁴ grid, then compass search from the best
    /// eight grid points with the step halved down to 1e-9.
    fn brute_force(p: &MpcParams, inp: &MpcInput) -> f64 {
        const G: usize = 11;
        let lo = [p.v_min, p.w_min, p.v_min, p.w_min];
        let hi = [p.v_max, p.w_max, p.v_max, p.w_max];
        let at = |d: usize, i: usize| lo[d] + (hi[d] - lo[d]) * i as f64 / (G - 1) as f64;
        let f = |x: &[f64; 4]| reference_cost(p, inp, &[(x[0], x[1]), (x[2], x[3])]);
        let mut best: Vec<(f64, [f64; 4])> = Vec::new();
        for a in 0..G {
            for b in 0..G {
                for c in 0..G {
                    for d in 0..G {
                        let x = [at(0, a), at(1, b), at(2, c), at(3, d)];
                        let j = f(&x);
                        if j.is_finite() {
                            best.push((j, x));
                        }
                    }
                }
            }
        }
        best.sort_by(|a, b| a.0.total_cmp(&b.0));
        best.truncate(8);
        let mut global = f64::INFINITY;
        for (mut j, mut x) in best {
            let mut step = (hi[0] - lo[0]) / (G - 1) as f64;
            while step > 1e-9 {
                let mut improved = false;
                for d in 0..4 {
                    for s in [step, -step] {
                        let mut y = x;
                        y[d] = (y[d] + s).clamp(lo[d], hi[d]);
                        let jy = f(&y);
                        if jy < j {
                            (j, x, improved) = (jy, y, true);
                        }
                    }
                }
                if !improved {
                    step *= 0.5;
                }
            }
            global = global.min(j);
        }
        global
    }

    #[test]
    fn optimal_within_a_tenth_of_a_percent_of_brute_force() {
        // Nc = 2 keeps the reference to a 4-D search; Np = 5 as in the thesis. The instances
        // are cold starts with up to 0.45 m of lateral error and 0.4 rad of heading error,
        // harder than steady tracking.
        let params = MpcParams {
            nc: 2,
            ..Default::default()
        };
        let mut mpc = Mpc::new(params.clone()).unwrap();
        let mut rng = Rng(4);
        let mut worst: f64 = 0.0;
        let mut iterations = Vec::new();
        for n in 0..200 {
            let inst = Instance::random(&mut rng, params.np);
            mpc.reset();
            let s = mpc.solve(&inst.input());
            let reference = brute_force(&params, &inst.input());
            let gap = (s.objective - reference) / reference.max(1e-9);
            worst = worst.max(gap);
            iterations.push(s.iterations);
            assert!(
                gap <= 1e-3,
                "instance {n}: sqp {} vs reference {reference} ({:?}, {} iterations) {inst:?}",
                s.objective,
                s.status,
                s.iterations
            );
        }
        iterations.sort();
        eprintln!(
            "worst relative gap to brute force {worst:.1e}; SQP iterations median {}, max {}",
            iterations[100], iterations[199]
        );
    }
}
