//! Real-time scaffolding: a periodic timer on absolute monotonic deadlines, and thread set-up
//! (SCHED_FIFO priority, CPU affinity, mlockall) that warns once where the OS refuses.

use std::time::{Duration, Instant};

/// Fixed-rate loop timer. Deadlines are absolute (next = previous + period), so the loop does
/// not drift; a missed slot is skipped, not burst through, and counted (copper-rs's
/// `LoopRateLimiter`, ros2_control's periodic sleep policy). It sleeps until `spin` before the
/// deadline and spins the rest, because the kernel's sleep overshoots by tens of µs.
#[derive(Debug)]
pub struct Periodic {
    period: Duration,
    next: Instant,
    spin: Duration,
    overruns: u64,
}

/// One tick of a [`Periodic`].
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    pub deadline: Instant,
    pub woke: Instant,
    /// Slots skipped before this tick because the loop was late.
    pub skipped: u64,
}

impl Periodic {
    pub fn new(period: Duration, spin: Duration, start: Instant) -> Self {
        Periodic {
            period,
            next: start,
            spin: spin.min(period / 2),
            overruns: 0,
        }
    }

    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Move the following deadlines by `by` seconds (phase locking to another clock's events),
    /// limited to half a period each call.
    pub fn shift(&mut self, by: f64) {
        let lim = self.period.as_secs_f64() / 2.0;
        let by = by.clamp(-lim, lim);
        if by >= 0.0 {
            self.next += Duration::from_secs_f64(by);
        } else {
            self.next = self
                .next
                .checked_sub(Duration::from_secs_f64(-by))
                .unwrap_or(self.next);
        }
    }

    /// Block until the next deadline.
    pub fn wait(&mut self) -> Tick {
        let mut skipped = 0;
        let now = Instant::now();
        // Late by more than one period: skip the slots we missed.
        if now > self.next + self.period {
            let late = now.duration_since(self.next).as_nanos() / self.period.as_nanos().max(1);
            skipped = late as u64;
            self.next += self.period * late as u32;
            self.overruns += skipped;
        }
        if let Some(d) = self.next.checked_duration_since(Instant::now() + self.spin) {
            std::thread::sleep(d);
        }
        while Instant::now() < self.next {
            std::hint::spin_loop();
        }
        let tick = Tick {
            deadline: self.next,
            woke: Instant::now(),
            skipped,
        };
        self.next += self.period;
        tick
    }
}

/// Real-time set-up for the calling thread. Returns a warning to print once, or `None`.
pub fn make_realtime(name: &str, priority: Option<u8>, cpu: Option<usize>) -> Option<String> {
    let mut warn = Vec::new();
    if let Some(p) = priority {
        use thread_priority::*;
        let r = ThreadPriorityValue::try_from(p)
            .map_err(|e| format!("{e:?}"))
            .and_then(|v| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(v),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        if let Err(e) = r {
            warn.push(format!(
                "SCHED_FIFO priority {p} refused ({e}); running with normal scheduling \
                 (needs root or CAP_SYS_NICE / an rtprio limit)"
            ));
        }
    }
    if let Some(c) = cpu {
        let ok = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|id| id.id == c))
            .is_some_and(core_affinity::set_for_current);
        if !ok {
            warn.push(format!("CPU affinity to core {c} refused or no such core"));
        }
    }
    if warn.is_empty() {
        None
    } else {
        Some(format!("{name}: {}", warn.join("; ")))
    }
}

/// Lock all current and future pages in RAM so page faults cannot stall the control loop.
pub fn lock_memory() -> Result<(), String> {
    // SAFETY: mlockall takes flags only and touches no Rust-managed memory.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_loop_skips_missed_slots_instead_of_bursting() {
        let start = Instant::now();
        let mut p = Periodic::new(Duration::from_millis(10), Duration::from_micros(100), start);
        p.wait();
        std::thread::sleep(Duration::from_millis(35));
        let t = p.wait();
        assert!(t.skipped >= 2, "{t:?}");
        assert_eq!(p.overruns(), t.skipped);
        // The next deadline is on the original grid.
        let grid = t.deadline.duration_since(start).as_nanos() % 10_000_000;
        assert_eq!(grid, 0);
    }

    #[test]
    fn deadlines_are_absolute() {
        let start = Instant::now();
        let mut p = Periodic::new(Duration::from_millis(5), Duration::from_micros(200), start);
        let mut last = None;
        for _ in 0..5 {
            let t = p.wait();
            assert!(t.woke >= t.deadline);
            if let Some(l) = last {
                assert_eq!(
                    t.deadline.duration_since(l),
                    Duration::from_millis(5 * (1 + t.skipped))
                );
            }
            last = Some(t.deadline);
        }
    }
}
