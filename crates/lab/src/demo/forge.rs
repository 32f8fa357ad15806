//! Hostile traffic for `--spoof`, `--replay` and `--forge-operator`: what a machine on the
//! network, or a netbook holding the group key, could send. None may change anything; every
//! datagram must be counted by its receivers.

use spfc_wire::message::{LEN, Repr, Status};
use spfc_wire::{Key, StationKey, TAG_LEN, command, path_msg};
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
    /// Operator datagrams made by a holder of the group key `group`, in turn: a stop-all and
    /// a resume signed with an Ed25519 key seeded with the group key, a stop-all with the
    /// group key's HMAC where the signature goes, and a plan (straight 2 m, starting in 1 s)
    /// signed like the first. Fresh numbers, so only the signature can refuse them.
    Operator { group: [u8; 32] },
}

/// The `n`-th forged operator datagram of [`Kind::Operator`] into `buf`; its length.
fn forged_operator(group: &[u8; 32], n: u64, buf: &mut [u8]) -> usize {
    let signer = StationKey::from_seed(group);
    let now = spfc_hal::clock::unix_ns();
    let number = u64::MAX / 2 + n;
    let cmd = |c| command::Repr {
        command: c,
        number,
        issued_unix_ns: now,
    };
    match n % 4 {
        0 => cmd(command::Command::StopAll)
            .emit(buf, &signer)
            .unwrap_or(0),
        1 => cmd(command::Command::Resume)
            .emit(buf, &signer)
            .unwrap_or(0),
        2 => {
            let len = cmd(command::Command::StopAll)
                .emit(buf, &signer)
                .unwrap_or(0);
            if len == command::LEN {
                let body = command::LEN - spfc_wire::SIG_LEN;
                let tag = Key::new(group).tag(&buf[..body]);
                buf[body..body + TAG_LEN].copy_from_slice(&tag);
                buf[body + TAG_LEN..len].copy_from_slice(&tag);
            }
            len
        }
        _ => path_msg::Repr::new(number, now + 1_000_000_000, [0.0; 3], &[(2.0, 0.0)])
            .and_then(|p| p.emit(buf, &signer))
            .unwrap_or(0),
    }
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
        let mut obuf = [0u8; path_msg::MAX_LEN];
        let mut n = 0u64;
        let period = Duration::from_secs_f64(1.0 / hz.clamp(1.0, 10_000.0));
        if let Kind::Replay { from, .. } = &kind {
            while Instant::now() < *from && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if let Kind::Operator { group } = &kind {
                let len = forged_operator(group, n, &mut obuf);
                n += 1;
                for a in &addrs {
                    let _ = sock.send_to(&obuf[..len], a);
                }
                next += period;
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
                continue;
            }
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
                Kind::Operator { .. } => continue,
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
