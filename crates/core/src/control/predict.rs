//! Latency compensation: carry a mocap pose forward to the instant the next command acts,
//! using the commands already sent (docs/concepts/method.md §9 item 4: latency was measured but not
//! compensated in the thesis).

use crate::path::Pose2;

const HISTORY: usize = 32;

/// The last commands sent, with the times they were issued (s, executive clock). Fixed size, so
/// recording never allocates.
#[derive(Debug, Clone)]
pub struct CommandHistory {
    items: [(f64, f64, f64); HISTORY],
    len: usize,
    head: usize,
}

impl Default for CommandHistory {
    fn default() -> Self {
        CommandHistory {
            items: [(0.0, 0.0, 0.0); HISTORY],
            len: 0,
            head: 0,
        }
    }
}

impl CommandHistory {
    pub fn push(&mut self, t: f64, v: f64, w: f64) {
        self.items[self.head] = (t, v, w);
        self.head = (self.head + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The i-th newest entry (0 = newest).
    fn newest(&self, i: usize) -> (f64, f64, f64) {
        self.items[(self.head + HISTORY - 1 - i) % HISTORY]
    }

    /// Body velocity acting at time `t` if every command acts `delay` s after it was issued.
    fn acting_at(&self, t: f64, delay: f64) -> (f64, f64) {
        for i in 0..self.len {
            let (tc, v, w) = self.newest(i);
            if tc + delay <= t {
                return (v, w);
            }
        }
        (0.0, 0.0)
    }

    /// Pose at `to`, starting from `pose` measured at `from`, integrating the unicycle exactly
    /// over the piecewise-constant commands (each acting `delay` s after issue).
    pub fn predict(&self, pose: Pose2, from: f64, to: f64, delay: f64) -> Pose2 {
        if to.partial_cmp(&from) != Some(std::cmp::Ordering::Greater) {
            return pose;
        }
        // Switch instants inside (from, to), oldest first.
        let mut p = pose;
        let mut t = from;
        for i in (0..self.len).rev() {
            let ts = self.newest(i).0 + delay;
            if ts > t && ts < to {
                let (v, w) = self.acting_at(t, delay);
                p = arc(p, v, w, ts - t);
                t = ts;
            }
        }
        let (v, w) = self.acting_at(t, delay);
        arc(p, v, w, to - t)
    }
}

/// Unicycle motion at constant (v, w) for `dt` seconds, exact.
pub fn arc(p: Pose2, v: f64, w: f64, dt: f64) -> Pose2 {
    let th = p.theta + w * dt;
    if (w * dt).abs() < 1e-9 {
        let m = p.theta + 0.5 * w * dt;
        Pose2::new(p.x + v * dt * m.cos(), p.y + v * dt * m.sin(), th)
    } else {
        let r = v / w;
        Pose2::new(
            p.x + r * (th.sin() - p.theta.sin()),
            p.y - r * (th.cos() - p.theta.cos()),
            th,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_then_turn_matches_hand_integration() {
        let mut h = CommandHistory::default();
        h.push(0.0, 0.2, 0.0);
        h.push(1.0, 0.0, 0.5);
        // Delay 0.1: (0.2, 0) acts 0.1..1.1, (0, 0.5) from 1.1. From t = 0.5 to 1.5:
        // 0.6 s straight = 0.12 m, then 0.4 s turning in place = 0.2 rad.
        let p = h.predict(Pose2::default(), 0.5, 1.5, 0.1);
        assert!((p.x - 0.12).abs() < 1e-12 && p.y.abs() < 1e-12 && (p.theta - 0.2).abs() < 1e-12);
    }

    #[test]
    fn arc_quarter_circle() {
        // v = 0.5, w = 0.5 → R = 1; after π s, θ = π/2: a quarter circle ending at (1, 1).
        let p = arc(Pose2::default(), 0.5, 0.5, std::f64::consts::PI);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn no_history_means_standing_still() {
        let h = CommandHistory::default();
        let p = h.predict(Pose2::new(1.0, 2.0, 0.3), 0.0, 1.0, 0.05);
        assert_eq!(p, Pose2::new(1.0, 2.0, 0.3));
    }
}
