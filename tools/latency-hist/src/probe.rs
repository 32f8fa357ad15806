//! The round-trip probe: `latency-hist ping` and `latency-hist echo`, the thesis's bounce test.
//!
//! `ping` sends [`spfc_hal::probe`] requests at a fixed rate on absolute deadlines of the
//! monotonic clock, stamps each with its send time, and on each reply records the round trip
//! (`rtt`) and half of it (`rtt_half`, the one-way estimate) in nanoseconds, into the same
//! interval-log format `spfc run` writes, so `latency-hist report` reads both. It counts lost,
//! reordered and duplicated replies. `echo` answers every valid request to its source, in place,
//! exactly as the executive's consensus socket does.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use spfc_hal::probe::{self as wire, Kind, Packet, Repr};
use spfc_hal::rt::Periodic;
use thiserror::Error;

use crate::log::LogWriter;
use crate::stages;

/// The largest `--count`: the receiver keeps one flag per sequence number.
pub const MAX_COUNT: u64 = 10_000_000;
/// The highest `--rate`, Hz.
pub const MAX_RATE_HZ: f64 = 100_000.0;

#[derive(Debug, Error)]
pub enum ProbeError {
    #[error("invalid setting --{key}={value}: {allowed}")]
    Setting {
        key: &'static str,
        value: String,
        allowed: &'static str,
    },
    #[error("cannot open a UDP socket for {what} {addr}: {source}")]
    Socket {
        what: &'static str,
        addr: SocketAddr,
        source: io::Error,
    },
    #[error("UDP socket failed: {0}")]
    Io(#[from] io::Error),
    #[error("cannot write the latency log {path}: {source}")]
    Log { path: PathBuf, source: io::Error },
}

/// What `ping` does; validated once by [`PingSettings::validate`].
#[derive(Debug, Clone)]
pub struct PingSettings {
    /// Where the echo listens.
    pub to: SocketAddr,
    /// Requests to send (1..=[`MAX_COUNT`]).
    pub count: u64,
    /// Send rate in Hz (> 0, ≤ [`MAX_RATE_HZ`]).
    pub rate_hz: f64,
    /// Request size in bytes, header included ([`wire::HEADER_LEN`]..=[`wire::MAX_LEN`]).
    pub size: usize,
    /// How long to wait for late replies after the last send.
    pub wait: Duration,
    /// Length of one histogram interval in the log.
    pub interval: Duration,
    /// The interval log to write, if any.
    pub log: Option<PathBuf>,
}

impl PingSettings {
    pub fn validate(&self) -> Result<(), ProbeError> {
        let bad = |key, value: String, allowed| {
            Err(ProbeError::Setting {
                key,
                value,
                allowed,
            })
        };
        if !(1..=MAX_COUNT).contains(&self.count) {
            return bad("count", self.count.to_string(), "1 to 10000000 requests");
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= MAX_RATE_HZ) {
            return bad(
                "rate",
                self.rate_hz.to_string(),
                "above 0 and at most 100000 Hz",
            );
        }
        if !(wire::HEADER_LEN..=wire::MAX_LEN).contains(&self.size) {
            return bad(
                "size",
                self.size.to_string(),
                "24 to 65507 bytes (header to max UDP payload)",
            );
        }
        if self.wait > Duration::from_secs(60) {
            return bad("wait", format!("{:?}", self.wait), "at most 60 s");
        }
        if !(Duration::from_millis(10)..=Duration::from_secs(3600)).contains(&self.interval) {
            return bad(
                "interval",
                format!("{:?}", self.interval),
                "10 ms to 3600 s",
            );
        }
        Ok(())
    }
}

/// What a ping run saw.
#[derive(Debug, Clone)]
pub struct PingOutcome {
    /// Requests handed to the socket.
    pub sent: u64,
    /// Distinct requests answered.
    pub received: u64,
    /// Sent but never answered within the wait.
    pub lost: u64,
    /// Replies that arrived after a reply to a later request.
    pub reordered: u64,
    /// Replies to a request already answered.
    pub duplicates: u64,
    /// Sends more than half a period late (the scheduler or a full socket held us up).
    pub late_sends: u64,
    /// Send or receive errors such as "connection refused" (no echo at the address).
    pub socket_errors: u64,
    /// Datagrams that were not replies to this run.
    pub foreign: u64,
    /// Round trips, ns.
    pub rtt: Histogram<u64>,
    /// Round trips / 2, ns.
    pub rtt_half: Histogram<u64>,
}

impl PingOutcome {
    /// One line with every counter.
    pub fn counters(&self) -> String {
        format!(
            "sent={} received={} lost={} reordered={} duplicates={} late_sends={} socket_errors={} foreign={}",
            self.sent,
            self.received,
            self.lost,
            self.reordered,
            self.duplicates,
            self.late_sends,
            self.socket_errors,
            self.foreign
        )
    }
}

/// The two histograms of the interval being recorded, and when it began.
struct IntervalHists {
    started: Instant,
    rtt: Histogram<u64>,
    half: Histogram<u64>,
}

impl IntervalHists {
    fn new(started: Instant) -> Self {
        IntervalHists {
            started,
            rtt: stages::new_histogram(),
            half: stages::new_histogram(),
        }
    }

    fn flush(
        &mut self,
        log: &mut Option<(PathBuf, LogWriter<io::BufWriter<std::fs::File>>)>,
        now: Instant,
    ) -> Result<(), ProbeError> {
        if let Some((path, w)) = log.as_mut() {
            let len = now.saturating_duration_since(self.started);
            let e = |source| ProbeError::Log {
                path: path.clone(),
                source,
            };
            // Both tags for every interval, even empty ones, so gaps show as zero counts.
            w.write(stages::RTT, &self.rtt, self.started, len)
                .map_err(e)?;
            w.write(stages::RTT_HALF, &self.half, self.started, len)
                .map_err(e)?;
        }
        *self = IntervalHists::new(now);
        Ok(())
    }
}

/// Run a ping to completion: all replies in, the wait after the last send over, or `stop` set.
pub fn ping(settings: &PingSettings, stop: &AtomicBool) -> Result<PingOutcome, ProbeError> {
    settings.validate()?;
    let local: SocketAddr = if settings.to.is_ipv4() {
        "0.0.0.0:0".parse().expect("literal address")
    } else {
        "[::]:0".parse().expect("literal address")
    };
    let socket_err = |source| ProbeError::Socket {
        what: "pinging",
        addr: settings.to,
        source,
    };
    let socket = UdpSocket::bind(local).map_err(socket_err)?;
    // Connected: the kernel drops datagrams from anyone else and reports ICMP refusals.
    socket.connect(settings.to).map_err(socket_err)?;
    socket
        .set_read_timeout(Some(Duration::from_millis(20)))
        .map_err(socket_err)?;
    let sender_socket = socket.try_clone().map_err(socket_err)?;

    let epoch = Instant::now();
    let mut log = match &settings.log {
        Some(path) => {
            let comment = format!(
                "latency-hist ping to {}: count {}, rate {} Hz, size {} bytes; rtt and rtt_half in ns",
                settings.to, settings.count, settings.rate_hz, settings.size
            );
            let w = LogWriter::create(path, &comment, epoch).map_err(|source| ProbeError::Log {
                path: path.clone(),
                source,
            })?;
            Some((path.clone(), w))
        }
        None => None,
    };

    let sent = Arc::new(AtomicU64::new(0));
    let late = Arc::new(AtomicU64::new(0));
    let send_errors = Arc::new(AtomicU64::new(0));
    let sending_done = Arc::new(AtomicBool::new(false));
    let stop_sender = Arc::new(AtomicBool::new(false));
    let sender = {
        let (sent, late, send_errors, done, stop_sender) = (
            sent.clone(),
            late.clone(),
            send_errors.clone(),
            sending_done.clone(),
            stop_sender.clone(),
        );
        let (count, size) = (settings.count, settings.size);
        let period = Duration::from_secs_f64(1.0 / settings.rate_hz);
        std::thread::Builder::new()
            .name("ping-send".into())
            .spawn(move || {
                let mut buf = vec![0u8; size];
                // Absolute deadlines; more than a period behind, the missed slots are skipped
                // instead of burst through. Sleep only, as before (no spinning core).
                let mut timer = Periodic::new(period, Duration::ZERO, Instant::now());
                for seq in 0..count {
                    if stop_sender.load(Ordering::Relaxed) {
                        break;
                    }
                    let tick = timer.wait();
                    if tick.skipped > 0 || tick.woke - tick.deadline > period / 2 {
                        late.fetch_add(1, Ordering::Relaxed);
                    }
                    let sent_ns = epoch.elapsed().as_nanos() as u64;
                    let repr = Repr {
                        kind: Kind::Request,
                        sequence: seq,
                        sent_ns,
                        len: size,
                    };
                    // `size` was validated and `buf` has exactly that length: emit cannot fail.
                    if repr.emit(&mut buf).is_ok() {
                        match sender_socket.send(&buf) {
                            Ok(_) => {
                                sent.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(_) => {
                                send_errors.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                }
                done.store(true, Ordering::Release);
            })?
    };

    let count = settings.count;
    let mut seen = vec![false; count as usize];
    let mut highest: Option<u64> = None;
    let mut out = PingOutcome {
        sent: 0,
        received: 0,
        lost: 0,
        reordered: 0,
        duplicates: 0,
        late_sends: 0,
        socket_errors: 0,
        foreign: 0,
        rtt: stages::new_histogram(),
        rtt_half: stages::new_histogram(),
    };
    let mut interval = IntervalHists::new(epoch);
    let mut buf = vec![0u8; wire::MAX_LEN + 1];
    let mut done_at: Option<Instant> = None;
    let result = loop {
        let received = socket.recv(&mut buf);
        let now = Instant::now();
        let now_ns = now.duration_since(epoch).as_nanos() as u64;
        match received {
            Ok(n) => match Packet::new_checked(&buf[..n]).and_then(|p| Repr::parse(&p)) {
                Ok(r) if r.kind == Kind::Reply && r.sequence < count && r.sent_ns <= now_ns => {
                    let slot = &mut seen[r.sequence as usize];
                    if *slot {
                        out.duplicates += 1;
                    } else {
                        *slot = true;
                        out.received += 1;
                        if highest.is_some_and(|h| r.sequence < h) {
                            out.reordered += 1;
                        }
                        highest = highest.max(Some(r.sequence));
                        let rtt = (now_ns - r.sent_ns).max(1);
                        // Auto-resizing histograms accept every u64.
                        let _ = out.rtt.record(rtt);
                        let _ = out.rtt_half.record(rtt / 2);
                        let _ = interval.rtt.record(rtt);
                        let _ = interval.half.record(rtt / 2);
                    }
                }
                _ => out.foreign += 1,
            },
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => out.socket_errors += 1,
            Err(e) => break Err(ProbeError::Io(e)),
        }
        if now.saturating_duration_since(interval.started) >= settings.interval
            && let Err(e) = interval.flush(&mut log, now)
        {
            break Err(e);
        }
        if done_at.is_none() && sending_done.load(Ordering::Acquire) {
            done_at = Some(now);
        }
        let all_in = done_at.is_some() && out.received >= sent.load(Ordering::Relaxed);
        let waited = done_at.is_some_and(|t| now.saturating_duration_since(t) >= settings.wait);
        if all_in || waited || stop.load(Ordering::Relaxed) {
            break Ok(());
        }
    };
    stop_sender.store(true, Ordering::Relaxed);
    let _ = sender.join();
    result?;
    interval.flush(&mut log, Instant::now())?;

    out.sent = sent.load(Ordering::Relaxed);
    out.lost = out.sent.saturating_sub(out.received);
    out.late_sends = late.load(Ordering::Relaxed);
    out.socket_errors += send_errors.load(Ordering::Relaxed);
    if let Some((path, mut w)) = log {
        let e = |source| ProbeError::Log {
            path: path.clone(),
            source,
        };
        let note = format!("{}{}]", crate::log::NOTE_PREFIX, out.counters());
        // NOTE_PREFIX carries the '#' that `comment` adds.
        w.comment(note.trim_start_matches('#')).map_err(e)?;
        w.flush().map_err(e)?;
    }
    Ok(out)
}

/// What an echo run answered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EchoOutcome {
    /// Requests answered.
    pub answered: u64,
    /// Datagrams that were not valid requests, dropped unanswered.
    pub ignored: u64,
}

/// Bind the echo socket (port 0 picks a free one; [`UdpSocket::local_addr`] tells which).
pub fn bind_echo(addr: SocketAddr) -> Result<UdpSocket, ProbeError> {
    UdpSocket::bind(addr).map_err(|source| ProbeError::Socket {
        what: "echo on",
        addr,
        source,
    })
}

/// Answer requests on `socket` until `until` (if any) or `stop`. Each valid request is turned
/// into its reply in place and sent back to its source; anything else is counted and dropped.
pub fn echo(
    socket: &UdpSocket,
    until: Option<Instant>,
    stop: &AtomicBool,
) -> Result<EchoOutcome, ProbeError> {
    socket.set_read_timeout(Some(Duration::from_millis(50)))?;
    let mut buf = vec![0u8; wire::MAX_LEN + 1];
    let mut out = EchoOutcome::default();
    while !stop.load(Ordering::Relaxed) && until.is_none_or(|t| Instant::now() < t) {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => match wire::make_reply_in_place(&mut buf[..n]) {
                Ok(_) => match socket.send_to(&buf[..n], from) {
                    Ok(_) => out.answered += 1,
                    // The pinger may be gone; that is its business, not a reason to stop.
                    Err(_) => out.ignored += 1,
                },
                Err(_) => out.ignored += 1,
            },
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        | io::ErrorKind::ConnectionRefused
                ) => {}
            Err(e) => return Err(ProbeError::Io(e)),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(to: SocketAddr, count: u64) -> PingSettings {
        PingSettings {
            to,
            count,
            rate_hz: 2000.0,
            size: 64,
            wait: Duration::from_millis(500),
            interval: Duration::from_secs(1),
            log: None,
        }
    }

    #[test]
    fn ping_against_in_process_echo_answers_every_request() {
        let echo_socket = bind_echo("127.0.0.1:0".parse().unwrap()).unwrap();
        let addr = echo_socket.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let echo_stop = stop.clone();
        let echo_thread = std::thread::spawn(move || {
            echo(
                &echo_socket,
                Some(Instant::now() + Duration::from_secs(10)),
                &echo_stop,
            )
        });
        let out = ping(&settings(addr, 200), &AtomicBool::new(false)).unwrap();
        stop.store(true, Ordering::Relaxed);
        let echoed = echo_thread.join().unwrap().unwrap();
        assert_eq!(out.sent, 200);
        assert_eq!(out.received, 200, "{}", out.counters());
        assert_eq!(out.lost, 0);
        assert_eq!(out.duplicates, 0);
        assert_eq!(out.rtt.len(), 200);
        assert_eq!(echoed.answered, 200);
        // Half the round trip, bin for bin (integer halving may move a value one bin down).
        assert!(out.rtt_half.max() <= out.rtt.max() / 2 + out.rtt.max() / 1000 + 1);
    }

    #[test]
    fn reordered_duplicated_and_dropped_replies_are_counted() {
        // A misbehaving echo: collects all 10 requests, then answers 1,0,3,2,5,4,7,6,8 and 0
        // again, never 9.
        let bad_echo = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = bad_echo.local_addr().unwrap();
        let echo_thread = std::thread::spawn(move || {
            bad_echo
                .set_read_timeout(Some(Duration::from_secs(5)))
                .unwrap();
            let mut got: Vec<(u64, Vec<u8>)> = Vec::new();
            let mut from = None;
            let mut buf = [0u8; 256];
            while got.len() < 10 {
                let Ok((n, src)) = bad_echo.recv_from(&mut buf) else {
                    break;
                };
                let repr = wire::make_reply_in_place(&mut buf[..n]).unwrap();
                got.push((repr.sequence, buf[..n].to_vec()));
                from = Some(src);
            }
            got.sort();
            for seq in [1, 0, 3, 2, 5, 4, 7, 6, 8, 0] {
                bad_echo.send_to(&got[seq].1, from.unwrap()).unwrap();
            }
        });
        let out = ping(&settings(addr, 10), &AtomicBool::new(false)).unwrap();
        echo_thread.join().unwrap();
        assert_eq!(out.sent, 10);
        assert_eq!(out.received, 9, "{}", out.counters());
        assert_eq!(out.lost, 1);
        assert_eq!(out.duplicates, 1);
        // 0, 2, 4 and 6 each arrive after a higher sequence number.
        assert_eq!(out.reordered, 4);
        assert_eq!(out.rtt.len(), 9);
    }

    #[test]
    fn ping_without_echo_loses_everything_and_stops_after_the_wait() {
        // A bound socket that never answers, kept open so no parallel test can take its port.
        let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = silent.local_addr().unwrap();
        let started = Instant::now();
        let out = ping(&settings(addr, 20), &AtomicBool::new(false)).unwrap();
        assert_eq!(out.received, 0);
        assert_eq!(out.lost, out.sent);
        assert!(started.elapsed() < Duration::from_secs(5));
    }

    #[test]
    fn settings_outside_their_range_are_refused_by_name() {
        let to: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let cases = [
            PingSettings {
                count: 0,
                ..settings(to, 1)
            },
            PingSettings {
                rate_hz: f64::NAN,
                ..settings(to, 1)
            },
            PingSettings {
                size: 10,
                ..settings(to, 1)
            },
            PingSettings {
                interval: Duration::ZERO,
                ..settings(to, 1)
            },
        ];
        let keys: Vec<&str> = cases
            .iter()
            .map(|s| match s.validate() {
                Err(ProbeError::Setting { key, .. }) => key,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(keys, ["count", "rate", "size", "interval"]);
    }

    #[test]
    fn echo_ignores_garbage_and_replies() {
        let echo_socket = bind_echo("127.0.0.1:0".parse().unwrap()).unwrap();
        let addr = echo_socket.local_addr().unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client.send_to(b"hello", addr).unwrap();
        let mut reply = [0u8; 64];
        let repr = Repr {
            kind: Kind::Reply,
            sequence: 1,
            sent_ns: 5,
            len: 32,
        };
        let n = repr.emit(&mut reply).unwrap();
        client.send_to(&reply[..n], addr).unwrap();
        let out = echo(
            &echo_socket,
            Some(Instant::now() + Duration::from_millis(300)),
            &AtomicBool::new(false),
        )
        .unwrap();
        assert_eq!(
            out,
            EchoOutcome {
                answered: 0,
                ignored: 2
            }
        );
    }
}
