//! The formation side of the executive.
//!
//! - `spfc-consensus` thread: blocks on the agent's UDP socket; authenticates and decodes
//!   datagrams off the real-time path, answers latency probes (`hal::probe`) in place (rate
//!   limited, [`ProbeLimiter`]), and forwards valid state messages over a lossless SPSC ring.
//!   The operator's signed plans and commands pass its [`Gate`] (new numbers only, start and
//!   issue windows), whose number it persists in the agent's state folder *before* forwarding
//!   them over a channel, so a restart never takes an old one again.
//! - [`Peers`], owned by the control loop: drains the ring into the neighbour table (the
//!   latest-value slot per neighbour), computes ṡ_ref (consensus law, then the curvature-aware
//!   cap), decides the synchronised start, and sends this agent's state to every neighbour on a
//!   non-blocking socket after each step. Nothing here allocates in steady state.

use super::latency::{Sample, Stage};
use crate::control::{Reason, StepOutput};
use crate::formation::neighbours::Liveness;
use crate::formation::operator::{Gate, OpRejection};
use crate::formation::{
    ConsensusSettings, Counters, Formation, NeighbourTable, SpeedCap, path_hash,
};
use crate::path::Path;
use ringbuf::traits::{Consumer, Producer};
use ringbuf::{HeapCons, HeapProd};
use spfc_hal::peer::command::{self, Command};
use spfc_hal::peer::message::{self, Status};
use spfc_hal::peer::{self, Key, OperatorKey, path_msg};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A state message and when it arrived (s on the executive clock; UNIX ns on the wall clock).
#[derive(Debug, Clone, Copy)]
pub struct Inbound {
    pub msg: message::Repr,
    pub received_at: f64,
    pub received_unix_ns: u64,
}

/// An operator datagram that passed the signature and the [`Gate`]. Moved by value through a
/// bounded channel (a plan is ~1 KiB): boxing it would allocate on the receive path.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Operator {
    Plan(path_msg::Repr),
    Command(Command),
}

/// Counters of the receiver thread (datagrams that never reach the neighbour table).
#[derive(Debug, Default)]
pub struct WireCounters {
    pub bad_mac: AtomicU64,
    pub malformed: AtomicU64,
    pub probes: AtomicU64,
    /// Probes not answered: over the rate limit.
    pub probes_limited: AtomicU64,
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
}

impl WireCounters {
    /// For the run's summary.json.
    pub fn to_json(&self) -> serde_json::Value {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "bad_mac": l(&self.bad_mac), "malformed": l(&self.malformed), "probes": l(&self.probes),
            "probes_limited": l(&self.probes_limited), "paths": l(&self.paths),
            "commands": l(&self.commands), "ring_full": l(&self.ring_full),
            "bad_signature": l(&self.bad_signature), "op_replay": l(&self.op_replay),
            "op_duplicate": l(&self.op_duplicate), "op_stale": l(&self.op_stale),
            "op_unpersisted": l(&self.op_unpersisted),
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

/// The operator number this agent last acted on, from its state file (0 if there is none
/// yet). An unreadable or garbled file is an error: starting from 0 would take replays.
pub fn load_operator_number(file: &std::path::Path) -> Result<u64, String> {
    match std::fs::read_to_string(file) {
        Ok(t) => t.trim().parse::<u64>().map_err(|_| {
            format!(
                "{}: expected the last operator number (decimal), found {:?}; if the folder was \
                 damaged, write the station's current number into it (never 0)",
                file.display(),
                t.trim()
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0),
        Err(e) => Err(format!("{}: {e}", file.display())),
    }
}

/// Write `n` to `file` durably (temporary file, fsync, rename), so a crash leaves the old or
/// the new number, never a torn one.
pub fn store_operator_number(file: &std::path::Path, n: u64) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(d) = file.parent() {
        std::fs::create_dir_all(d)?;
    }
    let tmp = file.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp)?;
    writeln!(f, "{n}")?;
    f.sync_all()?;
    std::fs::rename(&tmp, file)
}

/// What the receiver thread needs to judge operator datagrams.
pub struct OperatorIn {
    pub key: OperatorKey,
    pub gate: Gate,
    /// Where [`Gate::last`] is persisted.
    pub state_file: std::path::PathBuf,
}

/// Nanoseconds on CLOCK_MONOTONIC: comparable between processes on one host (one-way latency
/// in the emulated lab and network namespaces), meaningless across hosts.
pub fn mono_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Body of the `spfc-consensus` thread.
#[allow(clippy::too_many_arguments)]
pub fn receive(
    sock: UdpSocket,
    key: Key,
    mut op: OperatorIn,
    mut to_ctl: HeapProd<Inbound>,
    ops: crossbeam_channel::Sender<Operator>,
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
        if kind == peer::KIND_PATH || kind == peer::KIND_COMMAND {
            let judged = if kind == peer::KIND_PATH {
                path_msg::Repr::parse_bytes(d, &op.key).map(|p| {
                    let r = op.gate.check_plan(p.plan, p.start_unix_ns, now_unix);
                    (r, Operator::Plan(p))
                })
            } else {
                command::Repr::parse_bytes(d, &op.key).map(|c| {
                    let r = op.gate.check_command(c.number, c.issued_unix_ns, now_unix);
                    (r, Operator::Command(c.command))
                })
            };
            match judged {
                Ok((Ok(()), o)) => {
                    // Persist before acting. A stop is acted on even if that fails (stopping is
                    // always safe); anything else is refused.
                    let stored = store_operator_number(&op.state_file, op.gate.last()).is_ok();
                    if !stored && !matches!(o, Operator::Command(Command::StopAll)) {
                        count(&counters.op_unpersisted);
                        continue;
                    }
                    count(if matches!(o, Operator::Plan(_)) {
                        &counters.paths
                    } else {
                        &counters.commands
                    });
                    let _ = ops.try_send(o);
                }
                Ok((Err(why), _)) => count(match why {
                    OpRejection::Replay => &counters.op_replay,
                    OpRejection::Duplicate => &counters.op_duplicate,
                    OpRejection::StartPassed | OpRejection::StartTooFar | OpRejection::Stale => {
                        &counters.op_stale
                    }
                }),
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

/// Path speed ṡ = v cos(e_ψ) / (1 − κ e_y) of a robot driving at `v` (algorithm.md §4).
pub fn path_speed(v: f64, sp: &crate::spatial::Spatial) -> f64 {
    let k = 1.0 - sp.kappa * sp.ey;
    if k > 0.05 { v * sp.epsi.cos() / k } else { 0.0 }
}

/// This agent's progress carried to `now` from its last step (t, s, ṡ), like the neighbours'
/// progress is extrapolated to now; the tracker's own s is one period old, which biased the
/// consensus (every agent saw itself behind and the formation ran fast). Falls back to
/// `tracker_s` before the first step.
pub fn own_progress(
    last: Option<(f64, f64, f64)>,
    now: f64,
    tracker_s: Option<f64>,
) -> Option<f64> {
    last.map(|(t, s, sdot)| s + sdot * (now - t)).or(tracker_s)
}

/// What the formation decides before a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub sdot_ref: f64,
    /// Not started yet: the step must hold the robot.
    pub hold: bool,
    pub active_neighbours: usize,
    pub degraded: bool,
    /// Largest disagreement with a neighbour's slot (m), from the consensus law.
    pub formation_error: f64,
    /// Started, yet no neighbour heard within the timeout, and the formation says stop.
    pub isolated: bool,
    /// The formed depth to report (`Status::formed_depth`).
    pub formed_depth: u8,
}

/// The control loop's formation state.
pub struct Peers {
    pub table: NeighbourTable,
    consensus: ConsensusSettings,
    cap: SpeedCap,
    me: u32,
    delta_s: f64,
    inbox: HeapCons<Inbound>,
    ops: crossbeam_channel::Receiver<Operator>,
    sock: UdpSocket,
    dests: Vec<SocketAddr>,
    key: Key,
    hash: u64,
    buf: [u8; message::LEN],
    /// This process's boot instant (UNIX ns): the epoch of its state messages.
    epoch: u64,
    seq: u64,
    /// Latched by the operator's stop-all; cleared by a resume or a new plan only.
    operator_stop: bool,
    started: bool,
    /// Planner's start instant on the executive clock, if one was given.
    start_at: Option<f64>,
    pub send_errors: u64,
    pub wire: Arc<WireCounters>,
    was_degraded: bool,
    prefix: String,
    /// Last known (s, e_y), reported while the robot has no fix.
    last_position: Option<(f64, f64)>,
    /// Only agents with `path.source = "planner"` take the planner's paths.
    takes_planner_paths: bool,
    told_planner: bool,
    /// Neighbours already reported as driving another path (capacity fixed at start).
    other_path_seen: Vec<u32>,
    /// The formed depth decided before the step, sent after it.
    formed_depth: u8,
}

impl Peers {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        formation: &Formation,
        me: u32,
        latency: f64,
        path: Option<&Path>,
        cap: SpeedCap,
        inbox: HeapCons<Inbound>,
        ops: crossbeam_channel::Receiver<Operator>,
        sock: UdpSocket,
        wire: Arc<WireCounters>,
        prefix: String,
    ) -> Option<Peers> {
        let member = formation.member(me)?;
        let table = NeighbourTable::new(formation, me, path.map_or(0, path_hash))?;
        let dests = member
            .neighbours
            .iter()
            .filter_map(|n| formation.member(*n))
            .map(|m| m.address)
            // The lab station (issue 18) hears every agent's state too.
            .chain(formation.station)
            .collect();
        sock.set_nonblocking(true).ok()?;
        Some(Peers {
            table,
            consensus: ConsensusSettings::new(formation, latency),
            cap,
            me,
            delta_s: member.delta_s,
            inbox,
            ops,
            sock,
            dests,
            key: formation.key.clone(),
            hash: path.map_or(0, path_hash),
            buf: [0; message::LEN],
            epoch: unix_ns(),
            seq: 0,
            operator_stop: false,
            started: false,
            start_at: None,
            send_errors: 0,
            wire,
            was_degraded: false,
            prefix,
            last_position: None,
            takes_planner_paths: path.is_none(),
            told_planner: false,
            other_path_seen: Vec::with_capacity(formation.members().len()),
            formed_depth: 0,
        })
    }

    pub fn started(&self) -> bool {
        self.started
    }

    /// Holding on the operator's stop-all.
    pub fn operator_stopped(&self) -> bool {
        self.operator_stop
    }

    /// Act on the operator's datagrams that arrived: a stop-all latches the hold at once, a
    /// resume releases it, and a plan is returned if it may replace the current path now
    /// (before the start, or while this agent is stopped and no neighbour reports running);
    /// a plan taken releases a stop-all too.
    pub fn take_path(&mut self, now: f64, self_moving: bool) -> Option<Path> {
        let mut taken = None;
        while let Ok(op) = self.ops.try_recv() {
            match op {
                Operator::Command(Command::StopAll) => {
                    if !self.operator_stop {
                        crate::say!("{}: t={now:.2}s operator stop-all: holding", self.prefix);
                    }
                    self.operator_stop = true;
                }
                Operator::Command(Command::Resume) => {
                    if self.operator_stop {
                        crate::say!("{}: t={now:.2}s operator resume", self.prefix);
                    }
                    self.operator_stop = false;
                }
                Operator::Plan(msg) => {
                    if let Some(p) = self.plan(&msg, now, self_moving) {
                        taken = Some(p);
                    }
                }
            }
        }
        taken
    }

    fn plan(&mut self, msg: &path_msg::Repr, now: f64, self_moving: bool) -> Option<Path> {
        if !self.takes_planner_paths {
            if !self.told_planner {
                crate::say!(
                    "{}: ignoring the planner's path: this agent's path.source is not \"planner\"",
                    self.prefix
                );
                self.told_planner = true;
            }
            return None;
        }
        let others_running = self
            .table
            .active()
            .any(|n| n.status.contains(Status::RUNNING));
        if self.started && (self_moving || others_running) {
            crate::say!(
                "{}: new path refused: the formation is running",
                self.prefix
            );
            return None;
        }
        let path = crate::formation::path_from_message(msg).ok()?;
        self.hash = path_hash(&path);
        self.table.set_path(self.hash);
        self.started = false;
        self.operator_stop = false;
        let dt = (msg.start_unix_ns as f64 - unix_ns() as f64) / 1e9;
        self.start_at = Some(now + dt.max(0.0));
        crate::say!(
            "{}: new plan {} from the operator: {:.2} m, start in {:.2} s",
            self.prefix,
            msg.plan,
            path.length(),
            dt.max(0.0)
        );
        Some(path)
    }

    /// Drain received messages, age out silent neighbours, decide start and ṡ_ref. `formed`:
    /// the controller's (formed, only by the forming timeout).
    pub fn before_step(
        &mut self,
        now: f64,
        ready: bool,
        formed: (bool, bool),
        s: Option<f64>,
        path: &Path,
    ) -> Decision {
        while let Some(m) = self.inbox.try_pop() {
            if self.table.accept(&m.msg, m.received_at, m.received_unix_ns)
                == Err(crate::formation::Rejection::OtherPath)
                && !self.other_path_seen.contains(&m.msg.agent)
                && self.other_path_seen.len() < self.other_path_seen.capacity()
            {
                self.other_path_seen.push(m.msg.agent);
                crate::say!(
                    "{}: t={now:.2}s neighbour {} drives another path (hash {:#018x}, ours {:#018x}): \
                     not starting until every neighbour has the same path",
                    self.prefix,
                    m.msg.agent,
                    m.msg.path_hash,
                    self.hash
                );
            }
        }
        let may_start = ready && !self.operator_stop && self.start_at.is_none_or(|t| now >= t);
        let (mut d, live, started_now) = decide(
            &mut self.table,
            &self.consensus,
            &self.cap,
            self.delta_s,
            &mut self.started,
            may_start,
            formed.0,
            now,
            s,
            path,
        );
        if d.degraded != self.was_degraded {
            crate::say!(
                "{}: t={now:.2}s consensus {} ({} of {} neighbours active)",
                self.prefix,
                if d.degraded {
                    "degraded"
                } else {
                    "complete again"
                },
                live.active,
                live.total
            );
            self.was_degraded = d.degraded;
        }
        if started_now {
            crate::say!(
                "{}: t={now:.2}s synchronised start: all {} neighbours ready{}",
                self.prefix,
                live.total,
                if formed.1 {
                    "; NOT in the slot: forming timed out"
                } else {
                    ""
                }
            );
        }
        if self.operator_stop {
            d.hold = true;
            d.sdot_ref = 0.0;
        }
        self.formed_depth = d.formed_depth;
        d
    }

    /// Send this agent's state to every neighbour (non-blocking; errors are counted).
    pub fn after_step(&mut self, out: &StepOutput, ready: bool) {
        let Some(r) = report(out, ready, &mut self.last_position) else {
            return;
        };
        self.seq += 1;
        let status = if self.operator_stop {
            r.status | Status::OPERATOR_STOP
        } else {
            r.status
        }
        .with_formed_depth(self.formed_depth);
        let repr = message::Repr {
            agent: self.me,
            epoch: self.epoch,
            sequence: self.seq,
            sent_ns: unix_ns(),
            path_hash: self.hash,
            s: r.s,
            sdot: r.sdot,
            ey: r.ey,
            status,
        };
        if repr.emit(&mut self.buf, &self.key).is_err() {
            self.send_errors += 1;
            return;
        }
        for d in &self.dests {
            if self.sock.send_to(&self.buf, d).is_err() {
                self.send_errors += 1;
            }
        }
    }

    pub fn counters(&self) -> Counters {
        let mut c = self.table.counters();
        c.bad_mac += self.wire.bad_mac.load(Ordering::Relaxed);
        c
    }
}

/// The pure part of [`Peers::before_step`], shared with the lockstep simulator (`crate::sim`):
/// age out silent neighbours, decide the synchronised start (`may_start`: this agent is ready
/// and the planner's start instant, if any, has come; all neighbours must report READY, and
/// every agent be in its slot: this agent's formed depth (from `formed`, the controller's
/// verdict, and the neighbours' depths) has reached the table's start depth; or a neighbour
/// has started already, so the start spreads through the graph), and
/// compute ṡ_ref = min(consensus law, curvature cap). Returns the decision, the neighbours'
/// liveness, and whether the start happened in this call. Never allocates.
#[allow(clippy::too_many_arguments)]
pub fn decide(
    table: &mut NeighbourTable,
    consensus: &ConsensusSettings,
    cap: &SpeedCap,
    delta_s: f64,
    started: &mut bool,
    may_start: bool,
    formed: bool,
    now: f64,
    s: Option<f64>,
    path: &Path,
) -> (Decision, Liveness, bool) {
    let live = table.update(now);
    let degraded = live.degraded();
    let mut started_now = false;
    let formed_depth = table.formed_depth(formed);
    let everyone_formed = formed_depth >= table.start_depth();
    if !*started
        && may_start
        && ((everyone_formed && table.all_report(Status::READY))
            || table.active().any(|n| n.status.contains(Status::RUNNING)))
    {
        *started = true;
        started_now = true;
    }
    let Some(s) = s else {
        return (
            Decision {
                sdot_ref: 0.0,
                hold: true,
                active_neighbours: live.active,
                degraded,
                formation_error: f64::NAN,
                isolated: false,
                formed_depth,
            },
            live,
            started_now,
        );
    };
    let r = crate::formation::reference_speed(consensus, delta_s, s, now, table.active());
    let c = cap.cap(path, delta_s, s);
    // Alone, the consensus would drive on at ṡ_form with nobody to agree with.
    let isolated = *started && consensus.stop_when_isolated && live.total > 0 && live.active == 0;
    (
        Decision {
            sdot_ref: if isolated { 0.0 } else { r.sdot_ref.min(c) },
            hold: !*started,
            active_neighbours: live.active,
            degraded,
            formation_error: r.formation_error,
            isolated,
            formed_depth,
        },
        live,
        started_now,
    )
}

/// What an agent tells its neighbours after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    pub status: Status,
    pub s: f64,
    pub ey: f64,
    pub sdot: f64,
}

/// The state message content after step output `out` (`ready`: this agent could start), or
/// `None` when the step had no fix on the path (nothing is sent then). Shared with the
/// simulator.
///
/// A step without a fix (stale pose, paused base) still reports the last known position with
/// ṡ = 0 and its stopped/fault status, so the neighbours wait for this robot instead of timing
/// it out and driving on; `last` carries that position between steps.
pub fn report(out: &StepOutput, ready: bool, last: &mut Option<(f64, f64)>) -> Option<Report> {
    let mut status = if ready {
        Status::READY
    } else {
        Status::empty()
    };
    match out.reason {
        Reason::Tracking | Reason::Fallback | Reason::Aligning => status = status | Status::RUNNING,
        Reason::StalePose | Reason::SolverStop => status = status | Status::STOPPED | Status::FAULT,
        Reason::WaitingForStart | Reason::WaitingForPose | Reason::Forming => {}
        _ => status = status | Status::STOPPED,
    }
    let Some(sp) = out
        .spatial
        .filter(|sp| sp.s.is_finite() && sp.ey.is_finite())
    else {
        let (s, ey) = (*last)?;
        return Some(Report {
            status,
            s,
            ey,
            sdot: 0.0,
        });
    };
    *last = Some((sp.s, sp.ey));
    let (s, sdot) = measured(out, &sp);
    Some(Report {
        status,
        s,
        ey: sp.ey,
        sdot,
    })
}

/// Progress (s, ṡ) as measured from the poses (the step's `progress`), not as commanded; the
/// compensated fix and the commanded speed only before the first measurement. A stalled robot
/// makes no progress whatever it is commanded (a retry included).
fn measured(out: &StepOutput, sp: &crate::spatial::Spatial) -> (f64, f64) {
    let (s, sdot) = out
        .progress
        .filter(|(s, sdot)| s.is_finite() && sdot.is_finite())
        .unwrap_or((sp.s, path_speed(out.v, sp)));
    (s, if out.stalled { 0.0 } else { sdot })
}

/// This step's (now, s, ṡ) for [`own_progress`] at the next step: the same measured progress
/// the neighbours are told.
pub fn own_state(out: &StepOutput, now: f64) -> Option<(f64, f64, f64)> {
    let sp = out.spatial?;
    let (s, sdot) = measured(out, &sp);
    Some((now, s, sdot))
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// After the start, an agent that hears none of its neighbours for the timeout stops
    /// (`on_isolated = "stop"`, the default) and drives on once one is heard; "continue"
    /// keeps the old behaviour (ṡ_form alone).
    #[test]
    fn an_isolated_agent_stops_until_a_neighbour_is_heard() {
        use crate::formation::{CapLimits, ConsensusSettings, Formation, NeighbourTable, SpeedCap};
        let text = include_str!("../../config/triangle/formation.toml");
        let key = spfc_hal::peer::Key::new(&[0x42; 32]);
        let path = Path::from_pieces(crate::path::Pose2::default(), &[(10.0, 0.0)]).unwrap();
        for (policy, stops) in [("", true), ("on_isolated = \"continue\"\n", false)] {
            let text = format!("{policy}{text}");
            let f = Formation::parse("f.toml", &text, key.clone()).unwrap();
            let consensus = ConsensusSettings::new(&f, 0.002);
            let cap = SpeedCap::for_formation(&f, CapLimits::from_mpc(&Default::default()));
            let mut table = NeighbourTable::new(&f, 1, crate::formation::path_hash(&path)).unwrap();
            let mut started = true;
            let (d, _, _) = decide(
                &mut table,
                &consensus,
                &cap,
                0.0,
                &mut started,
                true,
                true,
                5.0,
                Some(1.0),
                &path,
            );
            assert_eq!(d.isolated, stops, "{policy:?}: {d:?}");
            assert_eq!(d.sdot_ref == 0.0, stops, "{policy:?}: {d:?}");
        }
        let bad = format!("on_isolated = \"panic\"\n{text}");
        let e = Formation::parse("f.toml", &bad, key).unwrap_err();
        assert_eq!(e.key, "on_isolated", "{e}");
    }

    #[test]
    fn the_operator_number_survives_a_restart_and_garbage_is_an_error() {
        let d = std::env::temp_dir().join(format!("spfc-opnum-{}", std::process::id()));
        let f = d.join("state/operator.last");
        let _ = std::fs::remove_dir_all(&d);
        assert_eq!(load_operator_number(&f), Ok(0));
        store_operator_number(&f, 1_700_000_000_123).unwrap();
        assert_eq!(load_operator_number(&f), Ok(1_700_000_000_123));
        std::fs::write(&f, "x12").unwrap();
        let e = load_operator_number(&f).unwrap_err();
        assert!(e.contains("expected the last operator number"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
