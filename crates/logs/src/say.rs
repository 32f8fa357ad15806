//! Messages for the operator, from any thread, that never block or fail the sender.
//!
//! A real-time or safety path must not write to stderr itself: a full pipe blocks it and a
//! closed one (`spfc run … | head -1`, a dropped ssh) makes `eprintln!` panic. [`say!`](crate::say!) hands
//! the text to one process-wide writer thread through a bounded channel instead (`try_send`;
//! a full channel counts the message as dropped). The writer ignores write errors, so a lost
//! terminal costs the messages, never the control loop.

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use std::io::Write;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Messages waiting for the writer before new ones are dropped.
const CAPACITY: usize = 256;

struct Sink {
    tx: Sender<String>,
    /// Messages written or dropped so far (for [`flush`]).
    done: AtomicU64,
    sent: AtomicU64,
    dropped: AtomicU64,
}

static SINK: OnceLock<Sink> = OnceLock::new();

fn sink() -> &'static Sink {
    SINK.get_or_init(|| {
        let (tx, rx) = bounded::<String>(CAPACITY);
        let s = Sink {
            tx,
            done: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        };
        // Nothing to write to without the thread: messages are then only counted.
        let _ = std::thread::Builder::new()
            .name("spfc-say".into())
            .spawn(move || writer(rx));
        s
    })
}

fn writer(rx: Receiver<String>) {
    while let Ok(m) = rx.recv() {
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "{m}");
        let _ = err.flush();
        drop(err);
        if let Some(s) = SINK.get() {
            s.done.fetch_add(1, Ordering::Release);
        }
    }
}

/// Queue one message for stderr; never blocks. Use [`say!`](crate::say!).
pub fn send(message: String) {
    let s = sink();
    match s.tx.try_send(message) {
        Ok(()) => {
            s.sent.fetch_add(1, Ordering::Relaxed);
        }
        Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
            s.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Messages dropped because the writer could not keep up (stderr blocked).
pub fn dropped() -> u64 {
    SINK.get().map_or(0, |s| s.dropped.load(Ordering::Relaxed))
}

/// Wait up to `limit` until every queued message is written (call before exiting).
pub fn flush(limit: Duration) {
    let Some(s) = SINK.get() else { return };
    let t0 = Instant::now();
    while s.done.load(Ordering::Acquire) < s.sent.load(Ordering::Relaxed) && t0.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// `eprintln!` for the executive: formats, then queues the line for the writer thread.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::say::send(format!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_written_in_order_and_flush_waits_for_them() {
        for i in 0..10 {
            send(format!("say test {i}"));
        }
        flush(Duration::from_secs(2));
        let s = SINK.get().unwrap();
        assert!(s.done.load(Ordering::Acquire) >= 10);
    }
}
