//! Latest-value slots for the neighbours' consensus messages.
//!
//! One slot per neighbour of this agent (fixed at construction, so nothing allocates
//! afterwards). The receive side hands every authenticated message to [`NeighbourTable::accept`]
//! with its arrival time; a message is kept only if it is newer than the slot's and makes sense
//! (right agent, right path, finite values); anything else is rejected and counted by reason.
//! The control loop calls [`NeighbourTable::update`] once per period: a neighbour silent for
//! longer than the timeout is dropped from the consensus and the table reports itself
//! degraded; it rejoins with its next accepted message.
//!
//! Freshness: a message is taken only if its send time (sender's wall clock) lies
//! within the replay window (±`clock_tolerance`) of the receiver's wall clock, and its (boot
//! epoch, sequence) is newer than the last taken from that sender: same epoch and a higher
//! sequence, or a newer epoch (a restarted sender) with a later send time. The last taken
//! message binds only while it is itself inside the window, so no single message, not even an
//! authentic one with a far-future sequence or epoch, locks a sender out for longer than the
//! window; and a recording is useless once it is older than the window, after this agent's
//! restart (empty table) as much as before. The window assumes the agents' wall clocks agree
//! within a few ms (chrony on the lab network, docs/concepts/security.md); it must cover that offset
//! plus the network delay.
//!
//! Times (`received_at`, `now`) are seconds on this agent's executive clock; `now_unix_ns` is
//! its wall clock at receipt.

use super::table::Formation;
use spfc_wire::message::{Repr as Message, Status};

/// Why a decoded message was not taken. (A bad tag never gets this far: the caller counts it
/// with [`NeighbourTable::count_bad_mac`].)
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// The sender's id is not in the formation.
    UnknownAgent,
    /// The sender is in the formation but not one of this agent's neighbours (or is this
    /// agent itself).
    NotNeighbour,
    /// (Epoch, sequence) not newer than the newest accepted from that sender: a replay, a
    /// duplicate or a reordered older datagram.
    Replay,
    /// Sent outside the replay window of this agent's wall clock: a recording played back
    /// late, or a sender whose clock is off by more than the tolerance.
    Stale,
    /// The sender drives another path (different path hash).
    OtherPath,
    /// s, ṡ or e_y is NaN or infinite.
    NonFinite,
}

/// Counts of what happened to received datagrams, for the periodic summary. Monotonic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    pub accepted: u64,
    pub bad_mac: u64,
    pub unknown_agent: u64,
    pub not_neighbour: u64,
    pub replay: u64,
    pub stale: u64,
    pub other_path: u64,
    pub non_finite: u64,
    /// Times a neighbour was dropped for silence.
    pub timeouts: u64,
    /// Times a dropped neighbour came back.
    pub rejoins: u64,
    /// Sequence numbers skipped between accepted messages of one sender epoch: messages lost
    /// on the way (shown by the lab station).
    pub lost: u64,
}

impl Counters {
    /// All rejected datagrams, bad tags included.
    pub fn rejected(&self) -> u64 {
        self.bad_mac
            + self.unknown_agent
            + self.not_neighbour
            + self.replay
            + self.stale
            + self.other_path
            + self.non_finite
    }
}

/// The newest accepted state of one neighbour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourState {
    pub id: u32,
    /// Its Δs in the formation (m).
    pub delta_s: f64,
    /// Progress s (m), path speed ṡ (m/s) and lateral offset e_y (m) as sent.
    pub s: f64,
    pub sdot: f64,
    pub ey: f64,
    pub status: Status,
    pub sequence: u64,
    /// Send time on the sender's clock (ns); not comparable with ours.
    pub sent_ns: u64,
    /// Arrival time on our clock (s).
    pub received_at: f64,
}

#[derive(Debug, Clone)]
struct Slot {
    id: u32,
    delta_s: f64,
    last: Option<NeighbourState>,
    /// (epoch, sequence, sent UNIX ns) of the newest message accepted from it (kept across
    /// timeouts; binding while its send time is within the window).
    high: Option<(u64, u64, u64)>,
    active: bool,
    /// Was dropped for silence at least once since it last spoke.
    dropped: bool,
    /// Its messages refused (other path, stale, non-finite) since the last one taken: not lost.
    refused: u64,
}

/// Liveness of the neighbours after an [`NeighbourTable::update`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Liveness {
    /// Neighbours heard from within the timeout.
    pub active: usize,
    /// Neighbours in the table.
    pub total: usize,
}

impl Liveness {
    /// Some neighbour is silent: the consensus runs on the rest.
    pub fn degraded(&self) -> bool {
        self.active < self.total
    }
}

/// The neighbour table of one agent.
#[derive(Debug, Clone)]
pub struct NeighbourTable {
    me: u32,
    path_hash: u64,
    timeout: f64,
    /// Half-width of the replay window (ns).
    window_ns: u64,
    /// Every id in the formation, sorted.
    known: Vec<u32>,
    slots: Vec<Slot>,
    counters: Counters,
    /// Formed depth this agent needs before it starts: 1 + its eccentricity in the graph of
    /// who hears whom, capped (`Status::FORMED_DEPTH_MAX`).
    start_depth: u8,
}

impl NeighbourTable {
    /// The table of agent `me` of `formation`, accepting only messages about `path_hash`.
    /// `None` if `me` is not in the formation.
    pub fn new(formation: &Formation, me: u32, path_hash: u64) -> Option<NeighbourTable> {
        let m = formation.member(me)?;
        let slots = m
            .neighbours
            .iter()
            .filter_map(|&n| formation.member(n))
            .map(|n| Slot {
                id: n.id,
                delta_s: n.delta_s,
                last: None,
                high: None,
                active: false,
                dropped: false,
                refused: 0,
            })
            .collect();
        Some(NeighbourTable {
            me,
            path_hash,
            timeout: formation.neighbour_timeout,
            window_ns: (formation.clock_tolerance * 1e9) as u64,
            known: formation.members().iter().map(|m| m.id).collect(),
            slots,
            counters: Counters::default(),
            start_depth: start_depth(formation, me),
        })
    }

    /// The formed depth (`Status::formed_depth`) this agent reports: 0 unless `formed`, else
    /// 1 + the smallest depth of its neighbours (a silent one counts 0), capped; with no
    /// neighbours, the cap.
    pub fn formed_depth(&self, formed: bool) -> u8 {
        if !formed {
            return 0;
        }
        let least = self
            .slots
            .iter()
            .map(|s| match (s.active, &s.last) {
                (true, Some(l)) => l.status.formed_depth(),
                _ => 0,
            })
            .min()
            .unwrap_or(Status::FORMED_DEPTH_MAX);
        least.saturating_add(1).min(Status::FORMED_DEPTH_MAX)
    }

    /// The formed depth at which every agent of the formation is in its slot, as far as this
    /// agent can know (all of them when the graph's reach from here is within 6 hops).
    pub fn start_depth(&self) -> u8 {
        self.start_depth
    }

    /// A new path: forget every neighbour's state (not their epochs and sequences) and accept
    /// only messages about `path_hash` from now on.
    pub fn set_path(&mut self, path_hash: u64) {
        self.path_hash = path_hash;
        for s in &mut self.slots {
            s.last = None;
            s.active = false;
        }
    }

    pub fn path_hash(&self) -> u64 {
        self.path_hash
    }

    /// Count a datagram whose tag did not verify.
    pub fn count_bad_mac(&mut self) {
        self.counters.bad_mac += 1;
    }

    /// Take `msg`, received at `received_at` (executive clock, s) when this agent's wall clock
    /// read `now_unix_ns`, into its sender's slot, or say why not (and count it). Never
    /// allocates.
    pub fn accept(
        &mut self,
        msg: &Message,
        received_at: f64,
        now_unix_ns: u64,
    ) -> Result<(), Rejection> {
        let r = self.check(msg, now_unix_ns);
        let c = &mut self.counters;
        match r {
            Ok(i) => {
                c.accepted += 1;
                let slot = &mut self.slots[i];
                if slot.dropped {
                    c.rejoins += 1;
                    slot.dropped = false;
                }
                if let Some((epoch, seq, _)) = slot.high
                    && epoch == msg.epoch
                {
                    // Saturating: a far-future sequence (u64::MAX) may be followed, after the window,
                    // by a lower one (see the far-future test).
                    let gap = msg.sequence.saturating_sub(seq).saturating_sub(1);
                    c.lost += gap.saturating_sub(slot.refused);
                }
                slot.refused = 0;
                slot.high = Some((msg.epoch, msg.sequence, msg.sent_ns));
                slot.active = true;
                slot.last = Some(NeighbourState {
                    id: msg.agent,
                    delta_s: slot.delta_s,
                    s: msg.s,
                    sdot: msg.sdot,
                    ey: msg.ey,
                    status: msg.status,
                    sequence: msg.sequence,
                    sent_ns: msg.sent_ns,
                    received_at,
                });
                Ok(())
            }
            Err(why) => {
                if matches!(
                    why,
                    Rejection::OtherPath | Rejection::Stale | Rejection::NonFinite
                ) && let Some(slot) = self.slots.iter_mut().find(|s| s.id == msg.agent)
                {
                    slot.refused += 1;
                }
                match why {
                    Rejection::UnknownAgent => c.unknown_agent += 1,
                    Rejection::NotNeighbour => c.not_neighbour += 1,
                    Rejection::Replay => c.replay += 1,
                    Rejection::Stale => c.stale += 1,
                    Rejection::OtherPath => c.other_path += 1,
                    Rejection::NonFinite => c.non_finite += 1,
                }
                Err(why)
            }
        }
    }

    fn check(&self, msg: &Message, now: u64) -> Result<usize, Rejection> {
        if self.known.binary_search(&msg.agent).is_err() {
            return Err(Rejection::UnknownAgent);
        }
        let i = self
            .slots
            .iter()
            .position(|s| s.id == msg.agent && s.id != self.me)
            .ok_or(Rejection::NotNeighbour)?;
        if msg.sent_ns.abs_diff(now) > self.window_ns {
            return Err(Rejection::Stale);
        }
        if let Some((epoch, seq, sent)) = self.slots[i].high
            && sent.saturating_add(self.window_ns) >= now
        {
            let newer = (msg.epoch == epoch && msg.sequence > seq)
                || (msg.epoch > epoch && msg.sent_ns > sent);
            if !newer {
                return Err(Rejection::Replay);
            }
        }
        if msg.path_hash != self.path_hash {
            return Err(Rejection::OtherPath);
        }
        if !(msg.s.is_finite() && msg.sdot.is_finite() && msg.ey.is_finite()) {
            return Err(Rejection::NonFinite);
        }
        Ok(i)
    }

    /// Drop neighbours silent for longer than the timeout at `now`, and report who is left.
    pub fn update(&mut self, now: f64) -> Liveness {
        let mut active = 0;
        for s in &mut self.slots {
            let alive = s.last.is_some_and(|l| now - l.received_at <= self.timeout);
            if s.active && !alive {
                self.counters.timeouts += 1;
                s.dropped = true;
            }
            s.active = alive;
            active += usize::from(alive);
        }
        Liveness {
            active,
            total: self.slots.len(),
        }
    }

    /// Neighbours taking part in the consensus (as of the last [`update`](Self::update) or
    /// accepted message).
    pub fn active(&self) -> impl Iterator<Item = &NeighbourState> + Clone {
        self.slots
            .iter()
            .filter(|s| s.active)
            .filter_map(|s| s.last.as_ref())
    }

    /// Newest state of neighbour `id`, active or not.
    pub fn get(&self, id: u32) -> Option<&NeighbourState> {
        self.slots
            .iter()
            .find(|s| s.id == id)
            .and_then(|s| s.last.as_ref())
    }

    /// Every neighbour is active and reports all of `status` (e.g. READY before the
    /// synchronised start).
    pub fn all_report(&self, status: Status) -> bool {
        self.slots
            .iter()
            .all(|s| s.active && s.last.is_some_and(|l| l.status.contains(status)))
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Number of neighbours (active or not).
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
}

/// 1 + the largest number of hops from any agent to `me` along who-hears-whom (j's state
/// reaches i when j is in i's neighbour list), capped at `Status::FORMED_DEPTH_MAX`; agents
/// that never reach `me` are ignored (the start cannot wait for them). Runs once, at set-up.
fn start_depth(formation: &Formation, me: u32) -> u8 {
    let members = formation.members();
    let mut hops: Vec<Option<usize>> = vec![None; members.len()];
    let Some(i) = formation.index_of(me) else {
        return 1;
    };
    hops[i] = Some(0);
    let mut frontier = vec![i];
    let mut far = 0;
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for &k in &frontier {
            let h = hops[k].unwrap_or(0);
            for n in &members[k].neighbours {
                if let Some(j) = formation.index_of(*n)
                    && hops[j].is_none()
                {
                    hops[j] = Some(h + 1);
                    far = far.max(h + 1);
                    next.push(j);
                }
            }
        }
        frontier = next;
    }
    (far + 1).min(usize::from(Status::FORMED_DEPTH_MAX)) as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;
    use spfc_wire::message::Repr;

    // A line 1 – 2 – 3 plus agent 4 hanging off 3: agent 2's neighbours are 1 and 3, and 4 is
    // in the formation but not its neighbour.
    const LINE: &str = r#"name = "line"
key_file = "k"
[agents.1]
delta_s = 0.0
address = "127.0.0.1:7101"
neighbours = [2]
[agents.2]
delta_s = -0.5
address = "127.0.0.1:7102"
neighbours = [1, 3]
[agents.3]
delta_s = -1.0
address = "127.0.0.1:7103"
neighbours = [2, 4]
[agents.4]
delta_s = -1.5
address = "127.0.0.1:7104"
neighbours = [3]
"#;
    const PATH: u64 = 0xfeed;
    /// UNIX time (ns) of executive time 0 in these tests.
    const T0: u64 = 1_700_000_000_000_000_000;

    fn table() -> NeighbourTable {
        let f = Formation::parse("line.toml", LINE, Key::new(&[1; 32])).unwrap();
        NeighbourTable::new(&f, 2, PATH).unwrap()
    }

    fn unix(t: f64) -> u64 {
        T0 + (t * 1e9) as u64
    }

    /// A message of `agent`'s first epoch, sent at executive time `t`.
    fn msg_at(agent: u32, sequence: u64, s: f64, t: f64) -> Repr {
        Repr {
            agent,
            epoch: T0,
            sequence,
            sent_ns: unix(t),
            path_hash: PATH,
            s,
            sdot: 0.2,
            ey: 0.0,
            status: Status::RUNNING,
        }
    }

    fn msg(agent: u32, sequence: u64, s: f64) -> Repr {
        msg_at(agent, sequence, s, 0.0)
    }

    /// Accept at executive time `t`, 2 ms after sending.
    fn take(t: &mut NeighbourTable, m: &Repr, at: f64) -> Result<(), Rejection> {
        t.accept(m, at, unix(at) + 2_000_000)
    }

    #[test]
    fn accepts_neighbours_and_keeps_the_newest() {
        let mut t = table();
        assert_eq!(t.len(), 2);
        assert_eq!(take(&mut t, &msg(1, 1, 1.0), 0.0), Ok(()));
        assert_eq!(take(&mut t, &msg_at(1, 5, 1.2, 0.1), 0.1), Ok(()));
        assert_eq!(take(&mut t, &msg_at(3, 1, 0.1, 0.1), 0.1), Ok(()));
        let n1 = t.get(1).unwrap();
        assert_eq!(
            (n1.s, n1.sequence, n1.received_at, n1.delta_s),
            (1.2, 5, 0.1, 0.0)
        );
        assert_eq!(t.get(3).unwrap().delta_s, -1.0);
        assert_eq!(t.active().count(), 2);
        assert_eq!(t.counters().accepted, 3);
        // Agent 1's sequence 1 → 5: three messages lost on the way.
        assert_eq!(t.counters().lost, 3);
        // 6 refused (another path), 7 taken: 6 was not lost.
        let other = Repr {
            path_hash: 1,
            ..msg_at(1, 6, 1.3, 0.15)
        };
        assert_eq!(take(&mut t, &other, 0.15), Err(Rejection::OtherPath));
        assert_eq!(take(&mut t, &msg_at(1, 7, 1.3, 0.15), 0.15), Ok(()));
        assert_eq!(t.counters().lost, 3);
        assert!(!t.update(0.2).degraded());
    }

    #[test]
    fn every_rejection_is_counted_by_reason() {
        let mut t = table();
        take(&mut t, &msg(1, 10, 1.0), 0.0).unwrap();
        assert_eq!(
            take(&mut t, &msg(9, 1, 1.0), 0.0),
            Err(Rejection::UnknownAgent)
        );
        assert_eq!(
            take(&mut t, &msg(4, 1, 1.0), 0.0),
            Err(Rejection::NotNeighbour)
        );
        assert_eq!(
            take(&mut t, &msg(2, 1, 1.0), 0.0),
            Err(Rejection::NotNeighbour)
        );
        assert_eq!(take(&mut t, &msg(1, 10, 9.0), 0.0), Err(Rejection::Replay));
        assert_eq!(take(&mut t, &msg(1, 3, 9.0), 0.0), Err(Rejection::Replay));
        let other = Repr {
            path_hash: PATH + 1,
            ..msg(1, 11, 1.0)
        };
        assert_eq!(take(&mut t, &other, 0.0), Err(Rejection::OtherPath));
        for bad in [
            Repr {
                s: f64::NAN,
                ..msg(1, 12, 0.0)
            },
            Repr {
                sdot: f64::INFINITY,
                ..msg(1, 13, 0.0)
            },
            Repr {
                ey: f64::NEG_INFINITY,
                ..msg(1, 14, 0.0)
            },
        ] {
            assert_eq!(take(&mut t, &bad, 0.0), Err(Rejection::NonFinite));
        }
        t.count_bad_mac();
        let c = t.counters();
        assert_eq!(
            c,
            Counters {
                accepted: 1,
                bad_mac: 1,
                unknown_agent: 1,
                not_neighbour: 2,
                replay: 2,
                stale: 0,
                other_path: 1,
                non_finite: 3,
                timeouts: 0,
                rejoins: 0,
                lost: 0,
            }
        );
        assert_eq!(c.rejected(), 10);
        // None of them touched the slot.
        assert_eq!(t.get(1).unwrap().s, 1.0);
        // A rejected sequence number is not consumed: the next genuine message is taken.
        assert_eq!(take(&mut t, &msg(1, 11, 1.1), 0.0), Ok(()));
    }

    #[test]
    fn neighbour_silenced_for_two_seconds_is_dropped_and_rejoins() {
        let mut t = table();
        // Both neighbours speak at 10 Hz for 1 s, then agent 3 goes silent for 2 s.
        let mut seq = 0;
        let mut now = 0.0;
        let mut dropped_at = None;
        while now < 3.0 {
            seq += 1;
            take(&mut t, &msg_at(1, seq, now * 0.2, now), now).unwrap();
            if now < 1.0 {
                take(&mut t, &msg_at(3, seq, now * 0.2 - 1.0, now), now).unwrap();
            }
            let l = t.update(now);
            if l.degraded() && dropped_at.is_none() {
                dropped_at = Some(now);
            }
            now += 0.1;
        }
        // Last heard at 0.9 s, timeout 0.5 s: dropped at the first update after 1.4 s.
        let at = dropped_at.expect("agent 3 was dropped");
        assert!((1.45..1.55).contains(&at), "dropped at {at}");
        assert!(t.active().all(|n| n.id == 1));
        assert!(!t.all_report(Status::RUNNING));
        assert_eq!((t.counters().timeouts, t.counters().rejoins), (1, 0));
        // Agent 3 speaks again: it is back at once.
        take(&mut t, &msg_at(3, seq + 1, 0.0, now), now).unwrap();
        let l = t.update(now);
        assert!(!l.degraded(), "{l:?}");
        assert_eq!(t.active().count(), 2);
        assert!(t.all_report(Status::RUNNING));
        assert_eq!((t.counters().timeouts, t.counters().rejoins), (1, 1));
        // A replay of one of its old messages is refused after the silence: it is stale.
        assert_eq!(
            take(&mut t, &msg_at(3, 3, 0.0, 0.2), now),
            Err(Rejection::Stale)
        );
    }

    #[test]
    fn a_new_path_forgets_the_states_but_not_the_sequences() {
        let mut t = table();
        take(&mut t, &msg(1, 4, 1.0), 0.0).unwrap();
        t.set_path(77);
        assert!(t.get(1).is_none() && t.active().count() == 0);
        assert_eq!(
            take(&mut t, &msg(1, 5, 1.0), 0.0),
            Err(Rejection::OtherPath)
        );
        let m = Repr {
            path_hash: 77,
            ..msg(1, 4, 1.0)
        };
        assert_eq!(take(&mut t, &m, 0.0), Err(Rejection::Replay));
        let m = Repr {
            path_hash: 77,
            ..msg(1, 6, 1.0)
        };
        assert_eq!(take(&mut t, &m, 0.0), Ok(()));
    }

    /// One authentic message with a far-future sequence must not lock a neighbour out: it
    /// binds only while it is inside the window (0.5 s).
    #[test]
    fn one_far_future_message_locks_nobody_out_for_longer_than_the_window() {
        let mut t = table();
        take(&mut t, &msg_at(1, 1, 0.0, 0.0), 0.0).unwrap();
        take(&mut t, &msg_at(1, u64::MAX, 0.0, 0.1), 0.1).unwrap();
        let mut refused_until = 0.0;
        for k in 2..30u64 {
            let at = 0.1 + k as f64 * 0.1;
            match take(&mut t, &msg_at(1, k, 0.0, at), at) {
                Ok(()) => {}
                Err(Rejection::Replay) => refused_until = at,
                Err(e) => panic!("{e:?}"),
            }
        }
        // Sent at 0.1 s, window 0.5 s: binding up to 0.6 s; fresh messages from 0.7 s on.
        assert!(
            (0.5..=0.65).contains(&refused_until),
            "refused until {refused_until}"
        );
        // The messages sent at 0.3, 0.4 and 0.5 s.
        assert_eq!(t.counters().replay, 3);
        // The same for a far-future epoch.
        take(
            &mut t,
            &Repr {
                epoch: u64::MAX,
                ..msg_at(1, 1, 0.0, 3.1)
            },
            3.1,
        )
        .unwrap();
        assert_eq!(
            take(&mut t, &msg_at(1, 40, 0.0, 3.2), 3.2),
            Err(Rejection::Replay)
        );
        assert_eq!(take(&mut t, &msg_at(1, 41, 0.0, 3.7), 3.7), Ok(()));
    }

    #[test]
    fn a_restarted_sender_is_taken_at_once_and_its_old_epoch_is_not() {
        let mut t = table();
        take(&mut t, &msg_at(1, 500, 0.0, 1.0), 1.0).unwrap();
        // Restarted at 1.05 s: new epoch, sequence from 1, later send time.
        let new_epoch = unix(1.05);
        let m = Repr {
            epoch: new_epoch,
            ..msg_at(1, 1, 0.0, 1.1)
        };
        assert_eq!(take(&mut t, &m, 1.1), Ok(()));
        // 500 → 1 across epochs is a restart, not 499 lost messages.
        assert_eq!(t.counters().lost, 0);
        // A message of the old epoch, even with a higher sequence, is a replay now.
        assert_eq!(
            take(&mut t, &msg_at(1, 501, 0.0, 1.15), 1.15),
            Err(Rejection::Replay)
        );
        // A newer epoch with an older send time (a forged or confused one) too.
        let m = Repr {
            epoch: new_epoch + 1,
            ..msg_at(1, 1, 0.0, 1.09)
        };
        assert_eq!(take(&mut t, &m, 1.15), Err(Rejection::Replay));
    }

    /// After this agent restarts (a new, empty table), a recording of an
    /// absent peer — READY included — must not fake it.
    #[test]
    fn a_recording_replayed_to_a_restarted_receiver_is_stale() {
        let recorded: Vec<Repr> = (1..=20)
            .map(|k| Repr {
                status: Status::READY,
                ..msg_at(1, k, 0.0, k as f64 * 0.1)
            })
            .collect();
        let mut fresh = table();
        for m in &recorded {
            // Played back from 10 s on.
            assert_eq!(take(&mut fresh, m, 10.0), Err(Rejection::Stale));
        }
        assert!(fresh.get(1).is_none());
        assert!(!fresh.all_report(Status::READY));
        assert_eq!(fresh.counters().stale, 20);
        // Messages from a sender whose clock runs 1 s ahead are refused too (beyond the
        // tolerance): the clock assumption is part of the contract.
        let ahead = msg_at(3, 1, 0.0, 11.0);
        assert_eq!(take(&mut fresh, &ahead, 10.0), Err(Rejection::Stale));
    }
}
