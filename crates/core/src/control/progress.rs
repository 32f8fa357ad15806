//! Measured progress along the path: what the agent tells its neighbours and feeds its own
//! consensus. From the mocap poses alone, never from the commands: a robot held by hand, slowed
//! by a wheel bias or slipping makes the progress it makes, whatever it was told (a
//! held robot advertising its commanded 0.5 m/s was extrapolated forward by its neighbours).
//!
//! The measured pose is projected with a tracker of its own (the control step's tracker sees
//! the latency-compensated pose, which moves with the commands), ṡ is the finite difference of
//! s between consecutive frames through a first-order filter of time constant τ, and s is
//! carried from the frame's time to `now` at that ṡ.

use crate::path::{Path, Pose2};
use crate::spatial::{Tracker, TrackerSettings};

/// Settings of the measured progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressSettings {
    /// Time constant τ (s) of the ṡ filter: one control period, so a stop shows within
    /// 0.4 s (below 1/10 of the speed before) and 0.5 mm mocap noise leaves ~4 mm/s on ṡ.
    pub tau: f64,
    /// Frames further apart (s) restart the filter from their mean speed.
    pub max_gap: f64,
}

impl Default for ProgressSettings {
    fn default() -> Self {
        ProgressSettings {
            tau: 0.1,
            max_gap: 0.5,
        }
    }
}

/// The meter's state between periods.
#[derive(Debug, Clone)]
pub struct ProgressMeter {
    tracker: Tracker,
    /// (time, s) of the last frame used.
    last: Option<(f64, f64)>,
    sdot: f64,
}

impl ProgressMeter {
    pub fn new(tracker: TrackerSettings) -> Self {
        ProgressMeter {
            tracker: Tracker::new(tracker),
            last: None,
            sdot: 0.0,
        }
    }

    /// Forget everything (a new path).
    pub fn reset(&mut self) {
        self.tracker.reset();
        self.last = None;
        self.sdot = 0.0;
    }

    /// Feed the newest measured pose (true at `measured_at`); returns (s at `now`, ṡ), or
    /// `None` for a pose the tracker cannot use. The same frame fed twice changes nothing.
    pub fn update(
        &mut self,
        s: &ProgressSettings,
        path: &Path,
        pose: Pose2,
        measured_at: f64,
        now: f64,
    ) -> Option<(f64, f64)> {
        match self.last {
            Some((t0, s0)) if measured_at <= t0 => {
                return Some((s0 + self.sdot * (now - t0).max(0.0), self.sdot));
            }
            _ => {}
        }
        let sp = self.tracker.update(path, pose)?;
        if let Some((t0, s0)) = self.last {
            let dt = measured_at - t0;
            let raw = (sp.s - s0) / dt;
            if dt > s.max_gap {
                self.sdot = raw;
            } else {
                self.sdot += dt / (s.tau + dt) * (raw - self.sdot);
            }
        }
        self.last = Some((measured_at, sp.s));
        Some((sp.s + self.sdot * (now - measured_at).max(0.0), self.sdot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_the_measured_speed_and_shows_a_stop_within_0_4_s() {
        let path = Path::from_pieces(Pose2::default(), &[(10.0, 0.0)]).unwrap();
        let s = ProgressSettings::default();
        let mut m = ProgressMeter::new(TrackerSettings::default());
        let mut x = 1.0;
        let mut out = (0.0, 0.0);
        for k in 0..30 {
            let t = 0.1 * k as f64;
            // Frames 10 ms old at each step.
            out = m
                .update(&s, &path, Pose2::new(x, 0.01, 0.0), t - 0.01, t)
                .unwrap();
            x += 0.02;
        }
        // 0.2 m/s measured; s carried 10 ms to now.
        assert!((out.1 - 0.2).abs() < 1e-6, "{out:?}");
        assert!((out.0 - (x - 0.02 + 0.002)).abs() < 1e-6, "{out:?}");
        // Held: the pose stops moving; ṡ falls below 0.02 m/s within 0.4 s.
        for k in 30..35 {
            let t = 0.1 * k as f64;
            out = m
                .update(&s, &path, Pose2::new(x, 0.01, 0.0), t - 0.01, t)
                .unwrap();
        }
        assert!(out.1.abs() < 0.02, "{out:?}");
        // The same frame again changes nothing but the carry to now.
        let again = m
            .update(&s, &path, Pose2::new(x, 0.01, 0.0), 3.39, 3.5)
            .unwrap();
        assert_eq!(again.1, out.1);
    }
}
