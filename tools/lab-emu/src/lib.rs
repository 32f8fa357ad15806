//! lab-emu: the emulated lab. N iRobot Creates on pseudo-terminals and an OptiTrack Motive
//! NatNet stream that observes them, so spfc runs unchanged against it.

pub mod creates;
pub mod motive;
pub mod net;
pub mod truth;
pub mod world;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(clap::Parser, Debug)]
#[command(
    name = "lab-emu",
    about = "Emulated lab: Creates on ptys + a NatNet stream"
)]
/// Command line of the emulator; also embedded as `spfc lab-emu` so one binary runs the lab.
// Flattened sections must have distinct group ids; clap defaults to the struct name `Args`.
#[group(id = "lab-emu")]
pub struct Args {
    /// Start pose of each robot as X,Y,HEADING_DEG (floor frame); repeat once per robot.
    #[arg(long = "start", value_parser = parse_pose, default_value = "0,0,0", allow_hyphen_values = true)]
    pub starts: Vec<(f64, f64, f64)>,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Scripted faults (`--fault`, `--mocap-hide`) count from a start announced on stdin as a
    /// line `start UNIX_NS`, not from the emulator's start, and none fires before it. spfc demo
    /// announces the formation's actual start, which forming before the start may delay.
    #[arg(long = "faults-after-start")]
    pub faults_after_start: bool,
    #[command(flatten)]
    pub creates: creates::Args,
    #[command(flatten)]
    pub motive: motive::Args,
}

fn parse_pose(s: &str) -> Result<(f64, f64, f64), String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("expected X,Y,HEADING_DEG, got {s:?}: {e}"))?;
    match v.as_slice() {
        [x, y, h] if v.iter().all(|f| f.is_finite()) => Ok((*x, *y, h.to_radians())),
        _ => Err(format!(
            "expected X,Y,HEADING_DEG (three finite numbers), got {s:?}"
        )),
    }
}

/// The stderr line that gives the world's epoch (t = 0 of the truth CSV) in Unix ns.
pub const CLOCK_LINE: &str = "lab-emu: clock: truth t=0 at unix_ns=";

/// Run the emulator until SIGINT/SIGTERM or `--duration`.
pub fn run(args: Args) -> std::process::ExitCode {
    let world = Arc::new(world::World::new(&args.starts));
    let stop = Arc::new(AtomicBool::new(false));
    if args.faults_after_start {
        world.set_fault_zero(f64::INFINITY);
        let w = world.clone();
        // Not joined: it blocks on stdin, and the process ends without it.
        let _ = std::thread::Builder::new()
            .name("fault-clock".into())
            .spawn(move || read_start(std::io::stdin().lock(), &w));
    }
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("lab-emu: cannot install signal handler: {e}");
            return std::process::ExitCode::from(1);
        }
    }
    let creates = match creates::spawn(&args.creates, world.clone(), stop.clone()) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("lab-emu: creates: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    let motive = match motive::spawn(&args.motive, world.clone(), stop.clone()) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("lab-emu: motive: {e}");
            stop.store(true, Ordering::SeqCst);
            return std::process::ExitCode::from(1);
        }
    };
    // Truth CSV times are seconds since this (spfc demo's lab.mcap reads it).
    eprintln!("{CLOCK_LINE}{}", world.epoch_unix_ns);
    eprintln!("lab-emu: ready ({} robots)", world.robots.len());
    while !stop.load(Ordering::SeqCst) {
        if args.duration.is_some_and(|d| world.now() >= d) {
            stop.store(true, Ordering::SeqCst);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for h in creates.into_iter().chain(motive) {
        let _ = h.join();
    }
    std::process::ExitCode::SUCCESS
}

/// `--faults-after-start`: set the fault clock's zero from each `start UNIX_NS` line; other
/// lines are reported and ignored.
fn read_start(input: impl std::io::BufRead, world: &world::World) {
    for line in input.lines() {
        let Ok(line) = line else { return };
        match line
            .trim()
            .strip_prefix("start ")
            .map(|n| n.trim().parse::<u64>())
        {
            Some(Ok(ns)) => {
                world.set_fault_zero_unix(ns);
                eprintln!("lab-emu: scripted faults count from unix_ns={ns}");
            }
            _ => eprintln!("lab-emu: ignored stdin line {line:?}: expected `start UNIX_NS`"),
        }
    }
}

/// SCHED_FIFO priorities of the emulator's threads: above every thread of `spfc run` (whose
/// highest is 80 by default), because the hardware they stand for runs on other silicon and
/// never waits for the agent; a demo or HIL test on a busy machine then measures the agent,
/// not the emulator. The links (netns) above the stream above the Creates, as a frame crosses
/// them in that order. At most 90, the service unit's `LimitRTPRIO`.
pub const WIRE_PRIORITY: u8 = 87;
pub const STREAM_PRIORITY: u8 = 86;
pub const CREATE_PRIORITY: u8 = 85;

/// Best effort: run the calling emulator thread under SCHED_FIFO so a loaded machine (builds,
/// other tests) cannot starve the emulated hardware, which never stalls in the real lab.
/// Without the privilege it stays a normal thread; the emulator says so once.
pub fn realtime_thread(priority: u8) {
    use thread_priority::*;
    static WARNED: std::sync::Once = std::sync::Once::new();
    let ok = ThreadPriorityValue::try_from(priority)
        .ok()
        .is_some_and(|v| {
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(v),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .is_ok()
        });
    if !ok {
        WARNED.call_once(|| {
            eprintln!("lab-emu: note: SCHED_FIFO refused; emulator threads run at normal priority")
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_count_from_the_announced_start() {
        let w = world::World::new(&[(0.0, 0.0, 0.0)]);
        assert!(
            w.fault_t() >= 0.0,
            "without the flag: since the emulator's start"
        );
        w.set_fault_zero(f64::INFINITY);
        assert_eq!(w.fault_t(), f64::NEG_INFINITY, "no fault before the start");
        // The start 2 s after the emulator's: fault time 0 then, −2 now.
        let start = w.epoch_unix_ns + 2_000_000_000;
        read_start(format!("hello\nstart {start}\n").as_bytes(), &w);
        let t = w.fault_t();
        assert!((-2.0..-1.9).contains(&t), "fault time {t}");
        // A bad line leaves it.
        read_start("start soon\n".as_bytes(), &w);
        assert!((-2.0..-1.9).contains(&w.fault_t()));
    }
}
