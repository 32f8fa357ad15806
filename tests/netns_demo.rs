//! `spfc demo --netns`: every process on a host of its own (network namespaces joined by a
//! bridge), robots behind links that delay and drop frames like the thesis's Wi-Fi. Goals
//! from the reliability issue: the triangle meets its goals under 4 ms ± 2 ms / 2 % loss,
//! the failure scenario still waits and rejoins, 20 % loss still finishes safely; nothing is
//! left behind. Needs root; without it each test says so and passes (`.ci/run` checks root).

mod common;

use common::{SPFC, assert_failure_goals, demo, f, wait_bounded};
use std::process::{Command, Stdio};
use std::time::Duration;

fn root() -> bool {
    // SAFETY: geteuid(2) cannot fail.
    let r = unsafe { libc::geteuid() } == 0;
    if !r {
        eprintln!("SKIPPED: --netns needs root");
    }
    r
}

/// Namespaces a lab of process `pid` made (named `spfc<pid>x<k>-…`).
fn namespaces_of(pid: u32) -> Vec<String> {
    lab_emu::net::ns::list()
        .into_iter()
        .filter(|n| lab_emu::net::ns::owner_pid(n) == Some(pid))
        .collect()
}

/// Every robot's link carried traffic and lost about `loss` of its outgoing frames.
fn links_lost_about(m: &serde_json::Value, loss: f64) {
    let links = m["network"]["links"]
        .as_array()
        .expect("network in metrics");
    assert_eq!(links.len(), 3);
    let (mut frames, mut lost) = (0.0, 0.0);
    for l in links {
        frames += f(&l["egress"], "frames");
        lost += f(&l["egress"], "lost");
        assert!(f(&l["ingress"], "frames") > 1000.0, "mocap reached {l}");
    }
    let p = lost / frames;
    assert!(
        p > loss * 0.5 && p < loss * 1.6,
        "lost {p} of outgoing frames, configured {loss}"
    );
}

#[test]
fn triangle_on_wifi_links_meets_its_goals_after_forming() {
    if !root() {
        return;
    }
    let (m, pid) = demo("netns-triangle", "triangle", &["--netns"]);
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
    links_lost_about(&m, 0.02);
    let w = &m["worst_formed"];
    assert!(f(w, "ey_max_m") <= 0.02, "path error {w}");
    assert!(f(w, "formation_path_max_m") <= 0.02, "formation error {w}");
    assert!(f(w, "formation_plane_max_m") <= 0.02, "formation error {w}");
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "all at the end: {m}"
    );
    for a in m["consensus"].as_array().unwrap() {
        assert!(f(&a["consensus"], "accepted") > 100.0, "{a}");
        assert_eq!(a["faulted"], false, "{a}");
    }
}

#[test]
fn failure_on_wifi_links_others_wait_and_agent_3_rejoins() {
    if !root() {
        return;
    }
    let (m, pid) = demo("netns-failure", "failure", &["--netns"]);
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
    assert_failure_goals(&m);
}

#[test]
fn twenty_percent_loss_still_finishes_safely_and_reports_the_formation_error() {
    if !root() {
        return;
    }
    let (m, pid) = demo(
        "netns-lossy",
        "triangle",
        &["--netns", "--netem", "4,2,20", "--netem-in", "0,0,20"],
    );
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
    links_lost_about(&m, 0.20);
    // Safely: every robot reached the end of the path and stopped there, none faulted.
    assert!(
        m["time_to_finish_s"].as_f64().is_some(),
        "all at the end: {m}"
    );
    for a in m["consensus"].as_array().unwrap() {
        assert_eq!(a["faulted"], false, "{a}");
    }
    let w = &m["worst_formed"];
    let err = f(w, "formation_plane_max_m");
    eprintln!(
        "20 % loss: formation error after forming {:.2} cm",
        err * 100.0
    );
    assert!(err.is_finite() && err < 0.10, "formation error {w}");
}

#[test]
fn a_demo_stopped_half_way_removes_its_namespaces() {
    if !root() {
        return;
    }
    let out = std::env::temp_dir().join(format!("spfc-netns-stop-{}", std::process::id()));
    let mut child = Command::new(SPFC)
        .args(["demo", "--quiet", "--netns", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let t0 = std::time::Instant::now();
    while namespaces_of(pid).len() < 5 && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        namespaces_of(pid).len(),
        5,
        "bridge, emulator, three robots"
    );
    std::thread::sleep(Duration::from_secs(3));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let st = wait_bounded(&mut child, Duration::from_secs(30), "spfc demo");
    assert!(st.code().is_some(), "exited by itself: {st:?}");
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn without_root_netns_says_so() {
    // setpriv (util-linux) drops to nobody; the binary must be reachable for that user.
    let probe = Command::new("setpriv")
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            SPFC,
            "--help",
        ])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!("SKIPPED: cannot run {SPFC} as nobody");
        return;
    }
    let o = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups", SPFC])
        .args(["demo", "--netns", "--out", "/tmp/spfc-netns-nobody"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("need root"), "{err}");
}
