//! `spfc identify` against the emulated lab (real processes, the Create on a pty, Motive over
//! UDP): a worn robot (right wheel +1.5 %, left −2 %, 80 ms lag, 0.4 m/s²) whose agent file
//! says a wheel base 4 % too wide is recovered: each wheel's gain within 0.5 %, the lag within
//! 10 %, the wheel base within 1 %, from a drive under 60 s that stays inside a 1.5 m square
//! (ground truth); the `[model]` section written loads as the agent file's. Ctrl-C mid-drive
//! stops the wheels and writes nothing.

mod common;

use common::{Lab, SPFC, read_truth};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The emulator's Create 2 (b = 0.235 m) wears: these are what identify must find.
const GAIN: [f64; 2] = [1.015, 0.98];
const LAG: f64 = 0.08;
const ACCEL: f64 = 0.4;
const WHEEL_BASE: f64 = 0.235;

/// The emulator with the worn robot and its agent file (the wheel base 4 % off, so identify
/// must not just echo it).
struct Emu {
    /// Kept alive (and killed on drop) with the test.
    _lab: Lab,
    dir: PathBuf,
}

impl Emu {
    fn start(name: &str) -> Emu {
        let bias = format!("1:{},{}", GAIN[0] - 1.0, GAIN[1] - 1.0);
        let (lag, accel) = (LAG.to_string(), ACCEL.to_string());
        let lab = Lab::start(
            &format!("identify-{name}"),
            &["0,0,30"],
            &[
                "--wheel-bias",
                &bias,
                "--wheel-lag",
                &lag,
                "--wheel-accel",
                &accel,
            ],
        );
        let dir = lab.dir.clone();
        std::fs::write(
            dir.join("agent1.toml"),
            format!(
                "[agent]\nid = 1\n\n[robot]\nport = \"{}\"\nwheel_base = 0.245\n\n[mocap]\n\
                 server = \"127.0.0.1:{}\"\n\n[log]\ndir = \"{}\"\n\n[path]\n\
                 from = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n",
                dir.join("create1").display(),
                lab.cmd_port,
                dir.join("logs").display()
            ),
        )
        .unwrap();
        Emu { _lab: lab, dir }
    }

    fn identify(&self) -> Command {
        let mut c = Command::new(SPFC);
        c.args(["identify", "--config"])
            .arg(self.dir.join("agent1.toml"))
            .arg("--out")
            .arg(self.dir.join("model.toml"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    }
}

#[test]
fn identify_recovers_a_worn_robot_inside_its_square() {
    let emu = Emu::start("worn");
    let t0 = Instant::now();
    let out = emu.identify().output().unwrap();
    let took = t0.elapsed().as_secs_f64();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(out.status.success(), "{err}");
    assert!(took < 60.0, "identify took {took:.1} s");
    let text = std::fs::read_to_string(emu.dir.join("model.toml")).unwrap();
    let png = std::fs::read(emu.dir.join("model.png")).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );
    if std::env::var_os("SPFC_IDENTIFY_PLOT").is_some() {
        std::fs::copy(emu.dir.join("model.png"), "target/identify.png").unwrap();
    }
    let t: toml::Table = text.parse().unwrap();
    let m = t["model"].as_table().unwrap();
    let f = |k: &str| m[k].as_float().unwrap();
    let rel = |got: f64, want: f64| (got - want).abs() / want;
    let (gr, gl, lag, b) = (f("gain_right"), f("gain_left"), f("lag"), f("wheel_base"));
    eprintln!(
        "identified in {took:.1} s: gains {gr:.4} / {gl:.4} (true {} / {}), lag {:.1} ms (true \
         {:.0}), wheel base {b:.4} m (true {WHEEL_BASE}), accel {:.3} (true {ACCEL})",
        GAIN[0],
        GAIN[1],
        lag * 1e3,
        LAG * 1e3,
        f("accel")
    );
    assert!(rel(gr, GAIN[0]) <= 0.005, "right gain {gr}");
    assert!(rel(gl, GAIN[1]) <= 0.005, "left gain {gl}");
    assert!(rel(lag, LAG) <= 0.10, "lag {lag}");
    assert!(rel(b, WHEEL_BASE) <= 0.01, "wheel base {b}");
    // Inside the 1.5 m square around its start (ground truth).
    let truth: Vec<_> = read_truth(&emu.dir.join("truth.csv"))
        .into_iter()
        .filter(|r| r.robot == 1)
        .collect();
    let (x0, y0) = (truth[0].x, truth[0].y);
    let far = truth
        .iter()
        .map(|r| (r.x - x0).abs().max((r.y - y0).abs()))
        .fold(0.0, f64::max);
    eprintln!("farthest from the start along x or y: {far:.3} m");
    assert!(far < 0.75, "{far} m");
    assert_eq!(truth.last().unwrap().cmd, [0.0, 0.0], "left driving");
    // The section loads as the agent file's `[model]`.
    let agent = std::fs::read_to_string(emu.dir.join("agent1.toml")).unwrap();
    let with = emu.dir.join("with-model.toml");
    std::fs::write(&with, format!("{agent}\n{text}")).unwrap();
    let check = Command::new(SPFC).arg("check").arg(&with).output().unwrap();
    assert!(
        check.status.success(),
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
}

#[test]
fn ctrl_c_mid_drive_stops_the_wheels_and_writes_nothing() {
    let emu = Emu::start("ctrl-c");
    let mut child = emu.identify().spawn().unwrap();
    std::thread::sleep(Duration::from_secs(5));
    let asked = Instant::now();
    // SAFETY: kill(2) on our own child.
    unsafe { kill(child.id() as i32, 2) };
    let status = child.wait().unwrap();
    let mut err = String::new();
    let _ = std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err);
    eprintln!("{err}");
    assert!(!status.success(), "{status}");
    assert!(err.contains("interrupted"), "{err}");
    assert!(!emu.dir.join("model.toml").exists());
    assert!(asked.elapsed() < Duration::from_secs(3));
    // The emulator writes its truth from a thread of its own: give it a moment, then the
    // robot stands (commanded 0 in the newest rows).
    std::thread::sleep(Duration::from_millis(500));
    let truth = read_truth(&emu.dir.join("truth.csv"));
    let last = truth.iter().rev().find(|r| r.robot == 1).unwrap();
    assert_eq!(last.cmd, [0.0, 0.0], "{last:?}");
}

unsafe extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}
