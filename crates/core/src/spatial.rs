//! Spatial coordinates (s, e_y, e_ψ) of a pose relative to a path (docs/concepts/method.md §3), by exact
//! projection onto the line and arc segments — no sample grid.
//!
//! The path is extended by its start and end tangents, so a robot before the start gets s < 0
//! and one past the end gets s > length (the executive's end-of-path rule needs to see that).

use crate::path::{Path, Pose2, Segment, wrap_angle};

/// A pose in path coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spatial {
    /// Arc length of the closest path point (m); < 0 before the start, > length past the end.
    pub s: f64,
    /// Signed lateral offset (m), positive to the left of the path direction.
    pub ey: f64,
    /// Heading error θ − ψ_path(s), wrapped to (−π, π].
    pub epsi: f64,
    /// Path curvature at s (1/m).
    pub kappa: f64,
}

/// The floor point with path coordinates (s, e_y), on the path extended by its end tangents:
/// the inverse of the projection. Used for formation slots and in tests.
pub fn point_at(path: &Path, s: f64, ey: f64) -> (f64, f64) {
    let q = if s < 0.0 {
        let a = path.start_pose();
        Pose2::new(a.x + s * a.theta.cos(), a.y + s * a.theta.sin(), a.theta)
    } else if s > path.length() {
        let a = path.end_pose();
        let d = s - path.length();
        Pose2::new(a.x + d * a.theta.cos(), a.y + d * a.theta.sin(), a.theta)
    } else {
        path.pose(s)
    };
    (q.x - ey * q.theta.sin(), q.y + ey * q.theta.cos())
}

/// Closest point of one segment within local arc-length bounds [lo, hi] ⊆ [0, length]:
/// (distance², local d, signed e_y).
fn project_segment(seg: &Segment, p: (f64, f64), lo: f64, hi: f64) -> (f64, f64, f64) {
    let Pose2 { x, y, theta } = seg.start;
    let (c, s) = (theta.cos(), theta.sin());
    let k = seg.kappa;
    let d = if k == 0.0 {
        ((p.0 - x) * c + (p.1 - y) * s).clamp(lo, hi)
    } else {
        // Centre of the arc lies 1/κ along the left normal.
        let (cx, cy) = (x - s / k, y + c / k);
        let (rx, ry) = (p.0 - cx, p.1 - cy);
        if rx == 0.0 && ry == 0.0 {
            lo
        } else {
            // Angle of the start point seen from the centre, and of p; d = Δφ / κ along the arc.
            let phi0 = (y - cy).atan2(x - cx);
            let dphi = (ry.atan2(rx) - phi0) * k.signum();
            let r = 1.0 / k.abs();
            let d0 = dphi.rem_euclid(std::f64::consts::TAU) * r;
            // The closest point on a bounded arc is the angular projection if it lies inside,
            // else the nearer of the two ends.
            if d0 >= lo && d0 <= hi {
                d0
            } else {
                let q_lo = seg.pose_at(lo);
                let q_hi = seg.pose_at(hi);
                let e_lo = (p.0 - q_lo.x).powi(2) + (p.1 - q_lo.y).powi(2);
                let e_hi = (p.0 - q_hi.x).powi(2) + (p.1 - q_hi.y).powi(2);
                if e_lo <= e_hi { lo } else { hi }
            }
        }
    };
    let q = seg.pose_at(d);
    let (dx, dy) = (p.0 - q.x, p.1 - q.y);
    let ey = q.theta.cos() * dy - q.theta.sin() * dx;
    (dx * dx + dy * dy, d, ey)
}

/// Projection onto the tangent ray before the start (d ≤ 0) or after the end (d ≥ 0) of a path.
fn project_ray(at: Pose2, p: (f64, f64), before: bool) -> (f64, f64, f64) {
    let (c, s) = (at.theta.cos(), at.theta.sin());
    let (rx, ry) = (p.0 - at.x, p.1 - at.y);
    let along = rx * c + ry * s;
    let d = if before {
        along.min(0.0)
    } else {
        along.max(0.0)
    };
    let (dx, dy) = (rx - d * c, ry - d * s);
    (dx * dx + dy * dy, d, c * dy - s * dx)
}

struct Best {
    dist2: f64,
    s: f64,
    ey: f64,
    seg: Option<usize>,
}

impl Best {
    fn offer(&mut self, (dist2, s, ey): (f64, f64, f64), seg: Option<usize>) {
        if dist2 < self.dist2 {
            *self = Best { dist2, s, ey, seg };
        }
    }
}

fn finish(path: &Path, pose: Pose2, b: &Best) -> Spatial {
    let s_clamped = b.s.clamp(0.0, path.length());
    let psi = path.pose(s_clamped).theta;
    let kappa = b.seg.map_or(0.0, |i| path.segments()[i].kappa);
    Spatial {
        s: b.s,
        ey: b.ey,
        epsi: wrap_angle(pose.theta - psi),
        kappa,
    }
}

/// Offer every candidate foot point of the segments overlapping arc lengths [lo, hi] (and
/// the end rays if the window reaches past either end) to `offer`, in increasing s: start
/// ray, segments, end ray. `hint` is a segment index near `lo` to start the walk from.
fn candidates(
    path: &Path,
    p: (f64, f64),
    lo: f64,
    hi: f64,
    hint: usize,
    mut offer: impl FnMut((f64, f64, f64), Option<usize>),
) {
    let segs = path.segments();
    if lo <= 0.0 {
        offer(project_ray(path.start_pose(), p, true), None);
    }
    if !segs.is_empty() {
        // Walk back from the hint to the first segment overlapping lo.
        let mut i = hint.min(segs.len() - 1);
        while i > 0 && path.segment_start(i) > lo {
            i -= 1;
        }
        while i < segs.len() {
            let st = path.segment_start(i);
            if st > hi {
                break;
            }
            let seg = &segs[i];
            let (a, b) = ((lo - st).max(0.0), (hi - st).min(seg.length));
            if a <= b {
                let (d2, d, ey) = project_segment(seg, p, a, b);
                offer((d2, st + d, ey), Some(i));
            }
            i += 1;
        }
    }
    if hi >= path.length() {
        let (d2, d, ey) = project_ray(path.end_pose(), p, false);
        offer((d2, path.length() + d, ey), None);
    }
}

fn empty_best() -> Best {
    Best {
        dist2: f64::INFINITY,
        s: 0.0,
        ey: 0.0,
        seg: None,
    }
}

fn to_spatial(path: &Path, pose: Pose2, best: &Best) -> (Spatial, usize) {
    let seg = best.seg.unwrap_or(if best.s <= 0.0 {
        0
    } else {
        path.segments().len().saturating_sub(1)
    });
    let mut out = finish(path, pose, best);
    if best.seg.is_none() {
        out.kappa = 0.0; // on an extension ray
    }
    (out, seg)
}

/// The closest candidate in the window [lo, hi].
fn search(path: &Path, pose: Pose2, lo: f64, hi: f64, hint: usize) -> (Spatial, usize) {
    let mut best = empty_best();
    candidates(path, (pose.x, pose.y), lo, hi, hint, |c, seg| {
        best.offer(c, seg)
    });
    to_spatial(path, pose, &best)
}

/// Two foot points this close in distance (m) are the same place passed twice…
const SAME_PLACE: f64 = 1e-3;
/// …if they are this far apart along the path (m); closer ones are one pass (a join).
const ONE_PASS: f64 = 0.5;

/// A first fix: the closest point over the whole path, except that where the path passes
/// the same place more than once (a lap repeated) the earliest pass wins, so a robot at the
/// start is at the start and not on the last lap.
fn first_fix(path: &Path, pose: Pose2) -> (Spatial, usize) {
    let p = (pose.x, pose.y);
    let all = |f: &mut dyn FnMut((f64, f64, f64), Option<usize>)| {
        candidates(path, p, f64::NEG_INFINITY, f64::INFINITY, 0, f)
    };
    let mut nearest = f64::INFINITY;
    all(&mut |(d2, ..), _| nearest = nearest.min(d2.sqrt()));
    // The earliest pass within SAME_PLACE of the nearest (candidates come in increasing s),
    // and the closest point of that pass. Candidates before it are all farther than it, so
    // only those after it can still win.
    let (mut pass, mut best) = (f64::NAN, empty_best());
    all(&mut |c, seg| {
        if pass.is_nan() && c.0.sqrt() <= nearest + SAME_PLACE {
            pass = c.1;
        }
        if (c.1 - pass).abs() < ONE_PASS {
            best.offer(c, seg);
        }
    });
    to_spatial(path, pose, &best)
}

/// Global projection: the closest point over the whole path (the first fix).
pub fn project(path: &Path, pose: Pose2) -> Spatial {
    search(path, pose, f64::NEG_INFINITY, f64::INFINITY, 0).0
}

/// Settings of the tracking projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerSettings {
    /// How far behind the previous s to search (m). Default 1.0.
    pub behind: f64,
    /// How far ahead of the previous s to search (m). Default 2.0.
    pub ahead: f64,
}

impl Default for TrackerSettings {
    fn default() -> Self {
        TrackerSettings {
            behind: 1.0,
            ahead: 2.0,
        }
    }
}

/// Tracking projection: searches only a window around the previous s, so a path that passes
/// near itself never makes s jump, and the cost is independent of the path length.
#[derive(Debug, Clone)]
pub struct Tracker {
    settings: TrackerSettings,
    last: Option<(f64, usize)>,
}

impl Tracker {
    pub fn new(settings: TrackerSettings) -> Self {
        Tracker {
            settings,
            last: None,
        }
    }

    /// Forget the previous fix; the next call projects globally.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The previous s, if any.
    pub fn last_s(&self) -> Option<f64> {
        self.last.map(|l| l.0)
    }

    /// Project `pose`; the first call (or after `reset`) is global, the earliest pass where
    /// the path passes the same place twice (see `first_fix`). Non-finite poses return
    /// `None` and leave the tracker unchanged.
    pub fn update(&mut self, path: &Path, pose: Pose2) -> Option<Spatial> {
        if !pose.is_finite() {
            return None;
        }
        let (sp, seg) = match self.last {
            None => first_fix(path, pose),
            Some((s, hint)) => search(
                path,
                pose,
                s - self.settings.behind,
                s + self.settings.ahead,
                hint,
            ),
        };
        self.last = Some((sp.s, seg));
        Some(sp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_fix_on_a_repeated_lap_is_on_the_first_lap() {
        // A closed loop (line, half circle, line back, half circle) driven three times.
        let r = 1.0;
        let lap = [(4.0, 0.0), (PI * r, 1.0 / r), (4.0, 0.0), (PI * r, 1.0 / r)];
        let pieces: Vec<(f64, f64)> = (0..3).flat_map(|_| lap).collect();
        let path = Path::from_pieces(Pose2::new(0.0, 0.0, 0.0), &pieces).unwrap();
        let lap_len = 8.0 + 2.0 * PI * r;
        for (x, y) in [(0.5, 0.02), (2.0, -0.01), (3.9, 0.0)] {
            let mut t = Tracker::new(TrackerSettings::default());
            let sp = t.update(&path, Pose2::new(x, y, 0.0)).unwrap();
            assert!(
                (sp.s - x).abs() < 1e-9,
                "at x = {x}: s = {} (lap {:.0})",
                sp.s,
                sp.s / lap_len
            );
            assert!((sp.ey - y).abs() < 1e-9);
            // Driving on, the tracker follows into the next laps.
            let mut s = sp.s;
            for k in 1..=40 {
                let q = path.pose(sp.s + k as f64 * 0.5);
                s = t.update(&path, q).unwrap().s;
            }
            assert!((s - (sp.s + 20.0)).abs() < 1e-6, "tracked to {s}");
        }
    }

    use crate::path::dubins;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn offset(path: &Path, s: f64, off: f64) -> Pose2 {
        let q = path.pose(s);
        Pose2::new(
            q.x - off * q.theta.sin(),
            q.y + off * q.theta.cos(),
            q.theta,
        )
    }

    #[test]
    fn left_is_positive_on_line_and_arcs() {
        let p =
            Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (1.0, 2.0), (1.0, -2.0)]).unwrap();
        for s in [0.5, 1.4, 2.6] {
            let sp = project(&p, offset(&p, s, 0.1));
            assert!(
                (sp.s - s).abs() < 1e-12 && (sp.ey - 0.1).abs() < 1e-12,
                "{s}: {sp:?}"
            );
            let sp = project(&p, offset(&p, s, -0.1));
            assert!(
                (sp.s - s).abs() < 1e-12 && (sp.ey + 0.1).abs() < 1e-12,
                "{s}: {sp:?}"
            );
        }
        assert_eq!(project(&p, offset(&p, 1.4, 0.1)).kappa, 2.0);
    }

    #[test]
    fn heading_error_is_wrapped() {
        let p = Path::from_pieces(Pose2::default(), &[(2.0, 0.0)]).unwrap();
        let sp = project(&p, Pose2::new(1.0, 0.0, 2.0 * PI + 0.2));
        assert!((sp.epsi - 0.2).abs() < 1e-12);
        let sp = project(&p, Pose2::new(1.0, 0.0, -PI));
        assert!((sp.epsi - PI).abs() < 1e-12);
    }

    #[test]
    fn before_start_and_past_end_extend_the_tangents() {
        let p = Path::from_pieces(Pose2::default(), &[(2.0, 0.0)]).unwrap();
        let sp = project(&p, Pose2::new(-0.5, 0.2, 0.0));
        assert!((sp.s + 0.5).abs() < 1e-12 && (sp.ey - 0.2).abs() < 1e-12);
        let sp = project(&p, Pose2::new(2.3, -0.1, 0.0));
        assert!((sp.s - 2.3).abs() < 1e-12 && (sp.ey + 0.1).abs() < 1e-12);
    }

    #[test]
    fn tracking_on_a_self_crossing_path_never_jumps() {
        // Straight 3 m, then a left 3/4 circle of R = 1 (centre (3, 1), ends at (2, 1) heading
        // −y) and 3 m straight down, crossing the first line at (2, 0): walk along it with a
        // 2 cm offset and never let s jump.
        let p = Path::from_pieces(Pose2::default(), &[(3.0, 0.0), (1.5 * PI, 1.0), (3.0, 0.0)])
            .unwrap();
        let mut t = Tracker::new(TrackerSettings::default());
        let mut prev = None;
        let n = 2000;
        for k in 0..=n {
            let s = p.length() * k as f64 / n as f64;
            let sp = t.update(&p, offset(&p, s, 0.02)).unwrap();
            assert!((sp.s - s).abs() < 1e-9, "at s = {s} got {}", sp.s);
            if let Some(q) = prev {
                assert!((sp.s - q) < 0.01, "jump {q} → {}", sp.s);
            }
            prev = Some(sp.s);
        }
        // Global projection at the crossing point is ambiguous; tracking is not.
        let cross = p.pose(3.0 + 1.5 * PI + 1.0);
        assert!(
            cross.y.abs() < 1e-9,
            "constructed crossing lies on the first line: {cross:?}"
        );
    }

    fn pieces_strategy() -> impl Strategy<Value = Vec<(f64, f64)>> {
        prop::collection::vec(
            (
                0.2..3.0f64,
                prop_oneof![Just(0.0), 0.5..2.0f64, -2.0..-0.5f64],
            ),
            1..8,
        )
    }

    /// Whether some part of the path farther than 0.5 m (in s) from `s` comes within
    /// |off| + 1 cm of `q` — then the nearest point is legitimately elsewhere.
    fn ambiguous(path: &Path, q: Pose2, s: f64, off: f64) -> bool {
        // The extension rays count as path too (10 m of each).
        let n = ((path.length() + 20.0) / 0.001).ceil() as usize;
        (0..=n)
            .map(|k| -10.0 + (path.length() + 20.0) * k as f64 / n as f64)
            .any(|t| {
                let p = point_at(path, t, 0.0);
                (t - s).abs() > 0.5 && (p.0 - q.x).hypot(p.1 - q.y) < off.abs() + 0.01
            })
    }

    /// The returned coordinates reproduce the query point: pose(s) + e_y·normal(s) = q.
    fn reproduces(path: &Path, sp: &Spatial, q: Pose2) -> bool {
        let r = point_at(path, sp.s, sp.ey);
        (r.0 - q.x).abs() < 1e-9 && (r.1 - q.y).abs() < 1e-9
    }

    proptest! {
        #[test]
        fn offset_points_project_back(pieces in pieces_strategy(), frac in 0.0..1.0f64, off_frac in -0.49..0.49f64) {
            let p = Path::from_pieces(Pose2::new(0.3, -0.2, 0.7), &pieces).unwrap();
            let s = frac * p.length();
            // |offset| < R/2 for the tightest arc (R = 0.5 → 0.25 m).
            let off = off_frac * 0.5;
            let q = offset(&p, s, off);
            let g = project(&p, q);
            prop_assert!(reproduces(&p, &g, q) && g.ey.abs() <= off.abs() + 1e-12);
            prop_assume!(!ambiguous(&p, q, s, off));
            let mut t = Tracker::new(TrackerSettings::default());
            for sp in [g, t.update(&p, q).unwrap()] {
                prop_assert!((sp.s - s).abs() < 1e-9, "s {} vs {}", sp.s, s);
                prop_assert!((sp.ey - off).abs() < 1e-9, "ey {} vs {}", sp.ey, off);
                prop_assert!(sp.epsi.abs() < 1e-9);
            }
        }

        #[test]
        fn tracking_follows_offset_points_on_any_path(pieces in pieces_strategy(), off_frac in -0.49..0.49f64) {
            // Tracking from the start along the path never leaves the true s, even where the
            // path comes back near itself (no ambiguity filter here).
            let p = Path::from_pieces(Pose2::new(0.0, 0.0, 0.0), &pieces).unwrap();
            let off = off_frac * 0.5;
            let mut t = Tracker::new(TrackerSettings::default());
            t.update(&p, offset(&p, 0.0, 0.0));
            let n = (p.length() / 0.02).ceil() as usize;
            for k in 0..=n {
                let s = p.length() * k as f64 / n as f64;
                let sp = t.update(&p, offset(&p, s, off)).unwrap();
                prop_assert!((sp.s - s).abs() < 1e-9 && (sp.ey - off).abs() < 1e-9, "s {} vs {s}", sp.s);
            }
        }

        #[test]
        fn dubins_offsets_project_back(x in -4.0..4.0f64, y in -4.0..4.0f64, h in -PI..PI, frac in 0.0..1.0f64, off in -0.24..0.24f64) {
            let d = dubins::shortest(Pose2::default(), Pose2::new(x, y, h), 0.5).unwrap();
            let s = frac * d.path.length();
            let q = offset(&d.path, s, off);
            let sp = project(&d.path, q);
            prop_assert!(reproduces(&d.path, &sp, q) && sp.ey.abs() <= off.abs() + 1e-12);
            prop_assume!(!ambiguous(&d.path, q, s, off));
            prop_assert!((sp.s - s).abs() < 1e-9 && (sp.ey - off).abs() < 1e-9 && sp.epsi.abs() < 1e-9);
        }
    }
}
