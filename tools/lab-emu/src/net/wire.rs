//! One impaired link: a thread that moves Ethernet frames between two TAP devices (the host's
//! `eth0` and its port on the bridge), through a [`DelayLine`] in each direction.

use super::impair::{Counters, DelayLine, Impairment};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tun_tap::Iface;

/// Frames seen on each direction of a link, when its thread ends.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct LinkStats {
    /// Host → bridge (the host's egress, where `tc netem` would sit).
    pub egress: Counters,
    /// Bridge → host.
    pub ingress: Counters,
}

/// Start the link's thread; it runs until `stop`, then returns its counters. `seed` makes
/// the loss and jitter draws repeatable.
pub fn spawn(
    name: String,
    host: Iface,
    bridge: Iface,
    egress: Impairment,
    ingress: Impairment,
    seed: u64,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<LinkStats>> {
    host.set_non_blocking()?;
    bridge.set_non_blocking()?;
    std::thread::Builder::new()
        .name(format!("wire-{name}"))
        .spawn(move || {
            // The network of a real lab does not stall when the emulating computer is busy.
            crate::realtime_thread(crate::WIRE_PRIORITY);
            let mut up = DelayLine::new(egress, seed);
            let mut down = DelayLine::new(ingress, seed ^ 0x9e37_79b9_7f4a_7c15);
            let t0 = Instant::now();
            let now = || t0.elapsed().as_nanos() as u64;
            let mut buf = vec![0u8; 65_536];
            while !stop.load(Ordering::Relaxed) {
                let next = [up.next_due(), down.next_due()].into_iter().flatten().min();
                let wait = next.map_or(Duration::from_millis(50), |d| {
                    Duration::from_nanos(d.saturating_sub(now())).min(Duration::from_millis(50))
                });
                wait_readable(&host, &bridge, wait);
                drain(&host, &mut buf, &mut up, now());
                drain(&bridge, &mut buf, &mut down, now());
                let t = now();
                // A full TAP queue drops the frame, like a full device queue would.
                up.release(t, |f| {
                    let _ = bridge.send(f);
                });
                down.release(t, |f| {
                    let _ = host.send(f);
                });
            }
            LinkStats {
                egress: up.counters,
                ingress: down.counters,
            }
        })
}

fn drain(from: &Iface, buf: &mut [u8], line: &mut DelayLine, now: u64) {
    while let Ok(n) = from.recv(buf) {
        if n == 0 {
            break;
        }
        line.push(now, &buf[..n]);
    }
}

/// Block until either device has a frame or `wait` passes (nanosecond timeout: ppoll).
fn wait_readable(a: &Iface, b: &Iface, wait: Duration) {
    let mut fds = [
        libc::pollfd {
            fd: a.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        },
        libc::pollfd {
            fd: b.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        },
    ];
    let ts = libc::timespec {
        tv_sec: wait.as_secs() as libc::time_t,
        tv_nsec: wait.subsec_nanos() as libc::c_long,
    };
    // SAFETY: two valid pollfd entries and a timespec on the stack; no signal mask change.
    unsafe { libc::ppoll(fds.as_mut_ptr(), 2, &ts, std::ptr::null()) };
}
