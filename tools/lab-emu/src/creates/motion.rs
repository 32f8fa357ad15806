//! Wheel dynamics and pose integration of one emulated Create.
//!
//! Each wheel follows its commanded speed through an acceleration limit (a ramp) and then a
//! first-order lag, and the speed that moves the robot is quantised (1 mm/s by default).
//! Per-wheel bias scales what the wheel really does relative to the command (encoders see it);
//! per-wheel slip loses a fraction of the wheel's travel on the floor (encoders do not see it).
//! Pure: time is an argument.

/// Motion realism settings (all per robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Wheel acceleration limit (m/s²). Default 0.5.
    pub accel: f64,
    /// First-order lag time constant (s). Default 0.05.
    pub lag: f64,
    /// Speed quantum (m/s). Default 0.001 (1 mm/s).
    pub quantum: f64,
    /// Distance between the wheels (m).
    pub wheel_base: f64,
    /// Relative speed error `[right, left]`: wheel speed = command × (1 + bias). Default 0.
    pub bias: [f64; 2],
    /// Fraction of wheel travel lost on the floor `[right, left]`, 0..1. Default 0.
    pub slip: [f64; 2],
}

impl Params {
    pub fn new(wheel_base: f64) -> Self {
        Params {
            accel: 0.5,
            lag: 0.05,
            quantum: 0.001,
            wheel_base,
            bias: [0.0; 2],
            slip: [0.0; 2],
        }
    }
}

/// State of both wheels, `[right, left]`, m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wheels {
    ramp: [f64; 2],
    speed: [f64; 2],
}

impl Wheels {
    /// Advance by `dt` s toward `cmd` (`[right, left]`, m/s). `blocked` holds the wheels at 0.
    /// Returns the quantised wheel surface speeds that act during this step.
    pub fn step(&mut self, cmd: [f64; 2], dt: f64, p: &Params, blocked: bool) -> [f64; 2] {
        if blocked {
            *self = Wheels::default();
            return [0.0; 2];
        }
        let alpha = if p.lag > 0.0 {
            1.0 - (-dt / p.lag).exp()
        } else {
            1.0
        };
        let mut out = [0.0; 2];
        for i in 0..2 {
            let target = cmd[i] * (1.0 + p.bias[i]);
            let max = p.accel * dt;
            self.ramp[i] += (target - self.ramp[i]).clamp(-max, max);
            self.speed[i] += (self.ramp[i] - self.speed[i]) * alpha;
            out[i] = if p.quantum > 0.0 {
                (self.speed[i] / p.quantum).round() * p.quantum
            } else {
                self.speed[i]
            };
        }
        out
    }

    pub fn is_still(&self) -> bool {
        self.speed.iter().chain(&self.ramp).all(|v| v.abs() < 1e-4)
    }
}

/// Body velocity `(v, w)` over the floor from wheel surface speeds, after slip.
pub fn body_velocity(wheel: [f64; 2], p: &Params) -> (f64, f64) {
    let r = wheel[0] * (1.0 - p.slip[0]);
    let l = wheel[1] * (1.0 - p.slip[1]);
    ((r + l) / 2.0, (r - l) / p.wheel_base)
}

/// Integrate a pose `(x, y, θ)` over `dt` at constant `(v, w)` (midpoint heading).
pub fn integrate(pose: (f64, f64, f64), v: f64, w: f64, dt: f64) -> (f64, f64, f64) {
    let (x, y, th) = pose;
    let mid = th + w * dt / 2.0;
    let th2 = th + w * dt;
    let th2 =
        (th2 + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    (x + v * dt * mid.cos(), y + v * dt * mid.sin(), th2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cmd: f64, secs: f64, p: &Params) -> (Wheels, f64) {
        let mut w = Wheels::default();
        let mut d = 0.0;
        let dt = 0.005;
        for _ in 0..(secs / dt).round() as usize {
            let s = w.step([cmd, cmd], dt, p, false);
            d += body_velocity(s, p).0 * dt;
        }
        (w, d)
    }

    #[test]
    fn acceleration_limit_and_lag_shape_the_ramp() {
        let p = Params::new(0.235);
        // After 0.2 s the ramp is at 0.1 m/s (0.5 m/s² · 0.2 s); the lagged speed is below it.
        let (w, _) = run(0.2, 0.2, &p);
        assert!((w.ramp[0] - 0.1).abs() < 1e-9);
        assert!(w.speed[0] < 0.1 && w.speed[0] > 0.05);
        // 2 s at 0.2 m/s: 0.4 m minus ramp loss ½·0.2·0.4 = 0.04 and lag loss ≈ 0.2·0.05 = 0.01.
        let (_, d) = run(0.2, 2.0, &p);
        assert!((d - 0.35).abs() < 0.003, "{d}");
    }

    #[test]
    fn blocked_wheels_do_not_move_and_bias_scales() {
        let mut p = Params::new(0.235);
        let mut w = Wheels::default();
        assert_eq!(w.step([0.3, 0.3], 0.01, &p, true), [0.0, 0.0]);
        p.bias = [0.1, 0.0];
        let (w2, _) = run(0.2, 3.0, &p);
        assert!((w2.speed[0] - 0.22).abs() < 1e-3 && (w2.speed[1] - 0.2).abs() < 1e-3);
        w = Wheels::default();
        let s = w.step([0.0004, 0.0], 10.0, &Params::new(0.235), false);
        assert_eq!(s, [0.0, 0.0], "0.4 mm/s quantises to 0");
    }

    #[test]
    fn spin_in_place_integrates_heading() {
        let p = Params::new(0.235);
        let (v, w) = body_velocity([0.1175, -0.1175], &p);
        assert!(v.abs() < 1e-12 && (w - 1.0).abs() < 1e-12);
        let pose = integrate((0.0, 0.0, 0.0), 0.0, 1.0, 0.5);
        assert!((pose.2 - 0.5).abs() < 1e-12 && pose.0 == 0.0);
    }
}
