//! `spfc demo` end to end in real time: `spfc lab-emu` plus one `spfc run` process per robot,
//! the path sent by the planner, metrics from the emulator's ground truth. Goals from the
//! formation and demo issues (algorithm.md §8 for the thesis's figures).

mod common;

use common::{assert_failure_goals, f};

fn demo(name: &str, scenario: &str, extra: &[&str]) -> serde_json::Value {
    common::demo(name, scenario, extra).0
}

#[test]
fn triangle_meets_its_goals_after_forming() {
    let m = demo("triangle", "triangle", &[]);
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
        // Agent 1's old authentic message, played back to agents 2 and 3: refused as a replay.
        let rep = c["replay"].as_u64().unwrap();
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
