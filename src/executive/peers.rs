//! The formation side of the executive.
//!
//! - `spfc-consensus` thread: blocks on the agent's UDP socket; authenticates and decodes
//!   datagrams off the real-time path, answers latency probes (`hal::probe`) in place, and
//!   forwards valid state messages over a lossless SPSC ring and path messages over a channel.
//! - [`Peers`], owned by the control loop: drains the ring into the neighbour table (the
//!   latest-value slot per neighbour), computes ṡ_ref (consensus law, then the curvature-aware
//!   cap), decides the synchronised start, and sends this agent's state to every neighbour on a
//!   non-blocking socket after each step. Nothing here allocates in steady state.

use super::latency::{Sample, Stage};
use crate::control::{Reason, StepOutput};
use crate::formation::neighbours::Liveness;
use crate::formation::{
    ConsensusSettings, Counters, Formation, NeighbourTable, SpeedCap, path_hash,
};
use crate::path::Path;
use ringbuf::traits::{Consumer, Producer};
use ringbuf::{HeapCons, HeapProd};
use spfc_hal::peer::message::{self, Status};
use spfc_hal::peer::{self, Key, path_msg};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A state message and when it arrived (s on the executive clock).
#[derive(Debug, Clone, Copy)]
pub struct Inbound {
    pub msg: message::Repr,
    pub received_at: f64,
}

/// Counters of the receiver thread (datagrams that never reach the neighbour table).
#[derive(Debug, Default)]
pub struct WireCounters {
    pub bad_mac: AtomicU64,
    pub malformed: AtomicU64,
    pub probes: AtomicU64,
    pub paths: AtomicU64,
    pub ring_full: AtomicU64,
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
    mut to_ctl: HeapProd<Inbound>,
    paths: crossbeam_channel::Sender<path_msg::Repr>,
    mut lat: HeapProd<Sample>,
    counters: Arc<WireCounters>,
    stop: Arc<AtomicBool>,
    epoch: Instant,
) {
    // Blocking with a timeout: this thread sleeps in recv, it must never spin.
    let _ = sock.set_nonblocking(false);
    let _ = sock.set_read_timeout(Some(Duration::from_millis(100)));
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = sock.recv_from(&mut buf) else {
            continue;
        };
        let received_at = epoch.elapsed().as_secs_f64();
        let now_ns = mono_ns();
        let d = &mut buf[..n];
        if d.starts_with(&spfc_hal::probe::MAGIC) {
            if spfc_hal::probe::make_reply_in_place(d).is_ok() {
                let _ = sock.send_to(d, from);
                counters.probes.fetch_add(1, Ordering::Relaxed);
            } else {
                counters.malformed.fetch_add(1, Ordering::Relaxed);
            }
            continue;
        }
        match message::Repr::parse_bytes(d, &key) {
            Ok(msg) => {
                if to_ctl.try_push(Inbound { msg, received_at }).is_err() {
                    counters.ring_full.fetch_add(1, Ordering::Relaxed);
                }
                let one_way = now_ns.wrapping_sub(msg.sent_ns);
                if one_way < 1_000_000_000 {
                    let _ = lat.try_push(Sample {
                        stage: Stage::ConsensusOneway,
                        ns: one_way,
                    });
                }
                continue;
            }
            Err(peer::Error::BadMac) => {
                counters.bad_mac.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Err(_) => {}
        }
        match path_msg::Repr::parse_bytes(d, &key) {
            Ok(p) => {
                counters.paths.fetch_add(1, Ordering::Relaxed);
                let _ = paths.try_send(p);
            }
            Err(peer::Error::BadMac) => {
                counters.bad_mac.fetch_add(1, Ordering::Relaxed);
            }
            Err(_) => {
                counters.malformed.fetch_add(1, Ordering::Relaxed);
            }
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
}

/// The control loop's formation state.
pub struct Peers {
    pub table: NeighbourTable,
    consensus: ConsensusSettings,
    cap: SpeedCap,
    me: u32,
    delta_s: f64,
    inbox: HeapCons<Inbound>,
    paths: crossbeam_channel::Receiver<path_msg::Repr>,
    sock: UdpSocket,
    dests: Vec<SocketAddr>,
    key: Key,
    hash: u64,
    buf: [u8; message::LEN],
    seq: u64,
    started: bool,
    /// Planner's start instant on the executive clock, if one was given.
    start_at: Option<f64>,
    pub send_errors: u64,
    pub wire: Arc<WireCounters>,
    was_degraded: bool,
    prefix: String,
    last_plan: Option<(u64, u64)>,
    /// Last known (s, e_y), reported while the robot has no fix.
    last_position: Option<(f64, f64)>,
    /// Only agents with `path.source = "planner"` take the planner's paths.
    takes_planner_paths: bool,
    told_planner: bool,
    /// Neighbours already reported as driving another path (capacity fixed at start).
    other_path_seen: Vec<u32>,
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
        paths: crossbeam_channel::Receiver<path_msg::Repr>,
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
            .collect();
        sock.set_nonblocking(true).ok()?;
        Some(Peers {
            table,
            consensus: ConsensusSettings::new(formation, latency),
            cap,
            me,
            delta_s: member.delta_s,
            inbox,
            paths,
            sock,
            dests,
            key: formation.key.clone(),
            hash: path.map_or(0, path_hash),
            buf: [0; message::LEN],
            seq: unix_ns(),
            started: false,
            start_at: None,
            send_errors: 0,
            wire,
            was_degraded: false,
            prefix,
            last_plan: None,
            last_position: None,
            takes_planner_paths: path.is_none(),
            told_planner: false,
            other_path_seen: Vec::with_capacity(formation.members().len()),
        })
    }

    pub fn started(&self) -> bool {
        self.started
    }

    /// A path message, if one arrived and may replace the current path now: before the start,
    /// or while this agent is stopped and no neighbour reports running.
    pub fn take_path(&mut self, now: f64, self_moving: bool) -> Option<Path> {
        let msg = self.paths.try_recv().ok()?;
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
        // The planner repeats its message against loss: the same plan again changes nothing.
        if Some((msg.hash(), msg.start_unix_ns)) == self.last_plan {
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
        let path = crate::formation::path_from_message(&msg).ok()?;
        self.last_plan = Some((msg.hash(), msg.start_unix_ns));
        self.hash = path_hash(&path);
        self.table.set_path(self.hash);
        self.started = false;
        let dt = (msg.start_unix_ns as f64 - unix_ns() as f64) / 1e9;
        self.start_at = Some(now + dt.max(0.0));
        crate::say!(
            "{}: new path from the planner: {:.2} m, start in {:.2} s",
            self.prefix,
            path.length(),
            dt.max(0.0)
        );
        Some(path)
    }

    /// Drain received messages, age out silent neighbours, decide start and ṡ_ref.
    pub fn before_step(&mut self, now: f64, ready: bool, s: Option<f64>, path: &Path) -> Decision {
        while let Some(m) = self.inbox.try_pop() {
            if self.table.accept(&m.msg, m.received_at)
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
        let may_start = ready && self.start_at.is_none_or(|t| now >= t);
        let (d, live, started_now) = decide(
            &mut self.table,
            &self.consensus,
            &self.cap,
            self.delta_s,
            &mut self.started,
            may_start,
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
                "{}: t={now:.2}s synchronised start: all {} neighbours ready",
                self.prefix,
                live.total
            );
        }
        d
    }

    /// Send this agent's state to every neighbour (non-blocking; errors are counted).
    pub fn after_step(&mut self, out: &StepOutput, ready: bool) {
        let Some(r) = report(out, ready, &mut self.last_position) else {
            return;
        };
        self.seq += 1;
        let repr = message::Repr {
            agent: self.me,
            sequence: self.seq,
            sent_ns: mono_ns(),
            path_hash: self.hash,
            s: r.s,
            sdot: r.sdot,
            ey: r.ey,
            status: r.status,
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
/// and the planner's start instant, if any, has come; all neighbours must report READY), and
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
    now: f64,
    s: Option<f64>,
    path: &Path,
) -> (Decision, Liveness, bool) {
    let live = table.update(now);
    let degraded = live.degraded();
    let mut started_now = false;
    if !*started && may_start && table.all_report(Status::READY) {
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
            },
            live,
            started_now,
        );
    };
    let r = crate::formation::reference_speed(consensus, delta_s, s, now, table.active());
    let c = cap.cap(path, delta_s, s);
    (
        Decision {
            sdot_ref: r.sdot_ref.min(c),
            hold: !*started,
            active_neighbours: live.active,
            degraded,
            formation_error: r.formation_error,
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
        Reason::WaitingForStart | Reason::WaitingForPose => {}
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
    Some(Report {
        status,
        s: sp.s,
        ey: sp.ey,
        // A stalled robot makes no progress whatever it is commanded (a retry included).
        sdot: if out.stalled {
            0.0
        } else {
            path_speed(out.v, &sp)
        },
    })
}
