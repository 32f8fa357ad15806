//! The thesis's exact discrete cost (docs/concepts/method.md §5, "exact discrete cost"), wrap included.
//!
//! This is the number `spfc solve` reports, so that a plan from any solver can be scored the
//! same way. The optimizer itself minimises the same sum *without* the heading wrap (see
//! `sqp.rs`); the two agree whenever no predicted |e_ψ| passes π.

use super::model::{self, State};
use super::{MpcInput, MpcParams};

/// The one angle wrap of the core (to (−π, π]), re-exported for the MPC's users.
pub use crate::path::wrap_angle;

/// The thesis's discrete cost of an input sequence, transcribed from docs/concepts/method.md §5:
///
/// ```text
/// for i in 0..Np, with (v_i, w_i) = inputs[min(i, Nc−1)], κ_i = kappa[i] and ṡ_ref the
/// reference of step i (constant in the thesis, [`MpcInput::sdot_ref_at`]):
///     ṡ_i  = v_i cos(e_ψ) / (1 − κ_i e_y)
///     e_y ← e_y + Δs · v_i sin(e_ψ) / ṡ_i
///     e_ψ ← wrap(e_ψ + Δs · (w_i / ṡ_i − κ_i))
///     J   += W_ey (e_y,ref − e_y)² + W_eψ e_ψ² + W_ṡ (ṡ_i − ṡ_ref)²
/// J += W_du Σ_k (Δv_k² + Δw_k²)   over the Nc inputs, Δ_0 against (v_prev, w_prev)
/// ```
///
/// `inputs` must hold exactly `params.nc` pairs and `input.kappa` at least `params.np` values;
/// otherwise the result is NaN. No domain check is made: a sequence that stops the robot
/// (ṡ = 0) costs NaN or ∞, as the formula gives. Pure arithmetic; never panics.
pub fn thesis_cost(params: &MpcParams, input: &MpcInput, inputs: &[(f64, f64)]) -> f64 {
    let (np, nc) = (params.np, params.nc);
    if nc == 0 || inputs.len() != nc || input.kappa.len() < np {
        return f64::NAN;
    }
    let (mut ey, mut epsi) = (input.ey, input.epsi);
    let mut j = 0.0;
    for (i, &kappa) in input.kappa[..np].iter().enumerate() {
        let (v, w) = inputs[i.min(nc - 1)];
        let sdot = v * epsi.cos() / (1.0 - kappa * ey);
        ey += params.ds * v * epsi.sin() / sdot;
        epsi = wrap_angle(epsi + params.ds * (w / sdot - kappa));
        j += params.w_ey * (input.ey_ref - ey).powi(2)
            + params.w_epsi * epsi * epsi
            + params.w_sdot * (sdot - input.sdot_ref_at(i)).powi(2);
    }
    let (mut pv, mut pw) = (input.v_prev, input.w_prev);
    for &(v, w) in inputs {
        j += params.w_du * ((v - pv).powi(2) + (w - pw).powi(2));
        (pv, pw) = (v, w);
    }
    j
}

/// The optimizer's cost: the same sum as [`thesis_cost`] but with the spatial model of
/// `model.rs` — no heading wrap (docs/concepts/method.md §9.8) — and +∞ as soon as the prediction leaves
/// the model's domain (ṡ ≤ 0, facing across the path, past the centre of curvature). Equal to
/// [`thesis_cost`] whenever every predicted |e_ψ| stays within π. NaN for malformed sizes, as
/// there.
pub fn objective(params: &MpcParams, input: &MpcInput, inputs: &[(f64, f64)]) -> f64 {
    rollout(params, input, inputs, |_, _, _| {})
}

/// [`objective`], calling `each(i, ṡ_i, x_{i+1})` for every step i it predicts.
pub(crate) fn rollout(
    params: &MpcParams,
    input: &MpcInput,
    inputs: &[(f64, f64)],
    mut each: impl FnMut(usize, f64, &State),
) -> f64 {
    let (np, nc) = (params.np, params.nc);
    if nc == 0 || inputs.len() != nc || input.kappa.len() < np {
        return f64::NAN;
    }
    let mut x = State::new(input.ey, input.epsi);
    let mut j = 0.0;
    for (i, &kappa) in input.kappa[..np].iter().enumerate() {
        let (v, w) = inputs[i.min(nc - 1)];
        let Some(s) = model::step(&x, v, w, kappa, params.ds) else {
            return f64::INFINITY;
        };
        x = s.next;
        each(i, s.sdot, &x);
        j += params.w_ey * (input.ey_ref - x[0]).powi(2)
            + params.w_epsi * x[1] * x[1]
            + params.w_sdot * (s.sdot - input.sdot_ref_at(i)).powi(2);
    }
    let (mut pv, mut pw) = (input.v_prev, input.w_prev);
    for &(v, w) in inputs {
        j += params.w_du * ((v - pv).powi(2) + (w - pw).powi(2));
        (pv, pw) = (v, w);
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(
        kappa: &[f64],
        ey: f64,
        epsi: f64,
        prev: (f64, f64),
        sdot_ref: f64,
        ey_ref: f64,
    ) -> MpcInput<'_> {
        MpcInput {
            kappa,
            ey,
            epsi,
            v_prev: prev.0,
            w_prev: prev.1,
            sdot_ref,
            sdot_ref_profile: &[],
            ey_ref,
        }
    }

    #[test]
    fn cost_matches_hand_calculation() {
        // Np = 3, Nc = 2, Δs = 0.1, weights (100, 5, 2, 1), κ = (0, 2, 2), x0 = (0.1, 0),
        // e_y,ref = 0.2, ṡ_ref = 0.2, prev = (0.1, 0), u = ((0.2, 0.1), (0.25, 0.2)).
        // i=0: ṡ = 0.2·cos0/1 = 0.2; e_y = 0.1 + 0.1·0.2·sin0/0.2 = 0.1;
        //      e_ψ = 0 + 0.1·(0.1/0.2 − 0) = 0.05
        //      stage = 100·0.1² + 5·0.05² + 2·0² = 1 + 0.0125 = 1.0125
        // i=1: a = 1 − 2·0.1 = 0.8; ṡ = 0.25·cos0.05/0.8 = 0.3125·0.998750260 = 0.312109456
        //      e_y = 0.1 + 0.1·0.8·tan0.05 = 0.1 + 0.08·0.050041708 = 0.104003337
        //      e_ψ = 0.05 + 0.1·(0.2/0.312109456 − 2) = 0.05 + 0.1·(0.640800835 − 2) = −0.085919917
        //      stage = 100·0.095996663² + 5·0.085919917² + 2·0.112109456²
        //            = 0.921535931 + 0.036911161 + 0.025137060 = 0.983584152
        // i=2 (u held at u_1): a = 1 − 2·0.104003337 = 0.791993326
        //      ṡ = 0.25·cos(−0.085919917)/0.791993326 = 0.25·0.996311154/0.791993326 = 0.314494807
        //      e_y = 0.104003337 + 0.1·0.791993326·tan(−0.085919917)
        //          = 0.104003337 − 0.079199333·0.086131970 = 0.097181742
        //      e_ψ = −0.085919917 + 0.1·(0.2/0.314494807 − 2) = −0.085919917 − 0.136405945
        //          = −0.222325862
        //      stage = 100·0.102818258² + 5·0.222325862² + 2·0.114494807²
        //            = 1.057159418 + 0.247143945 + 0.026218122 = 1.330521485
        // Δu: (0.2−0.1)² + (0.1−0)² + (0.25−0.2)² + (0.2−0.1)² = 0.01 + 0.01 + 0.0025 + 0.01 = 0.0325
        // J = 1.0125 + 0.983584152 + 1.330521485 + 0.0325 = 3.359105637
        let p = MpcParams {
            np: 3,
            nc: 2,
            ..Default::default()
        };
        let k = [0.0, 2.0, 2.0];
        let inp = input(&k, 0.1, 0.0, (0.1, 0.0), 0.2, 0.2);
        let j = thesis_cost(&p, &inp, &[(0.2, 0.1), (0.25, 0.2)]);
        assert!((j - 3.359105637).abs() < 5e-9, "{j}");
    }

    #[test]
    fn cost_wraps_the_heading_like_the_thesis() {
        // Np = Nc = 1, κ = 0, x0 = 0, u = prev = (0.01, 0.5), ṡ_ref = 0.01, e_y,ref = 0:
        // ṡ = 0.01, e_y stays 0, e_ψ = 0.1·0.5/0.01 = 5 rad → wrap: 5 − 2π = −1.283185307;
        // J = 5·1.283185307² = 8.232822663 (without the wrap it would be 5·5² = 125).
        let p = MpcParams {
            np: 1,
            nc: 1,
            ..Default::default()
        };
        let inp = input(&[0.0], 0.0, 0.0, (0.01, 0.5), 0.01, 0.0);
        let j = thesis_cost(&p, &inp, &[(0.01, 0.5)]);
        assert!((j - 8.232822663).abs() < 1e-8, "{j}");
    }

    #[test]
    fn objective_is_the_thesis_cost_without_the_wrap() {
        let p = MpcParams {
            np: 3,
            nc: 2,
            ..Default::default()
        };
        let k = [0.0, 2.0, 2.0];
        let inp = input(&k, 0.1, 0.0, (0.1, 0.0), 0.2, 0.2);
        let u = [(0.2, 0.1), (0.25, 0.2)];
        // equal up to rounding (the thesis writes v sin e_ψ / ṡ for a tan e_ψ, and its wrap
        // of a small angle is not bit-exact)
        assert!((objective(&p, &inp, &u) - thesis_cost(&p, &inp, &u)).abs() < 1e-12);
        // the wrap example above: 5·5² = 125 without the wrap
        let p = MpcParams {
            np: 1,
            nc: 1,
            ..Default::default()
        };
        let inp = input(&[0.0], 0.0, 0.0, (0.01, 0.5), 0.01, 0.0);
        assert!((objective(&p, &inp, &[(0.01, 0.5)]) - 125.0).abs() < 1e-9);
        // leaving the domain (facing across the path) costs ∞
        let inp = input(&[0.0], 0.0, 1.6, (0.2, 0.0), 0.2, 0.0);
        assert_eq!(objective(&p, &inp, &[(0.2, 0.0)]), f64::INFINITY);
    }

    #[test]
    fn malformed_sequences_cost_nan() {
        let p = MpcParams {
            np: 3,
            nc: 2,
            ..Default::default()
        };
        let k = [0.0; 3];
        let inp = input(&k, 0.0, 0.0, (0.2, 0.0), 0.2, 0.0);
        assert!(thesis_cost(&p, &inp, &[(0.2, 0.0)]).is_nan());
        let short = input(&k[..2], 0.0, 0.0, (0.2, 0.0), 0.2, 0.0);
        assert!(thesis_cost(&p, &short, &[(0.2, 0.0); 2]).is_nan());
    }
}
