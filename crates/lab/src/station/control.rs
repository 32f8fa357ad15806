//! The operator's actions: a goal (the Dubins path from the front agent's mocap pose, with the
//! formation's turning radius, checked lane by lane, led in by a straight as long as the
//! formation is deep), Go (the path as one signed plan with a
//! common start), Stop all and Resume (signed commands, as `spfc stop` / `spfc resume`).

use super::live::{Live, Plan};
use crate::operator::{Station, send_command, send_stop_with};
use spfc_core::formation::operator::COMMAND_REPEAT_S;
use spfc_core::formation::{CapLimits, Formation};
use spfc_core::path::{Path, Pose2, dubins};
use spfc_wire::StationKey;
use spfc_wire::command::Command;
use std::sync::{Arc, Mutex};

/// Seconds between Go and the formation's common start: every agent has the plan by then.
pub const START_IN_S: f64 = 1.0;

/// A front agent farther than this (m) from the path the formation stands on has been moved
/// off it: the next path is led in by a straight instead.
const ON_PATH_M: f64 = 0.15;

/// Plan the path to `goal` (x, y, heading rad) from where the formation stands: the stretch of
/// the path it stands on behind the front agent (the newest plan sent or heard), then the Dubins
/// path from there, so every slot of the new plan lies where its robot parked; before any plan,
/// or with the front agent moved off the path, a straight behind the front agent's pose.
pub fn set_goal(f: &Formation, live: &Mutex<Live>, goal: [f64; 3]) -> Result<Plan, String> {
    if !goal.iter().all(|v| v.is_finite()) {
        return Err("x, y and theta_deg must be finite numbers".into());
    }
    let (front, standing) = {
        let l = live.lock().map_err(|_| "state poisoned")?;
        (l.front(), l.front_on_path())
    };
    let Some((id, p)) = front else {
        return Err("no mocap pose of the front agent yet: is it on the floor and tracked?".into());
    };
    let front = Pose2::new(p[0], p[1], p[2]);
    let to = Pose2::new(goal[0], goal[1], goal[2]);
    let (from, lead) = match standing.and_then(|(old, s)| continuation(f, &old, s, front)) {
        Some(c) => c,
        None => straight_lead_in(f, front),
    };
    let d = dubins::shortest(from, to, f.turning_radius)
        .map_err(|e| format!("no Dubins path from agent {id}'s pose to the goal: {e}"))?;
    let pieces: Vec<(f64, f64)> = lead
        .1
        .into_iter()
        .chain(d.path.segments().iter().map(|g| (g.length, g.kappa)))
        .collect();
    let path = Path::from_pieces(lead.0, &pieces).map_err(|e| e.to_string())?;
    let off = live
        .lock()
        .ok()
        .and_then(|l| super::placement::leaves_floor(&l, &path));
    let warning = f
        .check_path(&path, &CapLimits::default())
        .err()
        .map(|e| e.to_string())
        .or(off.map(|(id, x, y)| {
            format!(
                "agent {id}'s lane leaves the floor area (formation `floor`) at ({x:.2}, {y:.2})"
            )
        }));
    let plan = Plan {
        goal,
        word: d.word.as_str().to_string(),
        path,
        warning,
        sent: None,
    };
    if let Ok(mut l) = live.lock() {
        l.plan = Some(plan.clone());
    }
    Ok(plan)
}

/// A lead-in: where the new path starts and its first pieces (length m, curvature 1/m).
type LeadIn = (Pose2, Vec<(f64, f64)>);

/// The new path's first metres (as deep as the formation) along `old`, the path the formation
/// stands on, ending at the front agent's arc length `s` on it: each follower's new slot is
/// then its slot on `old`, where it stands. Returns (where the Dubins path starts, the lead-in),
/// or `None` when the front agent stands farther than [`ON_PATH_M`] from `old` (moved by hand).
fn continuation(f: &Formation, old: &Path, s: f64, front: Pose2) -> Option<(Pose2, LeadIn)> {
    let s = s.clamp(0.0, old.length());
    let on = old.pose(s);
    if (on.x - front.x).hypot(on.y - front.y) > ON_PATH_M {
        return None;
    }
    let a = s - f.front_start_s();
    let mut pieces = Vec::new();
    let start = if a < 0.0 {
        // Before the old path's start: the straight it would have been led in by.
        let p = old.start_pose();
        pieces.push((-a, 0.0));
        let (sn, cs) = p.theta.sin_cos();
        Pose2::new(p.x + a * cs, p.y + a * sn, p.theta)
    } else {
        old.pose(a)
    };
    for (i, seg) in old.segments().iter().enumerate() {
        let s0 = old.segment_start(i);
        let (lo, hi) = (s0.max(a), (s0 + seg.length).min(s));
        if hi > lo + 1e-9 {
            pieces.push((hi - lo, seg.kappa));
        }
    }
    Some((on, (start, pieces)))
}

/// A straight as long as the formation is deep, ending at the front agent's pose `front`: every
/// slot of a formation parked in line lies on the path where its robot stands, as on the demo's
/// paths (forming's slots: the front agent's at the depth, each follower Δs behind it).
fn straight_lead_in(f: &Formation, front: Pose2) -> (Pose2, LeadIn) {
    let depth = f.front_start_s();
    let (s, c) = front.theta.sin_cos();
    let start = Pose2::new(front.x - depth * c, front.y - depth * s, front.theta);
    (front, (start, vec![(depth, 0.0)]))
}

/// Send the previewed path to every agent as one signed plan, starting in [`START_IN_S`].
pub fn go(f: &Formation, st: &Station, live: &Mutex<Live>) -> Result<u64, String> {
    let plan = live
        .lock()
        .map_err(|_| "state poisoned")?
        .plan
        .clone()
        .ok_or("no goal set: set one first")?;
    if let Some(w) = &plan.warning {
        return Err(format!("a lane cannot be driven on this path: {w}"));
    }
    let placed = {
        let l = live.lock().map_err(|_| "state poisoned")?;
        super::placement::refusal(&super::placement::placements(&l, &plan.path))
    };
    if let Some(why) = placed {
        return Err(why);
    }
    let number = st.next_number()?;
    let start = spfc_hal::clock::unix_ns() + (START_IN_S * 1e9) as u64;
    let msg =
        spfc_core::formation::path_message(&plan.path, number, start).map_err(|e| e.to_string())?;
    let mut buf = [0u8; spfc_wire::path_msg::MAX_LEN];
    let n = msg.emit(&mut buf, &st.key).map_err(|e| e.to_string())?;
    let sock = std::net::UdpSocket::bind("0.0.0.0:0").map_err(|e| format!("socket: {e}"))?;
    // Five copies 5 ms apart, as `spfc plan --send`: agents take one plan number once.
    for copy in 0..5 {
        if copy > 0 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        for m in f.members() {
            let _ = sock.send_to(&buf[..n], m.address);
        }
    }
    if let Ok(mut l) = live.lock() {
        if let Some(p) = &mut l.plan {
            p.sent = Some(number);
        }
        l.note_number(number);
        l.stop_over();
        l.last_command = Some(("go".into(), number));
    }
    Ok(number)
}

/// Sign `cmd` and send it to every agent, repeated for [`COMMAND_REPEAT_S`] on a thread of
/// its own so the request returns at once (the first copy leaves within a millisecond or so:
/// the number file is written first). The number goes to the page once sent.
pub fn command(f: Arc<Formation>, st: Arc<Station>, live: Arc<Mutex<Live>>, cmd: Command) {
    let name = match cmd {
        Command::StopAll => "stop-all",
        Command::Resume => "resume",
        Command::Heartbeat => "heartbeat",
    };
    if let Ok(mut l) = live.lock() {
        match cmd {
            Command::StopAll => l.stop_asked(std::time::Instant::now()),
            Command::Resume => l.stop_over(),
            Command::Heartbeat => {}
        }
        l.last_command = Some((name.to_string(), 0));
    }
    std::thread::spawn(move || {
        let r = send_command(&f, &st, cmd, COMMAND_REPEAT_S);
        if let Ok(mut l) = live.lock() {
            l.last_command = Some(match r {
                Ok((n, _)) => {
                    l.note_number(n);
                    (name.to_string(), n)
                }
                Err(e) => (format!("{name} failed: {e}"), 0),
            });
        }
    });
}

/// A stop-all signed with a stop key (formation `stop_keys`), sent off the caller's thread:
/// what a tool without the station's key (`spfc-bridge --stop-key`) can do.
pub fn stop_with(f: Arc<Formation>, key: Arc<StationKey>, live: Arc<Mutex<Live>>) {
    if let Ok(mut l) = live.lock() {
        l.stop_asked(std::time::Instant::now());
        l.last_command = Some(("stop-all (stop key)".to_string(), 0));
    }
    std::thread::spawn(move || {
        if let Err(e) = send_stop_with(&f, &key, COMMAND_REPEAT_S)
            && let Ok(mut l) = live.lock()
        {
            l.last_command = Some((format!("stop-all (stop key) failed: {e}"), 0));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;

    const TRIANGLE: &str = include_str!("../../../../config/triangle/formation.toml");

    fn lab(radius: f64) -> (Formation, Mutex<Live>) {
        let text = TRIANGLE.replacen(
            "\nkey_file",
            &format!("\nturning_radius = {radius}\nkey_file"),
            1,
        );
        let f = Formation::parse("triangle.toml", &text, Key::new(&[7; 32])).unwrap();
        let live = Mutex::new(Live::new(&f));
        live.lock()
            .unwrap()
            .pose(1, [1.0, 2.0, 0.0], std::time::Instant::now());
        (f, live)
    }

    #[test]
    fn a_goal_plans_from_the_front_agents_pose_and_warns_of_an_infeasible_lane() {
        // R = 1 m: lanes at ±0.25 m keep 1 − κ e_y = 0.75 on every arc.
        let (f, live) = lab(1.0);
        let p = set_goal(&f, &live, [4.0, 4.0, 0.0]).unwrap();
        // Led in from the formation's depth (0.6 m) behind the front agent, along its heading.
        let s = p.path.start_pose();
        assert!(
            (s.x - 0.4).abs() < 1e-9 && s.y == 2.0 && s.theta == 0.0,
            "{s:?}"
        );
        let at = p.path.pose(0.6);
        assert!(
            (at.x - 1.0).abs() < 1e-9 && (at.y - 2.0).abs() < 1e-9,
            "{at:?}"
        );
        let e = p.path.end_pose();
        assert!((e.x - 4.0).hypot(e.y - 4.0) < 1e-9, "{e:?}");
        assert!(p.warning.is_none(), "{:?}", p.warning);
        // R = 0.3 m: the outer lane of a turn passes within 0.05 m of its centre.
        let (f, live) = lab(0.3);
        let p = set_goal(&f, &live, [1.0, 3.0, std::f64::consts::PI]).unwrap();
        let w = p.warning.expect("a lane 0.25 m off an arc of R = 0.3 m");
        assert!(w.contains("ey_ref"), "{w}");
        // Go refuses it (before any key or socket is touched).
        let number =
            std::env::temp_dir().join(format!("spfc-station-{}.number", std::process::id()));
        let st = Station::new(spfc_config::keys::test_station(), number.clone());
        assert!(go(&f, &st, &live).unwrap_err().contains("cannot be driven"));
        assert!(!number.exists(), "no number spent on a refused plan");
        // No pose of the front agent: a clear error, no path.
        let (f, _) = lab(1.0);
        let empty = Mutex::new(Live::new(&f));
        let e = set_goal(&f, &empty, [4.0, 4.0, 0.0]).unwrap_err();
        assert!(e.contains("front agent"), "{e}");
        assert!(set_goal(&f, &live, [f64::NAN, 0.0, 0.0]).is_err());
    }

    #[test]
    fn a_formation_parked_on_an_arc_stands_in_the_next_plans_slots() {
        // The last plan: 0.6 m lead-in and a quarter circle of R = 1 m to (1.6, 1, 90°); each
        // robot parked in its end slot (s = L + Δs, e_y,ref to the side): the followers on the
        // arc. The next goal's plan runs along that arc first, so every robot is in its slot;
        // led in by a straight behind the front agent, the followers would be ~20 cm off.
        let (f, live) = lab(1.0);
        let old = Path::from_pieces(
            Pose2::default(),
            &[(0.6, 0.0), (std::f64::consts::FRAC_PI_2, 1.0)],
        )
        .unwrap();
        let t = std::time::Instant::now();
        {
            let mut l = live.lock().unwrap();
            for i in 0..3 {
                let a = l.agents[i].clone();
                let p = super::super::placement::slot(&old, old.length(), &a);
                l.pose(a.id, [p.x, p.y, p.theta], t);
            }
            l.plan = Some(Plan {
                goal: [1.6, 1.0, std::f64::consts::FRAC_PI_2],
                path: old.clone(),
                word: "LSL".into(),
                warning: None,
                sent: Some(1),
            });
        }
        let standing = |live: &Mutex<Live>, path: &Path| {
            let l = live.lock().unwrap();
            super::super::placement::placements(&l, path)
                .iter()
                .map(|p| (p.standing, p.to_go.unwrap().0))
                .collect::<Vec<_>>()
        };
        let p = set_goal(&f, &live, [1.6, 2.5, std::f64::consts::FRAC_PI_2]).unwrap();
        for (st, d) in standing(&live, &p.path) {
            assert!(
                st == super::super::placement::Standing::InSlot && d < 1e-9,
                "{st:?} {d}"
            );
        }
        let e = p.path.end_pose();
        assert!((e.x - 1.6).hypot(e.y - 2.5) < 1e-9, "{e:?}");
        // Without the last plan: a straight lead-in, the followers out of forming's reach.
        live.lock().unwrap().plan = None;
        let p = set_goal(&f, &live, [1.6, 2.5, std::f64::consts::FRAC_PI_2]).unwrap();
        let off = standing(&live, &p.path);
        assert!(off[1].1 > 0.15 && off[2].1 > 0.15, "{off:?}");
        assert!(
            go(
                &f,
                &Station::new(spfc_config::keys::test_station(), "/nonexistent".into()),
                &live
            )
            .unwrap_err()
            .contains("from its slot")
        );
    }

    #[test]
    fn the_formation_names_the_station_address_or_says_what_is_wrong() {
        let with = |line: &str| {
            let text = TRIANGLE.replacen("\nkey_file", &format!("\n{line}\nkey_file"), 1);
            Formation::parse("t.toml", &text, Key::new(&[7; 32]))
        };
        let f = with("station = \"127.0.0.1:7200\"").unwrap();
        assert_eq!(f.station, Some("127.0.0.1:7200".parse().unwrap()));
        assert_eq!(f.turning_radius, 0.5);
        let e = with("station = \"lab-pc\"").unwrap_err();
        assert_eq!(e.key, "station", "{e}");
        let e = with("turning_radius = 0.0").unwrap_err();
        assert_eq!(e.key, "turning_radius", "{e}");
        assert_eq!(with("").unwrap().station, None);
    }
}
