//! Paths the formation follows: chains of line and arc segments with exact pose and curvature
//! at any arc length. Dubins planning ([`dubins`]) and segment files ([`file`](mod@file)) both produce
//! this one type, so everything downstream (projection, MPC curvature profile) is shared.

pub mod dubins;
pub mod file;

use std::f64::consts::PI;

/// A planar pose: position in metres, heading in radians (CCW from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2 { x, y, theta }
    }
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI { w - 2.0 * PI } else { w }
}

/// Errors building a path.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PathError {
    #[error("turning radius must be a finite number > 0, got {0}")]
    BadRadius(f64),
    #[error("{what} must be finite, got {value}")]
    NonFinite { what: &'static str, value: f64 },
    #[error("segment {index}: length must be finite and ≥ 0, got {value}")]
    BadLength { index: usize, value: f64 },
    #[error("segment {index}: curvature must be finite, got {value}")]
    BadCurvature { index: usize, value: f64 },
    #[error("no Dubins word connects these poses (numerical failure)")]
    NoSolution,
}

/// One piece of a path: a line (κ = 0) or an arc of constant curvature κ (1/m, > 0 turns left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Pose at the start of the segment.
    pub start: Pose2,
    /// Arc length of the segment (m).
    pub length: f64,
    /// Signed curvature (1/m): 0 on a line, +1/R on a left arc, −1/R on a right arc.
    pub kappa: f64,
}

impl Segment {
    /// Pose after travelling `d` metres along the segment (exact; `d` may lie outside [0, length]).
    pub fn pose_at(&self, d: f64) -> Pose2 {
        let Pose2 { x, y, theta } = self.start;
        let k = self.kappa;
        let th = theta + k * d;
        // Small |κ d|: the closed form loses precision; use the series of sin/cos differences.
        let (dx, dy) = if (k * d).abs() < 1e-6 {
            let kd = k * d;
            // sin(θ+kd) − sinθ = cosθ·kd − sinθ·kd²/2 …, divided by κ.
            (
                d * (theta.cos() * (1.0 - kd * kd / 6.0) - theta.sin() * kd / 2.0),
                d * (theta.sin() * (1.0 - kd * kd / 6.0) + theta.cos() * kd / 2.0),
            )
        } else {
            ((th.sin() - theta.sin()) / k, (theta.cos() - th.cos()) / k)
        };
        Pose2::new(x + dx, y + dy, th)
    }

    pub fn end(&self) -> Pose2 {
        self.pose_at(self.length)
    }

    /// 'L', 'R' or 'S', as in Dubins words.
    pub fn kind(&self) -> char {
        if self.kappa > 0.0 {
            'L'
        } else if self.kappa < 0.0 {
            'R'
        } else {
            'S'
        }
    }
}

/// A continuous path: segments chained end to start, arc length s from 0 to [`Path::length`].
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    segments: Vec<Segment>,
    /// Arc length at the start of each segment; `starts[i+1] = starts[i] + len[i]`.
    starts: Vec<f64>,
    length: f64,
    start: Pose2,
}

impl Path {
    /// The path of no length at the origin: what an agent holds until the operator's plan.
    pub fn empty() -> Path {
        Path {
            segments: Vec::new(),
            starts: Vec::new(),
            length: 0.0,
            start: Pose2::default(),
        }
    }

    /// Chain segments given as (length, curvature) from `start`. Zero-length segments are kept
    /// out, so lookups never land on a degenerate piece.
    pub fn from_pieces(start: Pose2, pieces: &[(f64, f64)]) -> Result<Path, PathError> {
        for (what, value) in [
            ("start x", start.x),
            ("start y", start.y),
            ("start heading", start.theta),
        ] {
            if !value.is_finite() {
                return Err(PathError::NonFinite { what, value });
            }
        }
        let mut segments = Vec::with_capacity(pieces.len());
        let mut starts = Vec::with_capacity(pieces.len());
        let mut pose = start;
        let mut s = 0.0;
        for (index, &(length, kappa)) in pieces.iter().enumerate() {
            if !(length.is_finite() && length >= 0.0) {
                return Err(PathError::BadLength {
                    index,
                    value: length,
                });
            }
            if !kappa.is_finite() {
                return Err(PathError::BadCurvature {
                    index,
                    value: kappa,
                });
            }
            if length == 0.0 {
                continue;
            }
            let seg = Segment {
                start: pose,
                length,
                kappa,
            };
            pose = seg.end();
            segments.push(seg);
            starts.push(s);
            s += length;
        }
        Ok(Path {
            segments,
            starts,
            length: s,
            start,
        })
    }

    pub fn length(&self) -> f64 {
        self.length
    }
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }
    /// Arc length at which segment `i` starts.
    pub fn segment_start(&self, i: usize) -> f64 {
        self.starts[i]
    }
    pub fn start_pose(&self) -> Pose2 {
        self.start
    }
    pub fn end_pose(&self) -> Pose2 {
        self.segments.last().map_or(self.start, Segment::end)
    }

    /// Index of the segment holding arc length `s` (clamped to the path; a join belongs to the
    /// segment that starts there). `None` only for an empty path.
    pub fn segment_index(&self, s: f64) -> Option<usize> {
        if self.segments.is_empty() {
            return None;
        }
        // partition_point: first start > s, minus one.
        let i = self.starts.partition_point(|&st| st <= s);
        Some(i.saturating_sub(1))
    }

    /// Pose (x, y, ψ) at arc length `s`, clamped to [0, length]; ψ is not wrapped, so it is
    /// continuous along the path.
    pub fn pose(&self, s: f64) -> Pose2 {
        let s = s.clamp(0.0, self.length);
        match self.segment_index(s) {
            None => self.start,
            Some(i) => self.segments[i].pose_at(s - self.starts[i]),
        }
    }

    /// Curvature κ(s), clamped to the path (0 for an empty path).
    pub fn curvature(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, self.length);
        self.segment_index(s)
            .map_or(0.0, |i| self.segments[i].kappa)
    }

    /// Write κ(s0 + kΔs) for k = 0..out.len() into `out`, clamping past either end. Walks the
    /// segments once, so the cost is O(out.len() + segments crossed); never allocates.
    pub fn curvature_profile(&self, s0: f64, ds: f64, out: &mut [f64]) {
        if self.segments.is_empty() {
            out.fill(0.0);
            return;
        }
        let mut i = self.segment_index(s0.clamp(0.0, self.length)).unwrap_or(0);
        for (k, o) in out.iter_mut().enumerate() {
            let s = (s0 + k as f64 * ds).clamp(0.0, self.length);
            while i + 1 < self.segments.len() && self.starts[i + 1] <= s {
                i += 1;
            }
            while i > 0 && self.starts[i] > s {
                i -= 1;
            }
            *o = self.segments[i].kappa;
        }
    }

    /// Mean curvature over each step: `out[k] = (ψ(s0 + (k+1)Δs) − ψ(s0 + kΔs)) / Δs`, clamping
    /// past either end (ψ is continuous, so this is exact). The MPC's problem then moves
    /// continuously with s instead of jumping when a point sample crosses a change of curvature.
    pub fn mean_curvature_profile(&self, s0: f64, ds: f64, out: &mut [f64]) {
        if self.segments.is_empty() || ds.is_nan() || ds <= 0.0 {
            out.fill(0.0);
            return;
        }
        let mut prev = self.pose(s0).theta;
        for (k, o) in out.iter_mut().enumerate() {
            let s = s0 + (k + 1) as f64 * ds;
            let th = self.pose(s).theta;
            let (a, b) = (
                (s0 + k as f64 * ds).clamp(0.0, self.length),
                s.clamp(0.0, self.length),
            );
            // Past the end the path is extended straight: only the part on the path turns.
            *o = if b > a { (th - prev) / ds } else { 0.0 };
            prev = th;
        }
    }

    /// Samples (s, pose, κ) every `ds` metres from 0, plus the end point.
    pub fn sample(&self, ds: f64) -> Vec<(f64, Pose2, f64)> {
        let mut out = Vec::new();
        if !(ds.is_finite() && ds > 0.0) {
            return out;
        }
        let n = (self.length / ds).floor() as usize;
        for k in 0..=n {
            let s = k as f64 * ds;
            out.push((s, self.pose(s), self.curvature(s)));
        }
        if out.last().is_none_or(|l| l.0 < self.length) {
            out.push((
                self.length,
                self.pose(self.length),
                self.curvature(self.length),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range_is_half_open_at_minus_pi() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.1 - 4.0 * PI) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn quarter_circle_ends_where_geometry_says() {
        // Left arc R = 2 from the origin heading +x for a quarter turn ends at (2, 2), heading π/2.
        let p = Path::from_pieces(Pose2::default(), &[(PI, 0.5)]).unwrap();
        let e = p.end_pose();
        assert!((e.x - 2.0).abs() < 1e-12 && (e.y - 2.0).abs() < 1e-12);
        assert!((e.theta - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn tiny_arc_matches_line_limit() {
        let seg = Segment {
            start: Pose2::new(1.0, 2.0, 0.3),
            length: 1.0,
            kappa: 1e-9,
        };
        let e = seg.end();
        assert!((e.x - (1.0 + 0.3f64.cos())).abs() < 1e-9);
        assert!((e.y - (2.0 + 0.3f64.sin())).abs() < 1e-9);
    }

    #[test]
    fn curvature_profile_walks_segments_and_clamps() {
        let p =
            Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (1.0, 2.0), (1.0, -2.0)]).unwrap();
        let mut out = [9.0; 8];
        p.curvature_profile(0.75, 0.5, &mut out);
        // s = 0.75 1.25 1.75 2.25 2.75 3.25(→3) 3.75 4.25
        assert_eq!(out, [0.0, 2.0, 2.0, -2.0, -2.0, -2.0, -2.0, -2.0]);
        p.curvature_profile(-1.0, 0.5, &mut out[..3]);
        assert_eq!(&out[..3], &[0.0, 0.0, 0.0]);
    }

    #[test]
    fn mean_curvature_averages_across_a_join() {
        // 1 m line then a left arc of κ = 2: the step [0.95, 1.05] is half line, half arc.
        let p = Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (1.0, 2.0)]).unwrap();
        let mut out = [0.0; 3];
        p.mean_curvature_profile(0.95, 0.1, &mut out);
        assert!(
            (out[0] - 1.0).abs() < 1e-9 && (out[1] - 2.0).abs() < 1e-9,
            "{out:?}"
        );
        p.mean_curvature_profile(1.95, 0.1, &mut out);
        assert!(
            (out[0] - 1.0).abs() < 1e-9 && out[1] == 0.0,
            "past the end: {out:?}"
        );
    }

    #[test]
    fn bad_pieces_are_refused_with_their_index() {
        assert_eq!(
            Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (-1.0, 0.0)]),
            Err(PathError::BadLength {
                index: 1,
                value: -1.0
            })
        );
        assert!(matches!(
            Path::from_pieces(Pose2::default(), &[(1.0, f64::NAN)]),
            Err(PathError::BadCurvature { index: 0, .. })
        ));
    }

    #[test]
    fn sample_includes_the_end() {
        let p = Path::from_pieces(Pose2::default(), &[(1.05, 0.0)]).unwrap();
        let s = p.sample(0.5);
        assert_eq!(s.len(), 4);
        assert!((s[3].0 - 1.05).abs() < 1e-15 && (s[3].1.x - 1.05).abs() < 1e-12);
    }
}
