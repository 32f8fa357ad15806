//! `spfc sim` on the four scenarios: each asserts its scenario goals, and a seed gives identical
//! metrics run after run. In-process (the sim is a library call with no I/O), plus one run of
//! the real binary for the CLI, metrics.json and the PNGs.

mod common;

use spfc_lab::metrics::Metrics;
use spfc_lab::scenario::{self, Scenario};
use spfc_lab::sim::{self, SimOptions, thesis};
use std::process::Command;
use std::time::Duration;

fn run(name: &str, seed: u64) -> (Scenario, sim::SimResult) {
    let sc = Scenario::load(&scenario::resolve(name)).expect("scenario loads");
    let r = sim::run(&sc, &SimOptions { seed }).expect("sim runs");
    eprintln!("{}", thesis::table(&r.metrics));
    (sc, r)
}

fn assert_goals(m: &Metrics) {
    let goals = thesis::goals(m).expect("scenario has goals");
    assert!(!goals.is_empty());
    for g in &goals {
        assert!(
            g.met,
            "{}: {} — {} (goal {})",
            m.scenario, g.what, g.ours, g.goal
        );
    }
}

#[test]
fn triangle_meets_its_goals() {
    let (sc, r) = run("triangle", 1);
    let m = &r.metrics;
    assert_eq!((m.agents, m.per_agent.len()), (3, 3));
    assert!(m.worst_formed.ey_max_m <= 0.02, "{m:?}");
    assert!(m.worst_formed.formation_plane_max_m <= 0.02, "{m:?}");
    assert!(m.worst_formed.formation_path_max_m <= 0.02, "{m:?}");
    // Everyone reached the end of the path, and the run ended soon after.
    let finish = m.time_to_finish_s.expect("all finished");
    assert!(finish < sc.duration, "{finish}");
    assert!(r.sim_s < sc.duration);
    assert_goals(m);
}

#[test]
fn six_meets_its_goals() {
    let (_, r) = run("six", 1);
    let m = &r.metrics;
    assert_eq!(m.agents, 6);
    assert!(m.worst_formed.ey_max_m <= 0.01, "{m:?}");
    assert!(m.worst_formed.epsi_max_deg <= 3.0, "{m:?}");
    assert!(m.worst_formed.formation_plane_max_m <= 0.02, "{m:?}");
    assert!(m.worst_formed.formation_path_max_m <= 0.02, "{m:?}");
    assert_goals(m);
}

#[test]
fn twelve_meets_its_goals() {
    // Placed as the thesis's simulation placed them (σ 5 mm, 1°), as twelve.toml once did; every
    // scenario now has the default placement (σ 2 cm, 3°); from there the
    // start-up goal needs the forming phase before the start.
    let mut sc = Scenario::load(&scenario::resolve("twelve")).expect("scenario loads");
    sc.realism.start_error_pos = 0.005;
    sc.realism.start_error_rot = 1.0;
    let r = sim::run(&sc, &SimOptions { seed: 1 }).expect("sim runs");
    eprintln!("{}", thesis::table(&r.metrics));
    let m = &r.metrics;
    assert_eq!(m.agents, 12);
    assert!(m.worst_all.ey_max_m <= 0.02, "{m:?}");
    assert!(m.worst_formed.formation_plane_max_m <= 0.03, "{m:?}");
    assert!(m.worst_formed.formation_path_max_m <= 0.03, "{m:?}");
    assert_eq!(m.saturated_fraction, 0.0, "{m:?}");
    assert!(m.per_agent.iter().all(|a| a.saturated_fraction == 0.0));
    assert_goals(m);
}

#[test]
fn failure_others_wait_and_agent_3_rejoins() {
    let (_, r) = run("failure", 1);
    let m = &r.metrics;
    let f = m.failure.expect("failure metrics");
    assert!(f.hold_max_speed_mps <= 0.05, "{f:?}");
    let rejoin = f.rejoin_s.expect("agent 3 rejoined");
    assert!(rejoin <= 5.0, "{f:?}");
    // The hold really held agent 3: its formation error grew far beyond the goal meanwhile.
    let a3 = m.per_agent.iter().find(|a| a.id == 3).unwrap();
    assert!(a3.formed.formation_path_max_m > 0.3, "{a3:?}");
    assert_goals(m);
}

#[test]
fn a_seed_gives_identical_metrics_and_another_seed_differs() {
    let (_, a) = run("triangle", 7);
    let (_, b) = run("triangle", 7);
    assert_eq!(a.metrics, b.metrics);
    assert_eq!(a.traces.len(), b.traces.len());
    for (x, y) in a.traces.iter().zip(&b.traces) {
        assert_eq!(x.samples, y.samples);
    }
    let (_, c) = run("triangle", 8);
    assert_ne!(a.metrics, c.metrics);
}

#[test]
fn generated_formation_runs_in_rows_of_three() {
    let base = Scenario::load(&scenario::resolve("triangle")).unwrap();
    let sc = sim::generate::scale(&base, 7).unwrap();
    assert_eq!(sc.formation.members().len(), 7);
    assert_eq!(sc.formation.member(7).unwrap().delta_s, -1.2);
    let r = sim::run(&sc, &SimOptions { seed: 1 }).unwrap();
    assert_eq!(r.metrics.agents, 7);
    assert!(r.metrics.time_to_finish_s.is_some(), "{:?}", r.metrics);
    assert!(r.metrics.worst_formed.formation_plane_max_m <= 0.03);
}

#[test]
fn cli_writes_metrics_json_and_plots() {
    let dir = std::env::temp_dir().join(format!("spfc-sim-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(["sim", "--scenario", "six", "--seed", "3", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let status = common::wait_bounded(&mut child, Duration::from_secs(120), "spfc sim");
    let mut out = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert!(status.success(), "{out}");
    assert!(
        out.contains("1.099 cm") && out.contains("× real time"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(v["scenario"], "six");
    assert_eq!(v["agents"], 6);
    assert_eq!(v["formed_after_s"], 5.0);
    for k in [
        "ey_max_m",
        "ey_rms_m",
        "epsi_max_deg",
        "formation_path_max_m",
        "formation_plane_max_m",
    ] {
        assert!(v["worst_formed"][k].is_f64(), "{k}");
        assert!(v["worst_all"][k].is_f64(), "{k}");
        assert!(v["per_agent"][0][k].is_f64(), "{k}");
    }
    assert!(v.get("failure").is_none());
    for png in ["xy.png", "errors.png", "speeds.png", "formation.png"] {
        let bytes = std::fs::read(dir.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{png}");
        assert!(bytes.len() > 10_000, "{png} has content");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_rejects_bad_input_with_exit_2() {
    for args in [
        &["sim", "--scenario", "no-such-scenario"][..],
        &["sim", "--agents", "0"][..],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_spfc"))
            .args(args)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let status = common::wait_bounded(&mut child, Duration::from_secs(30), "spfc sim");
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert_eq!(status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
    }
}

#[test]
fn the_lab_preset_is_reproducible_for_a_seed_and_unkinder_than_the_default() {
    let mut sc = Scenario::load(&scenario::resolve("triangle")).expect("scenario loads");
    let default = sim::run(&sc, &SimOptions { seed: 3 }).expect("sim runs");
    scenario::realism::apply(&mut sc, Some("lab"), &[]).expect("preset applies");
    assert_eq!(
        (sc.realism.net_loss, sc.realism.clock_offset_ms),
        (0.1, 20.0)
    );
    let a = sim::run(&sc, &SimOptions { seed: 3 }).expect("sim runs");
    let b = sim::run(&sc, &SimOptions { seed: 3 }).expect("sim runs");
    assert_eq!(a.metrics, b.metrics, "same seed, same lab, same run");
    let lost = a.messages_lost as f64 / a.messages_sent as f64;
    assert!((0.07..0.13).contains(&lost), "10 % loss: {lost}");
    assert_eq!(default.messages_lost, 0);
    assert_ne!(a.metrics, default.metrics);
}
