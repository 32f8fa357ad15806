//! The curvature-aware cap on the formation speed: the largest path speed ṡ at which no agent
//! of the formation exceeds its wheel-speed, yaw-rate or ground-speed limits over the coming
//! stretch of path, braking early enough for the acceleration limit.
//!
//! An agent j in lane e_j on a stretch of curvature κ, moving at path speed ṡ, drives at ground
//! speed v = ṡ(1 − κ e_j) and yaw rate w = ṡ κ (the lane is parallel to the path), so its
//! wheels turn at v ± w b/2 = ṡ((1 − κ e_j) ± κ b/2). Each limit is linear in ṡ, so the lane's
//! top speed on that stretch is [`lane_speed`]. The thesis held ṡ_ref at ṡ_form whatever the
//! curvature, so its outer agents saturated w on curves (docs/concepts/method.md §8, 12 agents; §9.2);
//! capping ṡ_ref here removes that saturation before the MPC ever sees it.
//!
//! For a constraint of top speed c starting d metres ahead, the speed allowed *now* is the
//! largest ṡ from which braking at a per control period T still meets c on arrival, with ṡ held
//! for one period first (the controller acts once per period):
//!
//! ```text
//!     ṡ² ≤ c² + 2 a (d − ṡ T)   ⇒   ṡ ≤ −aT + sqrt(a²T² + c² + 2 a d)      (d ≥ c T)
//! ```
//!
//! and ṡ ≤ c once d < cT (the agent may enter the stretch at c). With the cap applied every
//! period, the next period's cap is never below ṡ − aT, so following it never needs harder
//! braking than the limit. The test `twelve_formation_on_a_dubins_path_stays_inside_the_limits`
//! fails without the braking term (a wheel reaches 0.49 m/s against 0.3) and without the
//! one-period hold (0.33 m/s).

use crate::mpc::MpcParams;
use crate::path::Path;

/// The limits one agent must respect, the same for every agent of the formation (a formation
/// of one robot model). Build with [`CapLimits::from_mpc`] from the agent's own MPC settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapLimits {
    /// Lowest ground speed the MPC will command (m/s); only used by the feasibility check.
    pub v_min: f64,
    /// Largest ground speed (m/s).
    pub v_max: f64,
    /// Largest |yaw rate| (rad/s).
    pub w_max: f64,
    /// Distance between the wheels b (m).
    pub wheel_base: f64,
    /// Largest |wheel speed| (m/s); `None`: not limited.
    pub wheel_speed_max: Option<f64>,
    /// Largest path acceleration a (m/s²), for braking before a curve; `None`: the cap does not
    /// look ahead (braking is then the MPC's problem).
    pub accel_max: Option<f64>,
    /// Control period T (s): the cap assumes ṡ is held this long before braking starts.
    pub period: f64,
}

impl Default for CapLimits {
    /// The thesis's boxes (v ≤ 1 m/s... its code used 0.5; |w| ≤ 0.5 rad/s), a Create 2's wheel
    /// base and 0.5 m/s wheel limit, a = 0.5 m/s², T = 0.1 s.
    fn default() -> Self {
        CapLimits {
            v_min: 0.01,
            v_max: 0.5,
            w_max: 0.5,
            wheel_base: 0.235,
            wheel_speed_max: Some(0.5),
            accel_max: Some(0.5),
            period: 0.1,
        }
    }
}

impl CapLimits {
    /// The limits the agent's MPC enforces: |w| ≤ min(w_max, −w_min), its wheel and
    /// acceleration limits and period.
    pub fn from_mpc(p: &MpcParams) -> CapLimits {
        CapLimits {
            v_min: p.v_min,
            v_max: p.v_max,
            w_max: p.w_max.min(-p.w_min),
            wheel_base: p.wheel_base,
            wheel_speed_max: p.wheel_speed_max,
            accel_max: p.accel_max,
            period: p.period,
        }
    }
}

/// The largest path speed ṡ at which lane `e` on curvature `kappa` keeps its ground speed,
/// yaw rate and wheel speeds within `limits`. 0 when the lane is at or beyond the centre of
/// curvature (1 − κe ≤ 0).
pub fn lane_speed(kappa: f64, e: f64, limits: &CapLimits) -> f64 {
    let g = 1.0 - kappa * e;
    if g.is_nan() || g <= 0.0 {
        return 0.0;
    }
    let mut top = limits.v_max / g;
    if kappa != 0.0 {
        top = top.min(limits.w_max / kappa.abs());
    }
    if let Some(vw) = limits.wheel_speed_max {
        let half = kappa * limits.wheel_base / 2.0;
        let worst = (g + half).abs().max((g - half).abs());
        top = top.min(vw / worst);
    }
    top.max(0.0)
}

/// The speed allowed now for a constraint of top speed `c` starting `d` m ahead (module doc).
fn braking_speed(c: f64, d: f64, a: Option<f64>, period: f64) -> f64 {
    if d <= 0.0 {
        return c;
    }
    match a {
        None => f64::INFINITY,
        Some(a) => {
            let at = a * period;
            (-at + (at * at + c * c + 2.0 * a * d).sqrt()).max(c)
        }
    }
}

/// The formation speed cap for one agent, built once from the formation table.
#[derive(Debug, Clone)]
pub struct SpeedCap {
    limits: CapLimits,
    lookahead: f64,
    /// (Δs_j, e_j) of every agent.
    lanes: Vec<(f64, f64)>,
}

impl SpeedCap {
    /// `lanes` are every agent's (Δs_j, e_y,ref,j); `lookahead` is how far ahead (m) of each
    /// agent curvature is considered. With an acceleration limit it should be at least the
    /// braking distance from the top speed, v_max²/(2a).
    pub fn new(limits: CapLimits, lookahead: f64, lanes: &[(f64, f64)]) -> SpeedCap {
        SpeedCap {
            limits,
            lookahead: lookahead.max(0.0),
            lanes: lanes.to_vec(),
        }
    }

    /// The cap of a whole formation table.
    pub fn for_formation(formation: &super::Formation, limits: CapLimits) -> SpeedCap {
        let lanes: Vec<(f64, f64)> = formation
            .members()
            .iter()
            .map(|m| (m.delta_s, m.ey_ref))
            .collect();
        SpeedCap::new(limits, formation.cap_lookahead, &lanes)
    }

    /// The largest formation speed (m/s) for the agent with offset `delta_s` at path position
    /// `s`: every agent j is assumed at s_j = s − Δs + Δs_j on its lane. Never allocates; the
    /// cost is O(agents × segments within the lookahead).
    ///
    /// Each lane looks ahead at least as far as braking from v_max needs (one period of hold
    /// plus v_max²/(2a) at the most conservative lane scaling of this path), whatever the
    /// configured lookahead, so a short lookahead can never make the cap brake too late.
    pub fn cap(&self, path: &Path, delta_s: f64, s: f64) -> f64 {
        let mut cap = f64::INFINITY;
        let segs = path.segments();
        if segs.is_empty() || !s.is_finite() {
            return 0.0;
        }
        let reach = match self.limits.accel_max {
            None => self.lookahead,
            Some(a) => {
                let kmax = segs.iter().map(|g| g.kappa.abs()).fold(0.0, f64::max);
                let emax = self.lanes.iter().map(|l| l.1.abs()).fold(0.0, f64::max);
                let a_min = a / (1.0 + kmax * emax);
                let v = self.limits.v_max;
                self.lookahead
                    .max(v * self.limits.period + v * v / (2.0 * a_min))
            }
        };
        // Braking along a lane changes its ground speed by (1 − κe)·Δṡ: scale a so that no
        // lane brakes or accelerates harder than the limit on any stretch considered.
        let mut g_max: f64 = 1.0;
        for &(dsj, e) in &self.lanes {
            for_stretches(path, s - delta_s + dsj, reach, |_, kappa| {
                g_max = g_max.max(1.0 - kappa * e);
            });
        }
        let a = self.limits.accel_max.map(|a| a / g_max);
        for &(dsj, e) in &self.lanes {
            for_stretches(path, s - delta_s + dsj, reach, |d, kappa| {
                let c = lane_speed(kappa, e, &self.limits);
                cap = cap.min(braking_speed(c, d, a, self.limits.period));
            });
        }
        cap
    }
}

/// Call `f(distance ahead, κ)` for every segment that overlaps [sj, sj + reach] (clamped to
/// the path: before its start the first segment applies, after its end the last).
fn for_stretches(path: &Path, sj: f64, reach: f64, mut f: impl FnMut(f64, f64)) {
    let segs = path.segments();
    let here = sj.clamp(0.0, path.length());
    let end = sj + reach;
    let first = path.segment_index(here).unwrap_or(0);
    for (i, seg) in segs.iter().enumerate().skip(first) {
        let start = path.segment_start(i);
        if i > first && start > end {
            break;
        }
        f((start - sj).max(0.0), seg.kappa);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::{Pose2, dubins};

    #[test]
    fn lane_speed_by_hand() {
        let l = CapLimits::default();
        // Straight: only v_max binds (wheels at ṡ ≤ 0.5 too).
        assert_eq!(lane_speed(0.0, 0.2, &l), 0.5);
        // κ = 2 (R = 0.5), outer lane e = −0.2: g = 1.4, wheels at ṡ(1.4 ± 0.235) → 0.5/1.635,
        // yaw 0.5/2 = 0.25, v 0.5/1.4: the yaw rate binds.
        assert!((lane_speed(2.0, -0.2, &l) - 0.25).abs() < 1e-15);
        let no_yaw = CapLimits { w_max: 10.0, ..l };
        assert!((lane_speed(2.0, -0.2, &no_yaw) - 0.5 / 1.635).abs() < 1e-12);
        // Lane at the centre of curvature: nothing is drivable.
        assert_eq!(lane_speed(2.0, 0.5, &l), 0.0);
    }

    #[test]
    fn braking_speed_meets_the_constraint_on_arrival() {
        // c = 0.1, d = 0.5, a = 0.5, T = 0.1: ṡ = −0.05 + sqrt(0.0025 + 0.01 + 0.5) = 0.6659.
        let v = braking_speed(0.1, 0.5, Some(0.5), 0.1);
        assert!((v - (-0.05 + 0.5125f64.sqrt())).abs() < 1e-12);
        // Holding v for T, then braking at a, reaches c exactly at the constraint.
        let d_left = 0.5 - v * 0.1;
        assert!((v * v - 0.01 - 2.0 * 0.5 * d_left).abs() < 1e-12);
        assert_eq!(braking_speed(0.1, 0.0, Some(0.5), 0.1), 0.1);
        assert_eq!(braking_speed(0.1, 0.005, Some(0.5), 0.1), 0.1);
        assert_eq!(braking_speed(0.1, 0.3, None, 0.1), f64::INFINITY);
    }

    #[test]
    fn cap_sees_a_curve_ahead_of_any_lane() {
        // 2 m straight then a left arc of R = 0.5. Front agent at s = 1.0, a second agent 0.5 m
        // behind in the outer lane. Lookahead 1 m: the front agent's own lane reaches the arc
        // at 1.0 m, so both lanes see it.
        let path = Path::from_pieces(Pose2::default(), &[(2.0, 0.0), (1.0, 2.0)]).unwrap();
        let l = CapLimits::default();
        let cap = SpeedCap::new(l, 1.0, &[(0.0, 0.0), (-0.5, -0.2)]);
        let far = cap.cap(&path, 0.0, 0.0);
        assert_eq!(far, 0.5, "nothing within 1 m of either lane");
        let near = cap.cap(&path, 0.0, 1.9);
        // 0.1 m ahead, on the centre lane: c = 0.25, g_max = 1.4, a = 0.5/1.4.
        let a = 0.5 / 1.4;
        let want = -a * 0.1 + ((a * 0.1f64).powi(2) + 0.0625 + 2.0 * a * 0.1).sqrt();
        assert!((near - want).abs() < 1e-12, "{near} vs {want}");
        // Asked from the second agent's perspective (its s is 0.5 less), the same cap.
        assert_eq!(cap.cap(&path, -0.5, 1.4), near);
        // On the arc the yaw limit binds exactly.
        assert!((cap.cap(&path, 0.0, 2.5) - 0.25).abs() < 1e-15);
    }

    #[test]
    fn twelve_formation_on_a_dubins_path_stays_inside_the_limits() {
        // Table 2-4 (docs/concepts/method.md §8) on an LSR Dubins path of R = 0.5 m, every agent exactly on
        // its lane. The consensus asks for the worst case — ṡ_max = 0.5 m/s all the way — and
        // the formation follows min(request, cap) with |Δṡ| ≤ a T per period.
        let ds = [0.0, 0.0, -0.5, -0.5, -1.0, -1.0];
        let ey_a = [-0.08, 0.08, 0.08, -0.08, -0.08, 0.08];
        let ey_b = [-0.2, 0.2, -0.2, 0.2, -0.2, 0.2];
        let lanes: Vec<(f64, f64)> = (0..12)
            .map(|j| (ds[j % 6], if j < 6 { ey_a[j] } else { ey_b[j - 6] }))
            .collect();
        let limits = CapLimits {
            wheel_speed_max: Some(0.3),
            accel_max: Some(0.3),
            ..CapLimits::default()
        };
        let path = dubins::shortest(Pose2::new(0.0, 0.0, 0.0), Pose2::new(3.0, 2.0, 0.0), 0.5)
            .unwrap()
            .path;
        assert!(path.segments().iter().any(|s| s.kappa != 0.0));
        let run = |capped: bool, lookahead: f64| -> (f64, f64, f64) {
            let cap = SpeedCap::new(limits, lookahead, &lanes);
            let t = limits.period;
            let a_lane = limits.accel_max.unwrap();
            let (mut sigma, mut v, mut worst_wheel, mut worst_w, mut worst_brake) =
                (0.0, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
            while sigma < path.length() + 1.0 {
                let c = if capped {
                    cap.cap(&path, 0.0, sigma)
                } else {
                    f64::INFINITY
                };
                let want = 0.5f64.min(v + a_lane * t).min(c);
                worst_brake = worst_brake.max(v - want);
                v = want;
                // Every lane passes over [s_j, s_j + vT] during this period at path speed v.
                for &(dsj, e) in &lanes {
                    let sj = sigma + dsj;
                    for (i, seg) in path.segments().iter().enumerate() {
                        let (a, b) = (path.segment_start(i), path.segment_start(i) + seg.length);
                        if b <= sj.max(0.0) || a > sj + v * t {
                            continue;
                        }
                        let k = seg.kappa;
                        let g = 1.0 - k * e;
                        let wheel = (v * (g + k * limits.wheel_base / 2.0))
                            .abs()
                            .max((v * (g - k * limits.wheel_base / 2.0)).abs());
                        worst_wheel = worst_wheel.max(wheel);
                        worst_w = worst_w.max((v * k).abs());
                    }
                }
                sigma += v * t;
            }
            (worst_wheel, worst_w, worst_brake)
        };
        // With the configured 1 m lookahead, and with none at all (the cap then looks exactly
        // as far as braking from v_max needs).
        for lookahead in [1.0, 0.0] {
            let (wheel, w, brake) = run(true, lookahead);
            eprintln!(
                "twelve, capped, lookahead {lookahead} m: max wheel {wheel:.4} m/s, max |w| \
                 {w:.4} rad/s, max brake {brake:.4} m/s per period"
            );
            assert!(wheel <= 0.3 + 1e-12, "wheel {wheel}");
            assert!(w <= 0.5 + 1e-12, "yaw {w}");
            // Never a harder brake than a·T (0.03 m/s per period).
            assert!(brake <= 0.3 * 0.1 + 1e-12, "brake {brake}");
        }
        // Without the cap the same request saturates both: the test can fail.
        let (wheel, w, _) = run(false, 1.0);
        eprintln!("twelve, uncapped: max wheel {wheel:.4} m/s, max |w| {w:.4} rad/s");
        assert!(wheel > 0.4 && w > 0.9, "uncapped wheel {wheel} yaw {w}");
    }
}
