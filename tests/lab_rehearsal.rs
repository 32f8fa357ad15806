//! The lab bring-up rehearsed as the guide writes it: Motive (lab-emu's stream, with the
//! emulated Creates on pseudo-terminals) on a network-namespace host of its own, the station on
//! another, three netbooks on three more, joined by a bridge. The test runs the guide's own
//! blocks (docs/guide/lab-bring-up.md, the ```sh blocks marked `# rehearsal: HOST`) with the
//! placeholders replaced: `spfc lab init` and `spfc check` on the station, `spfc mocap` on each
//! netbook (10 frames), the station's script, three `spfc run` with the generated agent
//! files, Go through the station's API; the formation ends at the goal within 5 cm, and a Stop
//! all sets every robot's wheels to 0 within 0.3 s (the emulator's ground truth). Needs root;
//! without it the test says SKIPPED and passes.

mod common;
#[path = "common/guide.rs"]
mod guide;
#[path = "common/station.rs"]
mod station;

use common::{SPFC, read_truth};
use lab_emu::net::{Impairment, NetLab, Spec, ns};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn root() -> bool {
    // SAFETY: geteuid(2) cannot fail.
    let r = unsafe { libc::geteuid() } == 0;
    if !r {
        eprintln!("SKIPPED: the lab rehearsal needs root (network namespaces)");
    }
    r
}

/// `sh -c SCRIPT` on host `ns`, with `spfc` on the PATH (the binary under test).
fn sh_in(ns: &str, script: &str) -> Command {
    let bin = Path::new(SPFC).parent().unwrap().display().to_string();
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns, "sh", "-c", script]).env(
        "PATH",
        format!("{bin}:{}", std::env::var("PATH").unwrap_or_default()),
    );
    c
}

/// Run a guide block on a host to its end (≤ `limit`).
fn run_block(ns: &str, script: &str, limit: Duration) -> Output {
    let mut child = sh_in(ns, script)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("not done within {limit:?} on {ns}:\n{script}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    eprintln!(
        "[{ns}] {script}--- stdout:\n{}--- stderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "failed on {ns}:\n{script}");
    out
}

/// Long-running processes of the rehearsal: interrupted (SIGINT, as Ctrl-C), then killed.
struct Running(Vec<Child>);

impl Drop for Running {
    fn drop(&mut self) {
        for c in &self.0 {
            station::signal(c.id() as i32, 2);
        }
        let t0 = Instant::now();
        for c in &mut self.0 {
            while c.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Start a block in the background; its stderr lines arrive on the returned channel.
fn spawn_block(ns: &str, script: &str, log: &Path) -> (Child, mpsc::Receiver<String>) {
    let mut child = sh_in(ns, script)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    let log = log.to_path_buf();
    std::thread::spawn(move || {
        let mut all = String::new();
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            all.push_str(&l);
            all.push('\n');
            let _ = std::fs::write(&log, &all);
            let _ = tx.send(l);
        }
    });
    (child, rx)
}

fn wait_line(rx: &mpsc::Receiver<String>, what: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    let mut seen = Vec::new();
    while t0.elapsed() < limit {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            if l.contains(what) {
                return l;
            }
            seen.push(l);
        }
    }
    panic!("no line with {what:?} within {limit:?}: {seen:?}");
}

/// `/api/state` of the station, asked from the station's own host.
fn state(ns_name: &str, http: &str) -> serde_json::Value {
    let http = http.to_string();
    ns::within(ns_name, move || Ok(station::state(&http))).unwrap()
}

fn wait_for(limit: Duration, what: &str, mut ok: impl FnMut() -> bool) -> Duration {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < limit, "not within {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
    t0.elapsed()
}

#[test]
fn the_guide_brings_up_a_lab_on_five_hosts() {
    if !root() {
        return;
    }
    let t_all = Instant::now();
    let net = NetLab::create(Spec {
        agents: 4,
        egress: Impairment::NONE,
        ingress: Impairment::NONE,
        seed: 1,
    })
    .unwrap();
    let motive = net.emu.clone();
    let st = net.agents[0].clone();
    let books: Vec<_> = net.agents[1..].to_vec();
    let dir: PathBuf = std::env::temp_dir().join(format!("spfc-rehearsal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("pty")).unwrap();
    let lab = dir.join("lab");
    let mut subs: Vec<(&str, String)> = vec![
        ("MOTIVE_IP", motive.addr.to_string()),
        ("STATION_IP", st.addr.to_string()),
        ("LAB", lab.display().to_string()),
        ("LOGS", dir.join("logs").display().to_string()),
    ];
    let (ip_keys, serial_keys) = (
        ["NETBOOK1_IP", "NETBOOK2_IP", "NETBOOK3_IP"],
        ["SERIAL1", "SERIAL2", "SERIAL3"],
    );
    for (i, b) in books.iter().enumerate() {
        subs.push((ip_keys[i], b.addr.to_string()));
        subs.push((
            serial_keys[i],
            dir.join(format!("pty/create{}", i + 1))
                .display()
                .to_string(),
        ));
    }

    // The station: the lab folder from the lab's facts, and its check.
    let station_blocks = guide::blocks("station");
    assert_eq!(
        station_blocks.len(),
        2,
        "lab init + check, then the station"
    );
    let out = run_block(
        &st.ns,
        &guide::substitute(&station_blocks[0], &subs),
        Duration::from_secs(60),
    );
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(
        printed.contains("ok (lab folder: formation \"triangle\" of 3 agents, 3 agent files"),
        "{printed}"
    );

    // Motive: lab-emu's stream on its own host, the Creates where the placement sheet puts them.
    let starts: Vec<String> = std::fs::read_to_string(lab.join("placement.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            format!("--start={},{},{}", v[1], v[2], v[3])
        })
        .collect();
    assert_eq!(starts.len(), 3);
    let emu_cmd = format!(
        "exec {SPFC} lab-emu {} --pty-dir {} --truth-csv {} --mocap-bind {} --duration 170",
        starts.join(" "),
        dir.join("pty").display(),
        dir.join("truth.csv").display(),
        motive.addr
    );
    let mut running = Running(Vec::new());
    let (emu, emu_rx) = spawn_block(&motive.ns, &emu_cmd, &dir.join("emu.log"));
    running.0.push(emu);
    let mut epoch_ns = 0u64;
    let t0 = Instant::now();
    loop {
        let l = emu_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("lab-emu ready");
        if let Some(ns) = l.strip_prefix(lab_emu::CLOCK_LINE) {
            epoch_ns = ns.trim().parse().unwrap();
        }
        if l.contains("lab-emu: ready") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10));
    }
    assert!(epoch_ns > 0, "lab-emu's clock line");

    // Each netbook sees Motive by its address: 10 frames.
    let mocap = guide::blocks("netbook");
    assert_eq!(mocap.len(), 1);
    for b in &books {
        let mut s = subs.clone();
        s.push(("NETBOOK_IP", b.addr.to_string()));
        let out = run_block(
            &b.ns,
            &guide::substitute(&mocap[0], &s),
            Duration::from_secs(30),
        );
        let frames = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter(|l| l.starts_with("frame "))
            .count();
        assert_eq!(
            frames, 10,
            "{} frames from Motive at {}",
            frames, motive.addr
        );
    }

    // The station, from its script.
    let (station_child, station_rx) = spawn_block(
        &st.ns,
        &guide::substitute(&station_blocks[1], &subs),
        &dir.join("station.log"),
    );
    running.0.push(station_child);
    let line = wait_line(&station_rx, "operator token", Duration::from_secs(15));
    let token = line
        .split("operator token ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .unwrap()
        .to_string();
    let http = format!("{}:8018", st.addr);

    // Three agents with the generated files.
    let run = guide::blocks("netbook-run");
    assert_eq!(run.len(), 1);
    for (i, b) in books.iter().enumerate() {
        let mut s = subs.clone();
        s.push(("robotN", format!("robot{}", i + 1)));
        let script = format!("exec {}", guide::substitute(&run[0], &s).trim());
        let (c, _) = spawn_block(&b.ns, &script, &dir.join(format!("agent{}.log", i + 1)));
        running.0.push(c);
    }
    let seen_after = wait_for(
        Duration::from_secs(30),
        "the station shows all three robots tracked",
        || {
            let s = state(&st.ns, &http);
            let a = s["agents"].as_array().cloned().unwrap_or_default();
            a.len() == 3
                && a.iter()
                    .all(|a| !a["x"].is_null() && a["status"] != "silent")
        },
    );
    eprintln!("all three robots at the station after {seen_after:?}");

    // The doctor on netbook 1 measures the clock offsets across the network to its two
    // neighbours and to the station (one kernel clock here: within a few ms).
    let out = sh_in(
        &books[0].ns,
        &format!(
            "exec spfc doctor --json --wait 1 --config {}",
            lab.join("robot1.toml").display()
        ),
    )
    .output()
    .unwrap();
    let j: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let clock = j["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == "clock offsets")
        .cloned()
        .unwrap_or_else(|| panic!("no clock offsets: {j}"));
    eprintln!("doctor on netbook 1: {clock}");
    assert_eq!(clock["status"], "ok", "{clock}");
    let detail = clock["detail"].as_str().unwrap();
    for who in [
        format!("agent 2 {}:7101", books[1].addr),
        format!("agent 3 {}:7101", books[2].addr),
        format!("station {}:7200", st.addr),
    ] {
        assert!(detail.contains(&who), "{who} not in {detail}");
    }

    // Go through the station's API, with the guide's own calls.
    let mut s = subs.clone();
    s.push(("TOKEN", token.clone()));
    let op = guide::blocks("operator");
    assert_eq!(op.len(), 1);
    let out = run_block(
        &st.ns,
        &guide::substitute(&op[0], &s),
        Duration::from_secs(20),
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("\"plan_id\""), "Go not taken: {said}");
    let drove = wait_for(
        Duration::from_secs(60),
        "every robot parked at the end of the plan",
        || station::all_at_the_end(&state(&st.ns, &http)),
    );
    eprintln!("at the goal {drove:?} after Go");

    // At the goal: each robot on its slot there (the goal 3 m ahead on a straight: the front
    // robot at (3, 0), each other Δs behind and e_y to the side), from the ground truth.
    let f = spfc_config::read_formation(&lab.join("formation.toml")).unwrap();
    let truth = read_truth(&dir.join("truth.csv"));
    for (i, m) in f.members().iter().enumerate() {
        let last = truth.iter().rev().find(|r| r.robot == i + 1).unwrap();
        let (x, y) = (3.0 + m.delta_s, m.ey_ref);
        let d = (last.x - x).hypot(last.y - y);
        eprintln!(
            "agent {}: {:.1} cm from its slot at the goal",
            m.id,
            d * 100.0
        );
        assert!(
            d <= 0.05,
            "agent {} {:.3} m from its goal slot ({}, {}): {last:?}",
            m.id,
            d,
            x,
            y
        );
    }

    // Stop all while driving on to a second goal: wheels 0 within 0.3 s.
    let go2 = guide::substitute(&op[0], &s).replace("\"x\": 3", "\"x\": 7");
    let said = run_block(&st.ns, &go2, Duration::from_secs(20));
    let said = String::from_utf8_lossy(&said.stdout);
    assert!(said.contains("\"plan_id\""), "second Go not taken: {said}");
    let emu_now = || (spfc_hal::clock::unix_ns() as f64 - epoch_ns as f64) / 1e9;
    wait_for(
        Duration::from_secs(20),
        "every robot driving the second plan",
        || {
            let t = emu_now();
            let rows = read_truth(&dir.join("truth.csv"));
            (1..=3).all(|k| {
                rows.iter()
                    .rev()
                    .find(|r| r.robot == k)
                    .is_some_and(|r| r.v > 0.1 && r.t > t - 0.5)
            })
        },
    );
    let stop = guide::blocks("operator-stop");
    let t_stop = emu_now();
    let said = run_block(
        &st.ns,
        &guide::substitute(&stop[0], &s),
        Duration::from_secs(10),
    );
    assert!(
        String::from_utf8_lossy(&said.stdout).contains("\"sent\":\"stop\""),
        "{said:?}"
    );
    std::thread::sleep(Duration::from_millis(1500));
    let truth = read_truth(&dir.join("truth.csv"));
    for k in 1..=3 {
        let zero_at = truth
            .iter()
            .filter(|r| r.robot == k && r.t >= t_stop)
            .find(|r| r.cmd == [0.0, 0.0])
            .map(|r| r.t - t_stop);
        eprintln!("robot {k}: wheels commanded 0 after {zero_at:?} s");
        let z = zero_at.unwrap_or_else(|| panic!("robot {k} never stopped"));
        assert!(z <= 0.3, "robot {k}: wheels 0 after {z:.3} s");
        let later = truth
            .iter()
            .filter(|r| r.robot == k && r.t >= t_stop + z)
            .all(|r| r.cmd == [0.0, 0.0]);
        assert!(later, "robot {k} drove again after the stop");
    }
    drop(running);
    drop(net);
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("rehearsal took {:?}", t_all.elapsed());
}
