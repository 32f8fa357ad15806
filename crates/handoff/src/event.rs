//! A futex-backed event: a counter that [`Event::notify`] bumps and [`Event::wait_past`]
//! sleeps on. Neither side ever waits for the other to finish an operation: the notifier does
//! one atomic add and, only when someone sleeps, one `FUTEX_WAKE`; the waiter sleeps in
//! `FUTEX_WAIT`, which the kernel returns from at once when the counter already moved.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// "Something new happened", with a timed wait. Shared by reference (`Arc<Event>` or a
/// field of a shared struct).
#[derive(Debug, Default)]
pub struct Event {
    count: AtomicU32,
    sleepers: AtomicU32,
}

impl Event {
    pub const fn new() -> Event {
        Event {
            count: AtomicU32::new(0),
            sleepers: AtomicU32::new(0),
        }
    }

    /// The count now: pass it to [`Event::wait_past`] after checking the condition, so a
    /// notification between the check and the wait is not missed.
    pub fn seen(&self) -> u32 {
        self.count.load(Ordering::SeqCst)
    }

    /// Bump the count and wake every sleeper.
    pub fn notify(&self) {
        self.count.fetch_add(1, Ordering::SeqCst);
        // SeqCst on both sides: a sleeper that registered after this load re-reads the count
        // after registering and sees the bump, so skipping the syscall loses no wake-up.
        if self.sleepers.load(Ordering::SeqCst) > 0 {
            futex_wake(&self.count);
        }
    }

    /// Sleep until the count differs from `seen` or `timeout` passed; whether it moved.
    pub fn wait_past(&self, seen: u32, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.count.load(Ordering::SeqCst) != seen {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            self.sleepers.fetch_add(1, Ordering::SeqCst);
            if self.count.load(Ordering::SeqCst) == seen {
                futex_wait(&self.count, seen, deadline - now);
            }
            self.sleepers.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// futex(2) FUTEX_WAIT_PRIVATE: sleeps while `*word == expected`, at most `timeout`; returns on
/// a wake, a signal, a timeout or a changed word alike (the caller re-checks).
fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `word` is a live, aligned u32 for the duration of the call; the timespec is on
    // this stack frame; the kernel only reads both.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

fn futex_wake(word: &AtomicU32) {
    // SAFETY: as above; FUTEX_WAKE only reads the address as a key.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
            i32::MAX,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_wait_returns_at_the_notify_and_times_out_without_one() {
        let e = Arc::new(Event::new());
        let seen = e.seen();
        let t0 = Instant::now();
        assert!(!e.wait_past(seen, Duration::from_millis(20)));
        assert!(t0.elapsed() >= Duration::from_millis(20));
        let e2 = e.clone();
        let n = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            e2.notify();
        });
        let t0 = Instant::now();
        assert!(e.wait_past(seen, Duration::from_secs(5)));
        let took = t0.elapsed();
        n.join().unwrap();
        assert!(took < Duration::from_secs(2), "woke after {took:?}");
        // Already past: no sleep at all.
        assert!(e.wait_past(seen, Duration::from_secs(5)));
    }
}
