//! Every way `spfc run` can go away ends with the robot stopped (safety issue): deaths that
//! no handler sees (SIGKILL: the guardian process writes the stop), session and terminal signals
//! (SIGHUP, SIGQUIT: handled like SIGTERM), and a terminal or disk that fails under a running
//! robot (control goes on). Judged from the emulator's ground truth on a real pty.

mod common;

use common::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A straight 20 m path: many trials on one lab each drive a short stretch of it.
const LONG: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [20.0, 0.0, 0.0]\nradius = 1.0\n";

/// Wait (≤ 30 s: a busy machine starts slowly) until robot 1 drives faster than 0.1 m/s; the
/// last truth time seen. A failure names the last truth row and the tail of `log`, the run's
/// messages, when there is one.
fn wait_driving(lab: &Lab, child: &mut std::process::Child, log: Option<&std::path::Path>) -> f64 {
    let t0 = Instant::now();
    let said = || {
        let text = log
            .and_then(|f| std::fs::read_to_string(f).ok())
            .unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(8)..].join("\n")
    };
    loop {
        let last = lab.truth().last().copied();
        if let Some(r) = last
            && r.v > 0.1
        {
            return r.t;
        }
        if let Some(st) = child.try_wait().unwrap() {
            panic!(
                "spfc run exited early ({st}); last truth {last:?}; it said:\n{}",
                said()
            );
        }
        if t0.elapsed() > Duration::from_secs(30) {
            panic!(
                "never drove in 30 s; last truth {last:?}; it said:\n{}",
                said()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `trials` runs, each killed by `sig` at a different moment while driving: both wheel commands
/// at 0 within 0.3 s of the signal and at most 10 cm driven after it, every time.
fn deaths(name: &str, sig: i32, trials: u32) {
    let lab = Lab::start(name, &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, LONG, "[controller]\nwheel_speed_max = 0.5\n");
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..trials {
        let (took, drove) = trial(&lab, &cfg, sig, k, false);
        worst = (worst.0.max(took), worst.1.max(drove));
    }
    eprintln!(
        "{name}: {trials}/{trials} trials stopped; worst {:.0} ms to wheels at 0, {:.1} cm driven after",
        worst.0 * 1e3,
        worst.1 * 100.0
    );
}

/// One run of `cfg` on `lab` (as `nobody` when `nobody`), killed by `sig` while driving, in
/// phase `k` of the control period; (seconds to both wheels at 0, metres driven after).
fn trial(lab: &Lab, cfg: &std::path::Path, sig: i32, k: u32, nobody: bool) -> (f64, f64) {
    use std::os::unix::process::CommandExt;
    let log = lab.dir.join(format!("trial{k}-sig{sig}.err"));
    let mut cmd = Command::new(SPFC);
    cmd.args(["run", "--config", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap());
    if nobody {
        cmd.uid(65534).gid(65534);
    }
    let mut child = Reaped(cmd.spawn().unwrap());
    wait_driving(lab, &mut child.0, Some(&log));
    // A different phase of the control period each trial (0..300 ms in 15.8 ms steps).
    std::thread::sleep(Duration::from_micros(300 + 15_800 * k as u64));
    // Judged from the signal's instant on the truth's clock, not from the newest row on disk
    // then (lab-emu writes its truth in 50 ms batches, later still on a busy machine).
    let signalled = lab.now();
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.0.id() as i32, sig) };
    let _ = wait_bounded(
        &mut child.0,
        Duration::from_secs(5),
        "spfc run after the signal",
    );
    std::thread::sleep(Duration::from_millis(800));
    let after: Vec<Truth> = lab
        .truth()
        .into_iter()
        .filter(|r| r.robot == 1 && r.t >= signalled)
        .collect();
    let before = *after
        .first()
        .unwrap_or_else(|| panic!("trial {k}: no truth after the signal"));
    let stopped = after
        .iter()
        .find(|r| r.cmd == [0.0, 0.0])
        .unwrap_or_else(|| panic!("trial {k}: wheels never commanded to 0"));
    let end = after.last().unwrap();
    let took = stopped.t - signalled;
    let drove = (end.x - before.x).hypot(end.y - before.y);
    assert!(
        took <= 0.3,
        "trial {k}: wheels at 0 {took:.3} s after the signal"
    );
    assert!(
        drove <= 0.10,
        "trial {k}: drove {drove:.3} m after the signal"
    );
    assert!(end.v.abs() < 1e-3, "trial {k}: still moving {end:?}");
    (took, drove)
}

#[test]
fn sigkill_20_of_20_the_guardian_stops_the_robot() {
    deaths("sigkill", libc::SIGKILL, 20);
}

/// As an ordinary user (the unit's `spfc` user, a student's own shell), where a killed
/// executive's TIOCEXCL stays on the tty while anyone else keeps it open and only root could
/// open it again: the guardian writes the stop on the port it opened before the executive
/// did. One trial a lab: the emulated port stays closed to this user after it (a pty lives
/// as long as lab-emu keeps its master).
#[test]
fn sigkill_as_an_ordinary_user_the_guardian_stops_the_robot() {
    if !is_root() {
        eprintln!("not root: the SIGKILL trials above ran as an ordinary user already");
        return;
    }
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..5 {
        let lab = Lab::start_as(&format!("sigkill-nobody{k}"), &["0,0,0"], &[], true);
        let cfg = lab.agent_file(1, LONG, "[controller]\nwheel_speed_max = 0.5\n");
        let (took, drove) = trial(&lab, &cfg, libc::SIGKILL, k, true);
        worst = (worst.0.max(took), worst.1.max(drove));
    }
    eprintln!(
        "sigkill as nobody: 5/5 trials stopped; worst {:.0} ms to wheels at 0, {:.1} cm driven after",
        worst.0 * 1e3,
        worst.1 * 100.0
    );
}

#[test]
fn sighup_20_of_20_stops_the_robot_like_sigterm() {
    deaths("sighup", libc::SIGHUP, 20);
}

#[test]
fn sigquit_20_of_20_stops_the_robot_like_sigterm() {
    deaths("sigquit", libc::SIGQUIT, 20);
}

/// A run for `secs` seconds with stderr set up by `stderr`, then SIGINT; returns the exit
/// status, summary.json and the truth.
fn drive_then_sigint(
    lab: &Lab,
    cfg: &std::path::Path,
    stderr: Stdio,
    secs: f64,
) -> (std::process::ExitStatus, serde_json::Value) {
    let mut child = Reaped(
        Command::new(SPFC)
            .args(["run", "--config", cfg.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .unwrap(),
    );
    wait_driving(lab, &mut child.0, None);
    std::thread::sleep(Duration::from_secs_f64(secs));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGINT) };
    let st = wait_bounded(
        &mut child.0,
        Duration::from_secs(5),
        "spfc run after SIGINT",
    );
    // The emulator writes its truth in 50 ms batches through a writer thread: wait (≤ 2 s)
    // until it has recorded 0.1 s past the exit, so the last row is after the final command.
    let exit_t = lab.truth().last().map_or(0.0, |r| r.t);
    let t0 = Instant::now();
    while lab.truth().last().is_none_or(|r| r.t < exit_t + 0.1)
        && t0.elapsed() < Duration::from_secs(2)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let summary =
        std::fs::read_to_string(lab.dir.join("logs1/summary.json")).expect("summary.json written");
    (st, serde_json::from_str(&summary).unwrap())
}

/// stderr a closed pipe (`spfc run … | head -1` after head exits, `| tee` over a dropped ssh):
/// the robot is still steered every period and SIGINT still ends the run cleanly.
#[test]
fn a_closed_stderr_costs_messages_not_control() {
    let lab = Lab::start("stderr-closed", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, LONG, "[controller]\nwheel_speed_max = 0.5\n");
    let (r, w) = std::io::pipe().unwrap();
    drop(r);
    let (st, summary) = drive_then_sigint(&lab, &cfg, Stdio::from(w), 3.0);
    assert!(st.success(), "exit {st:?}");
    assert_eq!(summary["faulted"], false, "{summary}");
    // Every period has its telemetry row (0.1 s period, ≥ 3 s of driving).
    let steps = summary["steps"].as_u64().unwrap();
    assert!(steps >= 30, "{summary}");
    assert_eq!(summary["telemetry_rows"].as_u64(), Some(steps), "{summary}");
    // Steered throughout: the commands kept changing while it drove.
    let truth = lab.truth();
    let cmds: std::collections::BTreeSet<(i64, i64)> = truth
        .iter()
        .filter(|r| r.v > 0.05)
        .map(|r| ((r.cmd[0] * 1e3) as i64, (r.cmd[1] * 1e3) as i64))
        .collect();
    assert!(cmds.len() > 3, "commands changed while driving: {cmds:?}");
    assert_eq!(truth.last().unwrap().cmd, [0.0, 0.0], "stopped at the end");
}

/// The telemetry file on a full disk (`/dev/full`): every failed write is counted in
/// summary.json instead of a claim of rows on disk, and the robot is driven throughout.
#[test]
fn a_full_disk_is_counted_not_hidden() {
    let lab = Lab::start("devfull", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, LONG, "[controller]\nwheel_speed_max = 0.5\n");
    let logs = lab.dir.join("logs1");
    std::fs::create_dir_all(&logs).unwrap();
    std::os::unix::fs::symlink("/dev/full", logs.join("telemetry.csv")).unwrap();
    let (st, summary) = drive_then_sigint(&lab, &cfg, Stdio::null(), 2.0);
    assert!(st.success(), "exit {st:?}");
    assert!(
        summary["telemetry_write_errors"].as_u64().unwrap() > 0,
        "{summary}"
    );
    assert!(summary["steps"].as_u64().unwrap() >= 20, "{summary}");
    assert_eq!(lab.truth().last().unwrap().cmd, [0.0, 0.0]);
}
