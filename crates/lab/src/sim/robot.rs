//! One simulated robot: the emulator's wheel model (`lab_emu::creates::motion`: acceleration
//! limit, lag, 1 mm/s quantisation, per-wheel bias) integrated at 200 Hz, and what the mocap
//! system reports of it (noise, latency, dropped and tracking-lost frames), seeded.

use crate::scenario::Realism;
use lab_emu::creates::motion::{self, Params, Wheels};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Physics step (s): the emulator's 200 Hz tick (`lab_emu::creates::TICK_S`).
pub const TICK_S: f64 = lab_emu::creates::TICK_S;

/// A mocap observation: the noisy pose, when it was true and when it arrives (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub measured_at: f64,
    pub received_at: f64,
}

pub struct Robot {
    pub params: Params,
    /// The per-wheel gains the commands are divided by (an identified model); 1 = nominal.
    pub gain: [f64; 2],
    wheels: Wheels,
    /// Commanded wheel speeds `[right, left]` (m/s), as the Open Interface receives them.
    cmd: [f64; 2],
    /// Ground truth (x, y, θ) and the current body speeds.
    pub pose: (f64, f64, f64),
    pub v: f64,
    pub w: f64,
    rng: StdRng,
    pos: Normal<f64>,
    rot: Normal<f64>,
    drop_p: f64,
    lost_p: f64,
    latency: f64,
}

fn normal(sigma: f64) -> Normal<f64> {
    Normal::new(
        0.0,
        if sigma.is_finite() {
            sigma.max(0.0)
        } else {
            0.0
        },
    )
    .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("σ 0 is valid"))
}

impl Robot {
    /// A robot at `pose` with the scenario's realism; the wheel bias is drawn from
    /// N(0, wheel_spread) per wheel, the start error is not applied here.
    pub fn new(pose: (f64, f64, f64), wheel_base: f64, r: &Realism, seed: u64) -> Robot {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut params = Params::new(wheel_base);
        params.accel = r.wheel_accel;
        params.lag = r.wheel_lag;
        let spread = normal(r.wheel_spread);
        params.bias = [spread.sample(&mut rng), spread.sample(&mut rng)];
        Robot {
            gain: [1.0; 2],
            params,
            wheels: Wheels::default(),
            cmd: [0.0; 2],
            pose,
            v: 0.0,
            w: 0.0,
            rng,
            pos: normal(r.mocap_noise_pos),
            rot: normal(r.mocap_noise_rot.to_radians()),
            drop_p: r.mocap_drop.clamp(0.0, 1.0),
            lost_p: r.mocap_lost.clamp(0.0, 1.0),
            latency: r.mocap_latency_ms.max(0.0) / 1000.0,
        }
    }

    /// Command body speeds (v m/s, w rad/s): the Open Interface's Drive Direct wheel speeds,
    /// whole mm/s within ±500 mm/s (Create 2 OI spec, opcode 145).
    pub fn drive(&mut self, v: f64, w: f64) {
        let half = w * self.params.wheel_base / 2.0;
        let mm = |x: f64| (x * 1000.0).round().clamp(-500.0, 500.0) / 1000.0;
        // x / 1.0 is x exactly: the nominal model's commands are unchanged, bit for bit
        self.cmd = [mm((v + half) / self.gain[0]), mm((v - half) / self.gain[1])];
    }

    /// Advance one physics tick; `blocked` holds the wheels still (a "hold" fault).
    pub fn tick(&mut self, blocked: bool) {
        let s = self.wheels.step(self.cmd, TICK_S, &self.params, blocked);
        let (v, w) = motion::body_velocity(s, &self.params);
        self.pose = motion::integrate(self.pose, v, w, TICK_S);
        (self.v, self.w) = (v, w);
    }

    /// The mocap frame exposed at `now` (s), if it reaches the executive: dropped frames and
    /// tracking-lost frames (which the executive's NatNet source rejects) give `None`.
    pub fn observe(&mut self, now: f64, hidden: bool) -> Option<Observation> {
        let dropped = self.drop_p > 0.0 && self.rng.random_bool(self.drop_p);
        let lost = self.lost_p > 0.0 && self.rng.random_bool(self.lost_p);
        // Draw the noise even for frames that are thrown away, so one robot's random stream
        // does not depend on its losses.
        let (nx, ny, nt) = (
            self.pos.sample(&mut self.rng),
            self.pos.sample(&mut self.rng),
            self.rot.sample(&mut self.rng),
        );
        if dropped || lost || hidden {
            return None;
        }
        let (x, y, th) = self.pose;
        Some(Observation {
            x: x + nx,
            y: y + ny,
            theta: spfc_core::path::wrap_angle(th + nt),
            measured_at: now,
            received_at: now + self.latency,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_like_the_emulator_and_blocks_on_hold() {
        let r = Realism {
            wheel_spread: 0.0,
            ..Realism::default()
        };
        let mut b = Robot::new((0.0, 0.0, 0.0), 0.235, &r, 1);
        b.drive(0.2, 0.0);
        for _ in 0..400 {
            b.tick(false);
        }
        // 2 s at 0.2 m/s from rest: 0.35 m (ramp + lag losses, as motion.rs's own test).
        assert!((b.pose.0 - 0.35).abs() < 0.003, "{:?}", b.pose);
        let x = b.pose.0;
        for _ in 0..100 {
            b.tick(true);
        }
        assert_eq!(b.pose.0, x);
        assert_eq!(b.v, 0.0);
    }

    #[test]
    fn observations_are_late_noisy_and_sometimes_missing() {
        let r = Realism {
            mocap_drop: 0.1,
            mocap_lost: 0.0,
            ..Realism::default()
        };
        let mut b = Robot::new((1.0, 2.0, 0.5), 0.235, &r, 3);
        let mut n = 0;
        for k in 0..1000 {
            if let Some(o) = b.observe(k as f64 / 120.0, false) {
                n += 1;
                assert!((o.received_at - o.measured_at - 0.005).abs() < 1e-12);
                assert!((o.x - 1.0).abs() < 0.005 && (o.theta - 0.5).abs() < 0.01);
            }
        }
        assert!((850..950).contains(&n), "{n}");
        assert!(b.observe(0.0, true).is_none());
    }
}
