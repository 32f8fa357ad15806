//! Hostile consensus traffic for `--spoof` and `--replay`: what a machine on the network could
//! send. Neither may change anything; every datagram must be counted by its receivers.

use spfc_hal::peer::Key;
use spfc_hal::peer::message::{LEN, Repr, Status};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub enum Kind {
    /// Well-formed state messages from agent 1's id under a wrong key, new sequence numbers.
    WrongKey,
    /// One authentic state message of agent 1 (right key and path) with an old sequence
    /// number, re-sent unchanged from `from` on: a captured datagram played back.
    Replay {
        key: Key,
        sequence: u64,
        path_hash: u64,
        from: Instant,
    },
}

/// Send at `hz` to every address until `stop`; returns how many datagrams went to each.
/// With `ns` (`--netns`) it sends from that namespace, as another host of the lab network.
pub fn spawn(
    kind: Kind,
    addrs: Vec<SocketAddr>,
    hz: f64,
    ns: Option<std::fs::File>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<u64> {
    std::thread::spawn(move || {
        if let Some(ns) = &ns
            && let Err(e) = lab_emu::net::ns::enter(ns)
        {
            eprintln!("spfc demo: forger: {e}");
            return 0;
        }
        let Ok(sock) = UdpSocket::bind("0.0.0.0:0") else {
            eprintln!("spfc demo: forger: no socket");
            return 0;
        };
        let wrong = Key::new(&[0x5a; 32]);
        let mut buf = [0u8; LEN];
        let mut n = 0u64;
        let period = Duration::from_secs_f64(1.0 / hz.clamp(1.0, 10_000.0));
        if let Kind::Replay { from, .. } = &kind {
            while Instant::now() < *from && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let (m, key) = match &kind {
                Kind::WrongKey => (
                    Repr {
                        agent: 1,
                        epoch: u64::MAX,
                        sequence: u64::MAX - 1_000_000 + n,
                        sent_ns: 0,
                        path_hash: 0,
                        s: 100.0,
                        sdot: 0.0,
                        ey: 0.0,
                        status: Status::READY,
                    },
                    &wrong,
                ),
                Kind::Replay {
                    key,
                    sequence,
                    path_hash,
                    ..
                } => (
                    Repr {
                        agent: 1,
                        epoch: *sequence,
                        sequence: *sequence,
                        sent_ns: *sequence,
                        path_hash: *path_hash,
                        s: 0.0,
                        sdot: 0.0,
                        ey: 0.0,
                        status: Status::READY,
                    },
                    key,
                ),
            };
            n += 1;
            if m.emit(&mut buf, key).is_ok() {
                for a in &addrs {
                    let _ = sock.send_to(&buf, a);
                }
            }
            next += period;
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
        n
    })
}
