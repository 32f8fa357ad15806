//! `spfc station` on its own: it prints its URL and an operator token, serves the
//! page with every asset embedded (nothing fetched from elsewhere), answers `/api/state`
//! view-only, refuses control without the token, and ends cleanly on SIGTERM.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn request(addr: &str, method: &str, path: &str, auth: Option<&str>) -> (u16, String) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let auth = auth.map_or(String::new(), |a| format!("Authorization: {a}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    let _ = s.read_to_string(&mut raw);
    let (head, body) = raw.split_once("\r\n\r\n").unwrap_or((&raw, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, body.to_string())
}

#[test]
fn spfc_station_serves_a_self_contained_page_and_guards_control_with_its_token() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("spfc-station-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root.join("config/triangle/formation.toml")).unwrap();
    let pubkey = root.join("config/test-station.pub");
    let text = text.replace(
        "station_key = \"../test-station.pub\"",
        &format!(
            "station_key = {:?}\nstation = \"127.0.0.1:{}\"",
            pubkey.display().to_string(),
            common::free_port()
        ),
    );
    std::fs::write(dir.join("formation.toml"), text).unwrap();
    std::fs::copy(
        root.join("config/triangle/formation.key"),
        dir.join("formation.key"),
    )
    .unwrap();
    let mut child = Command::new(common::SPFC)
        .args(["station", "--formation"])
        .arg(dir.join("formation.toml"))
        .args([
            "--http",
            "127.0.0.1:0",
            "--mocap",
            &format!("127.0.0.1:{}", common::free_port()),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let (mut url, mut token) = (String::new(), String::new());
    let t0 = Instant::now();
    while token.is_empty() && t0.elapsed() < Duration::from_secs(10) {
        let Some(Ok(l)) = lines.next() else { break };
        if let Some(u) = l.split_whitespace().find(|w| w.starts_with("http://")) {
            url = u.to_string();
        }
        if l.contains("token") && !l.contains("http://") {
            token = l
                .split_whitespace()
                .find(|w| w.len() == 32)
                .unwrap_or("")
                .to_string();
        }
    }
    assert!(
        !token.is_empty() && url.contains(&token),
        "url {url:?} token {token:?}"
    );
    let addr = url
        .trim_start_matches("http://")
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let (code, page) = request(&addr, "GET", "/", None);
    assert_eq!(code, 200);
    for id in [
        "id=\"go\"",
        "id=\"stop-all\"",
        "id=\"resume\"",
        "id=\"map\"",
    ] {
        assert!(page.contains(id), "no {id} in the page");
    }
    // Self-contained: no script, style or image from elsewhere.
    for external in ["src=\"http", "href=\"http", "src=\"//", "@import"] {
        assert!(!page.contains(external), "the page loads {external}…");
    }
    let (code, state) = request(&addr, "GET", "/api/state", None);
    assert_eq!(code, 200, "{state}");
    let v: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(v["agents"].as_array().unwrap().len(), 3, "{v}");
    assert_eq!(v["agents"][0]["status"], "unknown");
    assert_eq!(request(&addr, "POST", "/api/stop", None).0, 401);
    assert_eq!(
        request(&addr, "POST", "/api/stop", Some("Bearer 0000")).0,
        403
    );
    // With the token: authorised, and refused for a reason (no goal yet), not sent.
    let (code, body) = request(&addr, "POST", "/api/go", Some(&format!("Bearer {token}")));
    assert_eq!(code, 409, "{body}");
    assert!(body.contains("no goal"), "{body}");
    // SAFETY: kill(2) on our own child.
    unsafe { kill(child.id() as i32, 15) };
    let st = common::wait_bounded(&mut child, Duration::from_secs(5), "spfc station");
    assert!(st.success(), "{st:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

unsafe extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}

/// The formation file names the rigid bodies: agent 1 is Motive's "create3" (by
/// name, looked up in the model list), agent 3 is rigid body 1 (by id), agent 2 keeps the
/// default (body 2). Against the emulated Motive, `/api/state` puts each agent where the
/// emulator's truth has its body.
#[test]
fn spfc_station_maps_rigid_bodies_named_in_the_formation_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lab = common::Lab::start("station-bodies", &["0,0,0", "1,0.5,0", "2,-0.5,0"], &[]);
    let text = std::fs::read_to_string(root.join("config/triangle/formation.toml")).unwrap();
    let text = text
        .replace(
            "station_key = \"../test-station.pub\"",
            &format!(
                "station_key = {:?}\nstation = \"127.0.0.1:{}\"",
                root.join("config/test-station.pub").display().to_string(),
                common::free_port()
            ),
        )
        .replacen("[agents.1]", "[agents.1]\nrigid_body = \"create3\"", 1)
        .replacen("[agents.3]", "[agents.3]\nrigid_body = 1", 1);
    std::fs::write(lab.dir.join("formation.toml"), text).unwrap();
    std::fs::copy(
        root.join("config/triangle/formation.key"),
        lab.dir.join("formation.key"),
    )
    .unwrap();
    let http = format!("127.0.0.1:{}", common::free_port());
    let mut child = Command::new(common::SPFC)
        .args(["station", "--formation"])
        .arg(lab.dir.join("formation.toml"))
        .args(["--http", &http, "--mocap"])
        .arg(format!("127.0.0.1:{}", lab.cmd_port))
        .args(["--mocap-data-port", &lab.data_port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let state = loop {
        let v: Option<serde_json::Value> = std::net::TcpStream::connect(&http)
            .ok()
            .and_then(|_| serde_json::from_str(&request(&http, "GET", "/api/state", None).1).ok());
        if let Some(v) = &v
            && v["agents"]
                .as_array()
                .is_some_and(|a| a.iter().all(|a| a["x"].is_number()))
        {
            break v.clone();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no pose for every agent within 10 s: {v:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let truth = lab.truth();
    for (agent, body) in [(1usize, 3usize), (2, 2), (3, 1)] {
        let a = &state["agents"][agent - 1];
        let t = truth.iter().rev().find(|t| t.robot == body).unwrap();
        let off = (a["x"].as_f64().unwrap() - t.x).hypot(a["y"].as_f64().unwrap() - t.y);
        eprintln!(
            "agent {agent} (rigid body {body}): {:.1} mm from the body's truth",
            off * 1e3
        );
        assert!(
            off < 0.01,
            "agent {agent} at {a} is not body {body} ({t:?})"
        );
    }
    // SAFETY: kill(2) on our own child.
    unsafe { kill(child.id() as i32, 15) };
    let st = common::wait_bounded(&mut child, Duration::from_secs(5), "spfc station");
    assert!(st.success(), "{st:?}");
}
