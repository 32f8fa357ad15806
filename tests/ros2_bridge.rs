//! `spfc demo --bridge` seen from a ROS 2 lab with no ROS installed: independent clients from
//! PyPI (eclipse-zenoh as the router and a raw liveliness subscriber; ROBOTIS's zenoh-ros2-sdk,
//! which decodes with rosbags) and npm (@foxglove/ws-protocol), on loopback.
//! - While the demo drives, the SDK's subscribers decode every topic: each `/robotN/pose`
//!   within 1 cm of the emulator's ground truth at the pose's stamp, `/robotN/odom` and `/tf`
//!   with the same poses and frames, `/formation/status` with every agent, `/formation/path`
//!   once a plan is set. The latency from the mocap frame's arrival to the ROS sample is
//!   printed (p50, p99); Foxglove's client decodes `/tf` and the poses on the same poses.
//! - Bad goals (truncated CDR, NaN, frame `odom`, no attachment) are refused, counted, and
//!   nothing moves; the SDK's `/goal_pose` drives the formation there (front agent ≤ 5 cm);
//!   its Trigger client stops it (every wheel command 0 within 0.3 s) and resumes it.
//! - Ctrl-C: the node's liveliness tokens are withdrawn.
//!
//! Without the venv (scripts/py-venv.sh) or npm's packages (target/js): SKIPPED, except under CI.

#[path = "../tools/bridge/tests/common/mod.rs"]
mod bridge_common;
mod common;
#[path = "common/station.rs"]
mod station;

use bridge_common::{Py, expected_tokens, free_port, token_events, wait_for};
use common::{SPFC, read_truth};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// spfc-bridge beside spfc (cargo test --workspace builds it; a single test builds it here).
fn bridge_built() {
    let exe = Path::new(SPFC).with_file_name("spfc-bridge");
    if exe.exists() {
        return;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let st = Command::new(cargo)
        .args(["build", "-q", "-p", "spfc-bridge"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(st.success() && exe.exists(), "cargo build -p spfc-bridge");
}

fn node_modules() -> Option<PathBuf> {
    let m = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/js/node_modules");
    if m.join("@foxglove/ws-protocol").exists() && m.join("ws").exists() {
        return Some(m);
    }
    let why = format!(
        "no @foxglove/ws-protocol and ws in {} (.ci/run installs them)",
        m.display()
    );
    assert!(std::env::var_os("CI").is_none(), "{why}");
    eprintln!("SKIPPED: {why}");
    None
}

fn listen(py: &Py, port: &str, secs: f64, out: &Path) -> Value {
    py.run(
        &[
            "listen",
            port,
            &secs.to_string(),
            "1,2,3",
            out.to_str().unwrap(),
        ],
        Duration::from_secs_f64(secs + 60.0),
    );
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

/// The last `/formation/status` heard in `secs`: agent statuses (message per robot) and the
/// bridge's counters.
fn status(py: &Py, port: &str, dir: &Path) -> (Vec<String>, Value) {
    let l = listen(py, port, 1.2, &dir.join("status.json"));
    let last = l["/formation/status"]
        .as_array()
        .and_then(|a| a.last())
        .cloned()
        .unwrap_or_else(|| panic!("no /formation/status: {l}"));
    let st = last["status"].as_array().unwrap();
    let words = st[..3]
        .iter()
        .map(|s| s["message"].as_str().unwrap().to_string())
        .collect();
    (words, st[3]["values"].clone())
}

/// The truth of robot `id` at emulator time `t` (s), linearly between its rows.
fn truth_at(truth: &[lab_emu::truth::Row], id: usize, t: f64) -> Option<[f64; 3]> {
    let rows: Vec<&lab_emu::truth::Row> = truth.iter().filter(|r| r.robot == id).collect();
    let i = rows.partition_point(|r| r.t < t);
    let (a, b) = (rows.get(i.checked_sub(1)?)?, rows.get(i)?);
    let k = (t - a.t) / (b.t - a.t);
    Some([a.x + k * (b.x - a.x), a.y + k * (b.y - a.y), a.v])
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Wait for every agent to report `word` on /formation/status.
fn wait_status(py: &Py, port: &str, dir: &Path, word: &str, limit: Duration) {
    let t0 = std::time::Instant::now();
    loop {
        let (w, _) = status(py, port, dir);
        if w.iter().all(|s| s == word) {
            return;
        }
        assert!(
            t0.elapsed() < limit,
            "not all {word} within {limit:?}: {w:?}"
        );
    }
}

#[test]
fn a_ros2_lab_sees_drives_stops_and_resumes_the_formation() {
    let Some(py) = bridge_common::python() else {
        return;
    };
    let Some(modules) = node_modules() else {
        return;
    };
    bridge_built();
    let _one = common::one_demo_at_a_time();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/ros2-bridge");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let port = free_port();
    let p = port.to_string();
    let (_router, _r_in, _) = py.serve(&["router", &p]);
    let tokens_file = dir.join("tokens.jsonl");
    let (_w, _w_in, _) = py.serve(&["tokens", &p, tokens_file.to_str().unwrap()]);

    let formation = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/triangle/formation.toml");
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"ros2\"\nformation = {:?}\nformed_after = 3.0\nduration = 30.0\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [2.5, 0.0, 0.0]\nradius = 1.0\n\
             [controller]\nwheel_speed_max = 0.5\n",
            formation.display().to_string()
        ),
    )
    .unwrap();
    let fox = format!("127.0.0.1:{}", free_port());
    let out = dir.join("out");
    let mut demo = bridge_common::Reaped(
        Command::new(SPFC)
            .args(["demo", "--quiet", "--hold", "--bridge"])
            .arg(format!("tcp/127.0.0.1:{port}"))
            .args(["--foxglove", &fox, "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .stdout(std::fs::File::create(dir.join("demo.stdout")).unwrap())
            .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for(Duration::from_secs(40), "out/bridge.json", || {
        out.join("bridge.json").exists()
    });
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bridge.json")).unwrap()).unwrap();
    let zid = info["zid"].as_str().unwrap().to_string();
    let emu_log = std::fs::read_to_string(out.join("lab-emu.log")).unwrap();
    let emu0 = emu_log
        .lines()
        .find_map(|l| l.strip_prefix(lab_emu::CLOCK_LINE))
        .and_then(|v| v.trim().parse::<u64>().ok())
        .expect("the emulator's clock line") as f64
        / 1e9;

    // 1. While the demo drives: every topic, and Foxglove live beside it.
    let ws = format!("ws://{fox}");
    let fx_file = dir.join("foxglove.json");
    let fx_read = fx_file.clone();
    let node = std::thread::spawn(move || {
        Command::new("node")
            .arg(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("tools/bridge/tests/js/foxglove_client.cjs"),
            )
            .args([&ws, "4"])
            .arg(&fx_file)
            .env("NODE_PATH", modules)
            .output()
            .unwrap()
    });
    std::thread::sleep(Duration::from_secs(3));
    let l = listen(&py, &p, 4.0, &dir.join("driving.json"));
    let fx = node.join().unwrap();
    assert!(
        fx.status.success(),
        "{}",
        String::from_utf8_lossy(&fx.stderr)
    );
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(&fx_read).unwrap()).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let truth = read_truth(&out.join("truth.csv"));
    let (mut worst, mut moving, mut lat) = (0.0f64, 0, Vec::new());
    for id in 1..=3u32 {
        let poses = l[format!("/robot{id}/pose")].as_array().unwrap();
        assert!(poses.len() > 50, "robot {id}: {} poses", poses.len());
        for s in poses {
            assert_eq!(s["frame"], "map");
            let t = s["stamp"].as_f64().unwrap();
            lat.push((s["recv"].as_f64().unwrap() / 1e9 - t) * 1e3);
            let Some(g) = truth_at(&truth, id as usize, t - emu0) else {
                continue;
            };
            let e = (s["x"].as_f64().unwrap() - g[0]).hypot(s["y"].as_f64().unwrap() - g[1]);
            worst = worst.max(e);
            moving += (g[2].abs() > 0.05) as usize;
        }
        let odom = l[format!("/robot{id}/odom")].as_array().unwrap();
        assert!(!odom.is_empty());
        let o = &odom[odom.len() / 2];
        assert_eq!(o["child"], format!("robot{id}/base_link"));
        let same = poses
            .iter()
            .find(|s| s["stamp"] == o["stamp"])
            .expect("odom pose's stamp");
        assert_eq!(
            (&same["x"], &same["y"], &same["q"]),
            (&o["x"], &o["y"], &o["q"])
        );
    }
    eprintln!(
        "ROS poses vs ground truth: worst {:.2} cm over {} samples ({moving} while moving)",
        worst * 100.0,
        lat.len()
    );
    assert!(worst <= 0.01, "worst {worst} m");
    assert!(
        moving > 100,
        "{moving} samples while moving: the demo was not driving"
    );
    let (p50, p99) = (pct(&mut lat, 0.5), pct(&mut lat, 0.99));
    eprintln!(
        "bridge latency, mocap frame at the bridge -> ROS sample at the subscriber: p50 {p50:.2} ms, p99 {p99:.2} ms ({} samples)",
        lat.len()
    );
    let tf = l["/tf"].as_array().unwrap();
    let t = &tf[tf.len() / 2]["transforms"];
    let kids: Vec<&str> = t
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["child"].as_str().unwrap())
        .collect();
    assert_eq!(
        kids,
        ["robot1/base_link", "robot2/base_link", "robot3/base_link"]
    );
    assert!(t.as_array().unwrap().iter().all(|t| t["parent"] == "map"));
    let st = l["/formation/status"].as_array().unwrap();
    assert!(st.len() >= 6, "{} status messages in 4 s", st.len());
    // Some status while driving says every robot runs, with its numbers.
    let running = st.iter().find(|m| {
        m["status"].as_array().unwrap()[..3]
            .iter()
            .all(|s| s["message"] == "running" && s["level"] == 0)
    });
    let running = running.unwrap_or_else(|| panic!("no status with all running: {st:?}"));
    assert!(
        running["status"][0]["values"]["sdot"].is_string(),
        "{running}"
    );
    // The scenario's plan, heard by the bridge as by the station: its path from (0,0) to (2.5,0).
    let path = l["/formation/path"].as_array().unwrap();
    let pts = path.last().expect("a path")["poses"].as_array().unwrap();
    let end = pts.last().unwrap();
    assert!((end[0].as_f64().unwrap() - 2.5).abs() < 0.03, "{end}");
    // Foxglove: the channels of the recordings, decoded, the same poses as the truth.
    assert_eq!(fx["protocol"], "foxglove.websocket.v1");
    let topics: Vec<&str> = fx["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert_eq!(
        topics,
        [
            "/tf",
            "/lab/scene",
            "/agent1/pose",
            "/agent2/pose",
            "/agent3/pose",
            "/agent1/telemetry",
            "/agent1/status",
            "/agent1/consensus",
            "/agent2/telemetry",
            "/agent2/status",
            "/agent2/consensus",
            "/agent3/telemetry",
            "/agent3/status",
            "/agent3/consensus"
        ]
    );
    // The agents' series: what the state messages and reports say, while it drives.
    for id in 1..=3 {
        let tel = fx["messages"][format!("/agent{id}/telemetry")]
            .as_array()
            .unwrap_or_else(|| panic!("no /agent{id}/telemetry"));
        assert!(
            tel.len() >= 20,
            "agent {id}: {} telemetry messages",
            tel.len()
        );
        // The path runs along +x from the origin: an agent's s (its state message) is its x
        // (the mocap pose), up to the message's age at ≤ 0.5 m/s.
        let mut worst = 0.0f64;
        for m in tel {
            let d = &m["data"];
            let (s, x) = (d["s"].as_f64().unwrap(), d["x"].as_f64().unwrap());
            worst = worst.max((s - x).abs());
            assert!(
                d["status"].is_string() && d["e_y"].as_f64().unwrap().abs() < 0.5,
                "{d}"
            );
            assert!(d.get("v").is_none() && d.get("t").is_none(), "guessed: {d}");
        }
        eprintln!(
            "Foxglove /agent{id}/telemetry: {} messages, |s - x| at most {:.1} cm, statuses {:?}",
            tel.len(),
            worst * 100.0,
            tel.iter()
                .filter_map(|m| m["data"]["status"].as_str())
                .collect::<std::collections::BTreeSet<_>>()
        );
        assert!(worst < 0.08, "agent {id}: |s - x| {worst} m");
        let st = fx["messages"][format!("/agent{id}/status")]
            .as_array()
            .unwrap_or_else(|| panic!("no /agent{id}/status"));
        assert_eq!(st[0]["data"]["agent"], id);
        let c = fx["messages"][format!("/agent{id}/consensus")]
            .as_array()
            .unwrap_or_else(|| panic!("no /agent{id}/consensus"));
        assert!(
            c.iter()
                .all(|m| m["data"]["neighbours"].as_u64().is_some_and(|n| n <= 2)
                    && m["data"]["degraded"].is_boolean()),
            "{c:?}"
        );
        assert!(c.iter().any(|m| m["data"]["neighbours"] == 2), "{c:?}");
    }
    let fposes = fx["messages"]["/agent1/pose"]
        .as_array()
        .expect("/agent1/pose messages");
    assert!(fposes.len() > 50, "{}", fposes.len());
    let mut fworst = 0.0f64;
    for m in fposes {
        let d = &m["data"];
        assert_eq!(d["frame_id"], "world");
        let t = d["timestamp"]["sec"].as_f64().unwrap()
            + d["timestamp"]["nsec"].as_f64().unwrap() * 1e-9;
        if let Some(g) = truth_at(&truth, 1, t - emu0) {
            let p = &d["pose"]["position"];
            fworst = fworst
                .max((p["x"].as_f64().unwrap() - g[0]).hypot(p["y"].as_f64().unwrap() - g[1]));
        }
    }
    assert!(fworst <= 0.01, "Foxglove /agent1/pose worst {fworst} m");
    let ftf = fx["messages"]["/tf"].as_array().expect("/tf messages");
    assert!(ftf.iter().any(|m| m["data"]["child_frame_id"] == "agent3"));
    assert!(
        fx["messages"]["/lab/scene"]
            .as_array()
            .is_some_and(|s| !s.is_empty()),
        "no scene"
    );

    // 2. The scenario's path done: bad goals are refused, counted, and nothing moves.
    wait_status(&py, &p, &dir, "parked", Duration::from_secs(60));
    py.run(&["bad", &p], Duration::from_secs(30));
    let bad_at = station::unix_s();
    std::thread::sleep(Duration::from_secs(2));
    let (words, c) = status(&py, &p, &dir);
    eprintln!("after the bad goals: {words:?}, counters {c}");
    assert_eq!(c["refused_cdr"], "2", "{c}");
    assert_eq!(c["refused_value"], "1", "{c}");
    assert_eq!(c["refused_frame"], "1", "{c}");
    assert_eq!(c["refused_attachment"], "1", "{c}");
    assert_eq!(c["goals_taken"], "0", "{c}");
    let truth = read_truth(&out.join("truth.csv"));
    assert!(
        truth
            .iter()
            .filter(|r| r.t + emu0 > bad_at)
            .all(|r| r.cmd == [0.0, 0.0]),
        "a wheel moved after the bad goals"
    );

    // 3. A goal from the SDK's publisher, as RViz's 2D Goal Pose sends it.
    let goal = [3.5, 1.05, 90.0];
    py.run(&["goal", &p, "3.5", "1.05", "90"], Duration::from_secs(30));
    wait_status(&py, &p, &dir, "running", Duration::from_secs(30));
    wait_status(&py, &p, &dir, "parked", Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(500));
    let truth = read_truth(&out.join("truth.csv"));
    let front = truth.iter().rev().find(|t| t.robot == 1).unwrap();
    let miss = (front.x - goal[0]).hypot(front.y - goal[1]);
    eprintln!(
        "/goal_pose {goal:?}: front agent {:.1} cm from it",
        miss * 100.0
    );
    assert!(miss <= 0.05, "{miss} m");
    let l = listen(&py, &p, 1.2, &dir.join("path.json"));
    let pts = l["/formation/path"].as_array().unwrap().last().unwrap()["poses"].clone();
    let end = pts.as_array().unwrap().last().unwrap().clone();
    assert!(
        (end[0].as_f64().unwrap() - 3.5).abs() < 0.03
            && (end[1].as_f64().unwrap() - 1.05).abs() < 0.03,
        "{end}"
    );

    // 4. Stop while it drives to the next goal (3.35 m on: ~17 s of driving, so the stop
    // comes mid-way however slowly the clients start): every wheel command 0 within 0.3 s;
    // resume, and it drives on to the goal.
    py.run(&["goal", &p, "3.5", "4.4", "90"], Duration::from_secs(30));
    wait_status(&py, &p, &dir, "running", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(1));
    let r = py.run(&["call", &p, "/formation/stop"], Duration::from_secs(30));
    assert_eq!(r["success"], true, "{r}");
    let asked = r["t_sent"].as_f64().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let truth = read_truth(&out.join("truth.csv"));
    // The first moment after which no robot is commanded to move.
    let last_moving = truth
        .iter()
        .filter(|r| r.cmd != [0.0, 0.0])
        .map(|r| r.t + emu0)
        .fold(f64::NEG_INFINITY, f64::max);
    let stopped_in = last_moving - asked;
    eprintln!(
        "/formation/stop: wheels 0 {:.0} ms after the call",
        stopped_in * 1e3
    );
    assert!(stopped_in <= 0.3, "{stopped_in} s");
    assert!(
        stopped_in > -0.5,
        "it was not moving when stopped ({stopped_in} s)"
    );
    let r = py.run(&["call", &p, "/formation/resume"], Duration::from_secs(30));
    assert_eq!(r["success"], true, "{r}");
    let resumed = r["t_sent"].as_f64().unwrap();
    wait_status(&py, &p, &dir, "parked", Duration::from_secs(60));
    let truth = read_truth(&out.join("truth.csv"));
    let drove = truth
        .iter()
        .filter(|r| r.t + emu0 > resumed && r.cmd != [0.0, 0.0])
        .count();
    assert!(drove > 100, "{drove} truth rows driving after the resume");
    let front = truth.iter().rev().find(|t| t.robot == 1).unwrap();
    let miss = (front.x - 3.5).hypot(front.y - 4.4);
    eprintln!("resumed: front agent {:.1} cm from the goal", miss * 100.0);
    assert!(miss <= 0.05, "{miss} m");
    let (_, c) = status(&py, &p, &dir);
    assert_eq!(
        (&c["goals_taken"], &c["stops"], &c["resumes"]),
        (&"2".into(), &"1".into(), &"1".into()),
        "{c}"
    );

    // 5. Every token seen, and withdrawn when the demo ends (Ctrl-C).
    let want = expected_tokens(&zid, &[1, 2, 3]);
    let ev = token_events(&tokens_file);
    for t in &want {
        assert!(ev.contains(&("put".into(), t.clone())), "{t} not declared");
    }
    station::signal(demo.0.id() as i32, 2);
    wait_for(
        Duration::from_secs(60),
        "tokens withdrawn after Ctrl-C",
        || {
            let ev = token_events(&tokens_file);
            want.iter()
                .all(|t| ev.contains(&("delete".into(), t.clone())))
        },
    );
    let _ = common::wait_bounded(
        &mut demo.0,
        Duration::from_secs(60),
        "the demo after Ctrl-C",
    );
}
