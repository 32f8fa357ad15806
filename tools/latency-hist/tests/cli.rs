//! End-to-end runs of the `latency-hist` binary: `ping` against `echo` over loopback UDP, the
//! report and plots of the log that ping wrote, and the errors for unusable files.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_latency-hist");

fn tmp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("latency-hist-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Run to completion, killing the child if it outlives `limit`.
fn run(args: &[&str], limit: Duration) -> Output {
    let child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_bounded(child, limit)
}

fn wait_bounded(mut child: Child, limit: Duration) -> Output {
    let deadline = Instant::now() + limit;
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "latency-hist outlived {limit:?}; stdout: {}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Killed on drop, so a failing test never leaves an echo behind.
struct Echo {
    child: Child,
    addr: String,
}

impl Drop for Echo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Start `latency-hist echo` on a free loopback port and read the port from its first line.
fn start_echo() -> Echo {
    let mut child = Command::new(BIN)
        .args(["echo", "--bind", "127.0.0.1:0", "--for", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    // Read the first line on a thread so a silent child cannot hang the test.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx.recv_timeout(Duration::from_secs(10)).unwrap_or_default();
    let addr = line
        .trim()
        .strip_prefix("echo: listening on ")
        .unwrap_or_else(|| panic!("unexpected first line from echo: {line:?}"))
        .to_owned();
    Echo { child, addr }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn ping_echo_on_loopback_logs_every_round_trip_and_reports_it() {
    let dir = tmp_dir("ping");
    let log = dir.join("ping.hlog");
    let echo = start_echo();
    let out = run(
        &[
            "ping",
            "--to",
            &echo.addr,
            "--count",
            "300",
            "--rate",
            "1000",
            "--size",
            "128",
            "--wait",
            "1",
            "--interval",
            "0.1",
            "--log",
            log.to_str().unwrap(),
        ],
        Duration::from_secs(20),
    );
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("sent=300 received=300 lost=0"), "{stdout}");
    assert!(stdout.contains("== rtt: probe round trip"), "{stdout}");

    // The log holds both stages, several 0.1 s intervals, and the counters as a comment.
    let raw = std::fs::read_to_string(&log).unwrap();
    assert!(
        raw.contains("#[probe: sent=300 received=300 lost=0"),
        "{raw}"
    );
    assert!(
        raw.lines().filter(|l| l.starts_with("Tag=rtt,")).count() >= 2,
        "{raw}"
    );

    let png = dir.join("ping.png");
    let svg = dir.join("ping.svg");
    let out = run(
        &[
            "report",
            log.to_str().unwrap(),
            "--json",
            "--png",
            png.to_str().unwrap(),
            "--svg",
            svg.to_str().unwrap(),
        ],
        Duration::from_secs(20),
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The ping's counters come back from the log's comment.
    let note = json["runs"][0]["notes"][0].as_str().unwrap();
    assert!(
        note.contains("probe: sent=300 received=300 lost=0 reordered=0"),
        "{note}"
    );
    let stages = json["runs"][0]["stages"].as_array().unwrap();
    let tags: Vec<&str> = stages.iter().map(|s| s["tag"].as_str().unwrap()).collect();
    assert_eq!(tags, ["rtt", "rtt_half"]);
    for s in stages {
        assert_eq!(s["count"], 300);
        let (p50, p99, max) = (
            s["p50_ns"].as_u64().unwrap(),
            s["p99_ns"].as_u64().unwrap(),
            s["max_ns"].as_u64().unwrap(),
        );
        assert!(0 < p50 && p50 <= p99 && p99 <= max, "{s}");
        let b = &s["buckets"];
        let in_rows: u64 = b["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum();
        assert_eq!(in_rows + b["overflow"].as_u64().unwrap(), 300);
    }
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));

    // The same log through the default command, a window, and a comparison with itself.
    let out = run(
        &[log.to_str().unwrap(), "--from", "0", "--to", "100"],
        Duration::from_secs(10),
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("(overflow)"));
    let out = run(
        &["--compare", log.to_str().unwrap(), log.to_str().unwrap()],
        Duration::from_secs(10),
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let delta = text(&out.stdout);
    let row = delta.lines().find(|l| l.starts_with("B − A")).unwrap();
    assert!(
        row.split_whitespace()
            .skip(3)
            .all(|c| c == "+0" || c == "+0.0"),
        "{row}"
    );
}

#[test]
fn ping_with_no_echo_fails_with_a_clear_error() {
    // A bound socket that never answers; kept open so no parallel test's echo can take its port.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = silent.local_addr().unwrap();
    let out = run(
        &[
            "ping",
            "--to",
            &port.to_string(),
            "--count",
            "5",
            "--rate",
            "100",
            "--wait",
            "0.2",
        ],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stdout).contains("received=0 lost=5"),
        "{}",
        text(&out.stdout)
    );
    assert!(
        text(&out.stderr).contains("no reply from"),
        "{}",
        text(&out.stderr)
    );
}

fn report_error(path: &Path) -> String {
    let out = run(&["report", path.to_str().unwrap()], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stdout));
    let err = text(&out.stderr);
    assert!(
        err.starts_with("error: ") && err.contains(path.to_str().unwrap()),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

#[test]
fn missing_truncated_and_foreign_files_are_one_line_errors() {
    let dir = tmp_dir("bad");
    let err = report_error(&dir.join("missing.hlog"));
    assert!(err.contains("cannot read"), "{err}");

    // A log that ping writes, cut in the middle of its last interval line.
    let echo = start_echo();
    let log = dir.join("good.hlog");
    let out = run(
        &[
            "ping",
            "--to",
            &echo.addr,
            "--count",
            "50",
            "--rate",
            "500",
            "--interval",
            "0.05",
            "--log",
            log.to_str().unwrap(),
        ],
        Duration::from_secs(20),
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bytes = std::fs::read(&log).unwrap();
    let last_tag = bytes.windows(4).rposition(|w| w == b"Tag=").unwrap();
    let cut = dir.join("cut.hlog");
    std::fs::write(&cut, &bytes[..last_tag + 30]).unwrap();
    let err = report_error(&cut);
    assert!(err.contains("truncated"), "{err}");

    let foreign = dir.join("notes.txt");
    std::fs::write(&foreign, "shopping list\neggs\n").unwrap();
    let err = report_error(&foreign);
    assert!(err.contains("not an HdrHistogram interval log"), "{err}");

    let binary = dir.join("plot.png");
    std::fs::write(&binary, b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR\xff\xfe").unwrap();
    let err = report_error(&binary);
    assert!(err.contains("not an HdrHistogram interval log"), "{err}");
}
