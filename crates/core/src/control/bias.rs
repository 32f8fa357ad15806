//! Offset-free tracking: estimate and cancel the robot's constant turning bias.
//!
//! A wheel that runs a few per cent fast or slow (per-wheel gain g_r, g_l ≠ 1) turns the robot
//! by an extra yaw rate proportional to its speed: ω_true = ω_cmd + β·v with β ≈ (g_r − g_l)/b
//! (2 % on one wheel of a Create, b = 0.235 m: β ≈ 0.085 rad/m). The MPC's model has no such
//! term, so it settles where its lateral weight balances the bias: a steady e_y offset of
//! several millimetres. β is a *curvature* offset, constant along the path whatever the speed,
//! which makes it the natural disturbance state of the spatial model.
//!
//! The estimator compares, between two consecutive mocap poses, the measured heading change
//! with the one predicted from the (effective) commands sent — the same integration the latency
//! compensation uses — and attributes the difference to β, per metre driven:
//!
//! ```text
//!     innovation = θ_measured − θ_predicted  ≈ (β − β̂) · d      (d = distance between poses)
//!     β̂ ← clamp(β̂ + innovation / L, ±β_max)
//! ```
//!
//! so β̂ converges to β with a distance constant L (default 0.5 m), and mocap heading noise
//! telescopes (each frame's noise enters one innovation with + and the next with −). The
//! controller then sends ω = ω_mpc − β̂·v: the robot turns as the MPC planned, and the history
//! records ω_mpc, so the latency prediction uses the motion the robot really makes.
//!
//! Adaptation only runs while the controller tracks (not aligning in place, not stopped or
//! held: a held robot's heading says nothing about its wheels) and over plausible steps
//! (between `min_step` and `max_step` metres, at most `max_gap` seconds apart). The clamp is the
//! anti-windup: a blocked wheel or a wrong estimate can never command more than β_max·v of
//! correction. The estimate is a property of the robot, so it survives stops and new paths.

use super::predict::CommandHistory;
use crate::path::{Pose2, wrap_angle};

/// Settings of the turning-bias estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasSettings {
    /// Distance constant L (m) of the estimate; 0 turns the estimator off (β̂ = 0).
    pub distance: f64,
    /// Largest |β̂| (rad/m): ±10 % on one wheel of a Create is 0.43 rad/m.
    pub max: f64,
    /// Steps (m) between two poses shorter than this do not adapt (noise, turning in place).
    pub min_step: f64,
    /// Steps longer than this do not adapt (a jump, a lost track).
    pub max_step: f64,
    /// Poses further apart in time (s) do not adapt (the prediction drifts).
    pub max_gap: f64,
}

impl Default for BiasSettings {
    fn default() -> Self {
        BiasSettings {
            distance: 0.5,
            max: 0.5,
            min_step: 0.003,
            max_step: 0.2,
            max_gap: 0.5,
        }
    }
}

/// The estimator's state: the last measured pose and β̂.
#[derive(Debug, Clone, Default)]
pub struct BiasEstimator {
    prev: Option<(f64, Pose2)>,
    beta: f64,
}

impl BiasEstimator {
    /// β̂ (rad/m): the extra yaw per metre the robot makes on its own.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Feed a measured pose (taken at `measured_at`, executive clock). `adapt`: the robot was
    /// tracking since the previous pose, so its heading change is the wheels' doing. `history`
    /// holds the effective commands, each acting `delay` s after issue.
    pub fn update(
        &mut self,
        s: &BiasSettings,
        history: &CommandHistory,
        delay: f64,
        pose: Pose2,
        measured_at: f64,
        adapt: bool,
    ) {
        if s.distance <= 0.0 {
            self.beta = 0.0;
            return;
        }
        let Some((t0, p0)) = self.prev else {
            self.prev = Some((measured_at, pose));
            return;
        };
        // The same pose again (no new mocap frame since the last step): nothing to learn.
        if measured_at <= t0 {
            return;
        }
        self.prev = Some((measured_at, pose));
        let d = (pose.x - p0.x).hypot(pose.y - p0.y);
        if !adapt || measured_at - t0 > s.max_gap || d < s.min_step || d > s.max_step {
            return;
        }
        let predicted = history.predict(p0, t0, measured_at, delay);
        let innovation = wrap_angle(pose.theta - predicted.theta);
        self.beta = (self.beta + innovation / s.distance).clamp(-s.max, s.max);
    }

    /// The yaw rate to send for an effective command (v, w): w − β̂·v.
    pub fn correct(&self, v: f64, w: f64) -> f64 {
        w - self.beta * v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::predict::arc;

    /// A unicycle whose yaw rate is ω_cmd + β·v, driven at 10 Hz by a fixed effective command
    /// with the estimator's correction: β̂ converges to β within a few distance constants.
    fn drive(beta: f64, v: f64, w_eff: f64, metres: f64) -> f64 {
        let s = BiasSettings::default();
        let mut e = BiasEstimator::default();
        let mut h = CommandHistory::default();
        let mut p = Pose2::default();
        let mut t = 0.0;
        while t * v < metres {
            e.update(&s, &h, 0.0, p, t, true);
            let w_sent = e.correct(v, w_eff);
            h.push(t, v, w_eff);
            p = arc(p, v, w_sent + beta * v, 0.1);
            t += 0.1;
        }
        e.beta()
    }

    #[test]
    fn converges_to_the_bias_on_straights_and_curves() {
        for (beta, w) in [(0.085, 0.0), (-0.085, 0.0), (0.05, 0.2), (-0.12, -0.3)] {
            let b = drive(beta, 0.2, w, 4.0);
            assert!((b - beta).abs() < 1e-3, "β {beta}, ω {w}: β̂ {b}");
        }
        // After one distance constant it has covered most of the way (1 − e⁻¹ ≈ 63 %).
        let b = drive(0.085, 0.2, 0.0, 0.5);
        assert!(b > 0.5 * 0.085 && b < 0.085, "{b}");
    }

    #[test]
    fn clamped_off_and_frozen_while_not_tracking() {
        assert!(
            (drive(2.0, 0.2, 0.0, 6.0) - 0.5).abs() < 1e-12,
            "anti-windup clamp"
        );
        let s = BiasSettings {
            distance: 0.0,
            ..BiasSettings::default()
        };
        let mut e = BiasEstimator::default();
        let h = CommandHistory::default();
        e.update(&s, &h, 0.0, Pose2::default(), 0.0, true);
        e.update(&s, &h, 0.0, Pose2::new(0.02, 0.0, 0.1), 0.1, true);
        assert_eq!(e.beta(), 0.0);
        // Held or aligning (adapt = false), and turning in place (no distance): no change.
        let s = BiasSettings::default();
        let mut e = BiasEstimator::default();
        e.update(&s, &h, 0.0, Pose2::default(), 0.0, false);
        e.update(&s, &h, 0.0, Pose2::new(0.02, 0.0, 0.1), 0.1, false);
        e.update(&s, &h, 0.0, Pose2::new(0.02, 0.0, 0.3), 0.2, true);
        assert_eq!(e.beta(), 0.0);
    }
}
