//! Telemetry at the control rate, written by a non-real-time logger thread: the control loop
//! pushes fixed-size rows into a lossless SPSC ring (a full ring is counted, never waited on);
//! the logger drains it into `telemetry.csv` and reports every change of the command's reason.

use crate::control::Reason;
use crate::mpc::MpcStatus;
use crate::recording::agent::AgentRecorder;
use ringbuf::HeapCons;
use ringbuf::traits::Consumer;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// One control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub s: f64,
    pub ey: f64,
    pub epsi: f64,
    pub v: f64,
    pub w: f64,
    pub sdot_ref: f64,
    /// Active neighbours, whether some are missing, and the consensus's largest slot error (m).
    pub neighbours: u32,
    pub degraded: bool,
    pub formation_error: f64,
    pub solve_us: f64,
    pub pose_age_ms: f64,
    pub reason: Reason,
    pub mpc: Option<MpcStatus>,
}

pub const HEADER: &str = "t,x,y,theta,s,ey,epsi,v,w,sdot_ref,neighbours,degraded,formation_error,solve_us,pose_age_ms,status,mpc_status";

pub fn write_row(out: &mut impl Write, r: &Row) -> std::io::Result<()> {
    writeln!(
        out,
        "{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{},{:.4},{:.1},{:.2},{},{}",
        r.t,
        r.x,
        r.y,
        r.theta,
        r.s,
        r.ey,
        r.epsi,
        r.v,
        r.w,
        r.sdot_ref,
        r.neighbours,
        u8::from(r.degraded),
        r.formation_error,
        r.solve_us,
        r.pose_age_ms,
        r.reason.as_str(),
        r.mpc.map_or("", MpcStatus::as_str)
    )
}

/// What the logger wrote.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogOutcome {
    /// Rows taken from the ring (each written, or counted in `write_errors`).
    pub rows: u64,
    pub last: Option<Reason>,
    /// Rows or flushes that failed (full disk, I/O error): the file lacks them.
    pub write_errors: u64,
}

/// Drain rows into `out` (and the MCAP recording) until `stop`, logging reason changes to
/// stderr with `prefix`. The
/// file is flushed at least once a second, so a process killed outright loses at most the last
/// second; every failed write is counted (and said once), never ignored.
pub fn run_logger(
    mut rows: HeapCons<Row>,
    out: Option<std::fs::File>,
    mut recording: Option<AgentRecorder>,
    prefix: String,
    stop: Arc<AtomicBool>,
) -> LogOutcome {
    let mut out = out.map(std::io::BufWriter::new);
    let mut o = LogOutcome::default();
    let failed = |o: &mut LogOutcome, e: std::io::Error| {
        if o.write_errors == 0 {
            crate::say!("{prefix}: telemetry.csv: write failed: {e} (counted in summary.json)");
        }
        o.write_errors += 1;
    };
    if let Some(w) = out.as_mut()
        && let Err(e) = writeln!(w, "{HEADER}")
    {
        failed(&mut o, e);
    }
    let mut last_flush = std::time::Instant::now();
    loop {
        let done = stop.load(Ordering::Acquire);
        while let Some(r) = rows.try_pop() {
            if o.last != Some(r.reason) {
                crate::say!(
                    "{prefix} t={:.2}s command: {} → {} (v={:.3} w={:.3})",
                    r.t,
                    o.last.map_or("start", Reason::as_str),
                    r.reason.as_str(),
                    r.v,
                    r.w
                );
                o.last = Some(r.reason);
            }
            if let Some(w) = out.as_mut()
                && let Err(e) = write_row(w, &r)
            {
                failed(&mut o, e);
            }
            if let Some(rec) = recording.as_mut() {
                rec.row(&r);
            }
            o.rows += 1;
        }
        if let Some(rec) = recording.as_mut() {
            rec.poll();
        }
        if done || last_flush.elapsed() >= Duration::from_millis(500) {
            if let Some(w) = out.as_mut()
                && let Err(e) = w.flush()
            {
                failed(&mut o, e);
            }
            last_flush = std::time::Instant::now();
        }
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(rec) = recording {
        rec.finish();
    }
    o
}
