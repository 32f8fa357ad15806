//! The `spfc-serial` thread: owns the serial port. It opens the robot (retrying with backoff
//! until asked to stop), writes the newest command the instant one exists, polls the robot's
//! sensor stream into the latest-value slot, and whatever happens leaves the robot stopped and
//! out of Safe/Full (`Base::shutdown`). A stop asked for (a signal, a panic, the run's end)
//! reaches the wheels from here within one wait (10 ms), not at the control loop's next
//! period (up to a period later); from then on every command it writes is a stop.
//!
//! It never waits on the control loop (which runs below it): the commands arrive in a
//! latest-value slot ([`mod@spfc_handoff::latest`]) whose every operation is wait-free, so a
//! control thread preempted or frozen anywhere, even in the middle of a send, cannot keep this
//! thread from its stop path or from the driver's command latch.

use crate::latency::{Sample, Stage};
use ringbuf::HeapProd;
use ringbuf::traits::Producer;
use spfc_hal::base::{Base, BaseError, BaseState};
use spfc_handoff::{LatestRx, Recv};
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A command on its way to the wheels, with the stamps the latency monitor needs.
#[derive(Debug, Clone, Copy)]
pub struct Command {
    pub v: f64,
    pub w: f64,
    pub step_end: Instant,
    pub pose_received: Option<Instant>,
}

/// The serial thread's channels.
pub struct SerialIo {
    pub commands: LatestRx<Command>,
    pub state: triple_buffer::Input<BaseState>,
    pub latency: HeapProd<Sample>,
    pub drops: Arc<AtomicU64>,
}

/// Body of `spfc-serial`: returns the robot's last state (the default state when asked to stop
/// before the robot ever answered: nothing was driven, no fault). Runs until the command slot
/// closes (the control loop has sent its last command, a stop, and ended).
pub fn run<B: Base>(
    mut open: impl FnMut() -> Result<B, B::Error>,
    mut io: SerialIo,
    stop: &AtomicBool,
    prefix: &str,
) -> Option<BaseState> {
    let Some(mut base) = open_with_backoff(&mut open, stop, prefix) else {
        return Some(BaseState::default());
    };
    // Commands decided before the robot answered waited for its start-up, not for the
    // serial path: their latency would only measure the start-up (tens of ms), so the
    // steady-state figures leave them out.
    let opened_at = Instant::now();
    let mut last_err: Option<String> = None;
    let mut last_state = BaseState::default();
    let report = |m: String, last_err: &mut Option<String>| {
        if last_err.as_ref() != Some(&m) {
            spfc_logs::say!("{prefix}: robot: {m}");
            *last_err = Some(m);
        }
    };
    let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
        let mut stopping = false;
        loop {
            if !stopping && stop.load(Ordering::Relaxed) {
                stopping = true;
                if let Err(e) = base.drive(0.0, 0.0) {
                    report(format!("drive: {e} ({:?})", e.kind()), &mut last_err);
                }
            }
            // Only the newest command matters (the slot keeps just that one): older ones,
            // decided while the port was opening or while this thread wrote, are stale.
            match io.commands.recv_timeout(Duration::from_millis(10)) {
                Recv::Value(c) => {
                    let res = if stopping {
                        base.drive(0.0, 0.0)
                    } else {
                        base.drive(c.v, c.w)
                    };
                    let t = Instant::now();
                    match res {
                        Ok(()) if c.step_end >= opened_at => {
                            let mut push = |s| {
                                if io.latency.try_push(s).is_err() {
                                    io.drops.fetch_add(1, Ordering::Relaxed);
                                }
                            };
                            push(Sample::between(Stage::StepToSerial, c.step_end, t));
                            if let Some(r) = c.pose_received {
                                push(Sample::between(Stage::E2e, r, t));
                            }
                        }
                        Ok(()) => {}
                        Err(e) => report(format!("drive: {e} ({:?})", e.kind()), &mut last_err),
                    }
                }
                Recv::Timeout => {}
                Recv::Closed => break,
            }
            match base.poll() {
                Ok(s) => {
                    last_state = s;
                    io.state.write(s)
                }
                Err(e) => {
                    io.state.write(BaseState {
                        connected: false,
                        ..*io.state.input_buffer()
                    });
                    report(format!("poll: {e} ({:?})", e.kind()), &mut last_err);
                }
            }
        }
    }));
    // Whatever happened above, leave the robot stopped and out of Safe/Full.
    if let Err(e) = base.shutdown() {
        spfc_logs::say!("{prefix}: robot: shutdown: {e}");
    }
    if r.is_err() {
        std::panic::resume_unwind(Box::new("serial loop panicked"));
    }
    Some(last_state)
}

/// Open the robot, retrying with a doubling backoff (≤ 2 s); `None` when asked to stop first.
fn open_with_backoff<B: Base>(
    open: &mut impl FnMut() -> Result<B, B::Error>,
    stop: &AtomicBool,
    prefix: &str,
) -> Option<B> {
    let mut backoff = Duration::from_millis(100);
    loop {
        match open() {
            Ok(b) => return Some(b),
            Err(e) => {
                spfc_logs::say!(
                    "{prefix}: robot: {e} (retrying in {:.1} s)",
                    backoff.as_secs_f64()
                );
                let until = Instant::now() + backoff;
                while Instant::now() < until && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                if stop.load(Ordering::Relaxed) {
                    spfc_logs::say!(
                        "{prefix}: robot: stopped before it answered; nothing was driven"
                    );
                    return None;
                }
                backoff = (backoff * 2).min(Duration::from_secs(2));
            }
        }
    }
}
