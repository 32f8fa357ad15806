//! `spfc metrics` on the agents' logs of a `spfc demo` run agrees with the demo's own metrics
//! from the emulator's ground truth: path error and formation error within 2 mm (the mocap
//! noise is σ 0.5 mm, and the agents' poses are 10 Hz samples of what the truth has at 200 Hz).

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn metrics_from_the_agents_logs_match_the_truth_metrics() {
    let _one = common::one_demo_at_a_time();
    let dir = std::env::temp_dir().join(format!("spfc-metrics-logs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let demo = dir.join("demo");
    // A shorter path than the triangle's (4.3 m instead of 7.6 m) keeps the run near 30 s.
    let mut child = Command::new(common::SPFC)
        .args([
            "demo",
            "--quiet",
            "--set",
            "scenario.path.to=[4.0, 1.5, 0.0]",
            "--out",
        ])
        .arg(&demo)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = common::wait_bounded(&mut child, Duration::from_secs(55), "spfc demo");
    assert!(st.success(), "demo: {st:?}");
    let out = dir.join("from-logs");
    let o = Command::new(common::SPFC)
        .args([
            "metrics",
            "--set",
            "scenario.path.to=[4.0, 1.5, 0.0]",
            "--out",
        ])
        .arg(&out)
        .arg(&demo)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap()
    };
    let truth = read(&demo.join("metrics.json"));
    let logs = read(&out.join("metrics.json"));
    assert_eq!(logs["source"]["runs"], 1, "one plan, one run");
    assert_eq!(logs["agents"], 3);
    for part in ["worst_formed", "worst_all"] {
        for k in [
            "ey_max_m",
            "ey_rms_m",
            "formation_path_max_m",
            "formation_plane_max_m",
        ] {
            let (a, b) = (common::f(&truth[part], k), common::f(&logs[part], k));
            assert!(
                (a - b).abs() <= 0.002,
                "{part}.{k}: truth {a:.5} m, logs {b:.5} m"
            );
        }
    }
    // The start is found from the logs to within a control period: the finish time agrees.
    let (a, b) = (
        common::f(&truth, "time_to_finish_s"),
        common::f(&logs, "time_to_finish_s"),
    );
    assert!((a - b).abs() <= 0.2, "time to finish: truth {a}, logs {b}");
    let _ = std::fs::remove_dir_all(&dir);
}
