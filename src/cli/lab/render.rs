//! The text of a lab folder's files, from checked [`Facts`]: the formation file with the real
//! addresses, one agent file per robot, the station's command and the placement sheet.

use super::facts::{AGENT_PORT, Facts, Robot, STATION_PORT};
use spfc_core::formation::Member;
use spfc_core::formation::table::BodyRef;
use std::fmt::Write;

/// The formation file: the chosen formation's shape, graph and gains, each agent at its
/// netbook's address, the station's address, and the lab's own keys beside it.
pub fn formation(f: &Facts) -> String {
    let fm = &f.chosen.formation;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Written by `spfc lab init` from formation {:?}: the lab's addresses and its own keys.\n\
         # Every key: docs/reference/formation-file.md. Check the folder with `spfc check DIR`.",
        f.chosen.source
    );
    let _ = writeln!(
        t,
        "name = {:?}\nkey_file = \"formation.key\"\nstation_key = \"station.pub\"\n\
         station = \"{}:{STATION_PORT}\"\nclock_tolerance = {}",
        fm.name, f.station, fm.clock_tolerance
    );
    let _ = writeln!(
        t,
        "gain = {}\nsdot_form = {}\nsdot_max = {}\nneighbour_timeout = {}\non_isolated = {:?}\n\
         cap_lookahead = {}\nturning_radius = {}\nfootprint = {}\nmargin = {}",
        fm.gain,
        fm.sdot_form,
        fm.sdot_max,
        fm.neighbour_timeout,
        if fm.stop_when_isolated {
            "stop"
        } else {
            "continue"
        },
        fm.cap_lookahead,
        fm.turning_radius,
        fm.footprint,
        fm.margin
    );
    if let Some(fl) = fm.floor {
        let _ = writeln!(t, "floor = {fl:?}");
    }
    for m in fm.members() {
        let r = robot(f, m.id);
        let _ = writeln!(
            t,
            "\n[agents.{}]\ndelta_s = {}\ney_ref = {}\naddress = \"{}:{AGENT_PORT}\"\nneighbours = {:?}\nrigid_body = {}",
            m.id,
            m.delta_s,
            m.ey_ref,
            r.address,
            m.neighbours,
            body(m)
        );
    }
    t
}

fn robot(f: &Facts, id: u32) -> &Robot {
    // The facts were checked to hold exactly the formation's ids.
    f.robots.iter().find(|r| r.id == id).unwrap_or(&f.robots[0])
}

/// The rigid body as TOML: the formation's, else the agent id (Motive's streaming id).
fn body(m: &Member) -> String {
    match &m.rigid_body {
        Some(BodyRef::Id(i)) => i.to_string(),
        Some(BodyRef::Name(n)) => format!("{n:?}"),
        None => m.id.to_string(),
    }
}

/// The file name of robot `id`'s agent file (and its service name, `spfc@robotN`).
pub fn agent_name(id: u32) -> String {
    format!("robot{id}")
}

/// Robot `m`'s agent file: its serial device, Motive's address and this netbook's, the
/// planner as its path source, the formation file beside it.
pub fn agent(f: &Facts, m: &Member) -> String {
    let r = robot(f, m.id);
    let name = agent_name(m.id);
    let controller = toml::to_string(&f.chosen.controller).unwrap_or_default();
    format!(
        "# Written by `spfc lab init`: agent {id} on the netbook {addr}. Install it there as\n\
         # /etc/spfc/{name}.toml (service spfc@{name}); every key: docs/reference/agent-file.md.\n\
         [agent]\nid = {id}\nrigid_body = {body}\n\n\
         [robot]\nport = {port:?}\nmodel = {model:?}\n\n\
         [mocap]\nserver = \"{motive}\"\ninterface = \"{addr}\"\n{group}up_axis = {up:?}\n\n\
         [controller]\n{controller}\n\
         [path]\nsource = \"planner\"\n\n\
         [formation]\nfile = \"formation.toml\"\n\n\
         [log]\ndir = \"{log}/{name}\"\n",
        id = m.id,
        addr = r.address,
        body = body(m),
        port = r.serial,
        model = f.model,
        motive = f.motive,
        // Left out, the group and the data port are the ones Motive announces.
        group = if f.multicast == "auto" {
            String::new()
        } else {
            format!("multicast = {:?}\n", f.multicast)
        },
        up = f.up_axis,
        log = f.log_dir.trim_end_matches('/'),
    )
}

/// The station's command, as a script to run on the station's computer from the lab folder.
pub fn station(f: &Facts) -> String {
    let group = match f.multicast.as_str() {
        "auto" => String::new(),
        "" => " --mocap-unicast".to_string(),
        g => format!(" --mocap-group {g}"),
    };
    format!(
        "#!/bin/sh\n# Written by `spfc lab init`: the station of this lab. Run it on the station's computer\n\
         # ({st}, the formation's `station` address: the agents report there) from this folder;\n\
         # it keeps station.key (the operator's secret) here. Extra flags are passed on.\n\
         cd \"$(dirname \"$0\")\" || exit 2\n\
         exec spfc station --formation formation.toml --mocap {motive} --mocap-interface {st}{group} \\\n  --http {st}:8018 \"$@\"\n",
        st = f.station,
        motive = f.motive,
    )
}

/// One robot's start slot before the first Go: floor frame (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// The start slots of the first plan. Before any plan the station leads its path in by a
/// straight as deep as the formation, ending at the front robot's pose
/// (docs/guide/station.md, "Where a new path starts"), so each robot's slot is Δs along the
/// front robot's heading and e_y,ref to its left, all facing the same way.
pub fn slots(f: &Facts) -> Vec<Slot> {
    let (x0, y0, th) = f.start;
    let (c, s) = (th.cos(), th.sin());
    f.chosen
        .formation
        .members()
        .iter()
        .map(|m| Slot {
            id: m.id,
            x: x0 + m.delta_s * c - m.ey_ref * s,
            y: y0 + m.delta_s * s + m.ey_ref * c,
            theta: th,
        })
        .collect()
}

/// A floor point in Motive's own coordinates (the inverse of `hal/src/natnet/axes.rs`: with
/// Y up, floor x = Motive x and floor y = −Motive z; with Z up they are Motive's x and y).
pub fn in_motive(up_axis: &str, x: f64, y: f64) -> (f64, f64, f64) {
    if up_axis == "z" {
        (x, y, 0.0)
    } else {
        // + 0.0: floor y 0 is Motive z 0, not −0.
        (x, 0.0, -y + 0.0)
    }
}

/// The placement sheet: each robot's start slot in the floor frame and in Motive's.
pub fn placement(f: &Facts, slots: &[Slot]) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Placement before the first Go\n\n\
         Formation {:?} ({} robots), the front robot at ({:.2} m, {:.2} m) facing {:.0}°. Put each\n\
         robot's axle centre on its slot, facing the heading given: forming drives a robot in\n\
         from 15 cm and 30° at most, and the station refuses Go while one is farther.\n\
         The heading is counter-clockwise seen from above, from the floor's +x (Motive's +x)\n\
         to the robot's front. Picture: placement.png.\n",
        f.chosen.source,
        slots.len(),
        f.start.0,
        f.start.1,
        f.start.2.to_degrees()
    );
    let _ = writeln!(
        t,
        "| robot | netbook | floor x (m) | floor y (m) | heading (°) | Motive x (m) | Motive y (m) | Motive z (m) |\n\
         |---|---|---|---|---|---|---|---|"
    );
    for s in slots {
        let (mx, my, mz) = in_motive(&f.up_axis, s.x, s.y);
        let _ = writeln!(
            t,
            "| {} | {} | {:.3} | {:.3} | {:.1} | {:.3} | {:.3} | {:.3} |",
            s.id,
            robot(f, s.id).address,
            s.x,
            s.y,
            s.theta.to_degrees(),
            mx,
            my,
            mz
        );
    }
    let _ = writeln!(
        t,
        "\nMotive's up axis: {} (`[mocap] up_axis`). Check a robot once placed: \
         `spfc mocap --server {} --count 10` on its netbook prints its pose in the floor frame.",
        f.up_axis.to_uppercase(),
        f.motive.ip()
    );
    t
}

/// The same slots as CSV (`id,x,y,theta_deg`, floor frame), for scripts.
pub fn placement_csv(slots: &[Slot]) -> String {
    let mut t = String::from("id,x,y,theta_deg\n");
    for s in slots {
        let _ = writeln!(
            t,
            "{},{:.4},{:.4},{:.3}",
            s.id,
            s.x,
            s.y,
            s.theta.to_degrees()
        );
    }
    t
}

/// The lab folder's README: what goes where.
pub fn readme(f: &Facts) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# This lab's files (written by `spfc lab init`)\n\n\
         | file | goes to | what |\n|---|---|---|\n\
         | formation.toml | every netbook's /etc/spfc/, and the station's folder | the formation with this lab's addresses |\n\
         | formation.key | every netbook's /etc/spfc/ (mode 600, owner spfc) | the group key |\n\
         | station.pub | every netbook's /etc/spfc/ | the station's public key |\n\
         | station.key | the station's computer only | the station's secret key |\n\
         | station.sh | the station's computer ({}) | `spfc station` with this lab's settings |\n\
         | placement.md, placement.csv, placement.png | the floor | where each robot stands before the first Go |",
        f.station
    );
    for r in &f.robots {
        let _ = writeln!(
            t,
            "| {n}.toml | netbook {} as /etc/spfc/{n}.toml | agent {} (serial {}) |",
            r.address,
            r.id,
            r.serial,
            n = agent_name(r.id)
        );
    }
    let _ = writeln!(
        t,
        "\nBring-up, step by step: docs/guide/lab-bring-up.md in the spfc source tree."
    );
    t
}
