//! The crates' layering rules (docs/architecture.md), checked on `cargo metadata`'s resolved
//! graph (normal dependencies, transitively; dev-dependencies do not ship):
//! - spfc-core uses no I/O, thread, plotting, randomness or lab crate, and no spfc crate but
//!   spfc-wire; its sources (outside their test modules) touch no file, socket, thread or clock;
//! - spfc-agent links nothing of the lab (spfc-lab, lab-emu, plotters, rand, the web stack);
//! - spfc-lab does not use spfc-agent.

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
    let mut files = vec![root];
    let mut checked = 0;
    while let Some(p) = files.pop() {
        if p.is_dir() {
            files.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
            continue;
        }
        if p.extension().is_none_or(|e| e != "rs") || p.ends_with("formation/tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        // Test modules come last in every file; only the code above them ships.
        let shipped = text.split("#[cfg(test)]").next().unwrap_or("");
        for (i, line) in shipped.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for b in banned {
                assert!(
                    !code.contains(b),
                    "{}:{}: {b} in the pure core: {line}",
                    p.display(),
                    i + 1
                );
            }
        }
        checked += 1;
    }
    assert!(checked > 25, "only {checked} files checked");
}
