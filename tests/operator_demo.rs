//! The operator's signed commands end to end on the emulated lab (`spfc demo`, the triangle in real time): the
//! operator's signed stop-all stops every robot within 0.3 s of the command, by the emulator's
//! ground truth; they hold until the signed resume, then drive on and finish the path; and
//! operator commands and plans forged with the group key, sent to every agent at 200 Hz for
//! the whole run, are all refused and counted, and stop nobody. A whole run's datagrams,
//! recorded and played back to the parked formation, before and after an agent restart, move
//! nothing and are every one counted; the agents acknowledged the stop in their state messages.

mod common;

use common::{SPFC, read_truth, wait_bounded};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Run the short triangle (`faults`: TOML `[[fault]]` tables) with `extra` demo flags; the
/// demo must exit 0. Returns the output folder (under `dir`) and metrics.json.
fn demo(dir: &Path, faults: &str, extra: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    demo_of("triangle", "[5.0, 1.0, 0.0]", dir, faults, extra)
}

/// The same with formation `config/NAME/` on a Dubins path to `to` (from the origin, R = 1 m).
fn demo_of(
    name: &str,
    to: &str,
    dir: &Path,
    faults: &str,
    extra: &[&str],
) -> (std::path::PathBuf, serde_json::Value) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let formation = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name)
        .join("formation.toml");
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"security\"\nformation = {:?}\nformed_after = 5.0\nduration = 60.0\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = {to}\nradius = 1.0\n\
             [controller]\nwheel_speed_max = 0.5\n{faults}",
            formation.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let mut child = Command::new(SPFC)
        .args(["demo", "--quiet"])
        .args(extra)
        .arg("--scenario")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(130), "spfc demo");
    let stderr = std::fs::read_to_string(dir.join("demo.stderr")).unwrap_or_default();
    assert!(st.success(), "demo {st:?}: {stderr}");
    let m =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    (out, m)
}

fn summary(out: &Path, dir: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join(dir).join("summary.json")).unwrap())
        .unwrap()
}

/// Datagrams an agent refused as replayed, stale or repeated, state and operator alike.
fn refused_as_old(s: &serde_json::Value) -> u64 {
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let (c, w) = (&s["consensus"], &s["wire"]);
    n(&c["replay"])
        + n(&c["stale"])
        + n(&w["op_replay"])
        + n(&w["op_duplicate"])
        + n(&w["op_stale"])
}

/// From the emulator's truth: every robot drove before the stop-all, its wheel commands were
/// 0 within 0.3 s of the command's first copy and stayed 0 until the resume, and it drove again
/// after it.
fn assert_stopped_and_resumed(out: &Path, m: &serde_json::Value, robots: usize) {
    let ops = m["operator"]
        .as_array()
        .expect("operator commands in metrics.json");
    let t_stop = ops[0]["sent_emu_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{m}"));
    let t_resume = ops[1]["sent_emu_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{m}"));
    let start = m["start_emu_s"].as_f64().unwrap();
    let truth = read_truth(&out.join("truth.csv"));
    for robot in 1..=robots {
        let rows: Vec<_> = truth.iter().filter(|t| t.robot == robot).collect();
        // Driving before the stop, forgeries notwithstanding.
        let before: Vec<_> = rows
            .iter()
            .filter(|t| t.t >= start + 3.0 && t.t < t_stop)
            .collect();
        let v = before.iter().map(|t| t.v.abs()).sum::<f64>() / before.len().max(1) as f64;
        assert!(
            v > 0.05,
            "robot {robot} was not driving before the stop: {v:.3} m/s"
        );
        let held = common::assert_held(&truth, robot, t_stop, t_resume);
        // Driving again after the resume.
        let after: Vec<_> = rows
            .iter()
            .filter(|t| t.t >= t_resume + 1.0 && t.t < t_resume + 3.0)
            .collect();
        let v = after.iter().map(|t| t.v.abs()).sum::<f64>() / after.len().max(1) as f64;
        assert!(v > 0.05, "robot {robot} did not resume: {v:.3} m/s");
        eprintln!("robot {robot}: wheels at 0 {held:.3} s after the stop-all");
    }
}

#[test]
fn a_recorded_run_played_back_to_the_parked_formation_moves_nothing_and_is_all_counted() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-replay-{}", std::process::id()));
    // The recorded run includes the operator's stop-all and resume.
    let (out, m) = demo(
        &dir,
        "[[fault]]\nagent = 1\nkind = \"stop_all\"\nfrom = 7.0\nto = 10.0\n",
        &["--record-replay"],
    );
    let rr = &m["replay_recording"];
    let recorded: Vec<u64> = rr["recorded"]
        .as_array()
        .unwrap_or_else(|| panic!("{m}"))
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let first = rr["played_emu_s"][0].as_f64().unwrap();
    let end = rr["ended_emu_s"].as_f64().unwrap();
    assert_eq!(rr["restarted"], 2);
    // Plans (5 copies each), neighbours' state messages for the whole run.
    assert!(recorded.iter().all(|&r| r > 300), "{recorded:?}");
    let truth = read_truth(&out.join("truth.csv"));
    for robot in 1..=3usize {
        let rows: Vec<_> = truth
            .iter()
            .filter(|t| t.robot == robot && t.t >= first && t.t <= end)
            .collect();
        assert!(rows.len() > 100, "robot {robot}: {} truth rows", rows.len());
        assert!(
            rows.iter().all(|t| t.cmd == [0.0, 0.0]),
            "robot {robot} was commanded to move by a replay"
        );
        let moved = rows
            .iter()
            .map(|t| (t.x - rows[0].x).hypot(t.y - rows[0].y))
            .fold(0.0, f64::max);
        assert!(moved < 0.005, "robot {robot} moved {moved:.4} m");
        eprintln!(
            "robot {robot}: moved {:.2} mm while the recording played",
            moved * 1e3
        );
    }
    let col = |k: &str| -> Vec<u64> {
        rr[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect()
    };
    let (ops, distinct) = (col("recorded_operator"), col("distinct_operator"));
    // One plan, one stop-all, one resume, each repeated by the station.
    assert!(distinct.iter().all(|&d| d == 3), "{rr}");
    // Every agent acknowledged the stop-all in its state messages while it held.
    for id in ["1", "2", "3"] {
        let acks = rr["operator_stop_acks"][id].as_u64().unwrap_or(0);
        assert!(
            acks >= 20,
            "agent {id}: {acks} state messages with OPERATOR_STOP: {rr}"
        );
    }
    for (id, rounds) in [(1u32, 2), (2, 1), (3, 2)] {
        let i = id as usize - 1;
        // The station's repeats were already duplicates in the live run.
        let live = ops[i] - distinct[i];
        let s = summary(&out, &format!("agent{id}"));
        eprintln!(
            "agent {id}: recorded {} played back {rounds}x, refused as old {} (consensus {}, wire {})",
            recorded[i],
            refused_as_old(&s),
            s["consensus"],
            s["wire"]
        );
        assert_eq!(
            refused_as_old(&s),
            rounds * recorded[i] + live,
            "agent {id}: every played-back datagram counted: {s}"
        );
    }
    // Agent 2 after its restart: played back once more, all refused, no plan taken (its state
    // folder holds the plan's number; the recorded neighbours' messages are stale).
    let s = summary(&out, "agent2-restart");
    eprintln!(
        "agent 2 after restart: refused as old {} (consensus {}, wire {})",
        refused_as_old(&s),
        s["consensus"],
        s["wire"]
    );
    assert_eq!(refused_as_old(&s), recorded[1], "{s}");
    assert_eq!(s["wire"]["paths"], 0, "{s}");
    assert!(s["wire"]["op_duplicate"].as_u64().unwrap() >= 5, "{s}");
    assert_eq!(s["wire"]["commands"], 0, "{s}");
    assert!(s["consensus"]["stale"].as_u64().unwrap() > 100, "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stop_all_stops_every_robot_within_0_3_s_resume_finishes_and_group_key_forgeries_fail() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-operator-{}", std::process::id()));
    let (out, m) = demo(
        &dir,
        "[[fault]]\nagent = 1\nkind = \"stop_all\"\nfrom = 7.0\nto = 10.0\n",
        &["--forge-operator", "200"],
    );
    assert_stopped_and_resumed(&out, &m, 3);
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "all finished: {m}"
    );
    let forged = m["forged_operator_messages"].as_u64().unwrap();
    assert!(forged > 5_000, "the forger ran: {forged}");
    for id in 1..=3 {
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("agent{id}/summary.json"))).unwrap(),
        )
        .unwrap();
        let w = &s["wire"];
        // Exactly the stop and the resume were taken; the station's repeats counted apart.
        assert_eq!(w["commands"], 2, "agent {id}: {w}");
        assert_eq!(w["paths"], 1, "agent {id}: {w}");
        assert!(w["op_duplicate"].as_u64().unwrap() >= 10, "agent {id}: {w}");
        // Every forgery reaches every agent on loopback and is refused by its signature.
        let bad = w["bad_signature"].as_u64().unwrap();
        assert!(
            bad as f64 >= 0.99 * forged as f64 && bad <= forged,
            "agent {id}: {bad} of {forged} forgeries counted: {w}"
        );
        let log = std::fs::read_to_string(out.join(format!("agent{id}.log"))).unwrap();
        assert!(log.contains("operator stop-all: holding"), "{log}");
        assert!(log.contains("operator resume"), "{log}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stop_all_stops_all_twelve_robots_within_0_3_s_and_resume_finishes() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-operator12-{}", std::process::id()));
    // A straight 4 m: the twelve lanes are feasible on it and the run stays short.
    let (out, m) = demo_of(
        "twelve",
        "[4.0, 0.0, 0.0]",
        &dir,
        "[[fault]]\nagent = 1\nkind = \"stop_all\"\nfrom = 5.0\nto = 8.0\n",
        &[],
    );
    assert_stopped_and_resumed(&out, &m, 12);
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "all finished: {m}"
    );
    for id in 1..=12 {
        let s = summary(&out, &format!("agent{id}"));
        assert_eq!(s["wire"]["commands"], 2, "agent {id}: {}", s["wire"]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
