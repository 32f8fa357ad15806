//! The executive's own fault paths, driven in-process with scripted devices: a thread that
//! panics must still leave the robot stopped and shut down, and the run must report a fault.

use spfc_agent::{self as executive, RunOptions};
use spfc_config as config;
use spfc_hal::base::{Base, BaseError, BaseErrorKind, BaseState, OiMode};
use spfc_hal::pose::{PoseError, PoseErrorKind, PoseSample, PoseSource};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
#[error("scripted")]
struct E;
impl BaseError for E {
    fn kind(&self) -> BaseErrorKind {
        BaseErrorKind::Other
    }
}
impl PoseError for E {
    fn kind(&self) -> PoseErrorKind {
        PoseErrorKind::Timeout
    }
}

/// Records every call, with its time; panics on the `panic_at`-th drive.
struct ScriptedBase {
    log: Log,
    drives: usize,
    panic_at: Option<usize>,
}

impl Base for ScriptedBase {
    type Error = E;
    fn drive(&mut self, v: f64, w: f64) -> Result<(), E> {
        self.drives += 1;
        if Some(self.drives) == self.panic_at {
            panic!("scripted panic in the serial driver");
        }
        self.log
            .lock()
            .unwrap()
            .push((Instant::now(), format!("drive {v:.3} {w:.3}")));
        Ok(())
    }
    fn stop(&mut self) -> Result<(), E> {
        self.log
            .lock()
            .unwrap()
            .push((Instant::now(), "stop".into()));
        Ok(())
    }
    fn poll(&mut self) -> Result<BaseState, E> {
        Ok(BaseState {
            connected: true,
            mode: OiMode::Safe,
            ..BaseState::default()
        })
    }
    fn shutdown(&mut self) -> Result<(), E> {
        self.log
            .lock()
            .unwrap()
            .push((Instant::now(), "shutdown".into()));
        Ok(())
    }
}

/// A robot standing on the path start, seen at 100 Hz; panics after `panic_after` frames.
struct StillPose {
    n: usize,
    panic_after: Option<usize>,
}

impl PoseSource for StillPose {
    type Error = E;
    fn next(&mut self, _timeout: Duration) -> Result<PoseSample, E> {
        std::thread::sleep(Duration::from_millis(10));
        self.n += 1;
        if Some(self.n) == self.panic_after {
            panic!("scripted panic in the mocap thread");
        }
        let now = Instant::now();
        Ok(PoseSample {
            body_id: 1,
            x: 0.5,
            y: 0.0,
            theta: 0.0,
            frame: self.n as u64,
            latency_s: 0.0,
            received: now,
            parsed: now,
        })
    }
}

fn cfg(name: &str) -> config::AgentConfig {
    cfg_with(name, "")
}

/// The test agent file with `extra` (TOML) appended.
fn cfg_with(name: &str, extra: &str) -> config::AgentConfig {
    let dir = std::env::temp_dir().join(format!("spfc-exec-{}-{name}", std::process::id()));
    let text = format!(
        "[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\n[path]\nfrom = [0.0, 0.0, 0.0]\nto = [5.0, 0.0, 0.0]\nradius = 0.5\n[log]\ndir = \"{}\"\n{extra}",
        dir.display()
    );
    config::parse("test.toml", &text).unwrap()
}

/// Everything the scripted base was asked, with its time.
type Log = Arc<Mutex<Vec<(Instant, String)>>>;

/// One executive at a time in this test binary: the frozen-control test finds the control
/// thread by its name, which every executive's control thread has.
static ONE_EXECUTIVE: Mutex<()> = Mutex::new(());

fn one_executive() -> std::sync::MutexGuard<'static, ()> {
    ONE_EXECUTIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// One in-process run of `c` on the scripted devices, recording into `log`, until `stop` or
/// `secs`.
fn run_on(
    c: &config::AgentConfig,
    log: &Log,
    stop: Arc<AtomicBool>,
    (base_panic, pose_panic): (Option<usize>, Option<usize>),
    secs: f64,
) -> executive::RunReport {
    let path = config::build_path(c).unwrap().unwrap();
    let l2 = log.clone();
    let r = executive::run(
        c,
        Some(path),
        move || {
            Ok::<_, E>(ScriptedBase {
                log: l2.clone(),
                drives: 0,
                panic_at: base_panic,
            })
        },
        StillPose {
            n: 0,
            panic_after: pose_panic,
        },
        None,
        stop,
        RunOptions {
            exit_at_end: false,
            duration: Some(secs),
        },
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&c.log.dir);
    r
}

fn run(
    name: &str,
    base_panic: Option<usize>,
    pose_panic: Option<usize>,
) -> (executive::RunReport, Vec<String>, Duration) {
    let log = Log::default();
    let t0 = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));
    let r = run_on(&cfg(name), &log, stop, (base_panic, pose_panic), 3.0);
    let calls = log.lock().unwrap().iter().map(|(_, c)| c.clone()).collect();
    (r, calls, t0.elapsed())
}

#[test]
fn clean_run_ends_with_a_stop_then_shutdown() {
    let _one = one_executive();
    let (r, calls, _) = run("clean", None, None);
    assert!(!r.faulted, "{r:?}");
    assert!(r.steps >= 25, "{r:?}");
    assert_eq!(calls.last().map(String::as_str), Some("shutdown"));
    assert_eq!(
        calls[calls.len() - 2],
        "drive 0.000 0.000",
        "last command before shutdown is a stop: {calls:?}"
    );
    assert!(
        calls
            .iter()
            .any(|c| c.starts_with("drive 0.1") || c.starts_with("drive 0.2")),
        "it drove: {calls:?}"
    );
}

#[test]
fn serial_thread_panic_still_shuts_the_robot_down_and_faults() {
    let _one = one_executive();
    let (r, calls, took) = run("serial-panic", Some(8), None);
    assert!(r.faulted, "{r:?}");
    assert_eq!(
        calls.last().map(String::as_str),
        Some("shutdown"),
        "{calls:?}"
    );
    assert!(
        took < Duration::from_secs(2),
        "stopped early, not at the 3 s limit: {took:?}"
    );
}

#[test]
fn mocap_thread_panic_stops_the_robot_and_faults() {
    let _one = one_executive();
    let (r, calls, took) = run("mocap-panic", None, Some(80));
    assert!(r.faulted, "{r:?}");
    assert_eq!(calls.last().map(String::as_str), Some("shutdown"));
    assert_eq!(calls[calls.len() - 2], "drive 0.000 0.000", "{calls:?}");
    assert!(took < Duration::from_secs(2), "{took:?}");
}

/// A stop asked for between two periods (period 0.5 s) reaches the wheels from the serial
/// thread at once, not at the control loop's next period, and only stops follow it.
#[test]
fn a_stop_asked_between_periods_reaches_the_wheels_at_once() {
    let _one = one_executive();
    let c = cfg_with("stop-at-once", "[controller]\nperiod = 0.5\n");
    let log = Log::default();
    let stop = Arc::new(AtomicBool::new(false));
    let asked = Arc::new(Mutex::new(None));
    // 0.1 s after the second period's command: the next period is 0.4 s away.
    let asker = {
        let (log, stop, asked) = (log.clone(), stop.clone(), asked.clone());
        std::thread::spawn(move || {
            let t0 = Instant::now();
            while log.lock().unwrap().len() < 2 && t0.elapsed() < Duration::from_secs(60) {
                std::thread::sleep(Duration::from_millis(1));
            }
            std::thread::sleep(Duration::from_millis(100));
            *asked.lock().unwrap() = Some(Instant::now());
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
        })
    };
    let r = run_on(&c, &log, stop, (None, None), 10.0);
    asker.join().unwrap();
    assert!(!r.faulted, "{r:?}");
    let asked = asked.lock().unwrap().expect("the stop was asked for");
    let calls = log.lock().unwrap().clone();
    let after: Vec<&(Instant, String)> = calls.iter().filter(|(t, _)| *t >= asked).collect();
    let (first, what) = after.first().expect("a call after the stop");
    let took = first.duration_since(asked);
    assert_eq!(what, "drive 0.000 0.000", "{calls:?}");
    assert!(
        took < Duration::from_millis(100),
        "stop written {took:?} after it was asked for (the next period was 400 ms away)"
    );
    assert!(
        after
            .iter()
            .all(|(_, c)| c == "drive 0.000 0.000" || c == "shutdown"),
        "only stops after the stop: {after:?}"
    );
    eprintln!("stop asked between periods: written {took:?} after");
}

/// The control thread frozen (as a preempted SCHED_FIFO thread would be, anywhere in its
/// step): the serial thread, which never waits on it, goes on polling the robot (the driver's
/// command latch lives there) and writes a stop asked for within its 10 ms wait.
#[test]
fn a_stop_reaches_the_wheels_within_20_ms_while_the_control_thread_is_frozen() {
    let _one = one_executive();
    let c = cfg("control-frozen");
    let log = Log::default();
    let stop = Arc::new(AtomicBool::new(false));
    let result = Arc::new(Mutex::new(None));
    let freezer = {
        let (log, stop, result) = (log.clone(), stop.clone(), result.clone());
        std::thread::spawn(move || {
            let t0 = Instant::now();
            while log.lock().unwrap().len() < 5 && t0.elapsed() < Duration::from_secs(60) {
                std::thread::sleep(Duration::from_millis(1));
            }
            // Land somewhere in the period, not at its start.
            std::thread::sleep(Duration::from_millis(37));
            let tid = thread_named("spfc-control").expect("the control thread runs");
            let frozen = spfc_handoff::freeze::Frozen::new(tid).expect("control frozen");
            let frozen_at = Instant::now();
            std::thread::sleep(Duration::from_millis(300));
            let asked = Instant::now();
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(200));
            let calls = log.lock().unwrap().clone();
            drop(frozen);
            *result.lock().unwrap() = Some((frozen_at, asked, calls));
        })
    };
    let r = run_on(&c, &log, stop, (None, None), 10.0);
    freezer.join().unwrap();
    assert!(!r.faulted, "{r:?}");
    let (frozen_at, asked, calls) = result.lock().unwrap().take().expect("the freeze ran");
    let during: Vec<_> = calls
        .iter()
        .filter(|(t, _)| *t >= frozen_at && *t < asked)
        .collect();
    assert!(
        during.len() <= 1,
        "no new command while control is frozen (one may have been in flight): {during:?}"
    );
    let (t, what) = calls
        .iter()
        .find(|(t, _)| *t >= asked)
        .expect("a call after the stop was asked for, control still frozen");
    let took = t.duration_since(asked);
    assert_eq!(what, "drive 0.000 0.000", "{calls:?}");
    assert!(
        took <= Duration::from_millis(20),
        "stop written {took:?} after it was asked, control frozen"
    );
    eprintln!("control frozen: stop written {took:?} after it was asked");
}

/// The kernel id of this process's thread called `name`.
fn thread_named(name: &str) -> Option<i32> {
    std::fs::read_dir("/proc/self/task").ok()?.find_map(|e| {
        let e = e.ok()?;
        let comm = std::fs::read_to_string(e.path().join("comm")).ok()?;
        (comm.trim() == name).then(|| e.file_name().to_str()?.parse().ok())?
    })
}
