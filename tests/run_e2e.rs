//! `spfc run` end to end: one agent against `spfc lab-emu` (a Create on a real pty and a NatNet
//! stream on loopback), judged by the emulator's ground truth.

mod common;

use common::*;
use spfc_core::path::{Pose2, dubins};
use spfc_core::spatial::{Tracker, TrackerSettings};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n";

#[test]
fn single_agent_drives_a_two_arc_dubins_path_and_stops_at_its_end() {
    let lab = Lab::start("single", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[controller]\nwheel_speed_max = 0.5\n");
    let mut child = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap(), "--exit-at-end"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(60), "spfc run");
    assert!(st.success(), "{st:?}");
    std::thread::sleep(Duration::from_millis(1000));
    let plan = dubins::shortest(
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(4.0, 3.0, 90f64.to_radians()),
        0.5,
    )
    .unwrap();
    assert!(
        plan.length() >= 5.0
            && plan
                .path
                .segments()
                .iter()
                .filter(|s| s.kappa != 0.0)
                .count()
                == 2
    );
    let truth = lab.truth();
    let moving = truth
        .iter()
        .find(|r| r.v.abs() > 1e-3)
        .expect("robot moved")
        .t;
    let mut tr = Tracker::new(TrackerSettings::default());
    let mut worst: f64 = 0.0;
    let mut last_s = 0.0;
    for r in &truth {
        let sp = tr
            .update(&plan.path, Pose2::new(r.x, r.y, r.theta))
            .unwrap();
        last_s = sp.s;
        if r.t > moving + 2.0 {
            worst = worst.max(sp.ey.abs());
        }
    }
    eprintln!(
        "max |e_y| after the first 2 s (ground truth): {:.2} cm; final s {last_s:.3} of {:.3} m",
        worst * 100.0,
        plan.length()
    );
    assert!(worst <= 0.02, "max |e_y| {worst} m");
    let end = truth.last().unwrap();
    assert!(
        (last_s - plan.length()).abs() < 0.1,
        "stopped at s = {last_s}"
    );
    assert!(
        end.v.abs() < 1e-3 && end.cmd == [0.0, 0.0],
        "stopped: {end:?}"
    );
    assert!(end.mode <= 1, "OI left after exit: mode {}", end.mode);
    // The latency log round-trips through latency-hist: every stage the executive measures.
    let log = latency_hist::log::Log::read(&lab.dir.join("logs1/latency.hlog"))
        .expect("latency log reads");
    let stages = latency_hist::log::merge_stages([&log], Default::default());
    let count = |t: &str| {
        stages
            .iter()
            .find(|(n, _)| n == t)
            .map_or(0, |(_, h)| h.len())
    };
    let steps = spfc_telemetry_rows(&lab);
    for t in [
        "datagram_to_parsed",
        "pose_age",
        "control_step",
        "step_to_serial",
        "e2e",
        "jitter",
    ] {
        assert!(count(t) > 0, "stage {t} missing from the log");
    }
    assert_eq!(
        count("control_step"),
        steps,
        "one control_step sample per telemetry row"
    );
}

fn spfc_telemetry_rows(lab: &Lab) -> u64 {
    telemetry(&lab.dir.join("logs1/telemetry.csv")).len() as u64
}

#[test]
fn stale_pose_stops_the_wheels_within_timeout_plus_one_period() {
    // Body 1 hidden from t = 4 s to 7 s on the emulator's clock.
    let lab = Lab::start("stale", &["0,0,0"], &["--mocap-hide", "1:4:7"]);
    let cfg = lab.agent_file(1, PATH, "");
    let mut child = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(9));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    wait_bounded(&mut child, Duration::from_secs(5), "spfc run");
    let truth = lab.truth();
    let driving = truth
        .iter()
        .filter(|r| r.t > 3.0 && r.t < 4.0)
        .all(|r| r.cmd != [0.0, 0.0]);
    assert!(driving, "was driving before the hide");
    let stopped = truth
        .iter()
        .find(|r| r.t >= 4.0 && r.cmd == [0.0, 0.0])
        .expect("stopped")
        .t;
    // Timeout 0.3 s + one period 0.1 s; plus the mocap latency (5 ms) and serial transit.
    eprintln!("stopped {:.3} s after the pose went stale", stopped - 4.0);
    assert!(
        stopped - 4.0 <= 0.3 + 0.1 + 0.05,
        "stop came {:.3} s after the hide",
        stopped - 4.0
    );
    let resumed = truth
        .iter()
        .any(|r| r.t > 7.5 && r.t < 8.5 && r.cmd != [0.0, 0.0]);
    assert!(resumed, "drives again once poses return");
}

#[test]
fn sigterm_stops_the_robot_leaves_the_oi_and_exits_0_within_1_s() {
    let lab = Lab::start("sigterm", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "");
    let mut child = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let before = lab.truth();
    assert!(
        before.last().unwrap().v > 0.05,
        "was driving: {:?}",
        before.last()
    );
    let t0 = Instant::now();
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let st = wait_bounded(&mut child, Duration::from_secs(3), "spfc run after SIGTERM");
    let took = t0.elapsed();
    assert!(st.success(), "exit status {st:?}");
    assert!(took <= Duration::from_secs(1), "exit took {took:?}");
    // The wheels decelerate at the emulator's 0.5 m/s² with a 50 ms lag: 0.2 m/s needs ~0.45 s.
    std::thread::sleep(Duration::from_millis(1000));
    let end = *lab.truth().last().unwrap();
    assert_eq!(end.cmd, [0.0, 0.0], "Drive Direct 0,0 reached the robot");
    assert!(end.mode <= 1, "robot left Safe/Full: mode {}", end.mode);
    assert!(end.v.abs() < 1e-3, "robot stopped: {end:?}");
}

#[test]
fn check_reports_file_line_key_value_and_allowed() {
    let dir = std::env::temp_dir().join(format!("spfc-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.toml");
    std::fs::write(
        &good,
        format!("[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\n{PATH}"),
    )
    .unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        format!("[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\n[controller]\nperiod = 3\n{PATH}"),
    )
    .unwrap();
    let out = Command::new(SPFC)
        .args(["check", good.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(SPFC)
        .args(["check", good.to_str().unwrap(), bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}:6: controller.period = 3: allowed 0.01 ..= 1",
            bad.display()
        )),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Ctrl-C (SIGINT) ends `spfc run` within 1 s with status 0 in every phase where it waits:
/// for Motive, for the robot, for the planner's path, for its neighbours.
#[test]
fn ctrl_c_exits_0_within_1_s_while_waiting_in_every_phase() {
    let lab = Lab::start("ctrlc", &["0,0,0"], &[]);
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    std::fs::copy(
        config.join("triangle/formation.key"),
        lab.dir.join("formation.key"),
    )
    .unwrap();
    let station = config.join("test-station.pub");
    // Two agents; agent 2 never runs, so agent 1 waits for it (or for the planner's path).
    let (p1, p2) = (free_port(), free_port());
    std::fs::write(
        lab.dir.join("formation.toml"),
        format!(
            "name = \"pair\"\nkey_file = \"formation.key\"\nstation_key = {station:?}\n\
             test_keys = true\n\
             [agents.1]\ndelta_s = 0.0\ney_ref = 0.0\naddress = \"127.0.0.1:{p1}\"\nneighbours = [2]\n\
             [agents.2]\ndelta_s = -0.6\ney_ref = 0.0\naddress = \"127.0.0.1:{p2}\"\nneighbours = [1]\n"
        ),
    )
    .unwrap();
    let member = "[formation]\nfile = \"formation.toml\"\n";
    let silent_motive = format!("[mocap]\nserver = \"127.0.0.1:{}\"\n", free_port());
    let phases: [(&str, String); 4] = [
        (
            "Motive",
            lab.agent_file(1, PATH, "")
                .to_str()
                .map(|f| {
                    // The same agent, pointed at a port where no Motive answers.
                    let t = std::fs::read_to_string(f).unwrap();
                    let t = t.replace(
                        &format!("server = \"127.0.0.1:{}\"", lab.cmd_port),
                        silent_motive.trim_start_matches("[mocap]\n").trim(),
                    );
                    std::fs::write(f, t).unwrap();
                    f.to_string()
                })
                .unwrap(),
        ),
        ("the robot", {
            let f = lab.agent_file(1, PATH, "");
            let t = std::fs::read_to_string(&f).unwrap();
            let port = lab.dir.join("create1").display().to_string();
            std::fs::write(&f, t.replace(&port, &format!("{port}-unplugged"))).unwrap();
            f.display().to_string()
        }),
        (
            "the path",
            lab.agent_file(1, "[path]\nsource = \"planner\"\n", member)
                .display()
                .to_string(),
        ),
        (
            "the neighbours",
            lab.agent_file(1, PATH, member).display().to_string(),
        ),
    ];
    for (phase, cfg) in phases {
        let mut child = Command::new(SPFC)
            .args(["run", "--config", &cfg])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(2500));
        assert!(
            child.try_wait().unwrap().is_none(),
            "{phase}: spfc run was still waiting"
        );
        let t0 = Instant::now();
        unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
        let st = wait_bounded(&mut child, Duration::from_secs(5), "spfc run after SIGINT");
        let took = t0.elapsed();
        assert!(st.success(), "waiting for {phase}: exit status {st:?}");
        assert!(
            took <= Duration::from_secs(1),
            "waiting for {phase}: exit took {took:?}"
        );
    }
    // Nothing ever drove.
    assert!(lab.truth().iter().all(|r| r.v.abs() < 1e-3));
}

/// `spfc run --set`: the override reaches the controller (a wheel speed cap of 0.1 m/s, below
/// the file's 0.5) and the run's summary.json records it as typed.
#[test]
fn a_set_on_the_command_line_is_obeyed_and_recorded_in_the_summary() {
    let lab = Lab::start("set", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[controller]\nwheel_speed_max = 0.5\n");
    let mut child = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap(), "--duration", "4"])
        .args(["--set", "controller.wheel_speed_max=0.1"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(30), "spfc run");
    assert!(st.success(), "{st:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(lab.dir.join("logs1/summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["settings"]["set"],
        serde_json::json!(["controller.wheel_speed_max=0.1"]),
        "{}",
        summary["settings"]
    );
    let fastest = lab
        .truth()
        .iter()
        .map(|r| r.cmd[0].abs().max(r.cmd[1].abs()))
        .fold(0.0, f64::max);
    assert!(
        fastest > 0.02,
        "it drove: wheel commands up to {fastest:.3} m/s"
    );
    assert!(
        fastest <= 0.1 + 1e-3,
        "the --set cap holds: wheel commands up to {fastest:.3} m/s"
    );
}
