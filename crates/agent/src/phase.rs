//! Phase locking the control loop to the mocap stream: the loop keeps its absolute period, but
//! its deadlines are nudged so each step runs shortly after a frame arrives, so the pose it uses
//! is ~1 ms old instead of anything up to a whole mocap period (8.3 ms at 120 Hz).

/// Estimates the mocap frame period from (frame number, receive time) pairs and returns the
/// deadline correction that moves the pose age towards `target` seconds. Pure: times are
/// arguments (seconds on the executive clock).
#[derive(Debug, Clone)]
pub struct PhaseLock {
    target: f64,
    last: Option<(u64, f64)>,
    frame_period: Option<f64>,
}

impl PhaseLock {
    pub fn new(target: f64) -> Self {
        PhaseLock {
            target,
            last: None,
            frame_period: None,
        }
    }

    /// The mocap frame period estimate (s), once two frames have been seen.
    pub fn frame_period(&self) -> Option<f64> {
        self.frame_period
    }

    /// Seconds to move the next deadline by (negative = earlier), given the newest pose's
    /// frame number and receive time and the step's start time.
    pub fn correction(&mut self, received: f64, frame: u64, step_start: f64) -> f64 {
        if let Some((f0, t0)) = self.last
            && frame > f0
            && received > t0
        {
            let est = (received - t0) / (frame - f0) as f64;
            self.frame_period = Some(match self.frame_period {
                Some(p) => 0.8 * p + 0.2 * est,
                None => est,
            });
        }
        self.last = Some((frame, received));
        let Some(tm) = self.frame_period.filter(|p| *p > 1e-4 && *p < 0.1) else {
            return 0.0;
        };
        // Error of the age against the target, wrapped to (−T/2, T/2]: an age just short of a
        // full frame period means the step ran just before the next frame — move later.
        let mut e = (step_start - received - self.target) % tm;
        if e > tm / 2.0 {
            e -= tm;
        } else if e <= -tm / 2.0 {
            e += tm;
        }
        // Half the error per step: converges in a few steps without chasing arrival noise.
        -0.5 * e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames every 1/120 s from t = 0.0031; a 10 Hz loop starting at an arbitrary phase.
    fn simulate(start: f64) -> Vec<f64> {
        let tm = 1.0 / 120.0;
        let mut lock = PhaseLock::new(0.001);
        let mut t = start;
        let mut ages = Vec::new();
        for _ in 0..20 {
            let k = ((t - 0.0031) / tm).floor();
            let received = 0.0031 + k * tm;
            ages.push(t - received);
            t += 0.1 + lock.correction(received, k as u64, t);
        }
        ages
    }

    #[test]
    fn pose_age_converges_to_the_target_from_any_phase() {
        for start in [0.0, 0.002, 0.0045, 0.0079, 0.0083] {
            let ages = simulate(start);
            let last = ages.last().unwrap();
            assert!((last - 0.001).abs() < 2e-4, "start {start}: ages {ages:?}");
        }
    }

    #[test]
    fn no_correction_before_the_frame_period_is_known() {
        let mut lock = PhaseLock::new(0.001);
        assert_eq!(lock.correction(1.0, 10, 1.005), 0.0);
        assert!(lock.frame_period().is_none());
    }
}
