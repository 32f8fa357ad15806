//! Motive by its address alone, on hosts of their own: the emulated Motive (`spfc lab-emu`)
//! on one network namespace, `spfc mocap --server MOTIVE_IP` on another with no other flag
//! (the interface from the route, the stream as Motive announces it: multicast on the
//! default group, on another group and port, or unicast), and `spfc station --mocap
//! MOTIVE_IP:1510` on a third listing every robot in `/api/state`. Needs root; without it
//! each test says SKIPPED and passes (`.ci/run` runs as root).

mod common;
#[path = "common/netns.rs"]
mod netns;
#[path = "common/station.rs"]
mod station;

use lab_emu::net::{Impairment, NetLab, Spec, ns};
use netns::{Running, motive_on, root, spfc_in};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn lab(hosts: usize) -> NetLab {
    NetLab::create(Spec {
        agents: hosts,
        egress: Impairment::NONE,
        ingress: Impairment::NONE,
        seed: 1,
    })
    .unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spfc-netns-mocap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `spfc mocap --server MOTIVE_IP --count 10` on the netbook's host, bounded to 30 s:
/// (stdout, stderr).
fn mocap_from(host: &lab_emu::net::Host, motive: std::net::Ipv4Addr) -> (String, String) {
    let mut c = spfc_in(host);
    c.args(["mocap", "--server", &motive.to_string(), "--count", "10"]);
    let child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as i32;
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(30));
        station::signal(pid, 9);
    });
    let out = child.wait_with_output().unwrap();
    drop(killer);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "spfc mocap failed: {stderr}");
    (stdout, stderr)
}

#[test]
fn spfc_mocap_needs_only_motives_address_multicast_or_unicast() {
    if !root() {
        return;
    }
    let lab = lab(1);
    let netbook = &lab.agents[0];
    let dir = scratch("mocap");
    for (name, flags, expected) in [
        ("default", &[][..], "multicast 239.255.42.99:1511"),
        (
            "group",
            &[
                "--mocap-multicast",
                "239.255.7.7",
                "--mocap-data-port",
                "1600",
            ][..],
            "multicast 239.255.7.7:1600",
        ),
        ("unicast", &["--mocap-unicast"][..], "unicast"),
    ] {
        let pty = dir.join(name);
        let _motive = motive_on(&lab.emu, &["0,0,0", "1,0.5,90"], &pty, flags);
        let t0 = Instant::now();
        let (out, err) = mocap_from(netbook, lab.emu.addr);
        eprintln!("{name}: {:.2} s\n{err}", t0.elapsed().as_secs_f64());
        let frames = out.lines().filter(|l| l.starts_with("frame ")).count();
        assert_eq!(frames, 10, "{name}: {out}");
        assert!(
            out.contains("[1 create1]") && out.contains("[2 create2]"),
            "{name}: every body with its id and name: {out}"
        );
        let how = format!(
            "receiving {expected} on {} (as Motive announces)",
            netbook.addr
        );
        assert!(err.contains(&how), "{name}: expected {how:?} in {err}");
        assert!(
            err.contains(r#"Motive defines 2 rigid bodies: 1 "create1", 2 "create2""#),
            "{name}: {err}"
        );
        for body in [r#"id    1  "create1""#, r#"id    2  "create2""#] {
            assert!(err.contains(body), "{name}: {body} listed as seen: {err}");
        }
    }
}

/// The triangle's formation file with the station at `station` and its key beside it.
fn formation_in(dir: &Path, station: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("config/triangle/formation.toml")).unwrap();
    let text = text.replace(
        "station_key = \"../test-station.pub\"",
        &format!(
            "station_key = {:?}\nstation = \"{station}\"",
            root.join("config/test-station.pub").display().to_string()
        ),
    );
    let file = dir.join("formation.toml");
    std::fs::write(&file, text).unwrap();
    std::fs::copy(
        root.join("config/triangle/formation.key"),
        dir.join("formation.key"),
    )
    .unwrap();
    file
}

#[test]
fn spfc_station_on_a_third_host_lists_every_robot() {
    if !root() {
        return;
    }
    let lab = lab(2);
    let (netbook, station_host) = (&lab.agents[0], &lab.agents[1]);
    let dir = scratch("station");
    let _motive = motive_on(
        &lab.emu,
        &["0,0,0", "1,0.5,0", "2,-0.5,0"],
        &dir.join("ptys"),
        &[],
    );
    // The netbook sees the stream too (Motive multicasts to the whole lab).
    mocap_from(netbook, lab.emu.addr);
    let http = format!("{}:8018", station_host.addr);
    let formation = formation_in(&dir, &format!("{}:6100", station_host.addr));
    let mut c = spfc_in(station_host);
    c.args(["station", "--formation"]).arg(&formation).args([
        "--mocap",
        &format!("{}:1510", lab.emu.addr),
        "--http",
        &http,
    ]);
    let _station = Running::until(c, "operator token", Duration::from_secs(15));
    let t0 = Instant::now();
    let state = loop {
        let h = http.clone();
        // The station's address is reachable on its lab network only: ask from its host.
        let v = ns::within(&station_host.ns, move || {
            Ok(station::request(&h, "GET", "/api/state", None, "").1)
        })
        .ok()
        .and_then(|b| serde_json::from_str::<serde_json::Value>(&b).ok());
        if let Some(v) = &v
            && v["agents"]
                .as_array()
                .is_some_and(|a| a.len() == 3 && a.iter().all(|a| a["x"].is_number()))
        {
            break v.clone();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "no pose of every robot within 15 s: {v:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let mocap = state["mocap"].as_str().unwrap_or_default();
    eprintln!("station: mocap {mocap:?}");
    assert!(
        mocap.contains(&format!(
            "multicast 239.255.42.99:1511 on {}",
            station_host.addr
        )),
        "{mocap}"
    );
    for (i, x) in [0.0, 1.0, 2.0].into_iter().enumerate() {
        let a = &state["agents"][i];
        let got = a["x"].as_f64().unwrap();
        assert!(
            (got - x).abs() < 0.01,
            "agent {} at {a}, not x = {x}",
            i + 1
        );
    }
}

#[test]
fn spfc_run_on_a_netbook_takes_the_stream_from_motives_address() {
    if !root() {
        return;
    }
    let lab = lab(1);
    let netbook = &lab.agents[0];
    let dir = scratch("run");
    let ptys = dir.join("ptys");
    let _motive = motive_on(&lab.emu, &["0,0,0", "1,0,0"], &ptys, &[]);
    // Agent 2 on its Create, tracked by name; [mocap] names Motive's address and nothing else.
    let cfg = dir.join("agent2.toml");
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nid = 2\nrigid_body = \"create2\"\n\n[robot]\nport = \"{}\"\n\n\
             [mocap]\nserver = \"{}:1510\"\n\n[log]\ndir = \"{}\"\n\n\
             [path]\nfrom = [1.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n",
            ptys.join("create2").display(),
            lab.emu.addr,
            dir.join("logs").display()
        ),
    )
    .unwrap();
    let mut c = spfc_in(netbook);
    c.args(["run", "--duration", "1.5", "--config"]).arg(&cfg);
    let mut run = Running::until(c, "running:", Duration::from_secs(20));
    let status = common::wait_bounded(&mut run.child, Duration::from_secs(20), "spfc run");
    let err = run.stderr().join("\n");
    assert!(status.success(), "{err}");
    let line = format!(
        r#"mocap body 2 (agent.rigid_body = "create2"), multicast 239.255.42.99:1511 on {} from {}:1510"#,
        netbook.addr, lab.emu.addr
    );
    assert!(err.contains(&line), "expected {line:?} in {err}");
}

#[test]
fn a_host_with_no_route_to_motive_is_told_so() {
    if !root() {
        return;
    }
    // A host of its own with loopback only (named as the emulated labs are, so a killed run's
    // is swept by the next).
    let name = format!("spfc{}x900-noroute", std::process::id());
    ns::ip(&["netns", "add", &name]).unwrap();
    let host = lab_emu::net::Host {
        ns: name.clone(),
        addr: std::net::Ipv4Addr::LOCALHOST,
    };
    ns::ip(&["-n", &name, "link", "set", "lo", "up"]).unwrap();
    let out = spfc_in(&host)
        .args(["mocap", "--server", "10.77.0.2", "--count", "1"])
        .output();
    ns::ip(&["netns", "del", &name]).unwrap();
    let out = out.unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no route to the mocap server 10.77.0.2:1510")
            && err.contains("ip route get 10.77.0.2"),
        "{err}"
    );
}

#[test]
fn the_drive_check_on_a_netbook_passes_with_motive_on_its_own_host() {
    if !root() {
        return;
    }
    let lab = lab(1);
    let netbook = &lab.agents[0];
    let dir = scratch("drive");
    let ptys = dir.join("ptys");
    let _motive = motive_on(&lab.emu, &["0,0,60", "1,0.5,0"], &ptys, &[]);
    let cfg = dir.join("agent1.toml");
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nid = 1\nrigid_body = \"create1\"\n\n[robot]\nport = \"{}\"\n\n\
             [mocap]\nserver = \"{}:1510\"\n\n[log]\ndir = \"{}\"\n\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n",
            ptys.join("create1").display(),
            lab.emu.addr,
            dir.join("logs").display()
        ),
    )
    .unwrap();
    let mut c = spfc_in(netbook);
    c.args(["doctor", "--json", "--drive-check", "--config"])
        .arg(&cfg);
    let out = c.output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let check = v["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == "drive check")
        .unwrap()
        .clone();
    eprintln!("{check}");
    assert_eq!(check["status"], "ok", "{check}");
    let detail = check["detail"].as_str().unwrap();
    let how = format!(
        r#"body 1 (agent.rigid_body = "create1"), multicast 239.255.42.99:1511 on {} from {}:1510"#,
        netbook.addr, lab.emu.addr
    );
    assert!(detail.contains(&how), "{detail}");
}
