//! The executive: one process per robot, fixed-rate threads, lock-free hand-offs.
//!
//! | thread | does | rate | SCHED_FIFO (default) |
//! |---|---|---|---|
//! | `spfc-serial` | owns the serial port: writes commands, polls the robot's stream | on command, else 100 Hz | 80 |
//! | `spfc-mocap` | blocks on the NatNet data socket, validates, publishes the pose | per frame (120 Hz) | 79 |
//! | `spfc-control` | the control step on absolute deadlines | `controller.period` | 78 |
//! | `spfc-consensus` | neighbours' messages (formation runs) | per message | 70 |
//! | `spfc-latency` | HdrHistograms, interval log, summaries | 20 Hz, not real time | normal |
//! | `spfc-log` | telemetry CSV, reason changes | 20 Hz, not real time | normal |
//! | `spfc-status` | status report to the lab station (formation `station`) | 5 Hz, not real time | normal |
//!
//! Priorities follow `[threads] priority` (the serial thread's); why each ranks where it
//! does is at [`rt::Role`]. Refusals are reported once, in one warning with the fix. The four
//! real-time threads share one CPU (`[threads] cpu`, [`rt::Affinity`]): the hand-offs below
//! then wake a thread on the CPU that is already awake instead of the other one.
//!
//! Hand-offs, and why each is what it is. No real-time thread ever waits for another to finish
//! an operation: under SCHED_FIFO on one CPU a preempted lower thread would never finish it
//! (`spfc_handoff` says why; its freeze test shows each of these returns with its peer frozen
//! anywhere). No lock, Condvar or crossbeam channel between them (`tests/layers.rs`).
//! - pose (mocap → control): latest-value triple buffer, and a futex [`spfc_handoff::Event`]
//!   that wakes a step waiting for this period's frame. Only the newest pose matters; the
//!   control loop must never see a torn pose.
//! - robot state (serial → control): latest-value triple buffer, for the same reason.
//! - commands (control → serial): a latest-value slot with a wake-up
//!   ([`mod@spfc_handoff::latest`]), closed when the control thread ends. The serial thread wakes
//!   the instant a command exists (it is the end-to-end latency) and takes the newest: a
//!   command superseded before it was written is stale, and the last one, a stop, is never
//!   superseded. A stop asked for reaches the wheels from the serial thread itself.
//! - operator plans and commands (consensus → control): a bounded SPSC ring, behind a
//!   normal-priority thread that persists the operator's number first; a stop-all also raises
//!   a sticky atomic the control loop reads every period, so it is never queued, dropped or
//!   delayed by the disk.
//! - neighbours' state messages (consensus → control): lossless SPSC ring (ringbuf).
//! - latency samples (every RT thread → monitor): one lossless SPSC ring per producer
//!   (ringbuf); full rings count drops instead of blocking.
//! - telemetry rows (control → logger): lossless SPSC ring, same policy.
//! - messages (`say!`): a ring per thread, formatted on the caller's stack (`spfc_logs::say`).
//! - shutdown: an atomic flag set by SIGINT/SIGTERM or a thread's panic; the serial thread
//!   stops the wheels within its 10 ms wait, the control loop's last command is a stop, and
//!   the serial thread then leaves Safe/Full.

pub mod consensus;
pub mod control;
pub mod latency;
pub mod link;
pub mod mocap;
pub mod phase;
pub mod recording;
pub mod rotate;
mod run;
pub mod serial;
pub mod status;
pub mod telemetry;

pub use run::run;

use latency::{Monitor, Sample, StageSummary};
use ringbuf::HeapRb;
use ringbuf::traits::Split;
use spfc_config::AgentConfig;
use spfc_core::agent::Agent;
use spfc_core::control::Reason;
use spfc_core::path::Path;
use spfc_hal::base::{Base, BaseState};
use spfc_hal::pose::{PoseSample, PoseSource};
use spfc_hal::rt;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How a run ended and what it measured.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// A thread panicked or the robot could not be driven.
    pub faulted: bool,
    pub steps: u64,
    pub overruns: u64,
    /// Steps whose awaited mocap frame had not arrived after `pose_wait`
    /// ([`control::ControlOutcome::frames_missed`]).
    pub frames_missed: u64,
    pub telemetry_rows: u64,
    /// Telemetry rows or flushes that failed to reach the file (full disk, I/O error).
    pub telemetry_write_errors: u64,
    /// Operator messages dropped because stderr could not take them (blocked pipe).
    pub messages_dropped: u64,
    pub dropped_samples: u64,
    /// Commands superseded before the serial thread took them (the port opening, or two
    /// periods within one serial write): stale, never a stop.
    pub dropped_commands: u64,
    pub last_reason: Option<Reason>,
    pub latency: Vec<StageSummary>,
    /// The robot's last reported state (decoder counters, reconnects, battery).
    pub base: Option<BaseState>,
    /// Consensus counters (formation runs only).
    pub consensus: Option<spfc_core::formation::Counters>,
    /// The receiver thread's counters ([`consensus::WireCounters::to_json`]).
    pub wire: Option<serde_json::Value>,
    /// What each real-time thread asked for and got.
    pub realtime: Vec<rt::Grant>,
    /// mlockall: not asked (`None`), done, or refused with the reason.
    pub memory_lock: Option<Result<(), String>>,
}

impl RunReport {
    /// The report as JSON, written to `LOG_DIR/summary.json` at exit for tools and tests.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "faulted": self.faulted,
            "steps": self.steps,
            "overruns": self.overruns,
            "frames_missed": self.frames_missed,
            "telemetry_rows": self.telemetry_rows,
            "telemetry_write_errors": self.telemetry_write_errors,
            "messages_dropped": self.messages_dropped,
            "dropped_samples": self.dropped_samples,
            "dropped_commands": self.dropped_commands,
            "last_reason": self.last_reason.map(|r| r.as_str()),
            "latency": self.latency.iter().map(|s| serde_json::json!({
                "stage": s.stage.tag(), "count": s.count, "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us
            })).collect::<Vec<_>>(),
            "consensus": self.consensus.map(|c| serde_json::json!({
                "accepted": c.accepted, "bad_mac": c.bad_mac, "unknown_agent": c.unknown_agent,
                "not_neighbour": c.not_neighbour, "replay": c.replay, "stale": c.stale, "other_path": c.other_path,
                "non_finite": c.non_finite, "timeouts": c.timeouts, "rejoins": c.rejoins, "lost": c.lost
            })),
            "wire": self.wire,
            "base": self.base.map(|b| serde_json::json!({
                "frames_good": b.frames_good, "bad_checksums": b.bad_checksums,
                "skipped_bytes": b.skipped_bytes, "reconnects": b.reconnects,
                "voltage_v": b.voltage_v, "charge_ah": b.charge_ah
            })),
            "realtime": self.realtime_json(),
        })
    }
}

impl RunReport {
    /// `"realtime"` of summary.json: `granted` is true when every thread and the memory lock
    /// got what the agent file asked for (false also when it asked for nothing).
    fn realtime_json(&self) -> serde_json::Value {
        let all_fifo = !self.realtime.is_empty()
            && self
                .realtime
                .iter()
                .all(|g| g.granted.is_some() && g.error.is_none());
        let locked = self.memory_lock.as_ref().is_some_and(|r| r.is_ok());
        serde_json::json!({
            "granted": all_fifo && locked,
            "threads": self.realtime.iter().map(grant_json).collect::<Vec<_>>(),
            "mlockall": match &self.memory_lock {
                None => serde_json::json!({"asked": false, "locked": false}),
                Some(Ok(())) => serde_json::json!({"asked": true, "locked": true}),
                Some(Err(e)) => serde_json::json!({"asked": true, "locked": false, "error": e}),
            },
        })
    }
}

/// One thread's entry in summary.json's `"realtime"."threads"`.
fn grant_json(g: &rt::Grant) -> serde_json::Value {
    serde_json::json!({
        "thread": g.thread,
        "policy": if g.granted.is_some() { "SCHED_FIFO" } else { "SCHED_OTHER" },
        "priority": g.granted,
        "asked": g.asked,
        "cpu": g.cpu,
        "error": g.error,
    })
}

/// What an agent needs to take part in a formation: the validated table and its bound socket.
pub struct FormationSetup {
    pub formation: spfc_core::formation::Formation,
    pub latency: f64,
    pub socket: std::net::UdpSocket,
    /// The agent's state file for the operator number, and the number read from it.
    pub state_file: std::path::PathBuf,
    pub operator_last: u64,
}

/// Options that are not part of the agent file.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Exit once the end of the path is reached (tests, demo).
    pub exit_at_end: bool,
    /// Stop after this many seconds (benchmarks).
    pub duration: Option<f64>,
}

fn spawn<T: Send + 'static>(
    name: &str,
    fault: &Arc<AtomicBool>,
    stop: &Arc<AtomicBool>,
    f: impl FnOnce() -> T + Send + 'static,
) -> std::thread::JoinHandle<Option<T>> {
    let (fault, stop) = (fault.clone(), stop.clone());
    let n = name.to_string();
    std::thread::Builder::new()
        .name(name.into())
        .spawn(
            move || match std::panic::catch_unwind(AssertUnwindSafe(f)) {
                Ok(v) => Some(v),
                Err(_) => {
                    // Stop first: reporting can fail (stderr gone), stopping must not wait.
                    fault.store(true, Ordering::SeqCst);
                    stop.store(true, Ordering::SeqCst);
                    spfc_logs::say!("{n}: thread panicked; stopping the robot");
                    None
                }
            },
        )
        .expect("spawn thread")
}
