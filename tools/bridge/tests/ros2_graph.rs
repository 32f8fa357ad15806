//! spfc-bridge against independent Zenoh and ROS 2 clients from PyPI, on loopback, without a
//! lab: a router (eclipse-zenoh in router mode), a raw liveliness subscriber that must see the
//! node's exact token strings, and see them withdrawn when the bridge exits (SIGINT) and when
//! it is killed (SIGKILL); every sample carries rmw_zenoh's 33-byte attachment, sequence
//! numbers from 1 and a CDR payload; zenoh-ros2-sdk's subscriber decodes `/formation/status`;
//! its Trigger client is answered; bad goals are refused and counted; the type hashes equal
//! rosbags' `hash_rihs01`. Without the venv (scripts/py-venv.sh): SKIPPED, except under CI.

mod common;

use common::{Reaped, expected_tokens, free_port, free_udp_port, python, token_events, wait_for};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const BRIDGE: &str = env!("CARGO_BIN_EXE_spfc-bridge");

fn start_bridge(
    dir: &Path,
    formation: &Path,
    router: u16,
    key: bool,
) -> (Reaped, serde_json::Value) {
    let auth = if key {
        vec![
            "--station-key".to_string(),
            dir.join("station.key").display().to_string(),
        ]
    } else {
        vec!["--no-station-key".to_string()]
    };
    start_bridge_with(dir, formation, router, &auth)
}

fn start_bridge_with(
    dir: &Path,
    formation: &Path,
    router: u16,
    auth: &[String],
) -> (Reaped, serde_json::Value) {
    let info = dir.join("bridge.json");
    let _ = std::fs::remove_file(&info);
    let mut cmd = Command::new(BRIDGE);
    cmd.arg("--formation")
        .arg(formation)
        .args(["--connect", &format!("tcp/127.0.0.1:{router}")])
        // Nobody streams mocap here: the bridge keeps trying, the rest works.
        .args(["--mocap", "127.0.0.1:9"])
        .arg("--info")
        .arg(&info)
        .stdin(Stdio::null())
        .stderr(std::fs::File::create(dir.join("bridge.log")).unwrap());
    cmd.args(auth);
    let child = Reaped(cmd.spawn().unwrap());
    wait_for(Duration::from_secs(20), "bridge.json", || info.exists());
    let v = serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    (child, v)
}

fn signal(pid: u32, sig: i32) {
    unsafe extern "C" {
        fn kill(pid: i32, sig: i32) -> i32;
    }
    // SAFETY: kill(2) on our own child.
    unsafe { kill(pid as i32, sig) };
}

#[test]
fn a_ros_graph_sees_the_node_its_samples_its_services_and_its_exit() {
    let Some(py) = python() else { return };
    let dir = std::env::temp_dir().join(format!("spfc-bridge-graph-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(
        common::workspace().join("config/test-station.key"),
        dir.join("station.key"),
    )
    .unwrap();
    let formation = common::triangle_formation(&dir, free_udp_port());
    let port = free_port();
    let p = port.to_string();
    let (_router, _r_in, _) = py.serve(&["router", &p]);
    let tokens_file = dir.join("tokens.jsonl");
    let (_w, _w_in, _) = py.serve(&["tokens", &p, tokens_file.to_str().unwrap()]);

    // 1. Exact token strings, put on declare.
    let (mut bridge, info) = start_bridge(&dir, &formation, port, false);
    let zid = info["zid"].as_str().unwrap().to_string();
    // Zenoh prints a session id as hex without its leading zeros (1 in 16 ids is 31 digits).
    assert!(
        (1..=32).contains(&zid.len()) && zid.bytes().all(|b| b.is_ascii_hexdigit()),
        "{zid}"
    );
    let want = expected_tokens(&zid, &[1, 2, 3]);
    wait_for(Duration::from_secs(10), "every token seen", || {
        let ev = token_events(&tokens_file);
        want.iter().all(|t| ev.contains(&("put".into(), t.clone())))
    });
    let mine: Vec<String> = token_events(&tokens_file)
        .into_iter()
        .filter(|(k, t)| k == "put" && t.contains(&zid))
        .map(|(_, t)| t)
        .collect();
    assert_eq!(mine.len(), want.len(), "only these tokens: {mine:#?}");

    // 2. Raw samples: 33-byte attachment, sequence from 1 up, CDR header, the data key.
    let key = "0/formation/status/diagnostic_msgs::msg::dds_::DiagnosticArray_/\
               RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e";
    let raw = py.run(&["raw", &p, key, "1.6"], Duration::from_secs(30));
    let raw = raw.as_array().unwrap();
    assert!(raw.len() >= 2, "{raw:?}");
    let mut seqs = Vec::new();
    for s in raw {
        let att = s["attachment"].as_str().expect("an attachment");
        assert_eq!(att.len(), 66, "33 bytes: {att}");
        assert_eq!(&att[32..34], "10", "the GID's length byte: {att}");
        seqs.push(u64::from_str_radix(&att[..2], 16).unwrap());
        assert!(s["payload"].as_str().unwrap().starts_with("00010000"));
        assert_eq!(s["encoding"], "application/cdr");
    }
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");

    // 3. The SDK decodes the status; a Trigger without the station key is answered "refused".
    let got = py.run(
        &[
            "listen",
            &p,
            "2.0",
            "1",
            &dir.join("l.json").display().to_string(),
        ],
        Duration::from_secs(40),
    );
    assert!(got["/formation/status"].as_u64().unwrap_or(0) >= 2, "{got}");
    let l: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("l.json")).unwrap()).unwrap();
    let st = &l["/formation/status"][0]["status"];
    let names: Vec<&str> = st
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "formation: robot1",
            "formation: robot2",
            "formation: robot3",
            "formation_bridge: bridge"
        ]
    );
    // No state message heard yet: STALE (3), "unknown".
    assert_eq!(st[0]["level"], 3);
    assert_eq!(st[0]["message"], "unknown");
    let r = py.run(&["call", &p, "/formation/stop"], Duration::from_secs(30));
    assert_eq!(r["success"], false, "{r}");
    assert!(
        r["message"].as_str().unwrap().contains("no station key"),
        "{r}"
    );

    // 4. Bad goals: refused and counted, each by its reason.
    py.run(&["bad", &p], Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(700));
    py.run(
        &[
            "listen",
            &p,
            "1.2",
            "1",
            &dir.join("l.json").display().to_string(),
        ],
        Duration::from_secs(40),
    );
    let l: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("l.json")).unwrap()).unwrap();
    let counters =
        &l["/formation/status"].as_array().unwrap().last().unwrap()["status"][3]["values"];
    eprintln!("bridge counters after the bad goals: {counters}");
    assert_eq!(
        counters["refused_cdr"], "2",
        "truncated, big-endian: {counters}"
    );
    assert_eq!(counters["refused_value"], "1", "NaN: {counters}");
    assert_eq!(counters["refused_frame"], "1", "odom: {counters}");
    assert_eq!(counters["refused_attachment"], "1", "{counters}");
    assert_eq!(counters["goals_taken"], "0", "{counters}");
    assert_eq!(
        counters["refused_requests"], "1",
        "the stop without a key: {counters}"
    );

    // 5. SIGINT: every token withdrawn.
    signal(bridge.0.id(), 2);
    let st = common_wait(&mut bridge);
    assert!(st.success(), "{st}");
    wait_for(Duration::from_secs(5), "tokens withdrawn on exit", || {
        let ev = token_events(&tokens_file);
        want.iter()
            .all(|t| ev.contains(&("delete".into(), t.clone())))
    });

    // 6. With the station key; SIGKILL: the router sees the session go, the tokens with it.
    let (bridge, info) = start_bridge(&dir, &formation, port, true);
    let zid = info["zid"].as_str().unwrap().to_string();
    let want = expected_tokens(&zid, &[1, 2, 3]);
    wait_for(Duration::from_secs(10), "every token seen again", || {
        let ev = token_events(&tokens_file);
        want.iter().all(|t| ev.contains(&("put".into(), t.clone())))
    });
    let r = py.run(&["call", &p, "/formation/stop"], Duration::from_secs(30));
    assert_eq!(r["success"], true, "{r}");
    signal(bridge.0.id(), 9);
    wait_for(
        Duration::from_secs(10),
        "tokens withdrawn on SIGKILL",
        || {
            let ev = token_events(&tokens_file);
            want.iter()
                .all(|t| ev.contains(&("delete".into(), t.clone())))
        },
    );
    drop(bridge);

    // 7. With a stop key only (formation `stop_keys`): the stop is signed with it and reaches
    // every agent's address; resume is refused. A key the formation does not list: exit 2.
    let agents: Vec<std::net::UdpSocket> = (0..3)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let mut text = std::fs::read_to_string(&formation).unwrap();
    for (i, a) in agents.iter().enumerate() {
        let port = a.local_addr().unwrap().port();
        text = text.replace(
            &format!("127.0.0.1:710{}", i + 1),
            &format!("127.0.0.1:{port}"),
        );
        a.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let stop_key = spfc_wire::StationKey::from_seed(&[0x44; 32]);
    std::fs::write(dir.join("stop.key"), spfc_wire::to_hex32(&[0x44; 32])).unwrap();
    std::fs::write(
        dir.join("stop.pub"),
        spfc_wire::to_hex32(&stop_key.public().to_bytes()),
    )
    .unwrap();
    let stop_formation = dir.join("stop-formation.toml");
    std::fs::write(
        &stop_formation,
        text.replacen("key_file", "stop_keys = [\"stop.pub\"]\nkey_file", 1),
    )
    .unwrap();
    let wrong = Command::new(BRIDGE)
        .arg("--formation")
        .arg(&stop_formation)
        .arg("--stop-key")
        .arg(dir.join("station.key"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&wrong.stderr);
    assert_eq!(wrong.status.code(), Some(2), "{said}");
    assert!(said.contains("is not a stop key of formation"), "{said}");
    let auth = [
        "--stop-key".to_string(),
        dir.join("stop.key").display().to_string(),
    ];
    let (bridge, info) = start_bridge_with(&dir, &stop_formation, port, &auth);
    let zid = info["zid"].as_str().unwrap().to_string();
    let want = expected_tokens(&zid, &[1, 2, 3]);
    wait_for(
        Duration::from_secs(10),
        "the stop-key bridge's tokens",
        || {
            let ev = token_events(&tokens_file);
            want.iter().all(|t| ev.contains(&("put".into(), t.clone())))
        },
    );
    let r = py.run(&["call", &p, "/formation/stop"], Duration::from_secs(30));
    assert_eq!(r["success"], true, "{r}");
    assert!(r["message"].as_str().unwrap().contains("stop key"), "{r}");
    let station_pub = spfc_wire::StationKey::from_seed(
        &spfc_wire::parse_hex32(&std::fs::read_to_string(dir.join("station.key")).unwrap())
            .unwrap(),
    )
    .public();
    for a in &agents {
        let mut b = [0u8; 256];
        let (n, _) = a.recv_from(&mut b).expect("the stop at an agent's address");
        let c = spfc_wire::command::Repr::parse_bytes(&b[..n], &stop_key.public()).unwrap();
        assert_eq!(c.command, spfc_wire::command::Command::StopAll);
        assert!(spfc_wire::command::Repr::parse_bytes(&b[..n], &station_pub).is_err());
    }
    let r = py.run(&["call", &p, "/formation/resume"], Duration::from_secs(30));
    assert_eq!(r["success"], false, "{r}");
    assert!(
        r["message"].as_str().unwrap().contains("stop key only"),
        "{r}"
    );
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

fn common_wait(b: &mut Reaped) -> std::process::ExitStatus {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(st) = b.0.try_wait().unwrap() {
            return st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the bridge did not exit on SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_type_hashes_are_rosbags_hash_rihs01() {
    let Some(py) = python() else { return };
    let h = py.run(&["hashes"], Duration::from_secs(60));
    for t in spfc_bridge::rmw::TYPES {
        assert_eq!(h[t.ros], t.hash, "{}", t.ros);
    }
}
