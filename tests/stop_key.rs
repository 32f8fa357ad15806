//! A stop key end to end on the emulated lab (`spfc demo`, the triangle in real time): the
//! formation lists a stop key (`spfc keygen --stop-key`); `spfc stop --stop-key` from another
//! process stops every robot within 0.3 s of the call (ground truth), they hold until the
//! station's resume, then drive on and finish. The stop key cannot resume; every agent took its
//! stop once and refused the repeats.

#[path = "../tools/bridge/tests/common/mod.rs"]
mod bridge_common;
mod common;

use common::{SPFC, free_port, read_truth, wait_bounded};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn spfc(args: &[&str]) -> std::process::Output {
    Command::new(SPFC).args(args).output().unwrap()
}

#[test]
fn a_stop_key_stops_every_robot_within_0_3_s_and_only_the_station_resumes() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-stop-key-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.display().to_string();
    let made = spfc(&["keygen", "--formation", &d, "--stop-key", "button"]);
    assert!(made.status.success(), "{made:?}");
    // The triangle, its test keys by absolute path, and the stop key beside it.
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let formation = bridge_common::triangle_formation(&dir, free_port());
    let text = std::fs::read_to_string(&formation).unwrap();
    std::fs::write(
        &formation,
        text.replacen("key_file", "stop_keys = [\"button.pub\"]\nkey_file", 1),
    )
    .unwrap();
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"stop-key\"\nformation = {:?}\nformed_after = 5.0\nduration = 60.0\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [5.0, 1.0, 0.0]\nradius = 1.0\n\
             [controller]\nwheel_speed_max = 0.5\n",
            formation.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let mut demo = Command::new(SPFC)
        .args(["demo", "--quiet", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
        .spawn()
        .unwrap();

    // The demo's copy of the formation (its agents on free ports, the stop key kept).
    let run_formation = out.join("formation.toml");
    // Driving: robot 1 faster than 0.1 m/s for a second of truth.
    let t0 = Instant::now();
    let emu0 = loop {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the demo never drove"
        );
        std::thread::sleep(Duration::from_millis(200));
        let log = std::fs::read_to_string(out.join("lab-emu.log")).unwrap_or_default();
        let Some(emu0) = log
            .lines()
            .find_map(|l| l.strip_prefix(lab_emu::CLOCK_LINE))
            .and_then(|v| v.trim().parse::<u64>().ok())
        else {
            continue;
        };
        let truth = read_truth(&out.join("truth.csv"));
        let fast = truth
            .iter()
            .rev()
            .filter(|r| r.robot == 1)
            .take(50)
            .filter(|r| r.v.abs() > 0.1)
            .count();
        if fast >= 50 {
            break emu0 as f64 / 1e9;
        }
    };
    let text = std::fs::read_to_string(&run_formation).unwrap();
    assert!(text.contains("stop_keys = [\"stop-key-1.pub\"]"), "{text}");
    let f = run_formation.display().to_string();
    let asked = unix_s() - emu0;
    let stop = spfc(&[
        "stop",
        "--formation",
        &f,
        "--stop-key",
        &format!("{d}/button.key"),
    ]);
    assert!(stop.status.success(), "{stop:?}");
    assert!(String::from_utf8_lossy(&stop.stderr).contains("signed with the stop key"));
    // The stop key cannot resume, and a key the formation does not list cannot stop.
    let r = spfc(&[
        "resume",
        "--formation",
        &f,
        "--stop-key",
        &format!("{d}/button.key"),
    ]);
    assert_eq!(r.status.code(), Some(2), "{r:?}");
    assert!(String::from_utf8_lossy(&r.stderr).contains("can only stop"));
    let wrong = cfg.join("test-station.key").display().to_string();
    let r = spfc(&["stop", "--formation", &f, "--stop-key", &wrong]);
    assert_eq!(r.status.code(), Some(2), "{r:?}");
    assert!(String::from_utf8_lossy(&r.stderr).contains("is not a stop key"));
    std::thread::sleep(Duration::from_secs(3));
    let resumed = unix_s() - emu0;
    // The station's key, copied so its number file stays in this test's folder.
    std::fs::copy(cfg.join("test-station.key"), dir.join("station.key")).unwrap();
    let r = spfc(&[
        "resume",
        "--formation",
        &f,
        "--station-key",
        &format!("{d}/station.key"),
    ]);
    assert!(r.status.success(), "{r:?}");

    let st = wait_bounded(&mut demo, Duration::from_secs(120), "spfc demo");
    let stderr = std::fs::read_to_string(dir.join("demo.stderr")).unwrap_or_default();
    assert!(st.success(), "demo {st:?}: {stderr}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "all finished: {m}"
    );
    let truth = read_truth(&out.join("truth.csv"));
    for robot in 1..=3 {
        let held = common::assert_held(&truth, robot, asked, resumed);
        eprintln!("robot {robot}: wheels at 0 {held:.3} s after `spfc stop --stop-key` started");
        let rows: Vec<_> = truth.iter().filter(|t| t.robot == robot).collect();
        let after = rows
            .iter()
            .filter(|t| t.t >= resumed + 1.0 && t.t < resumed + 3.0 && t.v.abs() > 0.05)
            .count();
        assert!(after > 0, "robot {robot} did not drive on after the resume");
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("agent{robot}/summary.json"))).unwrap(),
        )
        .unwrap();
        let w = &s["wire"];
        assert_eq!(w["stop_key_stops"], 1, "agent {robot}: {w}");
        assert!(
            w["stop_key_refused"].as_u64().unwrap() >= 10,
            "the repeats: {w}"
        );
        assert_eq!(w["commands"], 1, "the station's resume only: {w}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
