//! Dubins paths: the shortest of the six words LSL, RSR, LSR, RSL, RLR, LRL between two poses
//! for a minimum turning radius R (docs/concepts/method.md §3).
//!
//! Formulation in the normalised frame (distance d = D/R, angles α, β relative to the line
//! joining the two positions) after Shkel & Lumelsky, "Classification of the Dubins set" (2001),
//! as also laid out in A. Walker's `dubins.c`. Every candidate is checked by forward integration
//! against the goal, so a numerically bad word can never be returned.

use super::{Path, PathError, Pose2};
use std::f64::consts::PI;

/// The six Dubins words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Word {
    Lsl,
    Rsr,
    Lsr,
    Rsl,
    Rlr,
    Lrl,
}

impl Word {
    pub const ALL: [Word; 6] = [
        Word::Lsl,
        Word::Rsr,
        Word::Lsr,
        Word::Rsl,
        Word::Rlr,
        Word::Lrl,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Word::Lsl => "LSL",
            Word::Rsr => "RSR",
            Word::Lsr => "LSR",
            Word::Rsl => "RSL",
            Word::Rlr => "RLR",
            Word::Lrl => "LRL",
        }
    }

    /// Turn direction of each of the three segments: +1 left, −1 right, 0 straight.
    fn turns(self) -> [f64; 3] {
        match self {
            Word::Lsl => [1.0, 0.0, 1.0],
            Word::Rsr => [-1.0, 0.0, -1.0],
            Word::Lsr => [1.0, 0.0, -1.0],
            Word::Rsl => [-1.0, 0.0, 1.0],
            Word::Rlr => [-1.0, 1.0, -1.0],
            Word::Lrl => [1.0, -1.0, 1.0],
        }
    }
}

/// A planned Dubins path: the chosen word, its three segment lengths (m) and the path itself.
#[derive(Debug, Clone, PartialEq)]
pub struct DubinsPath {
    pub word: Word,
    /// Lengths of the three segments in metres (any may be 0).
    pub lengths: [f64; 3],
    pub radius: f64,
    pub path: Path,
}

impl DubinsPath {
    pub fn length(&self) -> f64 {
        self.lengths.iter().sum()
    }
}

/// Angle in [0, 2π), with values within 1e-10 of 2π snapped to 0 so rounding noise never
/// turns "no turn" into a full circle.
fn mod2pi(a: f64) -> f64 {
    let m = a.rem_euclid(2.0 * PI);
    if 2.0 * PI - m < 1e-10 { 0.0 } else { m }
}

/// Normalised (t, p, q) of one word, or `None` where the word does not exist.
fn word_params(word: Word, d: f64, a: f64, b: f64) -> Option<[f64; 3]> {
    let (sa, sb, ca, cb) = (a.sin(), b.sin(), a.cos(), b.cos());
    let cab = (a - b).cos();
    match word {
        Word::Lsl => {
            let p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb);
            if p2 < 0.0 {
                return None;
            }
            let tmp = (cb - ca).atan2(d + sa - sb);
            Some([mod2pi(-a + tmp), p2.sqrt(), mod2pi(b - tmp)])
        }
        Word::Rsr => {
            let p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa);
            if p2 < 0.0 {
                return None;
            }
            let tmp = (ca - cb).atan2(d - sa + sb);
            Some([mod2pi(a - tmp), p2.sqrt(), mod2pi(-b + tmp)])
        }
        Word::Lsr => {
            let p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb);
            if p2 < 0.0 {
                return None;
            }
            let p = p2.sqrt();
            let tmp = (-ca - cb).atan2(d + sa + sb) - (-2.0f64).atan2(p);
            Some([mod2pi(-a + tmp), p, mod2pi(-b + tmp)])
        }
        Word::Rsl => {
            let p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb);
            if p2 < 0.0 {
                return None;
            }
            let p = p2.sqrt();
            let tmp = (ca + cb).atan2(d - sa - sb) - 2.0f64.atan2(p);
            Some([mod2pi(a - tmp), p, mod2pi(b - tmp)])
        }
        Word::Rlr => {
            let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0;
            if tmp.abs() > 1.0 {
                return None;
            }
            let p = mod2pi(2.0 * PI - tmp.acos());
            let t = mod2pi(a - (ca - cb).atan2(d - sa + sb) + p / 2.0);
            Some([t, p, mod2pi(a - b - t + p)])
        }
        Word::Lrl => {
            let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0;
            if tmp.abs() > 1.0 {
                return None;
            }
            let p = mod2pi(2.0 * PI - tmp.acos());
            let t = mod2pi(-a - (ca - cb).atan2(d + sa - sb) + p / 2.0);
            Some([t, p, mod2pi(b - a - t + p)])
        }
    }
}

fn build(from: Pose2, word: Word, lengths: [f64; 3], radius: f64) -> Result<Path, PathError> {
    let turns = word.turns();
    let pieces: [(f64, f64); 3] = std::array::from_fn(|i| (lengths[i], turns[i] / radius));
    Path::from_pieces(from, &pieces)
}

fn reaches(path: &Path, to: Pose2, radius: f64) -> bool {
    let e = path.end_pose();
    let tol = 1e-7 * radius.max(1.0) * (1.0 + path.length());
    (e.x - to.x).hypot(e.y - to.y) < tol && super::wrap_angle(e.theta - to.theta).abs() < 1e-7
}

/// Every word that exists between `from` and `to`, with its lengths (m), verified to reach the
/// goal. Sorted shortest first.
pub fn candidates(from: Pose2, to: Pose2, radius: f64) -> Result<Vec<DubinsPath>, PathError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(PathError::BadRadius(radius));
    }
    for (what, value) in [
        ("from x", from.x),
        ("from y", from.y),
        ("from heading", from.theta),
        ("to x", to.x),
        ("to y", to.y),
        ("to heading", to.theta),
    ] {
        if !value.is_finite() {
            return Err(PathError::NonFinite { what, value });
        }
    }
    let (dx, dy) = (to.x - from.x, to.y - from.y);
    let dist = dx.hypot(dy);
    // Coincident poses: the empty path, not a full circle of rounding noise.
    if dist < 1e-12 * radius.max(1.0) && super::wrap_angle(to.theta - from.theta).abs() < 1e-12 {
        let path = Path::from_pieces(from, &[])?;
        return Ok(vec![DubinsPath {
            word: Word::Lsl,
            lengths: [0.0; 3],
            radius,
            path,
        }]);
    }
    let d = dist / radius;
    let th = if dist > 0.0 {
        mod2pi(dy.atan2(dx))
    } else {
        0.0
    };
    let a = mod2pi(from.theta - th);
    let b = mod2pi(to.theta - th);
    let mut out = Vec::with_capacity(6);
    for word in Word::ALL {
        if let Some(n) = word_params(word, d, a, b) {
            let lengths = n.map(|x| x * radius);
            let path = build(from, word, lengths, radius)?;
            if reaches(&path, to, radius) {
                out.push(DubinsPath {
                    word,
                    lengths,
                    radius,
                    path,
                });
            }
        }
    }
    out.sort_by(|x, y| x.length().total_cmp(&y.length()));
    Ok(out)
}

/// The shortest Dubins path from `from` to `to` with turning radius `radius` (m).
pub fn shortest(from: Pose2, to: Pose2, radius: f64) -> Result<DubinsPath, PathError> {
    candidates(from, to, radius)?
        .into_iter()
        .next()
        .ok_or(PathError::NoSolution)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn deg(x: f64, y: f64, h: f64) -> Pose2 {
        Pose2::new(x, y, h.to_radians())
    }

    /// The word chosen, and the margin to the runner-up (so "unique optimum" is checked).
    fn chosen(from: Pose2, to: Pose2, r: f64) -> (Word, f64) {
        let c = candidates(from, to, r).unwrap();
        let margin = if c.len() > 1 {
            c[1].length() - c[0].length()
        } else {
            f64::INFINITY
        };
        (c[0].word, margin)
    }

    #[test]
    fn each_word_wins_its_constructed_case() {
        let r = 1.0;
        // Far goals: the first turn points the robot at the goal, the last turns it to the goal
        // heading; e.g. starting north, ending south 10 m east, both turns are right (RSR).
        let cases = [
            (deg(0.0, 0.0, 90.0), deg(10.0, 0.0, -90.0), Word::Rsr),
            (deg(0.0, 0.0, -90.0), deg(10.0, 0.0, 90.0), Word::Lsl),
            (deg(0.0, 0.0, 90.0), deg(10.0, 0.0, 90.0), Word::Rsl),
            (deg(0.0, 0.0, -90.0), deg(10.0, 0.0, -90.0), Word::Lsr),
        ];
        for (from, to, want) in &cases {
            let (w, margin) = chosen(*from, *to, r);
            assert_eq!(w, *want, "{from:?} → {to:?}");
            assert!(
                margin > 1e-3,
                "{want:?} not a unique optimum (margin {margin})"
            );
        }
        // A close goal facing back needs a three-arc word: slightly to the left, the path first
        // swings right to gain room (RLR); the mirror image gives LRL.
        let (w, m) = chosen(deg(0.0, 0.0, 0.0), deg(0.5, 0.3, 180.0), r);
        assert_eq!(w, Word::Rlr, "margin {m}");
        assert!(m > 1e-3);
        let (w, m) = chosen(deg(0.0, 0.0, 0.0), deg(0.5, -0.3, 180.0), r);
        assert_eq!(w, Word::Lrl, "margin {m}");
        assert!(m > 1e-3);
    }

    #[test]
    fn straight_line_is_its_distance() {
        let p = shortest(deg(1.0, 1.0, 45.0), deg(4.0, 4.0, 45.0), 0.5).unwrap();
        assert!((p.length() - 18f64.sqrt()).abs() < 1e-12);
        assert_eq!(p.path.segments().len(), 1);
    }

    #[test]
    fn u_turn_is_half_circle() {
        // Turn around onto a parallel lane 2R to the left: exactly πR, one arc (LSL with 0, 0).
        let r = 0.5;
        let p = shortest(deg(0.0, 0.0, 0.0), deg(0.0, 2.0 * r, 180.0), r).unwrap();
        assert!((p.length() - PI * r).abs() < 1e-9, "{}", p.length());
        // With a straight of 3 m after it: πR + 3.
        let p = shortest(deg(0.0, 0.0, 0.0), deg(-3.0, 2.0 * r, 180.0), r).unwrap();
        assert!((p.length() - (PI * r + 3.0)).abs() < 1e-9, "{}", p.length());
    }

    #[test]
    fn coincident_poses_give_empty_path() {
        let p = shortest(deg(1.0, 2.0, 30.0), deg(1.0, 2.0, 30.0), 0.5).unwrap();
        assert_eq!(p.length(), 0.0);
        assert!(p.path.segments().is_empty());
        assert_eq!(p.path.pose(0.3), deg(1.0, 2.0, 30.0));
    }

    #[test]
    fn bad_radius_and_nan_are_errors() {
        assert_eq!(
            shortest(deg(0.0, 0.0, 0.0), deg(1.0, 0.0, 0.0), 0.0),
            Err(PathError::BadRadius(0.0))
        );
        assert!(matches!(
            shortest(deg(0.0, 0.0, 0.0), deg(1.0, 0.0, 0.0), -1.0),
            Err(PathError::BadRadius(_))
        ));
        assert!(matches!(
            shortest(deg(0.0, f64::NAN, 0.0), deg(1.0, 0.0, 0.0), 1.0),
            Err(PathError::NonFinite { what: "from y", .. })
        ));
    }

    #[test]
    fn readme_example_plans() {
        let p = shortest(deg(0.0, 0.0, 0.0), deg(4.0, 3.0, 90.0), 0.5).unwrap();
        let e = p.path.end_pose();
        assert!((e.x - 4.0).abs() < 1e-9 && (e.y - 3.0).abs() < 1e-9);
        assert!(p.length() >= 5.0); // at least the straight-line distance
    }

    fn pose_strategy() -> impl Strategy<Value = Pose2> {
        (-5.0..5.0f64, -5.0..5.0f64, -PI..PI).prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    proptest! {
        #[test]
        fn shortest_reaches_goal_and_is_continuous(from in pose_strategy(), to in pose_strategy(), r in 0.2..2.0f64) {
            let p = shortest(from, to, r).unwrap();
            let e = p.path.end_pose();
            prop_assert!((e.x - to.x).abs() < 1e-9 && (e.y - to.y).abs() < 1e-9);
            prop_assert!(crate::path::wrap_angle(e.theta - to.theta).abs() < 1e-9);
            // Continuity at every join: end of one segment == start of the next.
            let segs = p.path.segments();
            for w in segs.windows(2) {
                let a = w[0].end();
                prop_assert!((a.x - w[1].start.x).abs() < 1e-12 && (a.y - w[1].start.y).abs() < 1e-12);
                prop_assert!((a.theta - w[1].start.theta).abs() < 1e-12);
            }
            // No candidate is shorter, and the shortest is never longer than LSL/RSR (always exist).
            let all = candidates(from, to, r).unwrap();
            prop_assert!(all.iter().all(|c| c.length() >= p.length() - 1e-12));
            prop_assert!(all.iter().any(|c| c.word == Word::Lsl) && all.iter().any(|c| c.word == Word::Rsr));
        }
    }
}
