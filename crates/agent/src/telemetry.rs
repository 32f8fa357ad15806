//! Telemetry at the control rate, written by a non-real-time logger thread: the control loop
//! pushes fixed-size rows into a lossless SPSC ring (a full ring is counted, never waited on);
//! the logger drains it into `telemetry.csv` and reports every change of the command's reason.

use crate::recording::AgentRecorder;
use ringbuf::HeapCons;
use ringbuf::traits::Consumer;
use spfc_core::control::Reason;
use spfc_core::telemetry::{HEADER, Row, write_row};
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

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
            spfc_logs::say!("{prefix}: telemetry.csv: write failed: {e} (counted in summary.json)");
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
                spfc_logs::say!(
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
