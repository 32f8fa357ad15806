//! A robot that is told to drive but does not move (held by hand, wheels blocked, stuck on a
//! cable) is stalled: pushing on is pointless and, for the wheel motors, harmful. Judged from
//! the measured pose (mocap) alone, so it is the same in the executive and the simulator.
//!
//! Commanded |v| ≥ `min_speed` for `after` seconds with the pose within `min_motion` of where it
//! was: stalled. The command is then 0 for `rest` seconds, after which the controller tries
//! again; a retry that moves the robot more than `min_motion` ends the stall.

use crate::path::Pose2;

/// Stall detection settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallSettings {
    /// Time (s) commanded motion may show no movement before the robot counts as stalled.
    pub after: f64,
    /// Movement (m) that counts as moving.
    pub min_motion: f64,
    /// Commanded speed (m/s) below which nothing is expected to move (the end-of-path creep).
    pub min_speed: f64,
    /// Time (s) the command is held at 0 before a retry.
    pub rest: f64,
}

impl Default for StallSettings {
    fn default() -> Self {
        StallSettings {
            after: 0.5,
            min_motion: 0.02,
            min_speed: 0.05,
            rest: 1.0,
        }
    }
}

/// The detector's state between periods.
#[derive(Debug, Clone, Default)]
pub struct StallWatch {
    /// Since when, and from where, motion has been commanded without the robot leaving.
    since: Option<(f64, Pose2)>,
    /// Stalled: hold at 0 until this time.
    rest_until: Option<f64>,
    /// Stalled and not yet seen moving again (retries included).
    stalled: bool,
}

impl StallWatch {
    /// Feed this period's measured pose and the speed commanded last period; true when the
    /// command must be 0 now (stalled, resting).
    pub fn update(&mut self, s: &StallSettings, now: f64, pose: Pose2, commanded_v: f64) -> bool {
        if let Some(until) = self.rest_until {
            if now < until {
                return true;
            }
            self.rest_until = None;
            self.since = None;
        }
        if commanded_v.abs() < s.min_speed {
            self.since = None;
            return false;
        }
        let Some((t0, p0)) = self.since else {
            self.since = Some((now, pose));
            return false;
        };
        if (pose.x - p0.x).hypot(pose.y - p0.y) > s.min_motion {
            self.since = Some((now, pose));
            self.stalled = false;
            return false;
        }
        if now - t0 > s.after {
            self.stalled = true;
            self.rest_until = Some(now + s.rest);
            self.since = None;
            return true;
        }
        false
    }

    /// Stalled and not seen moving since (also during a retry).
    pub fn stalled(&self) -> bool {
        self.stalled
    }

    pub fn reset(&mut self) {
        *self = StallWatch::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64) -> Pose2 {
        Pose2::new(x, 0.0, 0.0)
    }

    #[test]
    fn a_held_robot_is_stalled_after_half_a_second_then_retried_after_a_rest() {
        let s = StallSettings::default();
        let mut w = StallWatch::default();
        // Commanded 0.2 m/s, never moves: 0.1 s periods.
        let mut first = None;
        for k in 0..30 {
            let t = k as f64 * 0.1;
            if w.update(&s, t, at(0.0), 0.2) && first.is_none() {
                first = Some(k);
            }
        }
        // Armed at t = 0, stalled at the first period past 0.5 s (k = 6, t = 0.6 s).
        assert_eq!(first, Some(6));
        assert!(w.stalled());
    }

    #[test]
    fn a_moving_robot_never_stalls_and_a_retry_that_moves_ends_the_stall() {
        let s = StallSettings::default();
        let mut w = StallWatch::default();
        for k in 0..50 {
            let t = k as f64 * 0.1;
            assert!(!w.update(&s, t, at(0.02 * k as f64), 0.2), "t = {t}");
        }
        for k in 0..7 {
            w.update(&s, 10.0 + k as f64 * 0.1, at(1.0), 0.2);
        }
        assert!(w.stalled());
        // Rest: held at 0 for 1 s whatever comes.
        assert!(w.update(&s, 11.0, at(1.0), 0.0));
        // Retry after the rest: the robot moves; the stall ends.
        assert!(!w.update(&s, 11.7, at(1.0), 0.2));
        assert!(!w.update(&s, 11.8, at(1.05), 0.2));
        assert!(!w.stalled());
    }

    #[test]
    fn a_slow_creep_is_not_expected_to_move() {
        let s = StallSettings::default();
        let mut w = StallWatch::default();
        for k in 0..50 {
            assert!(!w.update(&s, k as f64 * 0.1, at(0.0), 0.01));
        }
    }
}
