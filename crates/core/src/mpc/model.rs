//! The discrete spatial unicycle model the optimizer predicts with, and its Jacobians.
//!
//! One Euler step of Δs along the path (docs/concepts/method.md §4, discretised as in the thesis's
//! Appendix B-2), from state x = (e_y, e_ψ) with input u = (v, w) and curvature κ:
//!
//! ```text
//! a    = 1 − κ e_y
//! ṡ    = v cos e_ψ / a                      (path speed during the step)
//! e_y' = e_y + Δs · a · tan e_ψ             (= e_y + Δs v sin e_ψ / ṡ)
//! e_ψ' = e_ψ + Δs · (w / ṡ − κ)             (no wrap: docs/concepts/method.md §9.8)
//! ```
//!
//! The model is defined only where a > 0 (the robot is on the path's side of its centre of
//! curvature), cos e_ψ > 0 (it faces forward along the path) and ṡ > 0; outside, [`step`]
//! returns `None`.

use nalgebra::{Matrix2, RowVector2, Vector2};

/// Spatial state (e_y [m], e_ψ [rad]).
pub type State = Vector2<f64>;

/// Path speeds below this (m/s) are outside the model: a step would last longer than 10⁹ s.
pub const SDOT_FLOOR: f64 = 1e-9;

/// One step of the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Path speed ṡ during the step, m/s.
    pub sdot: f64,
    /// State after the step.
    pub next: State,
}

/// One step with its first derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepJacobian {
    /// Path speed ṡ during the step, m/s.
    pub sdot: f64,
    /// State after the step.
    pub next: State,
    /// ∂ṡ/∂(e_y, e_ψ).
    pub dsdot_dx: RowVector2<f64>,
    /// ∂ṡ/∂v (ṡ does not depend on w).
    pub dsdot_dv: f64,
    /// ∂next/∂(e_y, e_ψ).
    pub dnext_dx: Matrix2<f64>,
    /// ∂next/∂(v, w); its first row is zero (e_y' does not depend on the input).
    pub dnext_du: Matrix2<f64>,
}

/// One model step, or `None` outside the model's domain (see the module doc).
#[inline]
pub fn step(x: &State, v: f64, w: f64, kappa: f64, ds: f64) -> Option<Step> {
    let a = 1.0 - kappa * x[0];
    let (sp, cp) = x[1].sin_cos();
    // written so that NaN fails every test
    if !(a > 0.0 && cp > 0.0 && v > 0.0) {
        return None;
    }
    let sdot = v * cp / a;
    if sdot.is_nan() || sdot <= SDOT_FLOOR {
        return None;
    }
    let next = State::new(x[0] + ds * a * sp / cp, x[1] + ds * (w / sdot - kappa));
    Some(Step { sdot, next })
}

/// One model step with its Jacobians, or `None` outside the domain.
#[inline]
pub fn step_jacobian(x: &State, v: f64, w: f64, kappa: f64, ds: f64) -> Option<StepJacobian> {
    let Step { sdot, next } = step(x, v, w, kappa, ds)?;
    let a = 1.0 - kappa * x[0];
    let (sp, cp) = x[1].sin_cos();
    let tp = sp / cp;
    let vc = v * cp;
    Some(StepJacobian {
        sdot,
        next,
        dsdot_dx: RowVector2::new(vc * kappa / (a * a), -v * sp / a),
        dsdot_dv: cp / a,
        dnext_dx: Matrix2::new(
            1.0 - ds * kappa * tp,
            ds * a / (cp * cp),
            -ds * w * kappa / vc,
            1.0 + ds * w * a * sp / (vc * cp),
        ),
        dnext_du: Matrix2::new(0.0, 0.0, -ds * w * a / (v * vc), ds * a / vc),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(x: State, v: f64, w: f64, kappa: f64) {
        let ds = 0.1;
        let j = step_jacobian(&x, v, w, kappa, ds).unwrap();
        let h = 1e-6;
        let f = |x: State, v: f64, w: f64| step(&x, v, w, kappa, ds).unwrap();
        for c in 0..2 {
            let mut xp = x;
            let mut xm = x;
            xp[c] += h;
            xm[c] -= h;
            let (fp, fm) = (f(xp, v, w), f(xm, v, w));
            let dnext = (fp.next - fm.next) / (2.0 * h);
            let dsdot = (fp.sdot - fm.sdot) / (2.0 * h);
            assert!((dnext - j.dnext_dx.column(c)).norm() < 1e-6, "dnext/dx{c}");
            assert!((dsdot - j.dsdot_dx[c]).abs() < 1e-6, "dsdot/dx{c}");
        }
        let (fp, fm) = (f(x, v + h, w), f(x, v - h, w));
        assert!(((fp.next - fm.next) / (2.0 * h) - j.dnext_du.column(0)).norm() < 1e-6);
        assert!(((fp.sdot - fm.sdot) / (2.0 * h) - j.dsdot_dv).abs() < 1e-6);
        let (fp, fm) = (f(x, v, w + h), f(x, v, w - h));
        assert!(((fp.next - fm.next) / (2.0 * h) - j.dnext_du.column(1)).norm() < 1e-6);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        fd_check(State::new(0.1, 0.2), 0.3, 0.4, 2.0);
        fd_check(State::new(-0.2, -0.5), 0.15, -0.3, -2.0);
        fd_check(State::new(0.0, 0.0), 0.2, 0.0, 0.0);
        fd_check(State::new(0.3, 1.0), 0.5, 0.5, 1.0);
    }

    #[test]
    fn straight_path_step_keeps_course() {
        // κ = 0, e_ψ = 0: ṡ = v, nothing else moves.
        let s = step(&State::new(0.1, 0.0), 0.2, 0.0, 0.0, 0.1).unwrap();
        assert_eq!(s.sdot, 0.2);
        assert_eq!(s.next, State::new(0.1, 0.0));
    }

    #[test]
    fn outside_the_domain_is_none() {
        // facing across the path, past the centre of curvature, reversing, NaN
        assert!(step(&State::new(0.0, 1.6), 0.2, 0.0, 0.0, 0.1).is_none());
        assert!(step(&State::new(0.6, 0.0), 0.2, 0.0, 2.0, 0.1).is_none());
        assert!(step(&State::new(0.0, 0.0), -0.2, 0.0, 0.0, 0.1).is_none());
        assert!(step(&State::new(f64::NAN, 0.0), 0.2, 0.0, 0.0, 0.1).is_none());
    }
}
