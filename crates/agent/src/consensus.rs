//! The formation side of the executive.
//!
//! - `spfc-consensus` thread: blocks on the agent's UDP socket; authenticates and decodes
//!   datagrams off the real-time path, answers latency probes (`hal::probe`) and clock probes
//!   (`spfc_wire::clock`) in place (rate limited, [`ProbeLimiter`]), and forwards valid state messages over a lossless SPSC ring.
//!   The operator's signed plans and commands pass its [`Gate`] (new numbers only, start and
//!   issue windows). A stop-all is raised at once on a sticky atomic the control loop reads
//!   every period; everything taken goes to `spfc-persist` ([`persist`]), a normal-priority
//!   thread that stores the operator's number in the agent's state folder (fsync) *before*
//!   forwarding it to the control loop, so a restart never takes an old one again and the disk
//!   never stalls the thread that reads the neighbours.
//! - The control loop's side is [`crate::link::Link`]: it drains the ring into the core
//!   agent's tick (neighbour table, consensus law, curvature-aware cap, synchronised start:
//!   `spfc_core::agent::Team`) and sends this agent's state to every neighbour on a
//!   non-blocking socket after each step. Nothing there allocates in steady state.

use super::latency::{Sample, Stage};
use ringbuf::traits::{Consumer, Observer, Producer};
use ringbuf::{HeapCons, HeapProd};
use spfc_config::operator_number::store_operator_number;
use spfc_core::formation::operator::{Gate, HeartbeatGate, OpRejection, stop_key_number};
use spfc_hal::clock::unix_ns;
use spfc_handoff::Event;
use spfc_wire::command::{self, Command};
use spfc_wire::message;
use spfc_wire::{self as peer, Key, OperatorKey, path_msg};
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

pub use spfc_core::agent::Inbound;

/// An operator datagram that passed the signature and the [`Gate`]. Moved by value through
/// bounded rings (a plan is ~1 KiB): boxing it would allocate on the receive path.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Operator {
    Plan(path_msg::Repr),
    Command(Command),
}

/// An operator datagram taken, with its number (plans and commands share one sequence).
#[derive(Debug, Clone)]
pub struct Taken {
    pub number: u64,
    pub op: Operator,
}

/// Where the consensus thread hands what the operator sent.
pub struct OperatorOut {
    /// To `spfc-persist`, which stores the number and then forwards it to the control loop.
    pub queue: HeapProd<Taken>,
    pub wake: Arc<Event>,
    /// The newest stop-all's number (0: none): raised before anything is queued, so a full
    /// queue or a slow disk never drops or delays a stop.
    pub stop_all: Arc<AtomicU64>,
    /// When the station's newest heartbeat was taken (UNIX ns; 0: none yet), for
    /// [`crate::link::Link`]'s watch (formation `station_heartbeat`).
    pub heartbeat_at: Arc<AtomicU64>,
}

/// Counters of the receiver thread (datagrams that never reach the neighbour table).
#[derive(Debug, Default)]
pub struct WireCounters {
    pub bad_mac: AtomicU64,
    pub malformed: AtomicU64,
    pub probes: AtomicU64,
    /// Probes not answered: over the rate limit.
    pub probes_limited: AtomicU64,
    /// Clock probes answered (`spfc doctor`, [`spfc_wire::clock`]).
    pub clock_probes: AtomicU64,
    /// Plans taken (signature and gate passed).
    pub paths: AtomicU64,
    /// Stop-all and resume commands taken.
    pub commands: AtomicU64,
    pub ring_full: AtomicU64,
    /// Operator datagrams whose signature did not verify (forged, e.g. with the group key).
    pub bad_signature: AtomicU64,
    /// Authentic operator datagrams with a number below the last taken.
    pub op_replay: AtomicU64,
    /// Authentic operator datagrams with the last number taken (the station's repeats).
    pub op_duplicate: AtomicU64,
    /// Authentic plans whose start passed or lies too far ahead, commands outside their window.
    pub op_stale: AtomicU64,
    /// Operator datagrams refused because the state folder could not be written.
    pub op_unpersisted: AtomicU64,
    /// Operator plans or resumes dropped because `spfc-persist` had eight waiting (a stop-all
    /// is never dropped: it does not wait in that queue).
    pub op_queue_full: AtomicU64,
    /// The station's heartbeats taken (signed, fresh, newer than the last).
    pub heartbeats: AtomicU64,
    /// Stop-alls signed by one of the formation's `stop_keys` and taken (fresh, newer than the
    /// last such stop).
    pub stop_key_stops: AtomicU64,
    /// Commands signed by a stop key that were not a fresh stop-all (a resume, a heartbeat, a
    /// repeat or a stale stop): a stop key may stop, nothing else.
    pub stop_key_refused: AtomicU64,
}

impl WireCounters {
    /// For the run's summary.json.
    pub fn to_json(&self) -> serde_json::Value {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "bad_mac": l(&self.bad_mac), "malformed": l(&self.malformed), "probes": l(&self.probes),
            "probes_limited": l(&self.probes_limited), "clock_probes": l(&self.clock_probes),
            "paths": l(&self.paths),
            "commands": l(&self.commands), "ring_full": l(&self.ring_full),
            "bad_signature": l(&self.bad_signature), "op_replay": l(&self.op_replay),
            "op_duplicate": l(&self.op_duplicate), "op_stale": l(&self.op_stale),
            "op_unpersisted": l(&self.op_unpersisted),
            "op_queue_full": l(&self.op_queue_full),
            "heartbeats": l(&self.heartbeats),
            "stop_key_stops": l(&self.stop_key_stops),
            "stop_key_refused": l(&self.stop_key_refused),
        })
    }
}

/// Latency probes answered per second at most (burst as many): twice `latency-hist ping`'s
/// default 100 Hz. A reply is as long as its probe, so the agent amplifies nothing, and with
/// [`PROBE_MAX_LEN`] a spoofed source can make it reflect at most 200 × 1 472 B/s (≈ 0.3 MB/s).
/// Probes are not authenticated: `latency-hist ping` needs no key.
pub const PROBE_REPLIES_PER_S: f64 = 200.0;
/// Longest probe answered: one unfragmented UDP datagram on a 1 500-byte MTU.
pub const PROBE_MAX_LEN: usize = 1500 - 20 - 8;

/// Token bucket for probe replies. Pure: time is an argument.
#[derive(Debug, Clone)]
pub struct ProbeLimiter {
    tokens: f64,
    last: f64,
}

impl ProbeLimiter {
    pub fn new() -> ProbeLimiter {
        ProbeLimiter {
            tokens: PROBE_REPLIES_PER_S,
            last: f64::NEG_INFINITY,
        }
    }

    /// May a probe arriving at `now` (s) be answered?
    pub fn allow(&mut self, now: f64) -> bool {
        let dt = (now - self.last).max(0.0);
        self.tokens = (self.tokens + dt * PROBE_REPLIES_PER_S).min(PROBE_REPLIES_PER_S);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

impl Default for ProbeLimiter {
    fn default() -> Self {
        ProbeLimiter::new()
    }
}

/// What the receiver thread needs to judge operator datagrams.
pub struct OperatorIn {
    pub key: OperatorKey,
    pub gate: Gate,
    pub heartbeat: HeartbeatGate,
    /// The formation's `stop_keys`: each may sign a stop-all, nothing else.
    pub stop_keys: Vec<OperatorKey>,
    /// Their stops, judged by instant (outside the station's numbers).
    pub stop_gate: HeartbeatGate,
}

impl OperatorIn {
    /// A datagram the station's key did not sign, tried against the stop keys: `Some(issued)`
    /// for a fresh stop-all one of them signed, `None` for anything else they signed (counted
    /// as refused), and `Err` when none of them signed it either.
    fn by_stop_key(&mut self, d: &[u8], now_unix: u64) -> Result<Option<u64>, ()> {
        let Some(c) = self
            .stop_keys
            .iter()
            .find_map(|k| command::Repr::parse_bytes(d, k).ok())
        else {
            return Err(());
        };
        let fresh =
            c.command == Command::StopAll && self.stop_gate.check(c.issued_unix_ns, now_unix);
        Ok(fresh.then_some(c.issued_unix_ns))
    }
}

/// Body of the `spfc-consensus` thread.
#[allow(clippy::too_many_arguments)]
pub fn receive(
    sock: UdpSocket,
    key: Key,
    me: u32,
    mut op: OperatorIn,
    mut to_ctl: HeapProd<Inbound>,
    mut ops: OperatorOut,
    mut lat: HeapProd<Sample>,
    counters: Arc<WireCounters>,
    stop: Arc<AtomicBool>,
    epoch: Instant,
) {
    // Blocking with a timeout: this thread sleeps in recv, it must never spin.
    let _ = sock.set_nonblocking(false);
    let _ = sock.set_read_timeout(Some(Duration::from_millis(100)));
    let mut buf = [0u8; 2048];
    let mut probes = ProbeLimiter::new();
    let count = |c: &AtomicU64| {
        c.fetch_add(1, Ordering::Relaxed);
    };
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = sock.recv_from(&mut buf) else {
            continue;
        };
        let received_at = epoch.elapsed().as_secs_f64();
        let now_unix = unix_ns();
        let d = &mut buf[..n];
        if d.starts_with(&spfc_hal::probe::MAGIC) {
            if d.len() > PROBE_MAX_LEN || !probes.allow(received_at) {
                count(&counters.probes_limited);
            } else if spfc_hal::probe::make_reply_in_place(d).is_ok() {
                let _ = sock.send_to(d, from);
                count(&counters.probes);
            } else {
                count(&counters.malformed);
            }
            continue;
        }
        let kind = d.get(5).copied().unwrap_or(0);
        if kind == peer::KIND_CLOCK {
            // A clock probe from `spfc doctor`: answered in place with this clock's receive
            // and send times, under the same rate limit as the latency probes.
            if !probes.allow(received_at) {
                count(&counters.probes_limited);
            } else if peer::clock::Repr::answer_in_place(d, &key, me, now_unix, unix_ns) {
                let _ = sock.send_to(d, from);
                count(&counters.clock_probes);
            } else {
                count(&counters.bad_mac);
            }
            continue;
        }
        if kind == peer::KIND_PATH || kind == peer::KIND_COMMAND {
            let judged = if kind == peer::KIND_PATH {
                path_msg::Repr::parse_bytes(d, &op.key).map(|p| {
                    let r = op.gate.check_plan(p.plan, p.start_unix_ns, now_unix);
                    (r, Operator::Plan(p))
                })
            } else {
                let c = command::Repr::parse_bytes(d, &op.key);
                // A heartbeat is judged by its instant alone: it is outside the numbers.
                if let Ok(c) = c
                    && c.command == Command::Heartbeat
                {
                    if op.heartbeat.check(c.issued_unix_ns, now_unix) {
                        ops.heartbeat_at.store(now_unix, Ordering::Relaxed);
                        count(&counters.heartbeats);
                    } else {
                        count(&counters.op_stale);
                    }
                    continue;
                }
                c.map(|c| {
                    let r = op.gate.check_command(c.number, c.issued_unix_ns, now_unix);
                    (r, Operator::Command(c.command))
                })
            };
            match judged {
                Ok((Ok(()), o)) => {
                    let number = op.gate.last();
                    // A stop is acted on before it is persisted, and even if that fails:
                    // stopping is always safe, and a replay of it after a restart only stops.
                    if matches!(o, Operator::Command(Command::StopAll)) {
                        ops.stop_all.fetch_max(number, Ordering::SeqCst);
                    }
                    if ops.queue.try_push(Taken { number, op: o }).is_err() {
                        count(&counters.op_queue_full);
                    }
                    ops.wake.notify();
                }
                Ok((Err(why), _)) => count(match why {
                    OpRejection::Replay => &counters.op_replay,
                    OpRejection::Duplicate => &counters.op_duplicate,
                    OpRejection::StartPassed | OpRejection::StartTooFar | OpRejection::Stale => {
                        &counters.op_stale
                    }
                }),
                Err(peer::Error::BadSignature) if kind == peer::KIND_COMMAND => {
                    match op.by_stop_key(d, now_unix) {
                        Ok(Some(issued)) => {
                            let number = stop_key_number(op.gate.last(), issued);
                            ops.stop_all.fetch_max(number, Ordering::SeqCst);
                            ops.wake.notify();
                            count(&counters.stop_key_stops);
                        }
                        Ok(None) => count(&counters.stop_key_refused),
                        Err(()) => count(&counters.bad_signature),
                    }
                }
                Err(peer::Error::BadSignature) => count(&counters.bad_signature),
                Err(_) => count(&counters.malformed),
            }
            continue;
        }
        match message::Repr::parse_bytes(d, &key) {
            Ok(msg) => {
                let inbound = Inbound {
                    msg,
                    received_at,
                    received_unix_ns: now_unix,
                };
                if to_ctl.try_push(inbound).is_err() {
                    count(&counters.ring_full);
                }
                // Wall clocks: exact between processes of one host (the emulated lab),
                // offset by the clocks' difference across hosts.
                let one_way = now_unix.wrapping_sub(msg.sent_ns);
                if one_way < 1_000_000_000 {
                    let _ = lat.try_push(Sample {
                        stage: Stage::ConsensusOneway,
                        ns: one_way,
                    });
                }
            }
            Err(peer::Error::BadMac) => count(&counters.bad_mac),
            Err(_) => count(&counters.malformed),
        }
    }
}

/// Body of `spfc-persist` (normal priority): store each taken operator number durably, then
/// hand plans and resumes to the control loop, in order, so nothing is acted on before its
/// number survives a restart. A plan or resume whose number could not be stored is refused
/// (counted); a stop-all's number is stored too, though the control loop has acted on it.
/// It may wait for room in the control loop's queue: it runs below every real-time thread.
#[allow(clippy::too_many_arguments)]
pub fn persist(
    mut from: HeapCons<Taken>,
    wake: Arc<Event>,
    stop_all: Arc<AtomicU64>,
    mut to_ctl: HeapProd<Taken>,
    state_file: std::path::PathBuf,
    last: u64,
    counters: Arc<WireCounters>,
    stop: Arc<AtomicBool>,
) {
    let mut persisted = last;
    let mut store = |n: u64| {
        if n <= persisted {
            return true;
        }
        let ok = store_operator_number(&state_file, n).is_ok();
        if ok {
            persisted = n;
        }
        ok
    };
    loop {
        let seen = wake.seen();
        while let Some(t) = from.try_pop() {
            let stored = store(t.number.max(stop_all.load(Ordering::SeqCst)));
            count_taken(&counters, &t.op, stored);
            if matches!(t.op, Operator::Command(Command::StopAll)) || !stored {
                continue;
            }
            let mut t = t;
            while let Err(back) = to_ctl.try_push(t) {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                t = back;
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        // A stop-all whose queue entry was dropped (full queue) still has its number stored.
        store(stop_all.load(Ordering::SeqCst));
        if stop.load(Ordering::Relaxed) && from.is_empty() {
            return;
        }
        wake.wait_past(seen, Duration::from_millis(100));
    }
}

fn count_taken(c: &WireCounters, op: &Operator, stored: bool) {
    let stop = matches!(op, Operator::Command(Command::StopAll));
    let counter = match op {
        _ if !stored && !stop => &c.op_unpersisted,
        Operator::Plan(_) => &c.paths,
        Operator::Command(_) => &c.commands,
    };
    counter.fetch_add(1, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringbuf::HeapRb;
    use ringbuf::traits::Split;

    #[test]
    fn probes_are_answered_at_200_per_second_at_most() {
        let mut l = ProbeLimiter::new();
        // A flood of 10 000 probes in one second (0.1 ms apart): the burst of 200, then one per
        // 5 ms: 400 in all.
        let answered = (0..10_000).filter(|k| l.allow(*k as f64 * 1e-4)).count();
        assert!((398..=401).contains(&answered), "{answered} answered");
        // latency-hist ping's default 100 Hz is never limited.
        let mut l = ProbeLimiter::new();
        assert!((0..1000).all(|k| l.allow(k as f64 * 0.01)));
    }

    #[test]
    fn a_stop_key_stops_once_per_instant_and_can_do_nothing_else() {
        use spfc_wire::StationKey;
        let station = StationKey::from_seed(&[0x33; 32]);
        let bridge = StationKey::from_seed(&[0x44; 32]);
        let stranger = StationKey::from_seed(&[0x55; 32]);
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = sock.local_addr().unwrap();
        let (inbox, _inbox_rx) = HeapRb::<Inbound>::new(8).split();
        let (queue, mut taken) = HeapRb::<Taken>::new(8).split();
        let (lat, _lat_rx) = HeapRb::<Sample>::new(8).split();
        let stop_all = Arc::new(AtomicU64::new(0));
        let counters = Arc::new(WireCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let op = OperatorIn {
            key: station.public(),
            gate: Gate::new(0, 0.5),
            heartbeat: HeartbeatGate::new(0.5),
            stop_keys: vec![bridge.public()],
            stop_gate: HeartbeatGate::new(0.5),
        };
        let out = OperatorOut {
            queue,
            wake: Arc::new(Event::new()),
            stop_all: stop_all.clone(),
            heartbeat_at: Arc::new(AtomicU64::new(0)),
        };
        let t = {
            let (c, s) = (counters.clone(), stop.clone());
            std::thread::spawn(move || {
                receive(
                    sock,
                    Key::new(&[7; 32]),
                    1,
                    op,
                    inbox,
                    out,
                    lat,
                    c,
                    s,
                    Instant::now(),
                )
            })
        };
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let send = |command: Command, issued: u64, key: &StationKey| {
            let mut b = [0u8; command::LEN];
            let r = command::Repr {
                command,
                number: issued,
                issued_unix_ns: issued,
            };
            r.emit(&mut b, key).unwrap();
            tx.send_to(&b, to).unwrap();
            b
        };
        let settle = |what: &dyn Fn() -> bool| {
            let t0 = Instant::now();
            while !what() && t0.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(5));
            }
            assert!(what(), "{}", counters.to_json());
        };
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let now = unix_ns();
        let first = send(Command::StopAll, now, &bridge);
        settle(&|| n(&counters.stop_key_stops) == 1);
        assert_eq!(
            stop_all.load(Ordering::SeqCst),
            now,
            "the stop's own instant"
        );
        // Its repeat, its resume, its heartbeat, a stale stop of it: refused, nothing moves.
        tx.send_to(&first, to).unwrap();
        send(Command::Resume, now + 1, &bridge);
        send(Command::Heartbeat, now + 2, &bridge);
        send(Command::StopAll, now - 2_000_000_000, &bridge);
        settle(&|| n(&counters.stop_key_refused) == 4);
        // A key the formation does not list: a bad signature.
        send(Command::StopAll, now + 3, &stranger);
        settle(&|| n(&counters.bad_signature) == 1);
        assert!(taken.try_pop().is_none(), "a stop key queued something");
        assert_eq!(stop_all.load(Ordering::SeqCst), now);
        // A newer stop of it raises the sticky stop again; the station's resume is queued.
        send(Command::StopAll, now + 4, &bridge);
        settle(&|| n(&counters.stop_key_stops) == 2);
        assert_eq!(stop_all.load(Ordering::SeqCst), now + 4);
        send(Command::Resume, now + 5, &station);
        let t0 = Instant::now();
        let r = loop {
            match taken.try_pop() {
                Some(r) => break r,
                None if t0.elapsed() < Duration::from_secs(5) => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                None => panic!(
                    "the station's resume was not queued: {}",
                    counters.to_json()
                ),
            }
        };
        assert!(matches!(r.op, Operator::Command(Command::Resume)) && r.number == now + 5);
        stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
    }

    /// What `spfc-persist` forwarded, with the stored number at the moment it was forwarded.
    fn persist_run(
        file: std::path::PathBuf,
        feed: &[(u64, Command)],
    ) -> (Vec<(u64, String)>, Arc<WireCounters>) {
        let (mut tx, rx) = HeapRb::<Taken>::new(8).split();
        let (to_ctl, mut from) = HeapRb::<Taken>::new(8).split();
        let wake = Arc::new(Event::new());
        let stops = Arc::new(AtomicU64::new(0));
        let counters = Arc::new(WireCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let t = {
            let (wake, stops, counters, stop, file) = (
                wake.clone(),
                stops.clone(),
                counters.clone(),
                stop.clone(),
                file.clone(),
            );
            std::thread::spawn(move || persist(rx, wake, stops, to_ctl, file, 0, counters, stop))
        };
        let mut got = Vec::new();
        for &(number, c) in feed {
            // As the consensus thread does: the stop-all's number is raised before it is queued.
            if c == Command::StopAll {
                stops.fetch_max(number, Ordering::SeqCst);
            }
            assert!(
                tx.try_push(Taken {
                    number,
                    op: Operator::Command(c)
                })
                .is_ok()
            );
            wake.notify();
            let t0 = Instant::now();
            // Whatever is forwarded, the file already holds its number.
            while t0.elapsed() < Duration::from_millis(500) {
                if let Some(t) = from.try_pop() {
                    let stored = std::fs::read_to_string(&file).unwrap_or_default();
                    got.push((t.number, stored.trim().to_string()));
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        stop.store(true, Ordering::SeqCst);
        wake.notify();
        t.join().unwrap();
        (got, counters)
    }

    #[test]
    fn the_operator_number_is_stored_before_anything_is_forwarded_and_a_stop_is_not_queued() {
        let dir = std::env::temp_dir().join(format!("spfc-persist-{}", std::process::id()));
        let file = dir.join("state/operator.last");
        let _ = std::fs::remove_dir_all(&dir);
        let (got, c) = persist_run(
            file.clone(),
            &[
                (10, Command::Resume),
                (12, Command::StopAll),
                (13, Command::Resume),
            ],
        );
        // The resumes reach the control loop after their numbers are on disk; the stop-all,
        // acted on through the sticky number, does not wait in the queue.
        assert_eq!(got, vec![(10, "10".into()), (13, "13".into())]);
        assert_eq!(c.commands.load(Ordering::Relaxed), 3);
        assert_eq!(
            spfc_config::operator_number::load_operator_number(&file),
            Ok(13)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_number_that_cannot_be_stored_refuses_the_command_but_never_a_stop() {
        // A state file under a regular file cannot be created.
        let (got, c) = persist_run(
            "/dev/null/operator.last".into(),
            &[(20, Command::StopAll), (21, Command::Resume)],
        );
        assert!(got.is_empty(), "nothing forwarded unpersisted: {got:?}");
        assert_eq!(c.op_unpersisted.load(Ordering::Relaxed), 1, "the resume");
        assert_eq!(
            c.commands.load(Ordering::Relaxed),
            1,
            "the stop, counted as taken"
        );
    }
}
