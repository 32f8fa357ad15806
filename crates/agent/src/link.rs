//! The control loop's side of the formation's network: it drains the consensus thread's ring
//! into the core agent's tick, acts on the operator's datagrams, logs the formation's events,
//! and sends this agent's state to every neighbour (and the station) on a non-blocking
//! socket. The decisions are the core agent's ([`spfc_core::agent::Team`]); this file moves
//! bytes and words. Nothing here allocates in steady state.

use crate::consensus::{Inbound, Operator, Taken, WireCounters};
use ringbuf::HeapCons;
use ringbuf::traits::Consumer;
use spfc_core::agent::{Agent, Events, Report};
use spfc_core::formation::{Counters, Formation};
use spfc_hal::clock::unix_ns;
use spfc_wire::command::Command;
use spfc_wire::{Key, message};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The sockets, rings and counters of one agent's formation traffic.
pub struct Link {
    inbox: HeapCons<Inbound>,
    ops: HeapCons<Taken>,
    /// The newest stop-all's number (the consensus thread raises it) and the last acted on.
    stop_all: Arc<AtomicU64>,
    stop_acted: u64,
    sock: UdpSocket,
    dests: Vec<SocketAddr>,
    key: Key,
    buf: [u8; message::LEN],
    /// This process's boot instant (UNIX ns): the epoch of its state messages.
    epoch: u64,
    pub send_errors: u64,
    pub wire: Arc<WireCounters>,
    prefix: String,
    /// The station's heartbeat: when the newest was taken (UNIX ns, 0: none) and the limit
    /// (s, formation `station_heartbeat`); silence is counted from this link's start.
    station: Option<(Arc<AtomicU64>, f64)>,
}

impl Link {
    /// `None` if `me` is not in `formation` or the socket cannot be made non-blocking.
    pub fn new(
        formation: &Formation,
        me: u32,
        inbox: HeapCons<Inbound>,
        (ops, stop_all): (HeapCons<Taken>, Arc<AtomicU64>),
        sock: UdpSocket,
        wire: Arc<WireCounters>,
        prefix: String,
    ) -> Option<Link> {
        let member = formation.member(me)?;
        let dests = member
            .neighbours
            .iter()
            .filter_map(|n| formation.member(*n))
            .map(|m| m.address)
            // The lab station hears every agent's state too.
            .chain(formation.station)
            .collect();
        sock.set_nonblocking(true).ok()?;
        Some(Link {
            inbox,
            ops,
            stop_all,
            stop_acted: 0,
            sock,
            dests,
            key: formation.key.clone(),
            buf: [0; message::LEN],
            epoch: unix_ns(),
            send_errors: 0,
            wire,
            prefix,
            station: None,
        })
    }

    /// Hold this agent while it drives and the station has been silent for `limit` s
    /// (`None`: never); `heard` is where the consensus thread puts the newest heartbeat's
    /// arrival (UNIX ns).
    pub fn watch_station(mut self, heard: Arc<AtomicU64>, limit: Option<f64>) -> Link {
        self.station = limit.map(|l| (heard, l));
        self
    }

    /// The state messages received since the last call, oldest first.
    pub fn inbox(&mut self) -> impl Iterator<Item = Inbound> + '_ {
        self.inbox.pop_iter()
    }

    /// Act on the operator's datagrams that arrived: a stop-all latches the hold at once, a
    /// resume releases it, and a plan replaces the path if the agent may take it now.
    pub fn operator(&mut self, agent: &mut Agent, now: f64) {
        self.take_stop(agent, now);
        if let Some((heard, limit)) = &self.station {
            let since = heard.load(Ordering::Relaxed).max(self.epoch);
            let silent = unix_ns().saturating_sub(since) as f64 / 1e9;
            if agent.station_silent(silent, *limit) {
                spfc_logs::say!(
                    "{}: t={now:.2}s the station silent for {silent:.1} s (station_heartbeat = \
                     {limit} s): holding until the operator resumes",
                    self.prefix
                );
            }
        }
        while let Some(Taken { number, op }) = self.ops.try_pop() {
            // A stop-all raised before this entry was queued is acted on before it.
            self.take_stop(agent, now);
            match op {
                // Acted on through the sticky number, never through the queue; heartbeats
                // are never queued (the consensus thread takes them).
                Operator::Command(Command::StopAll | Command::Heartbeat) => {}
                // A resume sent before the newest stop-all must not release it.
                Operator::Command(Command::Resume) if number < self.stop_acted => {
                    spfc_logs::say!(
                        "{}: t={now:.2}s operator resume {number} ignored: sent before the \
                         stop-all {} that holds",
                        self.prefix,
                        self.stop_acted
                    );
                }
                Operator::Command(Command::Resume) => {
                    if agent.operator_resume() {
                        spfc_logs::say!("{}: t={now:.2}s operator resume", self.prefix);
                    }
                }
                Operator::Plan(msg) => {
                    let Ok(path) = spfc_core::formation::path_from_message(&msg) else {
                        continue;
                    };
                    let dt = ((msg.start_unix_ns as f64 - unix_ns() as f64) / 1e9).max(0.0);
                    let length = path.length();
                    match agent.offer_plan(path, now + dt) {
                        Ok(()) => spfc_logs::say!(
                            "{}: new plan {} from the operator: {length:.2} m, start in {dt:.2} s",
                            self.prefix,
                            msg.plan
                        ),
                        Err(e) => spfc_logs::say!(
                            "{}: the operator's plan {} refused: {e}",
                            self.prefix,
                            msg.plan
                        ),
                    }
                }
            }
        }
    }

    fn take_stop(&mut self, agent: &mut Agent, now: f64) {
        let n = self.stop_all.load(Ordering::SeqCst);
        if n > self.stop_acted {
            self.stop_acted = n;
            if agent.operator_stop() {
                spfc_logs::say!("{}: t={now:.2}s operator stop-all: holding", self.prefix);
            }
        }
    }

    /// Log what the tick saw happen in the formation (the log thread writes it).
    pub fn log(&self, now: f64, e: &Events) {
        if let Some((agent, theirs, ours)) = e.other_path {
            spfc_logs::say!(
                "{}: t={now:.2}s neighbour {agent} drives another path (hash {theirs:#018x}, \
                 ours {ours:#018x}): not starting until every neighbour has the same path",
                self.prefix
            );
        }
        if let Some((degraded, active, total)) = e.degraded {
            spfc_logs::say!(
                "{}: t={now:.2}s consensus {} ({active} of {total} neighbours active)",
                self.prefix,
                if degraded {
                    "degraded"
                } else {
                    "complete again"
                }
            );
        }
        if let Some(total) = e.started {
            spfc_logs::say!(
                "{}: t={now:.2}s {}{}; all {total} neighbours ready{}{}",
                self.prefix,
                spfc_logs::start::MARKER,
                unix_ns(),
                if e.forming_timed_out { "; " } else { "" },
                if e.forming_timed_out {
                    spfc_logs::start::NOT_IN_SLOT
                } else {
                    ""
                }
            );
        }
    }

    /// Send this agent's state to every neighbour (non-blocking; errors are counted).
    pub fn send(&mut self, agent: &mut Agent, r: &Report) {
        let Some(repr) = agent.state_message(r, self.epoch, unix_ns()) else {
            return;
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

    /// The neighbour table's counters with the receiver's bad MACs.
    pub fn counters(&self, agent: &Agent) -> Counters {
        let mut c = agent.team().map(|t| t.table.counters()).unwrap_or_default();
        c.bad_mac += self.wire.bad_mac.load(Ordering::Relaxed);
        c
    }
}
