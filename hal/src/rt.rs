//! Real-time scaffolding: a periodic timer on absolute monotonic deadlines, and thread set-up
//! (SCHED_FIFO priorities per role, CPU affinity, mlockall) whose refusals are reported once.

use std::time::{Duration, Instant};

/// Fixed-rate loop timer. Deadlines are absolute (next = previous + period), so the loop does
/// not drift; a missed slot is skipped, not burst through, and counted (copper-rs's
/// `LoopRateLimiter`, ros2_control's periodic sleep policy). It sleeps until `spin` before the
/// deadline and spins the rest, because the kernel's sleep overshoots by tens of µs; with
/// `spin` zero it only sleeps (the tools' loops: `spfc base`, the emulated Creates and Motive,
/// `latency-hist ping`, the demo's forgers), waking those tens of µs late.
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

/// `[threads] priority` when the agent file does not set it: the serial thread's SCHED_FIFO
/// priority. Below 90 (the unit's `LimitRTPRIO`) so the emulated lab's threads (85, 86) and
/// `cyclictest` comparisons fit above or beside it; above 50, where a PREEMPT_RT kernel puts
/// its interrupt threads, would starve them, so the executive stays out of that range only
/// with its threads that block (all of them: none spins longer than 0.3 ms).
pub const DEFAULT_PRIORITY: u8 = 80;

/// The executive's real-time threads. Which outranks which, and why: on two cores the four
/// threads rarely run at once, but when they do, the short stage nearest the wheels goes first:
/// - serial (top): writes the command the instant it exists, a few µs; it ends the end-to-end
///   latency, and a stop must never wait behind a solve.
/// - mocap (top − 1): 120 short wake-ups a second (receive, parse, publish); its receipt stamp
///   starts the pose age, and it must not wait behind the control loop's 0.3 ms pre-deadline
///   spin or its solve (rate-monotonic: the fastest stream ranks higher).
/// - control (top − 2): 10 Hz, the longest work (the MPC solve); it waits for the mocap
///   thread's fresh pose, so ranking above it would only delay its own input.
/// - consensus (top − 10): neighbours' states are latest-value at 10 Hz and tolerate a
///   period's delay (`formation.latency`); they must never delay this robot's own chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Serial,
    Mocap,
    Control,
    Consensus,
}

impl Role {
    pub fn thread_name(self) -> &'static str {
        match self {
            Role::Serial => "spfc-serial",
            Role::Mocap => "spfc-mocap",
            Role::Control => "spfc-control",
            Role::Consensus => "spfc-consensus",
        }
    }

    /// This thread's priority when the serial thread has `top` (never below 1).
    pub fn priority(self, top: u8) -> u8 {
        let below = match self {
            Role::Serial => 0,
            Role::Mocap => 1,
            Role::Control => 2,
            Role::Consensus => 10,
        };
        top.saturating_sub(below).max(1)
    }
}

/// What one thread asked the OS for and what it got (reported once, and in summary.json).
#[derive(Debug, Clone, PartialEq)]
pub struct Grant {
    pub thread: &'static str,
    /// SCHED_FIFO priority asked for; `None` = normal scheduling on purpose.
    pub asked: Option<u8>,
    /// The SCHED_FIFO priority the thread runs at; `None` = normal scheduling.
    pub granted: Option<u8>,
    pub cpu: Option<usize>,
    /// Why the priority or the affinity was refused.
    pub error: Option<String>,
}

/// Where a real-time thread may run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Affinity {
    /// Anywhere the process may run.
    Free,
    /// The last CPU the process may run on ([`auto_cpu`]), but only once SCHED_FIFO is
    /// granted: a normal-priority thread pinned to one CPU could not escape a busy one.
    Auto,
    /// This CPU, whatever the scheduling class.
    Cpu(usize),
}

/// The CPUs the calling thread may run on (its affinity mask, so `taskset` and systemd's
/// `CPUAffinity=` are respected), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    let mut ids: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    ids.sort_unstable();
    ids
}

/// The CPU [`Affinity::Auto`] pins to: the last allowed one, away from CPU 0 where a small
/// computer's interrupts land by default. Every real-time thread of one agent gets the same
/// one, so each hand-off (pose → step → command) is a preemption on that CPU instead of a
/// wake-up of the other: pose age p50 4–7 µs against 11 (quiet) and 20–23 µs (both CPUs
/// busy) on this project's VM (`docs/realtime.md`, "One CPU for the chain").
pub fn auto_cpu() -> Option<usize> {
    allowed_cpus().last().copied()
}

/// Real-time set-up for the calling thread: SCHED_FIFO `priority` (none = leave it normal)
/// and its affinity. Never fails: the result says what the OS refused.
pub fn make_realtime(role: Role, top: Option<u8>, affinity: Affinity) -> Grant {
    let asked = top.map(|t| role.priority(t));
    let mut grant = Grant {
        thread: role.thread_name(),
        asked,
        granted: None,
        cpu: None,
        error: None,
    };
    let mut errors = Vec::new();
    if let Some(p) = asked {
        let param = libc::sched_param {
            sched_priority: p as i32,
        };
        // SAFETY: sets the calling thread's own policy from a plain struct.
        let r =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if r == 0 {
            grant.granted = Some(p);
        } else {
            errors.push(format!(
                "SCHED_FIFO {p}: {}",
                std::io::Error::from_raw_os_error(r)
            ));
        }
    }
    let cpu = match affinity {
        Affinity::Free => None,
        Affinity::Auto => grant.granted.and_then(|_| auto_cpu()),
        Affinity::Cpu(c) => Some(c),
    };
    if let Some(c) = cpu {
        let ok = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|id| id.id == c))
            .is_some_and(core_affinity::set_for_current);
        if ok {
            grant.cpu = Some(c);
        } else {
            errors.push(format!("affinity to CPU {c} refused or no such CPU"));
        }
    }
    if !errors.is_empty() {
        grant.error = Some(errors.join("; "));
    }
    grant
}

/// Whether the kernel grants SCHED_FIFO `priority` to a new thread of this process: the thread
/// asks for it and exits, so the asker (the doctor, the demo) never runs real time itself.
pub fn fifo_allowed(priority: u8) -> Result<(), String> {
    std::thread::spawn(move || {
        let p = libc::sched_param {
            sched_priority: priority as i32,
        };
        // SAFETY: sets this scratch thread's own policy.
        let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
        if r == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(r).to_string())
        }
    })
    .join()
    .unwrap_or_else(|_| Err("scratch thread panicked".into()))
}

/// (soft, hard) limit of resource `res`.
pub fn rlimit(res: libc::__rlimit_resource_t) -> (u64, u64) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct we pass.
    unsafe { libc::getrlimit(res, &mut r) };
    (r.rlim_cur, r.rlim_max)
}

/// A limit as people write it (`unlimited` for RLIM_INFINITY).
pub fn show_limit(v: u64) -> String {
    if v == libc::RLIM_INFINITY {
        "unlimited".into()
    } else {
        v.to_string()
    }
}

/// Whether this process has capability `cap` in its effective set (/proc/self/status CapEff).
pub fn has_capability(cap: u32) -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|bits| bits & (1 << cap) != 0)
}

const CAP_IPC_LOCK: u32 = 14;

/// Whether locking all current and future memory is allowed without making later allocations
/// fail: an unlimited RLIMIT_MEMLOCK or CAP_IPC_LOCK. A finite limit would let mlockall
/// succeed now and a thread's stack or a buffer fail later, so that case is refused up front.
pub fn memory_lock_allowed() -> Result<(), String> {
    let (soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
    if soft == libc::RLIM_INFINITY || has_capability(CAP_IPC_LOCK) {
        Ok(())
    } else {
        Err(format!(
            "RLIMIT_MEMLOCK {} and no CAP_IPC_LOCK",
            show_limit(soft)
        ))
    }
}

/// Lock all current and future pages in RAM so page faults cannot stall the control loop.
pub fn lock_memory() -> Result<(), String> {
    memory_lock_allowed()?;
    // SAFETY: mlockall takes flags only and touches no Rust-managed memory.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// The one warning for a run where real time was asked for and (partly) refused, with the fix;
/// `None` when everything asked for was granted.
pub fn refusal_warning(
    grants: &[Grant],
    mlock: &Result<(), String>,
    mlock_asked: bool,
) -> Option<String> {
    let refused: Vec<String> = grants
        .iter()
        .filter(|g| g.error.is_some())
        .map(|g| format!("{} ({})", g.thread, g.error.as_deref().unwrap_or("")))
        .collect();
    let mut what = Vec::new();
    if !refused.is_empty() {
        let (soft, hard) = rlimit(libc::RLIMIT_RTPRIO);
        what.push(format!(
            "refused {} (RLIMIT_RTPRIO {}/{}); those threads run at normal priority, so other \
             load on this computer delays poses and commands by milliseconds",
            refused.join(", "),
            show_limit(soft),
            show_limit(hard)
        ));
    }
    if mlock_asked && let Err(e) = mlock {
        what.push(format!(
            "memory not locked ({e}); pages may fault under memory pressure"
        ));
    }
    if what.is_empty() {
        return None;
    }
    Some(format!(
        "real time: {}. Fix: run under spfc@.service (LimitRTPRIO=90, LimitMEMLOCK=infinity), \
         or for a shell install /etc/security/limits.d/spfc.conf (scripts/install.sh) and log \
         in again; `spfc doctor --config FILE` checks it. To run without on purpose: [threads] \
         priority = \"none\", mlockall = false",
        what.join("; ")
    ))
}

/// The `Cpus_allowed_list` of a /proc `status` text ("0-1", "1"; empty if absent).
pub fn cpus_allowed_list(status: &str) -> String {
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or("")
        .trim()
        .to_string()
}

/// One thread of a process as the scheduler sees it (from /proc/PID/task/TID/stat).
#[derive(Debug, Clone, PartialEq)]
pub struct ThreadSched {
    pub name: String,
    /// SCHED_FIFO priority; `None` for any other policy.
    pub fifo: Option<u8>,
    /// The CPUs it may run on, as the kernel lists them (`Cpus_allowed_list`, e.g. "1", "0-1").
    pub cpus: String,
}

/// Every thread of process `pid` with its scheduling (the demo and tests report what the
/// kernel says, not what a process claims). Empty if the process is gone.
pub fn thread_scheds(pid: u32) -> Vec<ThreadSched> {
    let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    let mut out: Vec<ThreadSched> = rd
        .flatten()
        .filter_map(|t| {
            let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
            let (head, rest) = stat.rsplit_once(") ")?;
            let name = head.split_once(" (")?.1.to_string();
            // proc_pid_stat(5): after the name, field 3 is first; rt_priority is field 40 and
            // policy field 41.
            let f: Vec<&str> = rest.split(' ').collect();
            let prio: u8 = f.get(40 - 3)?.parse().ok()?;
            let policy: i32 = f.get(41 - 3)?.parse().ok()?;
            let cpus = cpus_allowed_list(
                &std::fs::read_to_string(t.path().join("status")).unwrap_or_default(),
            );
            Some(ThreadSched {
                name,
                fifo: (policy == libc::SCHED_FIFO).then_some(prio),
                cpus,
            })
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_rank_serial_over_mocap_over_control_over_consensus() {
        let p = |r: Role| r.priority(DEFAULT_PRIORITY);
        assert_eq!(
            [
                p(Role::Serial),
                p(Role::Mocap),
                p(Role::Control),
                p(Role::Consensus)
            ],
            [80, 79, 78, 70]
        );
        // An old file's low number still gives valid priorities (the order may collapse).
        assert_eq!(Role::Consensus.priority(5), 1);
        assert_eq!(Role::Control.priority(1), 1);
    }

    #[test]
    fn grant_says_what_the_kernel_runs_the_thread_at() {
        let (g, kernel) = std::thread::Builder::new()
            .name("rt-probe".into())
            .spawn(|| {
                let g = make_realtime(Role::Control, Some(12), Affinity::Free);
                let me = thread_scheds(std::process::id())
                    .into_iter()
                    .find(|t| t.name == "rt-probe")
                    .expect("this thread in /proc");
                (g, me.fifo)
            })
            .unwrap()
            .join()
            .unwrap();
        assert_eq!(g.thread, "spfc-control");
        assert_eq!(g.asked, Some(10));
        // Granted or refused, the grant matches the kernel, and a refusal carries its reason.
        assert_eq!(g.granted, kernel, "{g:?}");
        assert_eq!(g.error.is_some(), g.granted.is_none(), "{g:?}");
        // Not asked: nothing changes, nothing is refused.
        let none = make_realtime(Role::Serial, None, Affinity::Auto);
        assert_eq!((none.asked, none.granted, none.error), (None, None, None));
        // Auto pins nothing at normal priority: such a thread must stay free to move.
        assert_eq!(none.cpu, None);
    }

    /// The calling thread's allowed CPUs as the kernel lists them (/proc/self/task/TID/status).
    fn kernel_allowed_list() -> String {
        // SAFETY: gettid has no arguments and cannot fail.
        let tid = unsafe { libc::gettid() };
        cpus_allowed_list(
            &std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).unwrap(),
        )
    }

    #[test]
    fn auto_pins_to_the_last_allowed_cpu_once_fifo_is_granted() {
        let before = allowed_cpus();
        assert!(!before.is_empty());
        let (g, after) = std::thread::spawn(|| {
            let g = make_realtime(Role::Mocap, Some(12), Affinity::Auto);
            (g, kernel_allowed_list())
        })
        .join()
        .unwrap();
        if g.granted.is_some() {
            let last = *before.last().unwrap();
            assert_eq!(g.cpu, Some(last), "{g:?}");
            assert_eq!(after, last.to_string(), "{g:?}");
        } else {
            // Refused (no privilege): left free, and the kernel agrees.
            assert_eq!(g.cpu, None, "{g:?}");
            assert_ne!(after, "", "{g:?}");
        }
        // An explicit CPU is pinned whatever the class; one that does not exist is refused.
        let first = before[0];
        let (g, after) = std::thread::spawn(move || {
            let g = make_realtime(Role::Serial, None, Affinity::Cpu(first));
            (g, kernel_allowed_list())
        })
        .join()
        .unwrap();
        assert_eq!((g.cpu, g.error), (Some(first), None));
        assert_eq!(after, first.to_string());
        let g = std::thread::spawn(|| make_realtime(Role::Serial, None, Affinity::Cpu(4096)))
            .join()
            .unwrap();
        assert_eq!(g.cpu, None);
        assert!(g.error.unwrap().contains("CPU 4096"));
    }

    #[test]
    fn refusal_warning_names_each_refused_thread_and_the_fix_once() {
        let ok = Grant {
            thread: "spfc-serial",
            asked: Some(80),
            granted: Some(80),
            cpu: None,
            error: None,
        };
        assert_eq!(
            refusal_warning(std::slice::from_ref(&ok), &Ok(()), true),
            None
        );
        let refused = Grant {
            thread: "spfc-control",
            asked: Some(78),
            granted: None,
            cpu: None,
            error: Some("SCHED_FIFO 78: Operation not permitted".into()),
        };
        let w = refusal_warning(&[ok, refused], &Err("RLIMIT_MEMLOCK 65536".into()), true).unwrap();
        assert!(
            w.contains("spfc-control (SCHED_FIFO 78: Operation not permitted)"),
            "{w}"
        );
        assert!(!w.contains("spfc-serial"), "{w}");
        assert!(
            w.contains("memory not locked (RLIMIT_MEMLOCK 65536)"),
            "{w}"
        );
        assert!(
            w.contains("spfc doctor") && w.contains("LimitRTPRIO=90"),
            "{w}"
        );
    }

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
    fn sleep_only_timer_stays_on_its_grid() {
        // Spin 0 (the tools' setting): woken at or after each deadline, deadlines exactly one
        // period apart unless a slot was skipped; 10 × 2 ms.
        let start = Instant::now();
        let period = Duration::from_millis(2);
        let mut p = Periodic::new(period, Duration::ZERO, start);
        let mut slots = 0;
        for _ in 0..10 {
            let t = p.wait();
            assert!(t.woke >= t.deadline);
            slots += 1 + t.skipped as u32;
            assert_eq!(t.deadline, start + period * (slots - 1));
        }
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
