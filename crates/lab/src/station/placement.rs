//! Placement before Go: each robot's start slot on the previewed plan (where forming drives it
//! before the start), how far the robot stands from it, and whether forming can take it there
//! (`control/forming.rs`: within the capture region; within the done tolerance it is in
//! its slot already). Go is refused while a robot is out of reach or not tracked.

use super::live::{AgentView, Live};
use spfc_core::control::forming::{FormingSettings, in_slot_frame};
use spfc_core::path::{Path, Pose2};
use std::fmt::Write;

/// Where one robot stands against its start slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Standing {
    /// Within forming's done tolerance: it will not move before the start.
    InSlot,
    /// Within the capture region: forming drives it in.
    Forming,
    /// Outside the capture region: forming will not move it; the operator must.
    OutOfReach,
    /// The slot lies outside the formation file's floor area.
    OffFloor,
    /// No mocap pose.
    Untracked,
}

impl Standing {
    pub fn as_str(self) -> &'static str {
        match self {
            Standing::InSlot => "in_slot",
            Standing::Forming => "forming",
            Standing::OutOfReach => "out_of_reach",
            Standing::OffFloor => "off_floor",
            Standing::Untracked => "untracked",
        }
    }
}

/// One robot's start slot on a plan and its distance from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub id: u32,
    pub slot: Pose2,
    /// (m, rad) from the robot's mocap pose to the slot; `None` without a pose.
    pub to_go: Option<(f64, f64)>,
    pub standing: Standing,
}

/// Agent `a`'s start slot on `path` for a formation `depth` deep: the front agent's slot at
/// the depth, each follower Δs behind it and e_y,ref to its side (as the agents' forming).
pub fn slot(path: &Path, depth: f64, a: &AgentView) -> Pose2 {
    let s = (depth + a.delta_s).clamp(0.0, path.length());
    let (x, y) = spfc_core::spatial::point_at(path, s, a.ey_ref);
    Pose2::new(x, y, path.pose(s).theta)
}

/// Every robot against its start slot on `path`, judged with forming's default tolerances.
pub fn placements(live: &Live, path: &Path) -> Vec<Placement> {
    let s = FormingSettings::default();
    let depth = live.agents.iter().map(|a| -a.delta_s).fold(0.0, f64::max);
    live.agents
        .iter()
        .map(|a| {
            let slot = slot(path, depth, a);
            let to_go = a.pose.map(|(p, _)| {
                let (x, y, th) = in_slot_frame(slot, Pose2::new(p[0], p[1], p[2]));
                (x.hypot(y), th.abs())
            });
            let standing = match to_go {
                _ if !on_floor(live.floor, slot.x, slot.y) => Standing::OffFloor,
                None => Standing::Untracked,
                Some((d, th)) if d <= s.done_dist && th <= s.done_angle => Standing::InSlot,
                Some((d, th)) if d <= s.capture_dist && th <= s.capture_angle => Standing::Forming,
                Some(_) => Standing::OutOfReach,
            };
            Placement {
                id: a.id,
                slot,
                to_go,
                standing,
            }
        })
        .collect()
}

/// Why Go must wait for the operator (`None`: every robot is in its slot or within reach).
pub fn refusal(ps: &[Placement]) -> Option<String> {
    let s = FormingSettings::default();
    let mut why = String::new();
    for p in ps {
        match (p.standing, p.to_go) {
            (Standing::OutOfReach, Some((d, th))) => {
                let _ = write!(
                    why,
                    "{}agent {} is {:.0} cm and {:.0}° from its slot",
                    if why.is_empty() { "" } else { "; " },
                    p.id,
                    d * 100.0,
                    th.to_degrees()
                );
            }
            (Standing::OffFloor, _) => {
                let _ = write!(
                    why,
                    "{}agent {}'s slot ({:.2}, {:.2}) is off the floor area",
                    if why.is_empty() { "" } else { "; " },
                    p.id,
                    p.slot.x,
                    p.slot.y
                );
            }
            (Standing::Untracked, _) => {
                let _ = write!(
                    why,
                    "{}agent {} has no mocap pose",
                    if why.is_empty() { "" } else { "; " },
                    p.id
                );
            }
            _ => {}
        }
    }
    (!why.is_empty()).then(|| {
        format!(
            "{why} (forming drives a robot in from {:.0} cm and {:.0}° at most: place it by hand)",
            s.capture_dist * 100.0,
            s.capture_angle.to_degrees()
        )
    })
}

/// Whether (x, y) lies on the floor area `floor` (x_min, y_min, x_max, y_max; `None`: anywhere).
pub fn on_floor(floor: Option<[f64; 4]>, x: f64, y: f64) -> bool {
    floor.is_none_or(|f| x >= f[0] && x <= f[2] && y >= f[1] && y <= f[3])
}

/// Where the first lane of `path` leaves the floor area: (agent, x, y), sampled every 5 cm
/// of each agent's stretch of the path (from its start slot to its end slot).
pub fn leaves_floor(live: &Live, path: &Path) -> Option<(u32, f64, f64)> {
    let floor = live.floor?;
    let depth = live.agents.iter().map(|a| -a.delta_s).fold(0.0, f64::max);
    for a in &live.agents {
        let (s0, s1) = (
            (depth + a.delta_s).max(0.0),
            (path.length() + a.delta_s).max(0.0),
        );
        let n = ((s1 - s0) / 0.05).ceil().max(1.0) as usize;
        for k in 0..=n {
            let s = s0 + (s1 - s0) * k as f64 / n as f64;
            let (x, y) = spfc_core::spatial::point_at(path, s, a.ey_ref);
            if !on_floor(Some(floor), x, y) {
                return Some((a.id, x, y));
            }
        }
    }
    None
}

/// `"placement"` of a previewed plan in `/api/state`.
pub fn to_json(ps: &[Placement]) -> serde_json::Value {
    ps.iter()
        .map(|p| {
            serde_json::json!({
                "id": p.id,
                "slot": {"x": p.slot.x, "y": p.slot.y, "theta": p.slot.theta},
                "dist": p.to_go.map(|t| t.0),
                "angle_deg": p.to_go.map(|t| t.1.to_degrees()),
                "standing": p.standing.as_str(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_core::formation::Formation;
    use spfc_wire::Key;
    use std::time::Instant;

    #[test]
    fn robots_are_judged_against_their_start_slots_and_go_names_who_is_out_of_reach() {
        // Triangle: depth 0.6 m; on a straight along +x from the origin, agent 1's slot is at
        // (0.6, 0), agent 2's at (0, 0.25), agent 3's at (0, -0.25).
        let f = Formation::parse(
            "t.toml",
            include_str!("../../../../config/triangle/formation.toml"),
            Key::new(&[1; 32]),
        )
        .unwrap();
        let mut l = Live::new(&f);
        let path = Path::from_pieces(Pose2::default(), &[(2.0, 0.0)]).unwrap();
        let t = Instant::now();
        l.pose(1, [0.6, 0.01, 0.0], t);
        l.pose(2, [0.05, 0.25, 10f64.to_radians()], t);
        let ps = placements(&l, &path);
        let at = |i: usize| (ps[i].slot.x, ps[i].slot.y);
        assert_eq!(at(0), (0.6, 0.0));
        assert!((at(1).0).abs() < 1e-12 && (at(1).1 - 0.25).abs() < 1e-12);
        assert!((at(2).1 + 0.25).abs() < 1e-12);
        let kinds: Vec<Standing> = ps.iter().map(|p| p.standing).collect();
        assert_eq!(
            kinds,
            [Standing::InSlot, Standing::Forming, Standing::Untracked]
        );
        let (d, th) = ps[1].to_go.unwrap();
        assert!((d - 0.05).abs() < 1e-9 && (th.to_degrees() - 10.0).abs() < 1e-9);
        let why = refusal(&ps).unwrap();
        assert!(why.contains("agent 3 has no mocap pose"), "{why}");
        // 30 cm off: out of forming's reach (15 cm), named with its distance.
        l.pose(3, [0.3, -0.25, 0.0], t);
        let ps = placements(&l, &path);
        assert_eq!(ps[2].standing, Standing::OutOfReach);
        let why = refusal(&ps).unwrap();
        assert!(
            why.contains("agent 3 is 30 cm and 0° from its slot"),
            "{why}"
        );
        l.pose(3, [0.0, -0.25, 0.0], t);
        assert_eq!(refusal(&placements(&l, &path)), None);
        // A floor area from x = 0.1: agents 2 and 3's slots (x = 0) are off it, and so are
        // their lanes; the path to x = 2 leaves a floor that ends at x = 1.5.
        assert_eq!(leaves_floor(&l, &path), None, "no floor area: anywhere");
        l.floor = Some([0.1, -1.0, 3.0, 1.0]);
        let why = refusal(&placements(&l, &path)).unwrap();
        assert!(
            why.contains("agent 2's slot (0.00, 0.25) is off the floor area"),
            "{why}"
        );
        assert_eq!(leaves_floor(&l, &path).map(|(id, _, _)| id), Some(2));
        l.floor = Some([-1.0, -1.0, 1.5, 1.0]);
        assert_eq!(refusal(&placements(&l, &path)), None);
        let (id, x, _) = leaves_floor(&l, &path).unwrap();
        assert!(id == 1 && (1.5..1.56).contains(&x), "{id} {x}");
    }
}
