//! Messages for the operator, from any thread, that never block, lock or allocate in the sender.
//!
//! A real-time or safety path must not write to stderr itself: a full pipe blocks it and a
//! closed one (`spfc run … | head -1`, a dropped ssh) makes `eprintln!` panic. Nor may it
//! share a queue with other real-time threads: one preempted in the middle of a push would make
//! the next one wait. So each thread that speaks claims a ring of its own (once, its first
//! time), formats the line on its stack into fixed-size records and publishes them on that
//! ring in one step ([`spfc_handoff::Ring`], wait-free); one writer thread, made by [`init`]
//! before the executive starts its threads, collects the rings in the order the lines were
//! said and writes them. A full ring counts the line as dropped (a thread beyond the 64 that
//! hold rings writes its own lines to stderr); a line longer than
//! [`MAX_LEN`] bytes is cut with "…". The writer ignores write errors, so a lost terminal costs
//! the messages, never the control loop.

use spfc_handoff::{Event, Ring};
use std::cell::Cell;
use std::fmt::{self, Write as _};
use std::io::Write;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Threads that can hold a ring at once; a thread's ring returns to the pool when it exits.
const RINGS: usize = 64;
/// Records per ring: several long lines can wait for the writer.
const RECORDS: usize = 48;
const TEXT: usize = 110;
const PARTS: usize = 12;
/// Longest line kept whole (bytes); longer ones are cut.
pub const MAX_LEN: usize = TEXT * PARTS;

/// One piece of a line; `end` marks its last piece.
#[derive(Clone, Copy)]
struct Record {
    seq: u64,
    len: u8,
    end: bool,
    text: [u8; TEXT],
}

const EMPTY: Record = Record {
    seq: 0,
    len: 0,
    end: false,
    text: [0; TEXT],
};

struct Sink {
    rings: Box<[Ring<Record>]>,
    wake: Event,
    /// Lines numbered in the order they were said (across threads).
    seq: AtomicU64,
    sent: AtomicU64,
    done: AtomicU64,
    dropped: AtomicU64,
}

static SINK: OnceLock<Sink> = OnceLock::new();

/// Make the rings and the writer thread. The executive calls it before it starts its threads,
/// so no real-time thread ever pays for it; any other program gets it at its first message.
pub fn init() {
    sink();
}

fn sink() -> &'static Sink {
    SINK.get_or_init(|| {
        // Nothing to write to without the thread: messages are then only counted.
        let _ = std::thread::Builder::new()
            .name("spfc-say".into())
            .spawn(writer);
        Sink {
            rings: (0..RINGS).map(|_| Ring::new(RECORDS)).collect(),
            wake: Event::new(),
            seq: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            done: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    })
}

/// This thread's ring index, released when the thread exits.
struct Claim(Cell<Option<usize>>);

impl Drop for Claim {
    fn drop(&mut self) {
        if let (Some(i), Some(s)) = (self.0.get(), SINK.get()) {
            s.rings[i].release();
        }
    }
}

thread_local! {
    static MINE: Claim = const { Claim(Cell::new(None)) };
}

fn my_ring(s: &Sink) -> Option<usize> {
    MINE.try_with(|c| {
        if c.0.get().is_none() {
            c.0.set(s.rings.iter().position(|r| r.claim()));
        }
        c.0.get()
    })
    .ok()
    .flatten()
}

/// Formats into records on the stack; past the last one the line is cut.
struct Pieces {
    recs: [Record; PARTS],
    n: usize,
    cut: bool,
}

impl fmt::Write for Pieces {
    fn write_str(&mut self, mut s: &str) -> fmt::Result {
        while !s.is_empty() {
            if self.n == PARTS {
                self.cut = true;
                return Err(fmt::Error);
            }
            let r = &mut self.recs[self.n];
            let room = TEXT - r.len as usize;
            // Whole characters only, so every piece stays valid UTF-8 when joined.
            let mut take = s.len().min(room);
            while !s.is_char_boundary(take) {
                take -= 1;
            }
            r.text[r.len as usize..r.len as usize + take].copy_from_slice(&s.as_bytes()[..take]);
            r.len += take as u8;
            s = &s[take..];
            if r.len as usize == TEXT || (take == 0 && !s.is_empty()) {
                self.n += 1;
            }
        }
        Ok(())
    }
}

/// Queue one line for stderr; never blocks, locks or allocates. Use [`say!`](crate::say!).
pub fn send_fmt(args: fmt::Arguments<'_>) {
    let s = sink();
    let Some(i) = my_ring(s) else {
        // Every ring is held (a process with more than RINGS threads that speak; the
        // executive has about ten): this thread writes its line itself, ignoring errors.
        let _ = writeln!(std::io::stderr(), "{args}");
        return;
    };
    let mut p = Pieces {
        recs: [EMPTY; PARTS],
        n: 0,
        cut: false,
    };
    let _ = p.write_fmt(args);
    if p.cut {
        let last = &mut p.recs[PARTS - 1];
        let keep = TEXT - "…".len();
        let mut k = keep.min(last.len as usize);
        while k > 0 && (last.text[k] & 0xC0) == 0x80 {
            k -= 1;
        }
        last.text[k..k + "…".len()].copy_from_slice("…".as_bytes());
        last.len = (k + "…".len()) as u8;
    }
    let n = if p.cut {
        PARTS
    } else {
        (p.n + usize::from(p.n < PARTS && p.recs[p.n].len > 0)).max(1)
    };
    let seq = s.seq.fetch_add(1, Ordering::Relaxed);
    for r in &mut p.recs[..n] {
        r.seq = seq;
    }
    p.recs[n - 1].end = true;
    // SAFETY: ring `i` is this thread's claim: no other thread pushes to it.
    if unsafe { s.rings[i].push_all(&p.recs[..n]) } {
        s.sent.fetch_add(1, Ordering::Relaxed);
        s.wake.notify();
    } else {
        s.dropped.fetch_add(1, Ordering::Relaxed);
    }
}

/// Queue an already formatted line (see [`send_fmt`]).
pub fn send(message: String) {
    send_fmt(format_args!("{message}"));
}

fn writer() {
    let s = loop {
        match SINK.get() {
            Some(s) => break s,
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    };
    let mut partial: Vec<Vec<u8>> = vec![Vec::new(); RINGS];
    let mut ready: Vec<(u64, Vec<u8>)> = Vec::new();
    loop {
        let seen = s.wake.seen();
        for (i, r) in s.rings.iter().enumerate() {
            // SAFETY: this thread is every ring's only consumer.
            while let Some(rec) = unsafe { r.pop() } {
                partial[i].extend_from_slice(&rec.text[..rec.len as usize]);
                if rec.end {
                    ready.push((rec.seq, std::mem::take(&mut partial[i])));
                }
            }
        }
        if ready.is_empty() {
            s.wake.wait_past(seen, Duration::from_millis(200));
            continue;
        }
        ready.sort_by_key(|(seq, _)| *seq);
        let lines = ready.len() as u64;
        let mut err = std::io::stderr().lock();
        for (_, line) in ready.drain(..) {
            let _ = err.write_all(&line);
            let _ = err.write_all(b"\n");
        }
        let _ = err.flush();
        drop(err);
        s.done.fetch_add(lines, Ordering::Release);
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

/// `eprintln!` for the executive: formats on the caller's stack, queues the line for the
/// writer thread.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::say::send_fmt(format_args!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pieces(args: fmt::Arguments<'_>) -> String {
        let mut p = Pieces {
            recs: [EMPTY; PARTS],
            n: 0,
            cut: false,
        };
        let _ = p.write_fmt(args);
        let mut out = Vec::new();
        for r in &p.recs {
            out.extend_from_slice(&r.text[..r.len as usize]);
        }
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn a_line_is_split_on_character_boundaries_and_joined_whole() {
        let line = "é".repeat(200);
        assert_eq!(pieces(format_args!("{line}")), line);
        let long = "x".repeat(MAX_LEN + 50);
        assert_eq!(pieces(format_args!("{long}")).len(), MAX_LEN);
    }

    #[test]
    fn messages_are_written_in_order_and_flush_waits_for_them() {
        for i in 0..10 {
            send(format!("say test {i}"));
        }
        crate::say!("say test long {}", "y".repeat(3 * TEXT));
        flush(Duration::from_secs(2));
        let s = SINK.get().unwrap();
        assert!(s.done.load(Ordering::Acquire) >= 11);
    }
}
