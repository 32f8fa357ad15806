//! Shared by the station's end-to-end tests: `spfc demo --station … --hold` on a scenario
//! of the test's own, and raw HTTP calls to its page's API.
#![allow(dead_code)]

use crate::common::SPFC;
use serde_json::Value;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// A demo with its station, interrupted (SIGINT) and reaped on drop.
pub struct Demo {
    pub child: Child,
    pub http: String,
    pub token: String,
    pub out: PathBuf,
    /// The emulator's truth time 0 (UNIX s), from its clock line.
    pub emu0: f64,
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

/// kill(2) on a process of the test's own.
pub fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) takes any pid and signal; the callers pass their own children.
    unsafe { libc_kill(pid, sig) };
}

impl Demo {
    /// `spfc demo --quiet --hold --station` on `scenario` (the TOML text; `FORMATION` in it
    /// is replaced by the triangle's formation file), its files in `dir`.
    pub fn start(dir: &Path, scenario: &str) -> Demo {
        let _ = std::fs::remove_dir_all(dir);
        std::fs::create_dir_all(dir).unwrap();
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let formation = root.join("config/triangle/formation.toml");
        let file = dir.join("scenario.toml");
        std::fs::write(
            &file,
            scenario.replace(
                "FORMATION",
                &format!("{:?}", formation.display().to_string()),
            ),
        )
        .unwrap();
        let http = format!("127.0.0.1:{}", crate::common::free_port());
        let out = dir.join("out");
        let child = Command::new(SPFC)
            .args([
                "demo",
                "--quiet",
                "--hold",
                "--station",
                &http,
                "--scenario",
            ])
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .stdout(std::fs::File::create(dir.join("demo.stdout")).unwrap())
            .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
            .stdin(Stdio::null())
            .spawn()
            .unwrap();
        let info_file = out.join("station.json");
        wait_for(Duration::from_secs(30), "station.json", || {
            info_file.exists()
        });
        let info: Value =
            serde_json::from_str(&std::fs::read_to_string(&info_file).unwrap()).unwrap();
        let token = info["token"].as_str().unwrap().to_string();
        let emu_log = std::fs::read_to_string(out.join("lab-emu.log")).unwrap();
        let emu0 = emu_log
            .lines()
            .find_map(|l| l.strip_prefix(lab_emu::CLOCK_LINE))
            .and_then(|v| v.trim().parse::<u64>().ok())
            .unwrap_or_else(|| panic!("no clock line in lab-emu.log: {emu_log}"))
            as f64
            / 1e9;
        Demo {
            child,
            http,
            token,
            out,
            emu0,
        }
    }

    /// `request` with the operator token.
    pub fn control(&self, path: &str, body: &str) -> (u16, String) {
        request(
            &self.http,
            "POST",
            path,
            Some(&format!("Bearer {}", self.token)),
            body,
        )
    }

    pub fn state(&self) -> Value {
        state(&self.http)
    }

    /// SIGINT, then wait (≤ `limit`) for the exit.
    pub fn interrupt(&mut self, limit: Duration) -> Option<ExitStatus> {
        signal(self.child.id() as i32, 2);
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.interrupt(Duration::from_secs(8));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// A raw HTTP request to the station: (status, body).
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    auth: Option<&str>,
    body: &str,
) -> (u16, String) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = auth.map_or(String::new(), |a| format!("Authorization: {a}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut raw = String::new();
    let _ = s.read_to_string(&mut raw);
    let (head, rest) = raw.split_once("\r\n\r\n").unwrap_or((&raw, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let chunked = head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked");
    (
        code,
        if chunked {
            unchunk(rest)
        } else {
            rest.to_string()
        },
    )
}

/// The body of a chunked HTTP/1.1 response (RFC 9112 §7.1): hex size, CRLF, data, CRLF, … 0.
fn unchunk(mut rest: &str) -> String {
    let mut body = String::new();
    while let Some((size, after)) = rest.split_once("\r\n") {
        let n = usize::from_str_radix(size.split(';').next().unwrap_or("").trim(), 16).unwrap_or(0);
        if n == 0 || after.len() < n {
            break;
        }
        body.push_str(&after[..n]);
        rest = after[n..].trim_start_matches("\r\n");
    }
    body
}

pub fn state(addr: &str) -> Value {
    let (code, body) = request(addr, "GET", "/api/state", None, "");
    assert_eq!(code, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

pub fn wait_for(limit: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < limit, "not within {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Every agent in `/api/state` reports `status`.
pub fn all_are(s: &Value, status: &str) -> bool {
    s["agents"]
        .as_array()
        .unwrap()
        .iter()
        .all(|a| a["status"] == status)
}

/// Every agent stands at the end of the plan last sent or heard: parked, its last step's
/// reason end_of_path, on that plan (a robot standing before its start is parked too).
pub fn all_at_the_end(s: &Value) -> bool {
    s["agents"]
        .as_array()
        .unwrap()
        .iter()
        .all(|a| a["status"] == "parked" && a["reason"] == "end_of_path" && a["on_plan"] != false)
}

/// The synchronised-start lines of agent `id`'s log, oldest first.
pub fn start_lines(out: &Path, id: u32) -> Vec<String> {
    std::fs::read_to_string(out.join(format!("agent{id}.log")))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains(spfc_logs::start::MARKER))
        .map(str::to_string)
        .collect()
}
