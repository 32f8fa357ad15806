//! The freeze test's tool: stop a thread at whatever instruction it is at (a signal whose
//! handler sleeps until thawed), run the other side's operation, and see whether it returns.
//!
//! A preempted SCHED_FIFO thread on a busy CPU is exactly such a frozen thread, so an
//! operation that returns while its peer is frozen anywhere cannot spin on that peer under
//! real-time scheduling either. For tests only; SIGUSR2 is taken for the process.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

static FROZEN: AtomicBool = AtomicBool::new(false);
static THAW: AtomicBool = AtomicBool::new(false);
/// One freeze at a time in the process (tests run in parallel threads).
static ONE: Mutex<()> = Mutex::new(());

extern "C" fn on_freeze(_: libc::c_int) {
    FROZEN.store(true, Ordering::SeqCst);
    while !THAW.load(Ordering::SeqCst) {
        let ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 20_000,
        };
        // SAFETY: nanosleep is async-signal-safe; the timespec is on this frame.
        unsafe { libc::nanosleep(&ts, std::ptr::null_mut()) };
    }
    FROZEN.store(false, Ordering::SeqCst);
}

fn install() {
    static DONE: std::sync::Once = std::sync::Once::new();
    DONE.call_once(|| {
        // SAFETY: a plain handler (no SA_SIGINFO) for SIGUSR2, installed once.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_freeze as *const () as usize;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(libc::SIGUSR2, &sa, std::ptr::null_mut());
        }
    });
}

/// The calling thread's kernel id (for [`Frozen::new`]).
pub fn tid() -> i32 {
    // SAFETY: gettid has no arguments and cannot fail.
    unsafe { libc::gettid() }
}

/// A thread frozen until this is dropped (or [`Frozen::thaw`]).
pub struct Frozen {
    _one: std::sync::MutexGuard<'static, ()>,
}

impl Frozen {
    /// Freeze thread `tid` of this process; `None` if it did not stop within a second (it
    /// exited, or it blocks the signal).
    pub fn new(tid: i32) -> Option<Frozen> {
        install();
        let one = ONE.lock().unwrap_or_else(|e| e.into_inner());
        THAW.store(false, Ordering::SeqCst);
        // SAFETY: tgkill to a thread of our own process with a handled signal.
        if unsafe { libc::syscall(libc::SYS_tgkill, libc::getpid(), tid, libc::SIGUSR2) } != 0 {
            return None;
        }
        let t0 = Instant::now();
        while !FROZEN.load(Ordering::SeqCst) {
            if t0.elapsed() > Duration::from_secs(1) {
                THAW.store(true, Ordering::SeqCst);
                return None;
            }
            std::hint::spin_loop();
        }
        Some(Frozen { _one: one })
    }

    pub fn thaw(self) {}
}

impl Drop for Frozen {
    fn drop(&mut self) {
        THAW.store(true, Ordering::SeqCst);
        let t0 = Instant::now();
        while FROZEN.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(5) {
            std::hint::spin_loop();
        }
    }
}

/// What [`trials`] found.
#[derive(Debug, Clone, Copy, Default)]
pub struct Verdict {
    pub freezes: u64,
    /// Operations that burned CPU past the limit while the peer was frozen: they spun on it.
    pub spun: u64,
    /// Operations past the limit that did not burn the CPU (this thread was preempted).
    pub preempted: u64,
    /// Longest operation that returned on its own, ns.
    pub worst_ns: u64,
}

/// `lower` runs in a loop on a thread of its own; `n` times (or until `stop_at_spins` spins),
/// this thread runs `higher` for a random few microseconds, freezes the lower thread wherever it
/// is, and times one more `higher`. An operation still running after `limit` is ended by a
/// watchdog that thaws the peer; it counts as spun if it burned at least half the limit of CPU.
pub fn trials(
    n: u64,
    stop_at_spins: u64,
    limit: Duration,
    mut lower: impl FnMut() + Send,
    mut higher: impl FnMut(),
) -> Verdict {
    // One set of trials at a time: parallel tests would compete for the two CPUs.
    static TRIALS: Mutex<()> = Mutex::new(());
    let _one = TRIALS.lock().unwrap_or_else(|e| e.into_inner());
    let quit = AtomicBool::new(false);
    let lower_tid = AtomicI32::new(0);
    // The op's start (ns since `t0`, 0 = none); the watchdog thaws when it is older than `limit`.
    let in_op = AtomicU64::new(0);
    let t0 = Instant::now();
    let mut v = Verdict::default();
    std::thread::scope(|s| {
        s.spawn(|| {
            lower_tid.store(tid(), Ordering::SeqCst);
            while !quit.load(Ordering::Relaxed) {
                lower();
            }
        });
        s.spawn(|| {
            while !quit.load(Ordering::Relaxed) {
                let start = in_op.load(Ordering::SeqCst);
                if start != 0 && t0.elapsed().as_nanos() as u64 - start > limit.as_nanos() as u64 {
                    THAW.store(true, Ordering::SeqCst);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        while lower_tid.load(Ordering::SeqCst) == 0 {
            std::thread::yield_now();
        }
        let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ u64::from(std::process::id());
        for _ in 0..n {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            let until = Instant::now() + Duration::from_nanos(500 + rng % 20_000);
            while Instant::now() < until {
                higher();
            }
            let Some(frozen) = Frozen::new(lower_tid.load(Ordering::SeqCst)) else {
                continue;
            };
            v.freezes += 1;
            let cpu0 = thread_cpu_ns();
            let w0 = Instant::now();
            in_op.store((w0 - t0).as_nanos().max(1) as u64, Ordering::SeqCst);
            higher();
            in_op.store(0, Ordering::SeqCst);
            let (wall, cpu) = (w0.elapsed(), thread_cpu_ns() - cpu0);
            let thawed = THAW.load(Ordering::SeqCst);
            drop(frozen);
            if thawed || wall > limit {
                if cpu >= limit.as_nanos() as u64 / 2 {
                    v.spun += 1;
                } else {
                    v.preempted += 1;
                }
            } else {
                v.worst_ns = v.worst_ns.max(wall.as_nanos() as u64);
            }
            if v.spun >= stop_at_spins {
                break;
            }
        }
        quit.store(true, Ordering::Relaxed);
    });
    v
}

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: writes one timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
