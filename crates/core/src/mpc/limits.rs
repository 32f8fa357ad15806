//! The linear constraints on the inputs: boxes, the wheel-speed polytope and rate limits.
//!
//! Every constraint on u_k = (v_k, w_k) is a half-plane a·u ≤ c. The boxes and the wheel
//! polytope are the same for every k; a rate limit bounds u_k − u_{k−1}, where u_{−1} is the
//! *anchor*: the input applied last period, projected onto box ∩ polytope. Projecting it means
//! the rate limits stay satisfiable when the last applied input was itself outside the limits
//! (a stopped robot has v = 0 < v_min): the first input then moves from the nearest feasible
//! input instead of making the problem infeasible.

use super::MpcParams;

/// Half-plane a·u ≤ c on one input u = (v, w).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfPlane {
    pub a: [f64; 2],
    pub c: f64,
}

impl HalfPlane {
    fn excess(&self, u: (f64, f64)) -> f64 {
        self.a[0] * u.0 + self.a[1] * u.1 - self.c
    }
}

/// Most half-planes on one input: 4 box + 4 wheel + 4 rate.
pub const MAX_PLANES: usize = 12;

/// The input constraints, taken from [`MpcParams`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputLimits {
    pub v_min: f64,
    pub v_max: f64,
    pub w_min: f64,
    pub w_max: f64,
    /// (b/2, v_wheel_max) when the wheel polytope is on.
    pub wheel: Option<(f64, f64)>,
    /// Largest |Δv| between consecutive inputs, m/s.
    pub dv: Option<f64>,
    /// Largest |Δw| between consecutive inputs, rad/s.
    pub dw: Option<f64>,
}

impl InputLimits {
    pub fn new(p: &MpcParams) -> Self {
        InputLimits {
            v_min: p.v_min,
            v_max: p.v_max,
            w_min: p.w_min,
            w_max: p.w_max,
            wheel: p.wheel_speed_max.map(|vw| (0.5 * p.wheel_base, vw)),
            dv: p.accel_max.map(|a| a * p.period),
            dw: p.yaw_accel_max.map(|a| a * p.period),
        }
    }

    /// Writes the half-planes on u_k given u_{k−1} (`None`: box and wheel only) into `out` and
    /// returns how many (4 + 4 with the wheels + 2 per rate limit when `prev` is given). Order: v ≤ v_max, −v ≤ −v_min, w ≤ w_max, −w ≤ −w_min; then the
    /// wheels v + w·b/2 ≤ V, −v − w·b/2 ≤ V, v − w·b/2 ≤ V, −v + w·b/2 ≤ V; then ±Δv, ±Δw.
    pub fn planes(&self, prev: Option<(f64, f64)>, out: &mut [HalfPlane; MAX_PLANES]) -> usize {
        let mut n = 0;
        let mut push = |a: [f64; 2], c: f64| {
            out[n] = HalfPlane { a, c };
            n += 1;
        };
        push([1.0, 0.0], self.v_max);
        push([-1.0, 0.0], -self.v_min);
        push([0.0, 1.0], self.w_max);
        push([0.0, -1.0], -self.w_min);
        if let Some((hb, vw)) = self.wheel {
            push([1.0, hb], vw);
            push([-1.0, -hb], vw);
            push([1.0, -hb], vw);
            push([-1.0, hb], vw);
        }
        if let Some(p) = prev {
            if let Some(dv) = self.dv {
                push([1.0, 0.0], p.0 + dv);
                push([-1.0, 0.0], dv - p.0);
            }
            if let Some(dw) = self.dw {
                push([0.0, 1.0], p.1 + dw);
                push([0.0, -1.0], dw - p.1);
            }
        }
        n
    }

    /// The rate-limit anchor for u_0: the last applied input projected onto box ∩ polytope.
    pub fn anchor(&self, prev: (f64, f64)) -> (f64, f64) {
        self.project(prev, None)
    }

    /// The point nearest `target` that satisfies every half-plane on u_k given u_{k−1} = `prev`
    /// (`None`: box and wheel only). `prev`, when given, must itself satisfy box and wheel;
    /// then the set is non-empty (it holds `prev`). Exact 2-D projection: the target if
    /// feasible, else the nearest feasible point among the projections onto each edge line and
    /// the pairwise corners. No allocation.
    pub fn project(&self, target: (f64, f64), prev: Option<(f64, f64)>) -> (f64, f64) {
        let mut planes = [HalfPlane {
            a: [0.0; 2],
            c: 0.0,
        }; MAX_PLANES];
        let n = self.planes(prev, &mut planes);
        let planes = &planes[..n];
        let feasible = |u: (f64, f64)| {
            planes
                .iter()
                .all(|h| h.excess(u) <= 1e-12 * (1.0 + h.c.abs()))
        };
        if feasible(target) {
            return target;
        }
        let mut best: Option<((f64, f64), f64)> = None;
        let mut consider = |u: (f64, f64)| {
            if u.0.is_finite() && u.1.is_finite() && feasible(u) {
                let d = (u.0 - target.0).powi(2) + (u.1 - target.1).powi(2);
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((u, d));
                }
            }
        };
        for h in planes {
            let nn = h.a[0] * h.a[0] + h.a[1] * h.a[1];
            let t = h.excess(target) / nn;
            consider((target.0 - t * h.a[0], target.1 - t * h.a[1]));
        }
        for (i, h) in planes.iter().enumerate() {
            for g in &planes[i + 1..] {
                let det = h.a[0] * g.a[1] - h.a[1] * g.a[0];
                if det.abs() > 1e-12 {
                    consider((
                        (h.c * g.a[1] - h.a[1] * g.c) / det,
                        (h.a[0] * g.c - h.c * g.a[0]) / det,
                    ));
                }
            }
        }
        match best {
            Some((u, _)) => u,
            // only reachable through rounding; `prev` (or going straight at v_min) is feasible
            None => prev.unwrap_or((self.v_min, 0.0)),
        }
    }

    /// Largest violation of any constraint by the sequence `inputs` after `anchor`, in the
    /// constraint's units (≤ 0 means feasible); the hard set's reference optimum uses it.
    pub fn max_violation(&self, anchor: (f64, f64), inputs: &[(f64, f64)]) -> f64 {
        let mut planes = [HalfPlane {
            a: [0.0; 2],
            c: 0.0,
        }; MAX_PLANES];
        let mut prev = anchor;
        let mut worst = f64::NEG_INFINITY;
        for &u in inputs {
            let n = self.planes(Some(prev), &mut planes);
            for h in &planes[..n] {
                worst = worst.max(h.excess(u));
            }
            prev = u;
        }
        worst
    }

    /// Makes `inputs` feasible in place, input by input (each projected given its projected
    /// predecessor, u_0 given `anchor`). A feasible sequence is left unchanged.
    pub fn repair(&self, anchor: (f64, f64), inputs: &mut [(f64, f64)]) {
        let mut prev = anchor;
        for u in inputs.iter_mut() {
            *u = self.project(*u, Some(prev));
            prev = *u;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn create_limits() -> InputLimits {
        InputLimits::new(&MpcParams {
            wheel_speed_max: Some(0.5),
            wheel_base: 0.235,
            accel_max: Some(0.5),
            yaw_accel_max: Some(2.0),
            ..Default::default()
        })
    }

    #[test]
    fn projection_of_a_feasible_point_is_itself() {
        let l = create_limits();
        assert_eq!(l.project((0.3, 0.1), None), (0.3, 0.1));
    }

    #[test]
    fn projection_onto_the_wheel_polytope() {
        // v = 1, w = 0 is inside the box but the wheels would run at 1 m/s > 0.5:
        // the nearest point with |v ± w·b/2| ≤ 0.5 at w = 0 is v = 0.5.
        let l = create_limits();
        let u = l.project((1.0, 0.0), None);
        assert!((u.0 - 0.5).abs() < 1e-12 && u.1.abs() < 1e-12, "{u:?}");
        // a corner: v = 1, w = 0.5 → the edge v + w·b/2 = 0.5 (normal (1, 0.1175)):
        // t = (1 + 0.05875 − 0.5)/(1 + 0.1175²) = 0.55106..., u = (1 − t, 0.5 − 0.1175 t).
        let u = l.project((1.0, 0.5), None);
        let t = (1.0 + 0.5 * 0.1175 - 0.5) / (1.0 + 0.1175f64.powi(2));
        assert!((u.0 - (1.0 - t)).abs() < 1e-12 && (u.1 - (0.5 - 0.1175 * t)).abs() < 1e-12);
    }

    #[test]
    fn rate_limit_moves_from_the_anchor() {
        // a stopped robot (0, 0): anchor is (v_min, 0); Δv ≤ 0.5·0.1 = 0.05 → v_0 ≤ 0.06.
        let l = create_limits();
        let a = l.anchor((0.0, 0.0));
        assert_eq!(a, (0.01, 0.0));
        let mut seq = [(0.3, 0.0), (0.3, 0.0)];
        l.repair(a, &mut seq);
        assert!((seq[0].0 - 0.06).abs() < 1e-12 && (seq[1].0 - 0.11).abs() < 1e-12);
        assert!(l.max_violation(a, &seq) <= 1e-12);
    }
}
