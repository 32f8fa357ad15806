//! End to end on loopback: one `spfc lab-emu` process streams NatNet (multicast or unicast,
//! 3.1 or 4.1), another `spfc mocap --json --count 100` decodes it; poses equal the
//! emulator's ground truth (static robots at their `--start` poses) within the noise.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

const SPFC: &str = env!("CARGO_BIN_EXE_spfc");

/// Kills the emulator when the test ends, however it ends.
struct Emu(Child);
impl Drop for Emu {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

use spfc_test_support::free_port;

/// Start `spfc lab-emu` with `args` and wait (≤ 10 s) for its "ready" line.
fn lab_emu(args: &[String]) -> Emu {
    let mut child = Command::new(SPFC)
        .arg("lab-emu")
        .args(["--duration", "30"]) // never outlives a stuck test
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let emu = Emu(child);
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut seen = Vec::new();
    loop {
        match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(l) if l.contains("lab-emu: ready") => return emu,
            Ok(l) => seen.push(l),
            Err(e) => panic!("lab-emu not ready ({e}): {seen:?}"),
        }
    }
}

/// Run `spfc mocap ARGS` to completion within `limit`; returns stdout lines.
fn mocap(args: &[String], limit: Duration) -> Vec<serde_json::Value> {
    let child = Command::new(SPFC)
        .arg("mocap")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || tx.send(child.wait_with_output()));
    let out = match rx.recv_timeout(limit) {
        Ok(o) => o.unwrap(),
        Err(_) => {
            let _ = Command::new("kill").arg(pid.to_string()).status();
            panic!("spfc mocap {args:?} did not finish within {limit:?}");
        }
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Robot starts (x, y, heading°) in the floor frame, as given to `--start`.
const STARTS: [(f64, f64, f64); 3] = [(1.0, 2.0, 30.0), (-0.5, 0.25, -120.0), (2.5, -1.5, 179.0)];
const HEIGHT: f64 = 0.08;

/// Check 100 frames against the truth: with Y up, Motive (x, y, z) = (X, height, −Y) and the
/// yaw about +Y is the heading (`spfc_hal::natnet::axes`); with Z up, (X, Y, height).
/// Tolerance 6 σ (σ = 0.5 mm position; heading: 0.05° per axis).
fn check(frames: &[serde_json::Value], z_up: bool, allow_invalid: bool) -> usize {
    assert_eq!(frames.len(), 100);
    let numbers: Vec<i64> = frames
        .iter()
        .map(|f| f["frame"].as_i64().unwrap())
        .collect();
    assert!(
        numbers.windows(2).all(|w| w[1] > w[0]),
        "frame numbers increase"
    );
    let mut invalid = 0;
    for f in frames {
        let bodies = f["bodies"].as_array().unwrap();
        assert_eq!(bodies.len(), STARTS.len());
        for (i, (b, &(x, y, h))) in bodies.iter().zip(&STARTS).enumerate() {
            assert_eq!(b["id"].as_i64(), Some(i as i64 + 1));
            assert_eq!(
                b["name"].as_str(),
                Some(format!("create{}", i + 1).as_str())
            );
            if !b["valid"].as_bool().unwrap() {
                invalid += 1;
                assert!(allow_invalid, "{b}");
                continue;
            }
            let get = |k: &str| b[k].as_f64().unwrap();
            let want = if z_up {
                [x, y, HEIGHT]
            } else {
                [x, HEIGHT, -y]
            };
            for (k, w) in ["x", "y", "z"].iter().zip(want) {
                assert!((get(k) - w).abs() < 0.003, "{k}: {} vs {w} in {b}", get(k));
            }
            let d = (get("yaw") - h.to_radians() + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                d.abs() < 0.3f64.to_radians(),
                "yaw {} vs {h}°",
                get("yaw").to_degrees()
            );
            let qn: f64 = ["qx", "qy", "qz", "qw"]
                .iter()
                .map(|k| get(k).powi(2))
                .sum();
            assert!((qn - 1.0).abs() < 1e-5);
        }
    }
    invalid
}

fn starts() -> Vec<String> {
    // `--start=` form: a value starting with '-' would otherwise read as a flag.
    STARTS
        .iter()
        .map(|(x, y, h)| format!("--start={x},{y},{h}"))
        .collect()
}

fn run(version: &str, unicast: bool, z_up: bool, faults: bool) -> usize {
    let (cmd, data) = (free_port(), free_port());
    let mut emu_args = starts();
    // Each run its own pty folder: parallel emulators sharing the default one race on the
    // `createN` symlinks.
    let pty_dir =
        std::env::temp_dir().join(format!("spfc-natnet-e2e-{}-{cmd}", std::process::id()));
    emu_args.extend(["--pty-dir".to_string(), pty_dir.display().to_string()]);
    emu_args.extend(s(&[
        "--mocap-version",
        version,
        "--mocap-up",
        if z_up { "z" } else { "y" },
    ]));
    emu_args.extend([
        "--mocap-command-port".into(),
        cmd.to_string(),
        "--mocap-data-port".into(),
        data.to_string(),
    ]);
    emu_args.extend(["--mocap-height".into(), HEIGHT.to_string()]);
    if faults {
        // A body hidden for the whole run, and 20 % tracking-lost frames: streamed, not valid.
        emu_args.extend(s(&[
            "--mocap-lost",
            "0.2",
            "--mocap-drop",
            "0.1",
            "--mocap-hide",
            "create3:0:60",
        ]));
    } else {
        emu_args.extend(s(&["--mocap-lost", "0", "--mocap-drop", "0"]));
    }
    if unicast {
        emu_args.push("--mocap-unicast".into());
    }
    let _emu = lab_emu(&emu_args);
    let mut m = s(&[
        "--json",
        "--count",
        "100",
        "--timeout",
        "5",
        "--up",
        if z_up { "z" } else { "y" },
    ]);
    m.extend(["--server".into(), format!("127.0.0.1:{cmd}")]);
    if unicast {
        m.push("--unicast".into());
    } else {
        m.extend(s(&["--multicast", "239.255.42.99", "--iface", "127.0.0.1"]));
        m.extend(["--data-port".into(), data.to_string()]);
    }
    let frames = mocap(&m, Duration::from_secs(15));
    check(&frames, z_up, faults)
}

#[test]
fn multicast_natnet41_poses_equal_truth() {
    assert_eq!(run("4.1", false, false, false), 0);
}

#[test]
fn multicast_natnet31_poses_equal_truth() {
    assert_eq!(run("3.1", false, false, false), 0);
}

#[test]
fn unicast_natnet41_z_up_poses_equal_truth() {
    assert_eq!(run("4.1", true, true, false), 0);
}

#[test]
fn hidden_and_lost_bodies_are_streamed_as_untracked() {
    let invalid = run("4.1", false, false, true);
    // create3 hidden in all 100 frames, plus ≈ 20 % of the 200 others (binomial, 6 σ ≈ 34).
    assert!(
        (100 + 6..=100 + 74).contains(&invalid),
        "{invalid} untracked bodies"
    );
}
