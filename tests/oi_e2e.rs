//! End to end over real pseudo-terminals: the `spfc_hal::oi::Create` driver (in process, or
//! `spfc base` as a process) against the emulated Create of `spfc lab-emu`, with the
//! emulator's `--truth-csv` as ground truth. Every wait is bounded.

use lab_emu::creates::TICK_S;
use lab_emu::creates::motion::{self, Wheels};
use lab_emu::truth::Row;
use spfc_hal::base::{Base, BaseError as _, BaseErrorKind, BaseState, OiMode};
use spfc_hal::oi::{Create, Model, Settings};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Emu {
    child: Child,
    dir: PathBuf,
}

impl Emu {
    fn start(name: &str, extra: &[&str]) -> Emu {
        let dir = std::env::temp_dir().join(format!("spfc-oi-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut args: Vec<String> = [
            "lab-emu",
            "--start",
            "0,0,0",
            "--duration",
            "40",
            "--pty-dir",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.push(dir.display().to_string());
        args.push("--truth-csv".into());
        args.push(dir.join("truth.csv").display().to_string());
        args.extend(extra.iter().map(|s| s.to_string()));
        let child = Command::new(env!("CARGO_BIN_EXE_spfc"))
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let emu = Emu { child, dir };
        let t0 = Instant::now();
        while std::fs::read_link(emu.port()).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "emulator pty did not appear"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        emu
    }

    fn port(&self) -> PathBuf {
        self.dir.join("create1")
    }

    fn rows(&self) -> Vec<Row> {
        lab_emu::truth::read(&self.dir.join("truth.csv"))
    }

    fn last(&self) -> Row {
        *self.rows().last().expect("truth CSV has rows")
    }
}

impl Drop for Emu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn open(emu: &Emu) -> Create {
    Create::open(Settings::new(emu.port(), Model::Create2)).expect("start-up")
}

/// Call `drive(v, w)` + `poll` at 100 Hz for `secs`.
fn drive_for(c: &mut Create, v: f64, w: f64, secs: f64) -> BaseState {
    let t0 = Instant::now();
    let mut s = c.poll().unwrap();
    while t0.elapsed().as_secs_f64() < secs {
        c.drive(v, w).unwrap();
        std::thread::sleep(Duration::from_millis(10));
        s = c.poll().unwrap();
    }
    s
}

/// Stop, then poll until the emulated robot has been still for 0.2 s (bounded at 3 s).
fn settle(c: &mut Create, emu: &Emu) -> BaseState {
    c.stop().unwrap();
    let t0 = Instant::now();
    loop {
        let s = c.poll().unwrap();
        let rows = emu.rows();
        let n = rows.len();
        let still = n > 40 && rows[n - 40..].iter().all(|r| r.wheel == [0.0, 0.0]);
        if still {
            // Let the frames of the still robot arrive.
            std::thread::sleep(Duration::from_millis(60));
            return c.poll().unwrap();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "robot did not stop: {:?}",
            rows.last()
        );
        let _ = s;
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Replay the emulator's recorded commands through the motion model (same tick splitting as
/// the emulator) and return the wheel-averaged distance and heading change it predicts.
fn replay(rows: &[Row]) -> (f64, f64) {
    let p = motion::Params::new(Model::Create2.wheel_base_m());
    let mut w = Wheels::default();
    let (mut d, mut th) = (0.0, 0.0);
    for k in 1..rows.len() {
        let dt = (rows[k].t - rows[k - 1].t).clamp(0.0, 0.1);
        let steps = (dt / TICK_S).ceil().max(1.0) as usize;
        let h = dt / steps as f64;
        for _ in 0..steps {
            let s = w.step(rows[k].cmd, h, &p, false);
            let (v, om) = motion::body_velocity(s, &p);
            d += v * h;
            th += om * h;
        }
    }
    (d, th)
}

fn unwrapped_heading_change(rows: &[Row]) -> f64 {
    use std::f64::consts::PI;
    rows.windows(2)
        .map(|w| (w[1].theta - w[0].theta + PI).rem_euclid(2.0 * PI) - PI)
        .sum()
}

#[test]
fn startup_reaches_safe() {
    let emu = Emu::start("safe", &[]);
    let mut c = open(&emu);
    let s = c.poll().unwrap();
    assert!(s.connected);
    assert_eq!(s.mode, OiMode::Safe);
    assert!(s.voltage_v > 13.0 && s.capacity_ah > 2.0, "{s:?}");
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(emu.last().mode, 2, "emulator agrees the robot is in Safe");
}

#[test]
fn straight_0_2_m_s_for_2_s_matches_model_and_truth() {
    let emu = Emu::start("straight", &[]);
    let mut c = open(&emu);
    let d0 = c.poll().unwrap().distance_m;
    let r0 = emu.last();
    drive_for(&mut c, 0.2, 0.0, 2.0);
    let s = settle(&mut c, &emu);
    let rows = emu.rows();
    let r1 = *rows.last().unwrap();
    let truth = ((r1.x - r0.x).powi(2) + (r1.y - r0.y).powi(2)).sqrt();
    let odo = s.distance_m - d0;
    // Hand calculation: 2 s at 0.2 m/s = 0.40 m; the 0.4 s ramp up costs 0.04 m and the ramp
    // down gives it back, likewise the lag: ≈ 0.40 m, within the test's command timing jitter.
    assert!((truth - 0.40).abs() < 0.03, "truth {truth}");
    let (model_d, _) = replay(&rows);
    assert!(
        (truth - model_d).abs() <= 0.005 * model_d,
        "truth {truth} vs motion model {model_d}"
    );
    assert!(
        (odo - truth).abs() <= 0.02 * truth,
        "odometry {odo} vs truth {truth}"
    );
    assert_eq!(s.bad_checksums, 0);
    eprintln!(
        "figure straight: truth {truth:.4} m, motion model {model_d:.4} m ({:+.2} %), odometry {odo:.4} m ({:+.2} %)",
        (truth / model_d - 1.0) * 100.0,
        (odo / truth - 1.0) * 100.0
    );
}

#[test]
fn spin_in_place_angle_within_2_degrees() {
    let emu = Emu::start("spin", &[]);
    let mut c = open(&emu);
    let a0 = c.poll().unwrap().angle_rad;
    let n0 = emu.rows().len();
    drive_for(&mut c, 0.0, 1.0, 2.0);
    let s = settle(&mut c, &emu);
    let rows = emu.rows();
    let truth = unwrapped_heading_change(&rows[n0 - 1..]);
    let odo = s.angle_rad - a0;
    assert!(truth > 1.6, "spun only {truth} rad");
    assert!(
        (odo - truth).abs() < 2f64.to_radians(),
        "odometry {odo} vs truth {truth}"
    );
    let (_, model_th) = replay(&rows);
    assert!(
        (truth - model_th).abs() < 0.01,
        "truth {truth} vs motion model {model_th}"
    );
    let r = rows.last().unwrap();
    assert!(
        r.x.abs() < 1e-6 && r.y.abs() < 1e-6,
        "spin in place moved {r:?}"
    );
    eprintln!(
        "figure spin: truth {:.3}°, motion model {:.3}°, odometry {:.3}° (error {:+.3}°)",
        truth.to_degrees(),
        model_th.to_degrees(),
        odo.to_degrees(),
        (odo - truth).to_degrees()
    );
}

#[test]
fn wheel_drop_makes_driver_report_passive_and_stop() {
    let emu = Emu::start("drop", &["--fault", "1:wheeldrop:2.5"]);
    let mut c = open(&emu);
    let t0 = Instant::now();
    let mut dropped_at = None;
    while t0.elapsed() < Duration::from_secs(8) {
        let _ = c.drive(0.2, 0.0);
        let s = c.poll().unwrap();
        if s.wheel_drop && s.mode == OiMode::Passive {
            dropped_at = Some(Instant::now());
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(dropped_at.is_some(), "driver never reported the wheel drop");
    eprintln!(
        "figure wheeldrop: reported {:.3} s after start",
        dropped_at.unwrap().duration_since(t0).as_secs_f64()
    );
    // The executive keeps asking to drive; the driver keeps the wheels at 0 and leaves the
    // robot in Passive.
    let s = drive_for(&mut c, 0.2, 0.0, 0.5);
    assert_eq!(s.mode, OiMode::Passive);
    assert_eq!((s.requested_right_mps, s.requested_left_mps), (0.0, 0.0));
    let rows = emu.rows();
    let after: Vec<_> = rows.iter().rev().take(80).collect();
    assert!(
        after.iter().all(|r| r.mode == 1 && r.cmd == [0.0, 0.0]),
        "{:?}",
        after[0]
    );
    assert!(
        rows.iter().any(|r| r.cmd[0] > 0.19),
        "it was driving before the drop"
    );
}

#[test]
fn unplug_detected_and_driving_again_within_2_s_of_replug() {
    let emu = Emu::start("unplug", &["--fault", "1:unplug:2:2"]);
    let mut c = open(&emu);
    let target = emu.port().read_link().unwrap();
    let t0 = Instant::now();
    let (mut lost, mut replug, mut driving) = (None, None, None);
    while t0.elapsed() < Duration::from_secs(12) && driving.is_none() {
        // The loss is reported once, by whichever call meets it first.
        let r = c.drive(0.1, 0.0);
        if let Err(e) = &r
            && e.kind() == BaseErrorKind::Disconnected
            && replug.is_none()
            && lost.is_none()
            && c.state().reconnects == 0
            && !c.state().connected
        {
            lost = Some(Instant::now());
        }
        match c.poll() {
            Err(e) if e.kind() == BaseErrorKind::Disconnected => {
                lost.get_or_insert(Instant::now());
            }
            Err(e) => panic!("unexpected error {e}"),
            Ok(s) => {
                if replug.is_some()
                    && s.connected
                    && s.mode == OiMode::Safe
                    && (s.requested_right_mps - 0.1).abs() < 1e-9
                {
                    driving = Some(Instant::now());
                }
            }
        }
        if lost.is_some() && replug.is_none() && emu.port().read_link().is_ok() {
            replug = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let lost = lost.expect("unplug never reported");
    let replug = replug.expect("emulator never re-plugged");
    let driving = driving.expect("not driving again after re-plug");
    assert!(lost.duration_since(t0) < Duration::from_secs(4));
    let gap = driving.duration_since(replug);
    assert!(
        gap < Duration::from_secs(2),
        "driving again {gap:?} after re-plug"
    );
    eprintln!(
        "figure unplug: detected {:.3} s after start, driving again {:.3} s after re-plug",
        lost.duration_since(t0).as_secs_f64(),
        gap.as_secs_f64()
    );
    assert_eq!(c.state().reconnects, 1);
    let _ = target;
}

#[test]
fn driver_survives_garbage_corrupt_and_dropped_bytes() {
    let emu = Emu::start(
        "noise",
        &[
            "--fault",
            "1:garbage:1:3",
            "--fault",
            "1:corrupt:1.5:1.8",
            "--fault",
            "1:drop:2.2:2.5",
        ],
    );
    let mut c = open(&emu);
    let s = drive_for(&mut c, 0.05, 0.0, 3.5);
    assert!(s.connected && s.mode == OiMode::Safe, "{s:?}");
    assert!(s.bad_checksums > 0, "corruption not seen: {s:?}");
    assert!(s.skipped_bytes > 100, "garbage not seen: {s:?}");
    assert!(s.frames_good > 150);
    assert_eq!(s.reconnects, 0);
}

#[test]
fn sigterm_on_spfc_base_leaves_robot_stopped_and_off() {
    let emu = Emu::start("sigterm", &[]);
    let mut base = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(["base", "--port"])
        .arg(emu.port())
        .args(["--model", "create2", "--drive", "0.2,0", "--for", "10"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !emu.rows().iter().any(|r| r.wheel[0] > 0.15) {
        assert!(
            t0.elapsed() < Duration::from_secs(8),
            "spfc base never drove the robot"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let st = Command::new("kill")
        .args(["-TERM", &base.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let t1 = Instant::now();
    let status = loop {
        if let Some(s) = base.try_wait().unwrap() {
            break s;
        }
        if t1.elapsed() > Duration::from_secs(3) {
            let _ = base.kill();
            panic!("spfc base did not exit on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "{status:?}");
    // 0.2 m/s decelerates to 0 in 0.4 s (0.5 m/s²) plus the 50 ms lag.
    std::thread::sleep(Duration::from_millis(800));
    let r = emu.last();
    assert!(r.mode <= 1, "robot left in mode {}", r.mode);
    assert_eq!(r.cmd, [0.0, 0.0]);
    assert_eq!(r.wheel, [0.0, 0.0]);
    assert!(r.v.abs() < 1e-9);
}

#[test]
fn spfc_base_json_prints_one_object_per_frame() {
    let emu = Emu::start("json", &[]);
    let out = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(["base", "--port"])
        .arg(emu.port())
        .args(["--json", "--for", "0.5"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let objs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // 0.5 s at one frame per 15 ms ≈ 33 frames.
    assert!(objs.len() > 15, "{} objects", objs.len());
    assert_eq!(objs[0]["mode"], "safe");
    assert!(objs[0]["voltage_v"].as_f64().unwrap() > 13.0);
    assert!(
        objs.iter()
            .all(|o| o.get("encoder_left").is_some() && o.get("wheel_drop").is_some())
    );
    let frames: Vec<u64> = objs
        .iter()
        .map(|o| o["frames_good"].as_u64().unwrap())
        .collect();
    assert!(frames.windows(2).all(|w| w[1] > w[0]));
}

#[test]
fn spfc_base_rejects_missing_port_with_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(["base", "--port", "/nonexistent/create1", "--for", "0.1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/create1"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(["base", "--port", "/dev/null", "--drive", "0.2,0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn latch_stops_wheels_when_commands_stop() {
    let emu = Emu::start("latch", &[]);
    let mut c = open(&emu);
    drive_for(&mut c, 0.1, 0.0, 0.5);
    let last_cmd = Instant::now();
    // No more drive calls, only polls: the driver must send 0, 0 after the 0.2 s latch.
    let mut stopped = None;
    while last_cmd.elapsed() < Duration::from_secs(2) {
        let s = c.poll().unwrap();
        if s.requested_right_mps == 0.0 && s.requested_left_mps == 0.0 {
            stopped = Some(last_cmd.elapsed());
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let after = stopped.expect("wheels never stopped");
    assert!(
        after >= Duration::from_millis(190),
        "stopped before the latch: {after:?}"
    );
    assert!(
        after < Duration::from_millis(400),
        "stopped late: {after:?}"
    );
    assert_eq!(
        c.poll().unwrap().mode,
        OiMode::Safe,
        "latch stop keeps the mode"
    );
    eprintln!(
        "figure latch: robot reports 0 mm/s {:.0} ms after the last command",
        after.as_secs_f64() * 1e3
    );
}

#[test]
fn create1_straight_odometry_from_distance_packets() {
    let emu = Emu::start("create1", &["--model", "create1"]);
    let mut c = Create::open(Settings::new(emu.port(), Model::Create1)).expect("start-up");
    let d0 = c.poll().unwrap().distance_m;
    let r0 = emu.last();
    drive_for(&mut c, 0.2, 0.0, 1.5);
    let s = settle(&mut c, &emu);
    let r1 = emu.last();
    let truth = ((r1.x - r0.x).powi(2) + (r1.y - r0.y).powi(2)).sqrt();
    let odo = s.distance_m - d0;
    assert!(truth > 0.25, "{truth}");
    assert!(
        (odo - truth).abs() <= 0.02 * truth,
        "odometry {odo} vs truth {truth}"
    );
    assert_eq!(s.encoder_left, 0, "Create 1 has no encoders");
}

#[test]
fn mode_plus_one_robot_needs_the_workaround() {
    let emu = Emu::start("plusone", &["--mode-plus-one"]);
    // Without the workaround the robot's Safe (reported 3) reads as Full: start-up refuses.
    let mut s = Settings::new(emu.port(), Model::Create2);
    s.startup_timeout = Duration::from_millis(1500);
    let e = Create::open(s.clone())
        .err()
        .expect("start-up must not accept mode 3 as Safe");
    assert!(e.to_string().contains("Full"), "{e}");
    s.mode_report_offset = 1;
    let mut c = Create::open(s).expect("start-up with the workaround");
    assert_eq!(c.poll().unwrap().mode, OiMode::Safe);
    assert_eq!(c.raw_mode(), Some(3));
}

#[test]
fn wrong_model_baud_gives_a_clear_startup_error() {
    // A Create 2 (115200) opened as a Create 1 (57600) hears only noise.
    let emu = Emu::start("baud", &[]);
    let mut s = Settings::new(emu.port(), Model::Create1);
    s.startup_timeout = Duration::from_millis(1500);
    let t0 = Instant::now();
    let e = Create::open(s).err().expect("must fail");
    assert_eq!(e.kind(), BaseErrorKind::Timeout, "{e}");
    assert!(e.to_string().contains("baud"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(3));
}

#[test]
fn held_robot_does_not_move_and_odometry_agrees() {
    let emu = Emu::start("hold", &["--fault", "1:hold:0:3"]);
    let mut c = open(&emu);
    let d0 = c.poll().unwrap().distance_m;
    let r0 = emu.last();
    assert!(r0.t < 2.4, "test started too late for the hold window");
    // Commanded forward while held: wheels blocked, no encoder counts, no motion.
    let s = drive_for(&mut c, 0.2, 0.0, (2.8 - r0.t).max(0.3));
    let r1 = emu.last();
    assert!(r1.t < 3.0, "hold ended before the check: {r1:?}");
    assert!(
        (r1.x - r0.x).abs() < 1e-9,
        "held robot moved {r0:?} → {r1:?}"
    );
    assert!((s.distance_m - d0).abs() < 1e-3);
    // Released: it drives, and odometry follows truth.
    drive_for(&mut c, 0.2, 0.0, 1.0);
    let s = settle(&mut c, &emu);
    let r2 = emu.last();
    let truth = r2.x - r0.x;
    assert!(truth > 0.1, "{truth}");
    assert!((s.distance_m - d0 - truth).abs() <= 0.02 * truth);
}
