//! The crates' layering rules (docs/concepts/architecture.md), checked on `cargo metadata`'s resolved
//! graph (normal dependencies, transitively; dev-dependencies do not ship):
//! - spfc-core uses no I/O, thread, plotting, randomness or lab crate, and no spfc crate but
//!   spfc-wire; its sources (outside their test modules) touch no file, socket, thread or clock;
//! - spfc-agent links nothing of the lab (spfc-lab, lab-emu, plotters, rand, the web stack);
//! - spfc-lab does not use spfc-agent;
//! - nothing but spfc-bridge links Zenoh or tokio (the robot's executive never does);
//! - the code that runs on the executive's real-time threads uses no lock, Condvar or
//!   crossbeam channel (a real-time thread must never wait for another to finish).

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// Package name → the names of its normal (non-dev, non-build) dependencies.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        // The host's platform only: the offline registry holds no Windows-only crates.
        .args([
            "metadata",
            "--format-version",
            "1",
            "--offline",
            "--filter-platform",
        ])
        .arg(format!("{}-unknown-linux-gnu", std::env::consts::ARCH))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    let name_of: BTreeMap<&str, &str> = m["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    let mut g = BTreeMap::new();
    for node in m["resolve"]["nodes"].as_array().unwrap() {
        let me = name_of[node["id"].as_str().unwrap()].to_string();
        let deps = node["deps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| {
                d["dep_kinds"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k["kind"].is_null())
            })
            .map(|d| name_of[d["pkg"].as_str().unwrap()].to_string())
            .collect();
        g.insert(me, deps);
    }
    g
}

fn closure(g: &BTreeMap<String, BTreeSet<String>>, root: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![root.to_string()];
    while let Some(p) = todo.pop() {
        for d in g.get(&p).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

fn assert_none_of(g: &BTreeMap<String, BTreeSet<String>>, krate: &str, banned: &[&str]) {
    let deps = closure(g, krate);
    let found: Vec<&&str> = banned.iter().filter(|b| deps.contains(**b)).collect();
    assert!(found.is_empty(), "{krate} links {found:?}");
}

#[test]
fn the_crates_keep_their_layers() {
    let g = graph();
    for c in [
        "spfc-core",
        "spfc-agent",
        "spfc-lab",
        "spfc-config",
        "spfc-logs",
        "spfc-wire",
        "spfc-handoff",
    ] {
        assert!(g.contains_key(c), "{c} is not in the workspace");
    }
    let io_threads = [
        "socket2",
        "serialport",
        "libc",
        "tiny_http",
        "tungstenite",
        "crossbeam-channel",
        "ringbuf",
        "triple_buffer",
        "thread-priority",
        "core_affinity",
        "signal-hook",
        "mcap",
    ];
    let lab = ["spfc-lab", "lab-emu", "plotters", "rand", "rand_distr"];
    let spfc = ["spfc-hal", "spfc-config", "spfc-logs", "spfc-agent"];
    assert_none_of(&g, "spfc-core", &io_threads);
    assert_none_of(&g, "spfc-core", &lab);
    assert_none_of(&g, "spfc-core", &spfc);
    assert_none_of(&g, "spfc-wire", &io_threads);
    assert_none_of(&g, "spfc-agent", &lab);
    assert_none_of(
        &g,
        "spfc-agent",
        &["tiny_http", "tungstenite", "latency-hist"],
    );
    assert_none_of(&g, "spfc-lab", &["spfc-agent"]);
    // The hand-offs stand alone, and no channel crate is under them (triple_buffer takes
    // only crossbeam-utils' CachePadded).
    assert_none_of(
        &g,
        "spfc-handoff",
        &["crossbeam-channel", "spfc-hal", "spfc-core", "spfc-logs"],
    );
    // The robot's executive never links Zenoh or an async runtime: the ROS 2 bridge is a
    // binary of its own on the lab PC (tools/bridge), and nothing else depends on it.
    let zenoh = ["spfc-bridge", "zenoh", "zenoh-ext", "tokio", "async-std"];
    for c in [
        "spfc",
        "spfc-agent",
        "spfc-lab",
        "spfc-hal",
        "spfc-logs",
        "lab-emu",
    ] {
        assert_none_of(&g, c, &zenoh);
    }
    assert!(closure(&g, "spfc-bridge").contains("zenoh"));
    // The rules can fail: the binary on top links everything.
    assert!(closure(&g, "spfc").contains("spfc-agent"));
    assert!(closure(&g, "spfc").contains("spfc-lab"));
}

#[test]
fn the_core_touches_no_file_socket_thread_or_clock() {
    let banned = [
        "std::fs",
        "std::net::UdpSocket",
        "std::net::TcpStream",
        "std::thread",
        "Instant::now",
        "SystemTime",
        "std::env",
        "std::process",
        "println!",
        "eprintln!",
    ];
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/core/src");
    let files = rs_files(&root);
    assert_shipped_code_has_none(&files, &banned, "in the pure core");
    assert!(files.len() > 25, "only {} files checked", files.len());
}

/// The `.rs` files under `dir` (the core's big test file aside).
fn rs_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut todo = vec![dir.to_path_buf()];
    let mut files = Vec::new();
    while let Some(p) = todo.pop() {
        if p.is_dir() {
            todo.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
        } else if p.extension().is_some_and(|e| e == "rs") && !p.ends_with("formation/tests.rs") {
            files.push(p);
        }
    }
    files
}

/// No line of `files` above its test module (test modules come last in every file; only the
/// code above them ships) holds one of `banned` outside a comment.
fn assert_shipped_code_has_none(files: &[std::path::PathBuf], banned: &[&str], what: &str) {
    for p in files {
        let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let shipped = text.split("#[cfg(test)]").next().unwrap_or("");
        for (i, line) in shipped.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for b in banned {
                assert!(
                    !code.contains(b),
                    "{}:{}: {b} {what}: {line}",
                    p.display(),
                    i + 1
                );
            }
        }
    }
}

/// Every file whose code runs on a real-time thread (the serial, mocap, control and consensus
/// threads and all they call), outside its test module: no lock, Condvar, barrier, std mpsc or
/// crossbeam channel. A higher SCHED_FIFO thread waiting on a preempted lower one never runs
/// again on a busy CPU (spfc-handoff's freeze test shows crossbeam's bounded channel does
/// exactly that). The wiring (run.rs), the monitor and loggers (normal threads) may use them.
#[test]
fn the_real_time_code_takes_no_lock_and_no_channel() {
    let banned = [
        "crossbeam",
        "Mutex",
        "RwLock",
        "Condvar",
        "Barrier",
        "mpsc",
        "parking_lot",
    ];
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let agent = [
        "serial",
        "mocap",
        "control",
        "consensus",
        "link",
        "phase",
        "status",
    ]
    .map(|m| here.join(format!("crates/agent/src/{m}.rs")));
    let mut files: Vec<std::path::PathBuf> = agent.into_iter().collect();
    files.push(here.join("crates/logs/src/say.rs"));
    for m in ["event", "latest", "ring", "lib"] {
        files.push(here.join(format!("crates/handoff/src/{m}.rs")));
    }
    for dir in ["hal/src", "crates/core/src", "crates/wire/src"] {
        files.extend(rs_files(&here.join(dir)));
    }
    assert_shipped_code_has_none(&files, &banned, "in code a real-time thread runs");
    assert!(files.len() > 60, "only {} files checked", files.len());
}
