//! Robots have a size: how close any two slots of a formation come along a
//! whole path, and during a straight-line forming motion from where the robots were placed.
//! Two robots touch when their centres come closer than `footprint + margin`
//! ([`Formation::footprint`], [`Formation::margin`]). Pure geometry, no I/O.

use super::Formation;
use crate::path::{Path, PathError, Pose2};
use crate::spatial::point_at;
use std::f64::consts::PI;
use std::fmt;

/// Sampling step along the path (m of the front agent's arc length).
const STEP: f64 = 0.002;

/// The closest approach of two agents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    pub a: u32,
    pub b: u32,
    /// Where: the front agent's arc length s (m) along a path, or the fraction 0..=1 of a
    /// forming motion.
    pub at: f64,
    /// Distance between the two centres (m).
    pub distance: f64,
    /// The least distance that keeps them apart: footprint + margin (m).
    pub need: f64,
}

impl Approach {
    /// How much closer than `need` they come (m), 0 if they stay apart.
    pub fn shortfall(&self) -> f64 {
        (self.need - self.distance).max(0.0)
    }

    pub fn touches(&self) -> bool {
        self.distance < self.need
    }
}

impl fmt::Display for Approach {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "agents {} and {} come within {:.3} m (centre to centre)",
            self.a, self.b, self.distance
        )?;
        if self.touches() {
            write!(
                f,
                ", {:.3} m short of footprint + margin = {:.3} m",
                self.shortfall(),
                self.need
            )?;
        } else {
            write!(f, ", {:.3} m to spare", self.distance - self.need)?;
        }
        Ok(())
    }
}

fn need(f: &Formation) -> f64 {
    f.footprint + f.margin
}

/// Every slot's centre when the front agent is at `s`.
fn slots_at(f: &Formation, path: &Path, s: f64, out: &mut Vec<(f64, f64)>) {
    out.clear();
    out.extend(
        f.members()
            .iter()
            .map(|m| point_at(path, (s + m.delta_s).min(path.length()), m.ey_ref)),
    );
}

fn pair_distance(f: &Formation, path: &Path, s: f64, i: usize, j: usize) -> f64 {
    let (mi, mj) = (&f.members()[i], &f.members()[j]);
    let p = point_at(path, (s + mi.delta_s).min(path.length()), mi.ey_ref);
    let q = point_at(path, (s + mj.delta_s).min(path.length()), mj.ey_ref);
    (p.0 - q.0).hypot(p.1 - q.1)
}

/// The closest approach of any two slots while the front agent drives from its start
/// ([`Formation::front_start_s`]) to the end of `path`, each agent stopping at its own end (`L + Δs`, as
/// the controller's `end_offset` does). `None` for fewer than two agents.
pub fn along_path(f: &Formation, path: &Path) -> Option<Approach> {
    let n = f.members().len();
    if n < 2 {
        return None;
    }
    let (s0, end) = (f.front_start_s().min(path.length()), path.length());
    let steps = ((end - s0) / STEP).ceil().max(1.0) as usize;
    let mut pts = Vec::with_capacity(n);
    let mut best = (f64::INFINITY, 0, 1, s0);
    for k in 0..=steps {
        let s = (s0 + k as f64 * STEP).min(end);
        slots_at(f, path, s, &mut pts);
        for i in 0..n {
            for j in i + 1..n {
                let d = (pts[i].0 - pts[j].0).hypot(pts[i].1 - pts[j].1);
                if d < best.0 {
                    best = (d, i, j, s);
                }
            }
        }
    }
    // Refine the closest pair between its neighbouring samples (golden section).
    let (_, i, j, s) = best;
    let (mut lo, mut hi) = ((s - STEP).max(s0), (s + STEP).min(end));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..40 {
        let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if pair_distance(f, path, x1, i, j) < pair_distance(f, path, x2, i, j) {
            hi = x2;
        } else {
            lo = x1;
        }
    }
    let at = (lo + hi) / 2.0;
    let d = pair_distance(f, path, at, i, j).min(best.0);
    Some(Approach {
        a: f.members()[i].id,
        b: f.members()[j].id,
        at,
        distance: d,
        need: need(f),
    })
}

/// The closest approach while every robot drives in a straight line from `starts` to its
/// slot at the start of `path`, all starting and arriving together (fraction 0..=1 of the
/// motion). `starts` are in formation order. Pairs placed closer than footprint + margin
/// that the motion only takes apart are the placement's doing, not the motion's: they are
/// left out and returned apart (with pairs placed on top of each other).
pub fn forming(
    f: &Formation,
    path: &Path,
    starts: &[(f64, f64)],
) -> (Option<Approach>, Vec<(u32, u32)>) {
    let s0 = f.front_start_s();
    let mut slots = Vec::new();
    slots_at(f, path, s0, &mut slots);
    let mut best: Option<Approach> = None;
    let mut overlapping = Vec::new();
    let ms = f.members();
    for i in 0..ms.len().min(starts.len()) {
        for j in i + 1..ms.len().min(starts.len()) {
            // Relative position d(τ) = d0 + τ·v, linear in τ.
            let d0 = (starts[i].0 - starts[j].0, starts[i].1 - starts[j].1);
            let d1 = (slots[i].0 - slots[j].0, slots[i].1 - slots[j].1);
            let placed = d0.0.hypot(d0.1);
            if placed < f.footprint {
                overlapping.push((ms[i].id, ms[j].id));
                continue;
            }
            let v = (d1.0 - d0.0, d1.1 - d0.1);
            let vv = v.0 * v.0 + v.1 * v.1;
            let tau = if vv > 0.0 {
                (-(d0.0 * v.0 + d0.1 * v.1) / vv).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (d0.0 + tau * v.0).hypot(d0.1 + tau * v.1);
            if placed < need(f) && d >= placed - 1e-9 {
                overlapping.push((ms[i].id, ms[j].id));
                continue;
            }
            if best.is_none_or(|b| d < b.distance) {
                best = Some(Approach {
                    a: ms[i].id,
                    b: ms[j].id,
                    at: tau,
                    distance: d,
                    need: need(f),
                });
            }
        }
    }
    (best, overlapping)
}

/// The largest placement error (m, from each slot at the start of `path`) for which no
/// straight-line forming motion can bring two robots within footprint + margin: a robot
/// moving straight from within r of its slot stays within r of it, so two stay at least
/// their slot distance − 2r apart. Negative: the slots themselves are too close.
pub fn safe_placement(f: &Formation, path: &Path) -> f64 {
    let mut slots = Vec::new();
    slots_at(f, path, f.front_start_s(), &mut slots);
    let mut d = f64::INFINITY;
    for i in 0..slots.len() {
        for j in i + 1..slots.len() {
            d = d.min((slots[i].0 - slots[j].0).hypot(slots[i].1 - slots[j].1));
        }
    }
    (d - need(f)) / 2.0
}

/// A course with every turn the station can plan at the formation's `turning_radius`: a
/// straight, 270° left, 270° right, a straight, 270° right, 270° left, a straight (each
/// straight longer than the formation is deep), so every kind of transition is driven.
pub fn station_course(f: &Formation) -> Result<Path, PathError> {
    let r = f.turning_radius;
    let straight = f.front_start_s() + 1.0;
    let arc = 1.5 * PI * r;
    let (l, rt) = ((arc, 1.0 / r), (arc, -1.0 / r));
    Path::from_pieces(
        Pose2::new(0.0, 0.0, 0.0),
        &[
            (straight, 0.0),
            l,
            rt,
            (straight, 0.0),
            rt,
            l,
            (straight, 0.0),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;

    fn formation(extra: &str, agents: &[(u32, f64, f64)]) -> Formation {
        let mut t = format!("name = \"t\"\nkey_file = \"k\"\n{extra}\n");
        let ids: Vec<u32> = agents.iter().map(|a| a.0).collect();
        for &(id, ds, ey) in agents {
            let nb: Vec<String> = ids
                .iter()
                .filter(|&&j| j != id)
                .map(|j| j.to_string())
                .collect();
            t += &format!(
                "[agents.{id}]\ndelta_s = {ds}\ney_ref = {ey}\naddress = \"127.0.0.1:{}\"\n\
                 neighbours = [{}]\n",
                7100 + id,
                nb.join(", ")
            );
        }
        Formation::parse("t.toml", &t, Key::new(&[7; 32])).unwrap()
    }

    fn straight_then_left(radius: f64) -> Path {
        Path::from_pieces(
            Pose2::new(0.0, 0.0, 0.0),
            &[(3.0, 0.0), (PI * radius, 1.0 / radius), (3.0, 0.0)],
        )
        .unwrap()
    }

    #[test]
    fn lanes_side_by_side_that_touch_are_named_with_the_shortfall() {
        // Twelve's inner lanes: ±0.08 m, same Δs: 0.16 m apart everywhere.
        let f = formation("", &[(1, 0.0, -0.08), (2, 0.0, 0.08), (3, -1.0, 0.0)]);
        let a = along_path(&f, &straight_then_left(1.0)).unwrap();
        assert_eq!((a.a, a.b), (1, 2));
        assert!((a.distance - 0.16).abs() < 1e-6, "{a:?}");
        assert!((a.need - 0.39).abs() < 1e-12);
        assert!(a.touches() && (a.shortfall() - 0.23).abs() < 1e-6);
        let text = a.to_string();
        assert!(
            text.contains("agents 1 and 2") && text.contains("0.230 m short"),
            "{text}"
        );
    }

    #[test]
    fn a_row_behind_closes_up_on_the_inside_of_a_turn() {
        // 0.5 m behind in the same lane 0.3 m left of a radius-0.6 m left turn: on the arc the
        // lane's radius is 0.3 m, so 0.5 m of path is 0.25 m of lane: the chord is
        // 2·0.3·sin(0.25/0.6) = 0.243 m.
        let f = formation("", &[(1, 0.0, 0.3), (2, -0.5, 0.3)]);
        let a = along_path(&f, &straight_then_left(0.6)).unwrap();
        assert!(
            (a.distance - 2.0 * 0.3 * (0.25f64 / 0.6).sin()).abs() < 1e-4,
            "{a:?}"
        );
        assert!(
            a.at > 3.0 && a.at < 3.0 + PI * 0.6 + 0.5,
            "on the arc: {}",
            a.at
        );
        assert!(a.touches());
        // The same pair on the outside of the turn keeps more than its straight-line 0.5 m.
        let f = formation("", &[(1, 0.0, -0.3), (2, -0.5, -0.3)]);
        let a = along_path(&f, &straight_then_left(0.6)).unwrap();
        assert!((a.distance - 0.5).abs() < 1e-3 && !a.touches(), "{a:?}");
    }

    #[test]
    fn the_triangle_is_safe_and_a_smaller_margin_or_footprint_is_read() {
        let tri = [(1, 0.0, 0.0), (2, -0.6, 0.25), (3, -0.6, -0.25)];
        let f = formation("", &tri);
        let a = along_path(&f, &straight_then_left(1.0)).unwrap();
        assert!(!a.touches(), "{a}");
        assert_eq!((a.a, a.b), (2, 3));
        assert!((a.distance - 0.5).abs() < 1e-6);
        let big = formation("footprint = 0.5\nmargin = 0.1", &tri);
        let a = along_path(&big, &straight_then_left(1.0)).unwrap();
        assert!(a.touches() && (a.shortfall() - 0.1).abs() < 1e-6, "{a}");
        // Forming: placed within the safe radius, straight lines cannot touch.
        let r = safe_placement(&f, &straight_then_left(1.0));
        assert!((r - 0.055).abs() < 1e-9, "{r}");
    }

    #[test]
    fn forming_motions_that_cross_are_found() {
        let f = formation("", &[(1, 0.0, 0.25), (2, 0.0, -0.25)]);
        let path = straight_then_left(1.0);
        // Slots at (0, ±0.25), placed swapped and 0.6 m apart along x: the relative position
        // goes from (−0.6, −0.5) to (0, 0.5); closest at τ = 0.86 / 1.36.
        let (a, overlap) = forming(&f, &path, &[(-0.3, -0.25), (0.3, 0.25)]);
        let a = a.unwrap();
        assert!(overlap.is_empty());
        let tau = 0.86 / 1.36;
        assert!(a.touches() && (a.at - tau).abs() < 1e-9, "{a:?}");
        let d = (-0.6 + 0.6 * tau).hypot(-0.5 + tau);
        assert!((a.distance - d).abs() < 1e-9 && d < 0.26, "{a:?}");
        // Placed next to their slots: the closest is at the slots.
        let (a, _) = forming(&f, &path, &[(0.05, 0.3), (-0.05, -0.3)]);
        let a = a.unwrap();
        assert!(!a.touches() && (a.at - 1.0).abs() < 1e-9, "{a:?}");
        // Placed on top of each other, or close and only moving apart: left out, and named.
        let (a, overlap) = forming(&f, &path, &[(0.0, 0.0), (0.0, 0.1)]);
        assert!(a.is_none());
        assert_eq!(overlap, vec![(1, 2)]);
        let (a, overlap) = forming(&f, &path, &[(0.0, 0.18), (0.0, -0.18)]);
        assert!(a.is_none() && overlap == vec![(1, 2)]);
        // Placed close and driven closer still: found.
        let (a, _) = forming(&f, &path, &[(0.0, -0.18), (0.0, 0.18)]);
        assert!(a.unwrap().touches());
    }

    #[test]
    fn footprint_and_margin_out_of_range_name_their_line() {
        let t = "name = \"t\"\nkey_file = \"k\"\nfootprint = 0.0\n[agents.1]\ndelta_s = 0.0\n\
                 address = \"127.0.0.1:7101\"\nneighbours = []\n";
        let e = Formation::parse("t.toml", t, Key::new(&[7; 32])).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.line, e.value.as_str()),
            ("footprint", Some(3), "0")
        );
        assert!(e.allowed.contains("0.01 ..= 5"), "{e}");
        let e = Formation::parse(
            "t.toml",
            &t.replace("footprint = 0.0", "margin = -0.1"),
            Key::new(&[7; 32]),
        )
        .unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("margin", Some(3)));
        let e = Formation::parse(
            "t.toml",
            &t.replace("footprint = 0.0", "sim_only = 1"),
            Key::new(&[7; 32]),
        )
        .unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("sim_only", Some(3)));
    }

    #[test]
    fn the_station_course_turns_both_ways() {
        let f = formation("turning_radius = 0.8", &[(1, 0.0, 0.0), (2, -0.6, 0.25)]);
        let c = station_course(&f).unwrap();
        let ks: Vec<f64> = c.segments().iter().map(|s| s.kappa).collect();
        assert!(
            ks.contains(&1.25) && ks.contains(&-1.25) && ks.contains(&0.0),
            "{ks:?}"
        );
        assert!(c.length() > 4.0 * 1.5 * PI * 0.8);
    }
}
