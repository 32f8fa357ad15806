//! `spfc demo` end to end in real time: `spfc lab-emu` plus one `spfc run` process per robot,
//! the path sent by the planner, metrics from the emulator's ground truth. Goals from the
//! formation and demo issues (docs/concepts/method.md §8 for the thesis's figures).

mod common;

use common::{assert_failure_goals, f};

fn demo(name: &str, scenario: &str, extra: &[&str]) -> serde_json::Value {
    common::demo(name, scenario, extra).0
}

/// The README's own command (no arguments, from the repository root, default output folder):
/// a whole run that meets the triangle's goals, reported as complete with a table of real
/// numbers.
#[test]
fn readme_demo_drives_the_triangle_within_its_goals() {
    let (m, table) = common::readme_demo();
    assert_eq!(m["complete"], true, "{m}");
    assert!(table.contains("triangle"), "{table}");
    let w = &m["worst_formed"];
    assert!(f(w, "ey_max_m") <= 0.02, "path error {w}");
    assert!(
        f(w, "formation_path_max_m") <= 0.02,
        "formation error along the path {w}"
    );
    assert!(
        f(w, "formation_plane_max_m") <= 0.02,
        "formation error in the plane {w}"
    );
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "every agent reached the end: {m}"
    );
    for a in m["consensus"].as_array().unwrap() {
        assert!(
            a["consensus"]["accepted"].as_u64().unwrap() > 100,
            "consensus ran: {a}"
        );
        assert_eq!(a["faulted"], false, "{a}");
    }
}

#[test]
fn failure_others_wait_and_agent_3_rejoins_quickly() {
    let m = demo("failure", "failure", &[]);
    assert_failure_goals(&m);
}

#[test]
fn forged_and_replayed_messages_at_1_khz_change_nothing_and_are_all_counted() {
    let m = demo(
        "spoof",
        "triangle",
        &["--spoof", "1000", "--replay", "1000"],
    );
    let w = &m["worst_formed"];
    assert!(
        f(w, "ey_max_m") <= 0.02 && f(w, "formation_plane_max_m") <= 0.02,
        "{w}"
    );
    let spoofed = m["spoofed_messages"].as_u64().unwrap();
    let replayed = m["replayed_messages"].as_u64().unwrap();
    assert!(spoofed > 20_000, "the forger ran: {spoofed}");
    assert!(replayed > 20_000, "the replayer ran: {replayed}");
    for a in m["consensus"].as_array().unwrap() {
        let c = &a["consensus"];
        let bad = c["bad_mac"].as_u64().unwrap();
        // Every forged datagram reaches every agent on loopback; each is counted, none accepted
        // as a neighbour's state (the forger claims agent 1's id).
        assert!(
            bad as f64 >= 0.99 * spoofed as f64,
            "agent {}: {bad} of {spoofed} counted",
            a["id"]
        );
        // Agent 1's old authentic message, played back to agents 2 and 3: refused as stale
        // (sent before the start, outside the replay window) or as a replay.
        let rep = c["replay"].as_u64().unwrap() + c["stale"].as_u64().unwrap();
        if a["id"] == 1 {
            assert_eq!(rep, 0, "{a}");
        } else {
            assert!(
                rep as f64 >= 0.99 * replayed as f64,
                "agent {}: {rep} of {replayed} replays counted",
                a["id"]
            );
        }
        assert!(c["accepted"].as_u64().unwrap() > 100, "{a}");
    }
}

/// An agent process that dies during the run (here SIGKILLed from outside, as the OOM killer
/// would) is named with its log, the others are stopped, and the demo exits 1 with
/// metrics.json saying the run is incomplete.
#[test]
fn an_agent_that_dies_is_named_and_the_demo_fails() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-demo-{}-dies", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("out");
    let mut child = std::process::Command::new(common::SPFC)
        .args(["demo", "--quiet", "--scenario", "triangle", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
        .spawn()
        .unwrap();
    let agent2 = out.join("agent2.toml").display().to_string();
    let t0 = std::time::Instant::now();
    let pid = loop {
        if let Some(p) = common::pid_with_args(&["run", &agent2]) {
            break p;
        }
        assert!(t0.elapsed().as_secs() < 20, "agent 2 never started");
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    std::thread::sleep(std::time::Duration::from_secs(3));
    // SAFETY: kill(2) on a pid this test found running its own demo's agent.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let st = common::wait_bounded(&mut child, std::time::Duration::from_secs(60), "spfc demo");
    let stderr = std::fs::read_to_string(dir.join("stderr")).unwrap();
    assert_eq!(st.code(), Some(1), "{stderr}");
    assert!(stderr.contains("agent 2 exited"), "{stderr}");
    assert!(stderr.contains("SIGKILL"), "{stderr}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["complete"], false, "{m}");
    assert!(
        m["incomplete"].to_string().contains("agent 2 exited"),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
