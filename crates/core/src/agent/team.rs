//! The formation side of one agent: its neighbour table, the consensus law and speed cap,
//! the synchronised start, the operator's stop-all and plans, and what it tells the
//! neighbours. Pure: messages and times in, decisions out; the executive owns the sockets.

use super::phase::{Event, Phases};
use crate::control::{Reason, StepOutput};
use crate::formation::neighbours::Liveness;
use crate::formation::{
    CapLimits, ConsensusSettings, Formation, NeighbourTable, Rejection, SpeedCap, path_hash,
};
use crate::mpc::MpcParams;
use crate::path::Path;
use spfc_wire::message::{self, Status};

/// A state message and when it arrived (s on the agent's clock; UNIX ns on the wall clock).
#[derive(Debug, Clone, Copy)]
pub struct Inbound {
    pub msg: message::Repr,
    pub received_at: f64,
    pub received_unix_ns: u64,
}

/// What happened in the formation in one period, for the executive's log (the simulator
/// ignores it).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Events {
    /// The synchronised start happened: (neighbours ready).
    pub started: Option<usize>,
    /// The consensus became degraded (true) or complete again (false): (active, total).
    pub degraded: Option<(bool, usize, usize)>,
    /// A neighbour drives another path (first time per neighbour): (agent, its hash, ours).
    pub other_path: Option<(u32, u64, u64)>,
    /// The start happened while this robot was not in its slot (forming timed out).
    pub forming_timed_out: bool,
}

/// Why an operator's plan was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlanRefused {
    #[error("this agent's path.source is not \"planner\"")]
    NotPlanner,
    #[error("the formation is running")]
    Running,
    #[error("no formation")]
    NoFormation,
}

/// One agent's formation state, owned by its control loop.
pub struct Team {
    pub table: NeighbourTable,
    consensus: ConsensusSettings,
    cap: SpeedCap,
    me: u32,
    delta_s: f64,
    hash: u64,
    seq: u64,
    /// The path's phase and the operator's stop-all ([`super::phase`]).
    phases: Phases,
    /// The planner's start instant on the agent clock, if one was given.
    start_at: Option<f64>,
    was_degraded: bool,
    /// Last known (s, e_y), reported while the robot has no fix.
    last_position: Option<(f64, f64)>,
    /// Only agents without a path of their own (`path.source = "planner"`) take plans.
    takes_plans: bool,
    /// Neighbours already reported as driving another path (capacity fixed at start).
    other_path_seen: Vec<u32>,
    /// The formed depth decided before the step, sent after it.
    formed_depth: u8,
}

impl Team {
    /// `None` if `me` is not in `formation`.
    pub fn new(
        formation: &Formation,
        me: u32,
        latency: f64,
        path: Option<&Path>,
        mpc: &MpcParams,
    ) -> Option<Team> {
        let member = formation.member(me)?;
        let hash = path.map_or(0, path_hash);
        Some(Team {
            table: NeighbourTable::new(formation, me, hash)?,
            consensus: ConsensusSettings::new(formation, latency),
            cap: SpeedCap::for_formation(formation, CapLimits::from_mpc(mpc)),
            me,
            delta_s: member.delta_s,
            hash,
            seq: 0,
            phases: Phases::new(path.is_some()),
            start_at: None,
            was_degraded: false,
            last_position: None,
            takes_plans: path.is_none(),
            other_path_seen: Vec::with_capacity(formation.members().len()),
            formed_depth: 0,
        })
    }

    pub fn started(&self) -> bool {
        self.phases.started()
    }

    /// Holding on the operator's stop-all.
    pub fn operator_stopped(&self) -> bool {
        self.phases.stopped()
    }

    /// The path's phase and the stop-all latch.
    pub fn phases(&self) -> Phases {
        self.phases
    }

    /// The controller reached the end of the path.
    pub(crate) fn end_of_path(&mut self) {
        self.phases.on(Event::EndOfPath);
    }

    /// The hash of the path this agent drives (0: none yet).
    pub fn path_hash(&self) -> u64 {
        self.hash
    }

    pub(crate) fn operator_stop(&mut self) -> bool {
        self.phases.on(Event::StopAll)
    }

    pub(crate) fn operator_resume(&mut self) -> bool {
        self.phases.on(Event::Resume)
    }

    /// A plan replaces the path before the start, or while this agent is stopped and no
    /// neighbour reports running; taking one releases a stop-all and forms into the new
    /// path's slot before its start ([`Event::Plan`]).
    pub(crate) fn take_plan(
        &mut self,
        path: &Path,
        start_at: f64,
        self_moving: bool,
    ) -> Result<(), PlanRefused> {
        if !self.takes_plans {
            return Err(PlanRefused::NotPlanner);
        }
        let others_running = self
            .table
            .active()
            .any(|n| n.status.contains(Status::RUNNING));
        if self.phases.started() && (self_moving || others_running) {
            return Err(PlanRefused::Running);
        }
        self.hash = path_hash(path);
        self.table.set_path(self.hash);
        self.phases.on(Event::Plan);
        self.start_at = Some(start_at);
        Ok(())
    }

    /// Drain received messages, age out silent neighbours, decide start and ṡ_ref. `formed`:
    /// the controller's (formed, only by the forming timeout).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn before_step(
        &mut self,
        now: f64,
        ready: bool,
        formed: (bool, bool),
        s: Option<f64>,
        path: &Path,
        inbox: &mut dyn Iterator<Item = Inbound>,
        events: &mut Events,
    ) -> Decision {
        for m in inbox {
            if self.table.accept(&m.msg, m.received_at, m.received_unix_ns)
                == Err(Rejection::OtherPath)
                && !self.other_path_seen.contains(&m.msg.agent)
                && self.other_path_seen.len() < self.other_path_seen.capacity()
            {
                self.other_path_seen.push(m.msg.agent);
                events.other_path = Some((m.msg.agent, m.msg.path_hash, self.hash));
            }
        }
        let may_start = ready && !self.phases.stopped() && self.start_at.is_none_or(|t| now >= t);
        let mut started = self.phases.started();
        let (mut d, live, started_now) = decide(
            &mut self.table,
            &self.consensus,
            &self.cap,
            self.delta_s,
            &mut started,
            may_start,
            formed.0,
            now,
            s,
            path,
        );
        if d.degraded != self.was_degraded {
            events.degraded = Some((d.degraded, live.active, live.total));
            self.was_degraded = d.degraded;
        }
        if started_now {
            self.phases.on(Event::Start);
            events.started = Some(live.total);
            events.forming_timed_out = formed.1;
        }
        if self.phases.stopped() {
            d.hold = true;
            d.sdot_ref = 0.0;
        }
        self.formed_depth = d.formed_depth;
        d
    }

    /// What to tell the neighbours after the step (`None`: nothing to say yet).
    pub(crate) fn after_step(&mut self, out: &StepOutput, ready: bool) -> Option<Report> {
        let mut r = report(out, ready, &mut self.last_position)?;
        if self.phases.stopped() {
            r.status = r.status | Status::OPERATOR_STOP;
        }
        r.status = r.status.with_formed_depth(self.formed_depth);
        Some(r)
    }

    pub(crate) fn message(&mut self, r: &Report, epoch: u64, sent_ns: u64) -> message::Repr {
        self.seq += 1;
        message::Repr {
            agent: self.me,
            epoch,
            sequence: self.seq,
            sent_ns,
            path_hash: self.hash,
            s: r.s,
            sdot: r.sdot,
            ey: r.ey,
            status: r.status,
        }
    }
}

/// Path speed ṡ = v cos(e_ψ) / (1 − κ e_y) of a robot driving at `v` (docs/concepts/method.md §4).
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
    /// The same law ahead of now, capped like `sdot_ref` (`None` while it is 0 by rule:
    /// no progress yet, or isolated).
    pub profile: Option<crate::formation::ReferenceBasis>,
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

/// Age out silent neighbours, decide the synchronised start (`may_start`: this agent is ready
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
                profile: None,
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
            profile: (!isolated).then(|| r.basis.capped(c)),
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

    /// After the start, an agent that hears none of its neighbours for the timeout stops
    /// (`on_isolated = "stop"`, the default) and drives on once one is heard; "continue"
    /// keeps the old behaviour (ṡ_form alone).
    #[test]
    fn an_isolated_agent_stops_until_a_neighbour_is_heard() {
        use crate::formation::{CapLimits, ConsensusSettings, Formation, NeighbourTable, SpeedCap};
        let text = include_str!("../../../../config/triangle/formation.toml");
        let key = spfc_wire::Key::new(&[0x42; 32]);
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
}
