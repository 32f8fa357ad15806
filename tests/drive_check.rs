//! `spfc doctor --drive-check` against the emulated lab (real processes, the Create on a pty,
//! Motive over UDP): it passes on a right set-up and names each set-up mistake the emulator
//! streams on purpose (another robot's body id, a wrong up axis, a mirrored frame, swapped
//! wheels, a rotated rigid body) with its fix; the robot is left stopped every time; Ctrl-C
//! and a fault (a bump) in the middle of the drive stop the wheels at once.

mod common;

use common::{SPFC, Truth, free_port, read_truth, wait_bounded};
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Mutex, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// One drive at a time: the checks are timed (10 ms legs) and the machine has two cores.
static ONE: Mutex<()> = Mutex::new(());

/// The emulator with two Creates: robot 1 at (0, 0, 60°) drives, robot 2 stands at
/// (1, 0.5, 0). Killed and its folder removed on drop.
struct Emu {
    child: Child,
    stdin: Option<ChildStdin>,
    dir: PathBuf,
    epoch_unix_ns: u64,
}

impl Emu {
    fn start(name: &str, extra: &[&str]) -> Emu {
        let dir = std::env::temp_dir().join(format!("spfc-drive-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let cmd_port = free_port();
        let mut child = Command::new(SPFC)
            .args([
                "lab-emu",
                "--duration",
                "120",
                "--start=0,0,60",
                "--start=1,0.5,0",
            ])
            .arg("--pty-dir")
            .arg(&dir)
            .arg("--truth-csv")
            .arg(dir.join("truth.csv"))
            .args(["--mocap-command-port", &cmd_port.to_string()])
            .args(["--mocap-data-port", &free_port().to_string()])
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let err = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        let mut epoch_unix_ns = 0;
        loop {
            match rx.recv_timeout(Duration::from_secs(10)) {
                Ok(l) if l.contains("lab-emu: ready") => break,
                Ok(l) => {
                    if let Some(ns) = l.strip_prefix(lab_emu::CLOCK_LINE) {
                        epoch_unix_ns = ns.trim().parse().unwrap();
                    }
                }
                Err(e) => panic!("lab-emu not ready: {e}"),
            }
        }
        // The agent file names Motive's command address and nothing else about the stream.
        std::fs::write(
            dir.join("agent1.toml"),
            format!(
                "[agent]\nid = 1\n\n[robot]\nport = \"{}\"\n\n[mocap]\nserver = \"127.0.0.1:{cmd_port}\"\n\n\
                 [log]\ndir = \"{}\"\n\n[path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n",
                dir.join("create1").display(),
                dir.join("logs").display()
            ),
        )
        .unwrap();
        Emu {
            stdin: child.stdin.take(),
            child,
            dir,
            epoch_unix_ns,
        }
    }

    fn doctor(&self) -> Command {
        let mut c = Command::new(SPFC);
        c.args(["doctor", "--json", "--drive-check", "--config"])
            .arg(self.dir.join("agent1.toml"))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        c
    }

    fn robot1(&self) -> Vec<Truth> {
        read_truth(&self.dir.join("truth.csv"))
            .into_iter()
            .filter(|r| r.robot == 1)
            .collect()
    }

    /// Emulator time of `unix_ns`.
    fn t(&self, unix_ns: u64) -> f64 {
        (unix_ns as f64 - self.epoch_unix_ns as f64) / 1e9
    }
}

impl Drop for Emu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// The drive check's verdict (status, detail, fix) and the exit code.
fn verdict(out: std::process::Output) -> (String, String, String, i32) {
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"));
    let c = v["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == "drive check")
        .unwrap_or_else(|| panic!("no drive check in {v}"))
        .clone();
    let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
    eprintln!("{}: {} — fix: {}", s("status"), s("detail"), s("fix"));
    (
        s("status"),
        s("detail"),
        s("fix"),
        out.status.code().unwrap_or(-1),
    )
}

fn check_on(name: &str, extra: &[&str]) -> (String, String, String, i32) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let emu = Emu::start(name, extra);
    let child = emu.doctor().spawn().unwrap();
    let pid = child.id();
    let watchdog = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(60));
        // SAFETY: kill(2) on our own child's pid (a no-op if it has exited and not been reused).
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    });
    let out = child.wait_with_output().unwrap();
    drop(watchdog);
    let r = verdict(out);
    // Whatever the verdict, the robot is left stopped and out of Safe.
    std::thread::sleep(Duration::from_millis(300));
    let last = *emu.robot1().last().unwrap();
    assert!(
        last.v.abs() < 0.005 && last.w.abs() < 0.02 && last.mode <= 1,
        "robot left {last:?}"
    );
    r
}

#[test]
fn a_right_set_up_passes() {
    let (status, detail, _, code) = check_on("right", &[]);
    assert_eq!((status.as_str(), code), ("ok", 0), "{detail}");
    assert!(detail.contains("body 1 is this robot"), "{detail}");
    // It drove the few centimetres it said.
    assert!(
        detail.contains("Motive saw body 1 (\"create1\") move 8."),
        "{detail}"
    );
}

#[test]
fn another_robots_body_is_named() {
    let (status, detail, fix, code) = check_on("swap", &["--mocap-body", "create1:swap:create2"]);
    assert_eq!((status.as_str(), code), ("fail", 1));
    assert!(detail.starts_with("another robot's body"), "{detail}");
    assert!(fix.contains(r#"set agent.rigid_body = "create2""#), "{fix}");
}

#[test]
fn a_wrong_up_axis_is_named() {
    let (status, detail, fix, _) = check_on("up", &["--mocap-up", "z"]);
    assert_eq!(status, "fail");
    assert!(detail.starts_with("wrong up axis"), "{detail}");
    assert!(fix.contains(r#"mocap.up_axis = "z""#), "{fix}");
}

#[test]
fn a_mirrored_frame_is_named() {
    let (status, detail, fix, _) = check_on("mirror", &["--mocap-body", "1:mirrored"]);
    assert_eq!(status, "fail");
    assert!(detail.starts_with("mirrored frame"), "{detail}");
    assert!(fix.contains("Ground Plane"), "{fix}");
}

#[test]
fn swapped_wheels_are_named() {
    let (status, detail, fix, _) = check_on("wheels", &["--wheels-swapped", "1"]);
    assert_eq!(status, "fail");
    assert!(detail.starts_with("wheels swapped"), "{detail}");
    assert!(fix.contains("motor"), "{fix}");
}

#[test]
fn a_rotated_rigid_body_is_named_with_its_angle() {
    let (status, detail, fix, _) = check_on("rotated", &["--mocap-body", "create1:rotated:45"]);
    assert_eq!(status, "fail");
    assert!(
        detail.starts_with("rigid body rotated on the robot: its +x points 45° left"),
        "{detail}"
    );
    assert!(fix.contains("by -45°"), "{fix}");
}

/// Start the check, wait until robot 1 drives, then `interrupt`; returns the verdict, the
/// emulator time of the interruption and robot 1's truth.
fn interrupted(
    name: &str,
    extra: &[&str],
    interrupt: impl FnOnce(&mut Emu, u32),
) -> ((String, String, String, i32), f64, Vec<Truth>) {
    interrupted_after(name, extra, |_| {}, interrupt)
}

/// [`interrupted`], with `prepare` run on the emulator's folder before the check starts.
fn interrupted_after(
    name: &str,
    extra: &[&str],
    prepare: impl FnOnce(&std::path::Path),
    interrupt: impl FnOnce(&mut Emu, u32),
) -> ((String, String, String, i32), f64, Vec<Truth>) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let mut emu = Emu::start(name, extra);
    prepare(&emu.dir);
    let mut child = emu.doctor().spawn().unwrap();
    let t0 = Instant::now();
    loop {
        let driving = emu.robot1().last().is_some_and(|r| r.v > 0.05);
        if driving {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "robot 1 never drove"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let at = emu.t(unix_ns());
    interrupt(&mut emu, child.id());
    wait_bounded(&mut child, Duration::from_secs(10), "spfc doctor");
    let mut out = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let v = verdict(std::process::Output {
        status: child.wait().unwrap(),
        stdout: out.into_bytes(),
        stderr: Vec::new(),
    });
    std::thread::sleep(Duration::from_millis(300));
    (v, at, emu.robot1())
}

/// The wheel commands are 0 within `limit` s of `at`, and stay 0.
fn stopped_within(truth: &[Truth], at: f64, limit: f64) {
    let zero = truth
        .iter()
        .find(|r| r.t >= at && r.cmd == [0.0, 0.0])
        .unwrap_or_else(|| panic!("the wheels were never stopped after t = {at}"));
    eprintln!("wheels commanded 0 {:.0} ms after", (zero.t - at) * 1e3);
    assert!(zero.t - at <= limit, "stopped {:.3} s after", zero.t - at);
    assert!(
        truth
            .iter()
            .filter(|r| r.t >= zero.t)
            .all(|r| r.cmd == [0.0, 0.0]),
        "driven again after the stop"
    );
}

#[test]
fn ctrl_c_in_the_drive_stops_the_wheels() {
    let ((status, detail, _, code), at, truth) = interrupted("sigint", &[], |_, pid| {
        // SAFETY: kill(2) on our own running child.
        unsafe { libc::kill(pid as i32, libc::SIGINT) };
    });
    assert_eq!((status.as_str(), code), ("fail", 1));
    assert!(
        detail.contains("stopped: interrupted (Ctrl-C or SIGTERM)"),
        "{detail}"
    );
    stopped_within(&truth, at, 0.1);
    assert!(truth.last().unwrap().mode <= 1, "left in Safe");
}

#[test]
fn a_bump_in_the_drive_stops_the_wheels() {
    // The bump starts when the test announces the fault clock's zero, once the robot drives.
    let extra = ["--faults-after-start", "--fault", "1:bump:0"];
    let ((status, detail, _, _), at, truth) = interrupted("bump", &extra, |emu, _| {
        let mut s = emu.stdin.take().unwrap();
        writeln!(s, "start {}", unix_ns()).unwrap();
        s.flush().unwrap();
        std::mem::forget(s); // closing stdin is not part of the fault
    });
    assert_eq!(status, "fail");
    assert!(
        detail.contains("stopped: the robot reported a bump"),
        "{detail}"
    );
    stopped_within(&truth, at, 0.15);
}

#[test]
fn the_stations_stop_all_in_the_drive_stops_the_wheels() {
    // A formation of the lab's own keys with this agent at a free address: `spfc stop` sends
    // the stop-all there, as to a running agent.
    let prepare = |dir: &std::path::Path| {
        let out = Command::new(SPFC)
            .args(["keygen", "--formation"])
            .arg(dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::write(
            dir.join("formation.toml"),
            format!(
                "name = \"pair\"\nkey_file = \"formation.key\"\nstation_key = \"station.pub\"\n\
                 [agents.1]\ndelta_s = 0.0\naddress = \"127.0.0.1:{}\"\nneighbours = [2]\n\
                 [agents.2]\ndelta_s = -0.6\naddress = \"127.0.0.1:{}\"\nneighbours = [1]\n",
                free_port(),
                free_port()
            ),
        )
        .unwrap();
        let agent = dir.join("agent1.toml");
        let text = std::fs::read_to_string(&agent).unwrap();
        std::fs::write(
            &agent,
            format!("{text}\n[formation]\nfile = \"formation.toml\"\n"),
        )
        .unwrap();
    };
    let ((status, detail, _, _), at, truth) =
        interrupted_after("stopall", &[], prepare, |emu, _| {
            // It repeats the stop for a second; reaped on a thread of its own.
            let formation = emu.dir.join("formation.toml");
            std::thread::spawn(move || {
                Command::new(SPFC)
                    .args(["stop", "--formation"])
                    .arg(formation)
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .status()
            });
        });
    assert_eq!(status, "fail");
    assert!(
        detail.contains("stopped: the station's stop-all"),
        "{detail}"
    );
    stopped_within(&truth, at, 0.15);
}

#[test]
fn motive_losing_the_body_in_the_drive_stops_the_wheels() {
    // Body 1 hidden from the moment the test announces the fault clock's zero.
    let extra = ["--faults-after-start", "--mocap-hide", "create1:0:100"];
    let ((status, detail, _, _), at, truth) = interrupted("hidden", &extra, |emu, _| {
        let mut s = emu.stdin.take().unwrap();
        writeln!(s, "start {}", unix_ns()).unwrap();
        s.flush().unwrap();
        std::mem::forget(s);
    });
    assert_eq!(status, "fail");
    assert!(
        detail.contains("stopped: Motive did not track body 1 for 500 ms"),
        "{detail}"
    );
    // 0.5 s of silence, plus the 5 ms of frame latency, one 10 ms step, one 5 ms truth tick
    // and scheduling on a shared machine (the forward leg would have ended at 0.7 s).
    stopped_within(&truth, at, 0.6);
}
