//! The spatial model predictive controller (docs/concepts/method.md §4–§5), solved by SQP whose QPs go to
//! a dense dual active set on the condensed problem (Clarabel as reference and fallback).
//!
//! Per control period the executive gives the curvature ahead κ_0..κ_{Np−1}, the agent's
//! spatial error (e_y, e_ψ), the input it applied last period and its references (ṡ_ref,
//! e_y,ref); [`Mpc::solve`] returns the input to apply now, the whole plan and its prediction.
//! Pure: no I/O, no clock, no threads; after [`Mpc::new`] it allocates nothing outside
//! Clarabel's own internals (and Clarabel only runs when chosen or as a fallback).
//!
//! | file | concept |
//! |---|---|
//! | `params.rs` | [`MpcParams`]: units, defaults (the thesis's), validation |
//! | `model.rs` | the discrete spatial unicycle and its Jacobians |
//! | `cost.rs` | [`thesis_cost`] (exact, heading wrapped) and the optimizer's [`objective`] |
//! | `limits.rs` | boxes, wheel-speed polytope, rate limits; 2-D projection onto them |
//! | `qp.rs` | a parametric QP on Clarabel; knows nothing about robots |
//! | `active_set.rs` | a dense strictly convex QP by Goldfarb–Idnani; knows nothing about robots |
//! | `condensed.rs` | the SQP's QP with the states eliminated, for the active set |
//! | `sqp.rs` | the SQP iteration, its line search, warm start and fallbacks |
//! | `instance.rs` | recorded instances and the shipped hard set's episodes |
//! | `hard.rs` | the hard set's reference optimum (polish, replay) and its optimality test |
//!
//! `docs/concepts/mpc.md` explains the choices (no wrap in the prediction, the ṡ guard, the rate-limit
//! conservatism) and how to tune the weights with `spfc solve`.

mod active_set;
mod condensed;
mod cost;
pub mod hard;
mod instance;
mod limits;
mod model;
mod params;
mod qp;
mod sqp;

pub use cost::{objective, thesis_cost, wrap_angle};
pub use instance::{Episode, HARD_INSTANCES, Instance, parse_episodes};
pub use params::{MAX_HORIZON, MpcError, MpcParams, QpSolver};
#[doc(hidden)]
pub use qp::inside_clarabel;
pub use sqp::ACTIVE_SET_MAX_VARS;

/// One instance of the control problem.
#[derive(Clone, Copy, Debug)]
pub struct MpcInput<'a> {
    /// Path curvature κ at steps 0..Np−1 ahead (1/m, positive turning left); at least Np
    /// values, the first Np are used.
    pub kappa: &'a [f64],
    /// Lateral error e_y now, metres, positive left of the path.
    pub ey: f64,
    /// Heading error e_ψ now, radians, in (−π/2, π/2) for the model to apply.
    pub epsi: f64,
    /// Linear speed applied last period, m/s.
    pub v_prev: f64,
    /// Angular speed applied last period, rad/s.
    pub w_prev: f64,
    /// Reference path speed ṡ_ref, m/s: held over the horizon (the thesis), or the value of
    /// every step `sdot_ref_profile` leaves out.
    pub sdot_ref: f64,
    /// ṡ_ref per prediction step (m/s): step i tracks `sdot_ref_profile[i]` where given,
    /// `sdot_ref` beyond. Empty (the thesis's constant reference) makes no difference at all.
    pub sdot_ref_profile: &'a [f64],
    /// Reference lateral offset e_y,ref (the agent's lane in the formation), metres.
    pub ey_ref: f64,
}

impl MpcInput<'_> {
    /// ṡ_ref of prediction step `i`.
    #[inline]
    pub fn sdot_ref_at(&self, i: usize) -> f64 {
        self.sdot_ref_profile
            .get(i)
            .copied()
            .unwrap_or(self.sdot_ref)
    }
}

/// The prediction at the end of one spatial step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PredictedStep {
    /// Lateral error after the step, metres.
    pub e_y: f64,
    /// Heading error after the step, radians, not wrapped.
    pub e_psi: f64,
    /// Path speed during the step, m/s (the step lasts Δs/ṡ seconds).
    pub sdot: f64,
}

/// Where the returned plan comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    /// The optimizer's result for this instance.
    Optimized,
    /// The previous plan, advanced by the distance the robot has covered since.
    Shifted,
    /// No plan: v = w = 0.
    Stop,
}

/// How a solve ended. Only the failure statuses replace the optimizer's plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MpcStatus {
    /// Converged: the QP predicts no further decrease above the tolerance.
    Solved,
    /// The line search found no decrease along the QP step; the plan is the best iterate.
    Stalled,
    /// The iteration budget ran out; the plan is the best iterate (it still satisfies every
    /// constraint and costs no more than the initial guess).
    BudgetExhausted,
    /// Clarabel failed; the plan is the previous plan shifted.
    SolverFailedShifted,
    /// Clarabel failed and there was no previous plan; stop.
    SolverFailedStop,
    /// An input was non-finite or κ too short; previous plan shifted, or stop ([`Plan`]).
    InvalidInput,
    /// The state is outside the spatial model (facing across the path, or beyond the centre
    /// of curvature), so no prediction exists; previous plan shifted, or stop ([`Plan`]).
    OutOfDomain,
}

impl MpcStatus {
    pub const ALL: [MpcStatus; 7] = [
        MpcStatus::Solved,
        MpcStatus::Stalled,
        MpcStatus::BudgetExhausted,
        MpcStatus::SolverFailedShifted,
        MpcStatus::SolverFailedStop,
        MpcStatus::InvalidInput,
        MpcStatus::OutOfDomain,
    ];

    /// The status named `s` ([`MpcStatus::as_str`]).
    pub fn parse(s: &str) -> Option<MpcStatus> {
        MpcStatus::ALL.into_iter().find(|m| m.as_str() == s)
    }

    /// The name `spfc solve` prints.
    pub fn as_str(self) -> &'static str {
        match self {
            MpcStatus::Solved => "solved",
            MpcStatus::Stalled => "stalled",
            MpcStatus::BudgetExhausted => "budget_exhausted",
            MpcStatus::SolverFailedShifted => "solver_failed_shifted",
            MpcStatus::SolverFailedStop => "solver_failed_stop",
            MpcStatus::InvalidInput => "invalid_input",
            MpcStatus::OutOfDomain => "out_of_domain",
        }
    }
}

/// The result of one solve; sized once, overwritten by every call.
#[derive(Clone, Debug)]
pub struct MpcSolution {
    /// Linear speed to apply now, m/s (= `inputs[0].0`).
    pub v: f64,
    /// Angular speed to apply now, rad/s (= `inputs[0].1`).
    pub w: f64,
    /// The plan u_0..u_{Nc−1} as (v, w); held at u_{Nc−1} beyond Nc.
    pub inputs: Vec<(f64, f64)>,
    /// The optimizer's prediction for steps 0..Np−1 (NaN when the plan is a fallback that
    /// cannot be predicted).
    pub predicted: Vec<PredictedStep>,
    /// How the solve ended.
    pub status: MpcStatus,
    /// Where `inputs` come from.
    pub plan: Plan,
    /// QPs solved (SQP iterations).
    pub iterations: usize,
    /// QP solver iterations summed over the QPs: active-set changes, or Clarabel's
    /// interior-point iterations (both when Clarabel took over a QP).
    pub qp_iterations: u32,
    /// QPs the active set failed on and Clarabel solved instead.
    pub qp_fallbacks: u32,
    /// [`thesis_cost`] of `inputs` (wrap included), NaN for a stop.
    pub cost: f64,
    /// The optimizer's [`objective`] of `inputs` (no wrap).
    pub objective: f64,
    /// [`thesis_cost`] of the initial guess (NaN if none was formed).
    pub guess_cost: f64,
    /// [`objective`] of the initial guess.
    pub guess_objective: f64,
}

impl MpcSolution {
    fn new(p: &MpcParams) -> Self {
        MpcSolution {
            v: 0.0,
            w: 0.0,
            inputs: vec![(0.0, 0.0); p.nc],
            predicted: vec![PredictedStep::default(); p.np],
            status: MpcStatus::InvalidInput,
            plan: Plan::Stop,
            iterations: 0,
            qp_iterations: 0,
            qp_fallbacks: 0,
            cost: f64::NAN,
            objective: f64::NAN,
            guess_cost: f64::NAN,
            guess_objective: f64::NAN,
        }
    }
}

/// The controller: parameters, the Clarabel problem and every buffer, built once.
pub struct Mpc {
    sqp: sqp::Sqp,
    solution: MpcSolution,
    /// The last input solved and whether it was warm-started (for recording instances).
    last: Instance,
    last_warm: bool,
}

impl Mpc {
    /// Validates `params` and builds the QP structure.
    pub fn new(params: MpcParams) -> Result<Self, MpcError> {
        let solution = MpcSolution::new(&params);
        let last = Instance {
            kappa: vec![0.0; params.np],
            ey: 0.0,
            epsi: 0.0,
            v_prev: 0.0,
            w_prev: 0.0,
            sdot_ref: 0.0,
            sdot_ref_profile: Vec::with_capacity(params.np),
            ey_ref: 0.0,
        };
        Ok(Mpc {
            sqp: sqp::Sqp::new(params)?,
            solution,
            last,
            last_warm: false,
        })
    }

    /// The parameters this controller was built with.
    pub fn params(&self) -> &MpcParams {
        self.sqp.params()
    }

    /// Solves one instance. The first call (and the first after [`Mpc::reset`] or a stop)
    /// starts from ṡ_ref with w following κ; later calls start from the previous plan
    /// advanced by ṡ_0·period. Never panics; failures are statuses.
    pub fn solve(&mut self, input: &MpcInput) -> &MpcSolution {
        self.last.copy_from(input);
        self.last_warm = self.sqp.has_prev();
        self.sqp.solve(input, &mut self.solution);
        &self.solution
    }

    /// The input of the last [`Mpc::solve`] (κ as far as it was given) and whether that solve
    /// started from a previous plan; lets a simulation record the instances it meets.
    pub fn last_input(&self) -> (&Instance, bool) {
        (&self.last, self.last_warm)
    }

    /// Forgets the previous plan, so that the next solve is independent of earlier ones.
    pub fn reset(&mut self) {
        self.sqp.reset();
    }
}
