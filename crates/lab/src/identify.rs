//! Identification of one robot's wheel model from its commands and its mocap poses: per wheel
//! a gain (1 + bias), a shared first-order lag and acceleration limit, and the wheel base: the
//! model the emulator and the simulator drive (`lab_emu::creates::motion`: each wheel ramps
//! towards gain × command at the acceleration limit, then lags behind the ramp).
//!
//! The fit is on poses, not on differentiated speeds (mocap noise differentiated at 100 Hz is
//! tens of mm/s): the model is driven by the recorded commands from the start, and every
//! `WINDOW_S` it is re-anchored on the measured pose; the residuals are the predicted minus the
//! measured position (m) and heading × b₀/2 (m of wheel travel) at every pose sample.
//! Levenberg–Marquardt on the five parameters, forward-difference Jacobian. Pure: records in,
//! parameters out.
//!
//! [`Fit::model_toml`] writes the agent file's `[model]` section, which the executive's wheel
//! mapping, latency prediction and MPC take (docs/reference/agent-file.md). `spfc identify`
//! drives [`excitation`] on a robot and fits its records here.

/// The wheel model of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelModel {
    /// What each wheel really does per unit commanded, `[right, left]` (1 + bias).
    pub gain: [f64; 2],
    /// First-order lag time constant (s).
    pub lag: f64,
    /// Wheel acceleration limit (m/s²).
    pub accel: f64,
    /// Distance between the wheels (m).
    pub wheel_base: f64,
}

impl WheelModel {
    /// The nominal Create: no bias, 50 ms lag, 0.5 m/s², b = 0.235 m.
    pub fn nominal() -> WheelModel {
        WheelModel {
            gain: [1.0; 2],
            lag: 0.05,
            accel: 0.5,
            wheel_base: 0.235,
        }
    }

    fn to_vec(self) -> [f64; 5] {
        [
            self.gain[0],
            self.gain[1],
            self.lag,
            self.accel,
            self.wheel_base,
        ]
    }

    fn from_vec(p: [f64; 5]) -> WheelModel {
        WheelModel {
            gain: [p[0], p[1]],
            lag: p[2],
            accel: p[3],
            wheel_base: p[4],
        }
    }
}

/// A wheel-speed command `[right, left]` (m/s), acting from `t` (s) until the next one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub t: f64,
    pub wheels: [f64; 2],
}

/// A mocap pose at `t` (s): position (m), heading (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Re-anchoring interval of the pose prediction (s).
pub const WINDOW_S: f64 = 1.0;
/// Integration step of the model (s).
const DT: f64 = 0.001;

/// The fit's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub model: WheelModel,
    /// RMS of the position residuals (m) and of the heading residuals (rad).
    pub rms_position_m: f64,
    pub rms_heading_rad: f64,
    /// Residuals used (pose samples).
    pub samples: usize,
    pub iterations: usize,
}

/// Why a fit is not possible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    #[error("too few records: {commands} commands, {poses} poses (need at least 2 and 50)")]
    TooFew { commands: usize, poses: usize },
    #[error("a record is not finite or not in time order (record {0})")]
    BadRecord(usize),
    #[error("the fit did not converge to a physical model: {0:?}")]
    Unphysical(WheelModel),
}

/// The poses the model predicts at the pose samples' times: driven by the commands from the
/// start, integrated every DT from the first pose, re-anchored on the measured pose every
/// [`WINDOW_S`] (what the fit compares; `spfc identify` plots it beside the measured poses).
pub fn rollout(m: &WheelModel, cmds: &[Command], poses: &[PoseSample]) -> Vec<PoseSample> {
    let alpha = if m.lag > 0.0 {
        1.0 - (-DT / m.lag).exp()
    } else {
        1.0
    };
    let mut ramp = [0.0; 2];
    let mut speed = [0.0; 2];
    let mut out = Vec::with_capacity(poses.len());
    let mut ci = 0;
    let mut t = cmds[0].t.min(poses[0].t);
    let mut pose = (poses[0].x, poses[0].y, poses[0].theta);
    let mut anchor = poses[0].t;
    for p in poses {
        // re-anchor on the measured pose every WINDOW_S (the previous sample's)
        if p.t - anchor >= WINDOW_S
            && let Some(last) = out.len().checked_sub(1)
        {
            let q = poses[last];
            pose = (q.x, q.y, q.theta);
            anchor = q.t;
        }
        while t + DT <= p.t + 1e-12 {
            while ci + 1 < cmds.len() && cmds[ci + 1].t <= t + 1e-12 {
                ci += 1;
            }
            let c = if cmds[ci].t <= t + 1e-12 {
                cmds[ci].wheels
            } else {
                [0.0; 2]
            };
            for i in 0..2 {
                let max = m.accel * DT;
                ramp[i] += (c[i] * m.gain[i] - ramp[i]).clamp(-max, max);
                speed[i] += (ramp[i] - speed[i]) * alpha;
            }
            if t >= poses[0].t - 1e-12 {
                let v = (speed[0] + speed[1]) / 2.0;
                let w = (speed[0] - speed[1]) / m.wheel_base;
                let mid = pose.2 + w * DT / 2.0;
                pose = (
                    pose.0 + v * DT * mid.cos(),
                    pose.1 + v * DT * mid.sin(),
                    pose.2 + w * DT,
                );
            }
            t += DT;
        }
        out.push(PoseSample {
            t: p.t,
            x: pose.0,
            y: pose.1,
            theta: pose.2,
        });
    }
    out
}

/// Residuals, three per pose: position x, y (m) and heading × b₀/2 (m).
fn residuals(m: &WheelModel, cmds: &[Command], poses: &[PoseSample], out: &mut Vec<f64>) {
    let pred = rollout(m, cmds, poses);
    out.clear();
    let half = WheelModel::nominal().wheel_base / 2.0;
    for (a, b) in pred.iter().zip(poses) {
        out.push(a.x - b.x);
        out.push(a.y - b.y);
        out.push(half * spfc_core::path::wrap_angle(a.theta - b.theta));
    }
}

/// Fit the wheel model to `cmds` (time order) and `poses` (time order), starting from
/// `start` (e.g. [`WheelModel::nominal`]).
pub fn fit(
    cmds: &[Command],
    poses: &[PoseSample],
    start: WheelModel,
) -> Result<Fit, IdentifyError> {
    if cmds.len() < 2 || poses.len() < 50 {
        return Err(IdentifyError::TooFew {
            commands: cmds.len(),
            poses: poses.len(),
        });
    }
    for (i, w) in cmds.windows(2).enumerate() {
        let ok = w
            .iter()
            .all(|c| c.t.is_finite() && c.wheels.iter().all(|v| v.is_finite()));
        if !ok || w[1].t < w[0].t {
            return Err(IdentifyError::BadRecord(i + 1));
        }
    }
    for (i, w) in poses.windows(2).enumerate() {
        let ok = w
            .iter()
            .all(|p| [p.t, p.x, p.y, p.theta].iter().all(|v| v.is_finite()));
        if !ok || w[1].t <= w[0].t {
            return Err(IdentifyError::BadRecord(i + 1));
        }
    }
    let mut p = start.to_vec();
    let mut r = Vec::new();
    residuals(&WheelModel::from_vec(p), cmds, poses, &mut r);
    let mut cost: f64 = r.iter().map(|x| x * x).sum();
    let mut lambda = 1e-3;
    let mut jac = vec![[0.0; 5]; r.len()];
    let mut rk = Vec::new();
    let mut iterations = 0;
    for _ in 0..60 {
        iterations += 1;
        for k in 0..5 {
            let mut q = p;
            let h = 1e-6 * p[k].abs().max(1e-3);
            q[k] += h;
            residuals(&WheelModel::from_vec(q), cmds, poses, &mut rk);
            for (j, (a, b)) in jac.iter_mut().zip(rk.iter().zip(&r)) {
                j[k] = (a - b) / h;
            }
        }
        let mut jtj = [[0.0; 5]; 5];
        let mut jtr = [0.0; 5];
        for (j, &e) in jac.iter().zip(&r) {
            for a in 0..5 {
                jtr[a] += j[a] * e;
                for b in 0..5 {
                    jtj[a][b] += j[a] * j[b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut m = jtj;
            for (a, row) in m.iter_mut().enumerate() {
                row[a] += lambda * jtj[a][a].max(1e-12);
            }
            let Some(step) = solve5(m, jtr.map(|x| -x)) else {
                lambda *= 10.0;
                continue;
            };
            let mut q = p;
            for k in 0..5 {
                q[k] += step[k];
            }
            if q[2] < 0.0 || q[3] <= 0.0 || q[4] <= 0.0 {
                lambda *= 10.0;
                continue;
            }
            residuals(&WheelModel::from_vec(q), cmds, poses, &mut rk);
            let c: f64 = rk.iter().map(|x| x * x).sum();
            if c < cost {
                let done = (cost - c) < 1e-10 * cost.max(1e-30);
                p = q;
                cost = c;
                std::mem::swap(&mut r, &mut rk);
                lambda = (lambda / 10.0).max(1e-9);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let model = WheelModel::from_vec(p);
    if !(model.gain.iter().all(|g| *g > 0.2 && *g < 5.0)
        && model.lag >= 0.0
        && model.lag < 2.0
        && model.wheel_base > 0.05
        && model.wheel_base < 1.0)
    {
        return Err(IdentifyError::Unphysical(model));
    }
    let n = poses.len();
    let half = WheelModel::nominal().wheel_base / 2.0;
    let (mut sp, mut sh) = (0.0, 0.0);
    for c in r.chunks(3) {
        sp += c[0] * c[0] + c[1] * c[1];
        sh += (c[2] / half).powi(2);
    }
    Ok(Fit {
        model,
        rms_position_m: (sp / n as f64).sqrt(),
        rms_heading_rad: (sh / n as f64).sqrt(),
        samples: n,
        iterations,
    })
}

impl Fit {
    /// The agent file's `[model]` section for this fit (docs/reference/agent-file.md).
    pub fn model_toml(&self) -> String {
        let m = &self.model;
        format!(
            "[model]\n\
             gain_right = {}\n\
             gain_left = {}\n\
             lag = {}\n\
             accel = {}\n\
             wheel_base = {}\n\
             residual_position_m = {}\n\
             residual_heading_rad = {}\n",
            m.gain[0],
            m.gain[1],
            m.lag,
            m.accel,
            m.wheel_base,
            self.rms_position_m,
            self.rms_heading_rad
        )
    }
}

/// Solve the 5×5 system `a x = b` by Gaussian elimination with partial pivoting.
fn solve5(mut a: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for c in 0..5 {
        let piv = (c..5).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-300 || !a[piv][c].is_finite() {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        let pivot_row = a[c];
        for r in c + 1..5 {
            let f = a[r][c] / pivot_row[c];
            for (x, p) in a[r][c..].iter_mut().zip(&pivot_row[c..]) {
                *x -= f * p;
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 5];
    for c in (0..5).rev() {
        let s: f64 = (c + 1..5).map(|k| a[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    Some(x)
}

/// The excitation: wheel-speed steps that stay near the start, as (duration s, [right, left]
/// m/s): forward and back at two speeds, spins both ways, arcs both ways and back; every
/// wheel speed within `wheel_max`. About 30 s; its net displacement is nil by construction
/// (each move is undone), and no leg goes further than 0.3 m from the start on a nominal
/// robot, inside a 1.5 m square with room to spare.
pub fn excitation(wheel_max: f64) -> Vec<(f64, [f64; 2])> {
    let f = |x: f64| x.min(wheel_max);
    let (a, b) = (f(0.15), f(0.3));
    vec![
        (1.0, [0.0, 0.0]),
        (2.0, [a, a]),
        (1.0, [0.0, 0.0]),
        (2.0, [-a, -a]),
        (1.0, [0.0, 0.0]),
        (1.0, [b, b]),
        (1.0, [0.0, 0.0]),
        (1.0, [-b, -b]),
        (1.0, [0.0, 0.0]),
        (2.0, [a, -a]),
        (1.0, [0.0, 0.0]),
        (2.0, [-a, a]),
        (1.0, [0.0, 0.0]),
        (2.0, [b, a / 2.0]),
        (1.0, [0.0, 0.0]),
        (2.0, [-b, -a / 2.0]),
        (1.0, [0.0, 0.0]),
        (2.0, [a / 2.0, b]),
        (1.0, [0.0, 0.0]),
        (2.0, [-a / 2.0, -b]),
        (1.0, [0.0, 0.0]),
    ]
}

/// Drive the emulator's wheel model (`p`, 5 ms steps) through [`excitation`] with commands
/// every 0.1 s in whole mm/s, and sample mocap at `rate` Hz with N(0, `noise_pos` m) per axis and
/// N(0, `noise_rot` °) noise (its own random stream from `seed`). Returns the commands, the
/// poses and the farthest the robot got from its start along x or y (m).
pub fn record_emulated(
    p: &lab_emu::creates::motion::Params,
    rate: f64,
    noise_pos: f64,
    noise_rot: f64,
    seed: u64,
) -> (Vec<Command>, Vec<PoseSample>, f64) {
    use lab_emu::creates::motion::{self, Wheels};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let pos = Normal::new(0.0, noise_pos.max(0.0)).unwrap_or(Normal::new(0.0, 0.0).expect("σ 0"));
    let rot = Normal::new(0.0, noise_rot.max(0.0).to_radians())
        .unwrap_or(Normal::new(0.0, 0.0).expect("σ 0"));
    let mm = |x: f64| (x * 1000.0).round() / 1000.0;
    let mut cmds = Vec::new();
    let mut t0 = 0.0;
    for (d, w) in excitation(0.5) {
        let n = (d / 0.1f64).round() as usize;
        for k in 0..n {
            cmds.push(Command {
                t: t0 + k as f64 * 0.1,
                wheels: w.map(mm),
            });
        }
        t0 += d;
    }
    let tick = 0.005;
    // one frame every `every` ticks (a whole number: 200 Hz physics)
    let every = ((1.0 / rate.clamp(1.0, 200.0)) / tick).round().max(1.0) as usize;
    let mut wheels = Wheels::default();
    let mut pose = (0.0, 0.0, 0.0);
    let mut poses = Vec::new();
    let mut far: f64 = 0.0;
    let mut ci = 0;
    for k in 0..(t0 / tick).round() as usize {
        let t = k as f64 * tick;
        while ci + 1 < cmds.len() && cmds[ci + 1].t <= t + 1e-9 {
            ci += 1;
        }
        if k % every == 0 {
            poses.push(PoseSample {
                t,
                x: pose.0 + pos.sample(&mut rng),
                y: pose.1 + pos.sample(&mut rng),
                theta: pose.2 + rot.sample(&mut rng),
            });
        }
        let s = wheels.step(cmds[ci].wheels, tick, p, false);
        let (v, w) = motion::body_velocity(s, p);
        pose = motion::integrate(pose, v, w, tick);
        far = far.max(pose.0.abs()).max(pose.1.abs());
    }
    (cmds, poses, far)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lab_emu::creates::motion::Params;

    fn record(p: &Params, seed: u64) -> (Vec<Command>, Vec<PoseSample>, f64) {
        record_emulated(p, 100.0, 0.0005, 0.2, seed)
    }

    #[test]
    fn recovers_the_emulators_wheels() {
        // A worn robot: right wheel +1.5 %, left −2 %, 80 ms lag, 0.4 m/s², b = 0.24 m.
        let mut p = Params::new(0.24);
        p.bias = [0.015, -0.02];
        p.lag = 0.08;
        p.accel = 0.4;
        let (cmds, poses, far) = record(&p, 7);
        let duration = poses.last().unwrap().t;
        assert!(duration < 60.0, "{duration} s");
        assert!(
            far < 0.75,
            "left a 1.5 m square centred on the start: {far} m"
        );
        let f = fit(&cmds, &poses, WheelModel::nominal()).unwrap();
        eprintln!("{f:?} ({duration} s, within {far:.2} m of the start)");
        let m = f.model;
        for (i, b) in p.bias.iter().enumerate() {
            let rel = (m.gain[i] - (1.0 + b)).abs() / (1.0 + b);
            assert!(rel < 0.005, "wheel {i}: gain {} for {}", m.gain[i], 1.0 + b);
        }
        assert!(
            (m.lag - p.lag).abs() / p.lag < 0.10,
            "lag {} for {}",
            m.lag,
            p.lag
        );
        assert!(
            (m.wheel_base - 0.24).abs() / 0.24 < 0.01,
            "b {}",
            m.wheel_base
        );
        assert!((m.accel - p.accel).abs() / p.accel < 0.10, "a {}", m.accel);
        // the residuals are the mocap noise, not model error
        assert!(f.rms_position_m < 0.002, "{f:?}");
        // The fit as an agent file's [model]: read back by the agent-file parser, validated,
        // the same numbers; the wheel mapping and the MPC take them.
        let text = format!(
            "[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\n[path]\nsource = \"planner\"\n{}",
            f.model_toml()
        );
        let cfg = spfc_config::parse("agent.toml", &text).unwrap();
        let sec = cfg.model.as_ref().unwrap();
        assert_eq!((sec.gain_right, sec.gain_left), (m.gain[0], m.gain[1]));
        assert_eq!(
            (sec.lag, sec.accel, sec.wheel_base),
            (m.lag, m.accel, m.wheel_base)
        );
        assert_eq!(cfg.wheel_gain(), m.gain);
        assert_eq!(cfg.wheel_base(), m.wheel_base);
        assert_eq!(cfg.mpc_params().accel_max, Some(m.accel));
    }

    #[test]
    fn refuses_short_or_disordered_records() {
        let c = [Command {
            t: 0.0,
            wheels: [0.1; 2],
        }];
        let e = fit(&c, &[], WheelModel::nominal()).unwrap_err();
        assert!(matches!(e, IdentifyError::TooFew { .. }), "{e}");
        let (cmds, mut poses, _) = record(&Params::new(0.235), 1);
        poses[10].t = poses[9].t;
        let e = fit(&cmds, &poses, WheelModel::nominal()).unwrap_err();
        assert_eq!(e, IdentifyError::BadRecord(10));
    }
}
