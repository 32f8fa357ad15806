//! One agent, one control period: what a `spfc run` process decides each period, as one pure
//! call. The executive's control thread and the lockstep simulator both call [`Agent::tick`],
//! so `spfc sim` runs what a robot runs; only the clock and the I/O around it differ.
//!
//! A tick: drain the neighbours' state messages into the neighbour table, decide the
//! synchronised start and ṡ_ref ([`team::decide`]: consensus law, curvature cap), run the
//! control step ([`Controller::step`]), and say what to tell the neighbours
//! ([`team::report`]) and what to log ([`Row`]). Never allocates in steady state.

pub mod phase;
pub mod team;

use crate::control::{Controller, ControllerSettings, PoseObs, StepInput, StepOutput};
use crate::formation::Formation;
use crate::mpc::MpcError;
use crate::path::Path;
use crate::telemetry::Row;
pub use phase::{Event, Motion, Phase, Phases};
use spfc_wire::message;
pub use team::{Decision, Events, Inbound, PlanRefused, Report, Team};

/// How one agent is set up (the executive and the simulator fill it from the agent file).
#[derive(Debug, Clone)]
pub struct AgentSettings {
    pub id: u32,
    pub controller: ControllerSettings,
    /// ṡ_ref (m/s) of an agent without a formation.
    pub sdot_ref: f64,
    /// After the base stops being ready (Passive, bump, wheel drop), drive again once it is
    /// ready; false latches the stop until the process restarts.
    pub resume_when_cleared: bool,
}

/// What the agent is given each period (times on the agent's own clock, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    pub now: f64,
    /// Newest pose, if any has arrived.
    pub pose: Option<PoseObs>,
    /// The base may drive (connected, Safe/Full, no stop sensor triggered).
    pub base_ready: bool,
    /// Shutdown requested: stop for good.
    pub shutdown: bool,
}

/// What one period decided.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// What the control step was given.
    pub input: StepInput,
    /// The command (`out.v`, `out.w`) and why.
    pub out: StepOutput,
    /// The formation's decision (formation runs only).
    pub decision: Option<Decision>,
    /// What to tell the neighbours (formation runs, once the robot has been on the path).
    pub report: Option<Report>,
    /// What happened in the formation this period, for the log.
    pub events: Events,
    /// The telemetry row of this period; `solve_us` is NaN (the caller has the clock).
    pub row: Row,
}

/// One agent: its controller and, in a formation, its [`Team`] state.
pub struct Agent {
    id: u32,
    controller: Controller,
    team: Option<Team>,
    sdot_ref: f64,
    resume_when_cleared: bool,
    pose_timeout: f64,
    have_path: bool,
    /// Latched when the base stopped being ready and `resume_when_cleared` is false.
    paused: bool,
    /// (t, s, ṡ) of the last step, to carry this agent's progress to the next one.
    own: Option<(f64, f64, f64)>,
}

impl Agent {
    /// `path`: the agent's path, or `None` when it waits for the operator's plan.
    /// `formation`: its formation and the expected one-way message latency (s).
    pub fn new(
        settings: AgentSettings,
        path: Option<Path>,
        formation: Option<(&Formation, f64)>,
    ) -> Result<Agent, AgentError> {
        let have_path = path.is_some();
        let team = match formation {
            Some((f, latency)) => Some(
                Team::new(
                    f,
                    settings.id,
                    latency,
                    path.as_ref(),
                    &settings.controller.mpc,
                )
                .ok_or(AgentError::NotMember {
                    id: settings.id,
                    formation: f.name.clone(),
                })?,
            ),
            None => None,
        };
        let path = path.unwrap_or_else(Path::empty);
        let pose_timeout = settings.controller.pose_timeout;
        let controller = Controller::new(settings.controller, path).map_err(AgentError::Mpc)?;
        Ok(Agent {
            id: settings.id,
            controller,
            team,
            sdot_ref: settings.sdot_ref,
            resume_when_cleared: settings.resume_when_cleared,
            pose_timeout,
            have_path,
            paused: false,
            own: None,
        })
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    pub fn team(&self) -> Option<&Team> {
        self.team.as_ref()
    }

    pub fn has_path(&self) -> bool {
        self.have_path
    }

    /// The operator's stop-all: hold until [`Agent::operator_resume`] or a new plan.
    /// Returns true if this latched it (it was not held already).
    pub fn operator_stop(&mut self) -> bool {
        self.team.as_mut().is_some_and(Team::operator_stop)
    }

    /// The station has been silent for `silent_s` s, its heartbeat limit is `limit_s`
    /// (formation `station_heartbeat`): an agent that would move holds as on a stop-all, until
    /// a resume or a new plan. True if this held it now.
    pub fn station_silent(&mut self, silent_s: f64, limit_s: f64) -> bool {
        let Some(team) = self.team.as_mut() else {
            return false;
        };
        silent_s > limit_s && team.phases().motion() != Motion::StandStill && team.operator_stop()
    }

    /// The operator's resume; true if a stop-all was released.
    pub fn operator_resume(&mut self) -> bool {
        self.team.as_mut().is_some_and(Team::operator_resume)
    }

    /// The operator's plan: a new path with its synchronised start at `start_at` (agent clock).
    /// Taken before the start, or while this agent is stopped and no neighbour runs.
    pub fn offer_plan(&mut self, path: Path, start_at: f64) -> Result<(), PlanRefused> {
        let moving = self.controller.last_command() != (0.0, 0.0);
        let team = self.team.as_mut().ok_or(PlanRefused::NoFormation)?;
        team.take_plan(&path, start_at, moving)?;
        self.controller.set_path(path);
        self.have_path = true;
        // Progress on the old path says nothing about the new one.
        self.own = None;
        Ok(())
    }

    /// One control period: `inbox` holds the neighbours' state messages received since the
    /// last tick (oldest first).
    pub fn tick(&mut self, x: &Inputs, inbox: &mut dyn Iterator<Item = Inbound>) -> Tick {
        let now = x.now;
        if !x.base_ready && !self.resume_when_cleared {
            self.paused = true;
        }
        let ready = x.base_ready && !self.paused;
        let pose_ok = x
            .pose
            .is_some_and(|p| now - p.received_at <= self.pose_timeout);
        let own_ready = self.have_path && pose_ok && ready;
        let own_s = team::own_progress(self.own, now, self.controller.progress());
        let mut events = Events::default();
        let decision = self.team.as_mut().map(|t| {
            t.before_step(
                now,
                own_ready,
                self.controller.formed(),
                own_s,
                self.controller.path(),
                inbox,
                &mut events,
            )
        });
        let input = StepInput {
            now,
            pose: x.pose,
            base_ready: ready,
            sdot_ref: decision.map_or(self.sdot_ref, |d| d.sdot_ref),
            profile: decision.and_then(|d| d.profile),
            shutdown: x.shutdown,
            hold: !self.have_path || decision.is_some_and(|d| d.hold),
            form: self
                .team
                .as_ref()
                .is_some_and(|t| t.phases().motion() == Motion::Form),
            isolated: decision.is_some_and(|d| d.isolated),
        };
        let out = self.controller.step(&input);
        if out.reason == crate::control::Reason::EndOfPath
            && let Some(t) = self.team.as_mut()
        {
            t.end_of_path();
        }
        let report = self
            .team
            .as_mut()
            .and_then(|t| t.after_step(&out, own_ready));
        self.own = team::own_state(&out, now);
        let row = Row::of(&input, &out, decision.as_ref());
        Tick {
            input,
            out,
            decision,
            report,
            events,
            row,
        }
    }

    /// The state message for `report`, numbered in sequence (`epoch`: this process's boot
    /// instant, UNIX ns; `sent_ns`: now, UNIX ns).
    pub fn state_message(&mut self, r: &Report, epoch: u64, sent_ns: u64) -> Option<message::Repr> {
        self.team.as_mut().map(|t| t.message(r, epoch, sent_ns))
    }
}

/// Why an agent cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AgentError {
    #[error("agent {id} is not in formation {formation:?}")]
    NotMember { id: u32, formation: String },
    #[error("controller: {0}")]
    Mpc(MpcError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::predict::arc;
    use crate::control::{ControllerSettings, PoseObs, Reason};
    use crate::mpc::MpcParams;
    use crate::path::Pose2;

    /// One period of `agent` on a unicycle at `p` (10 Hz, a fresh pose every period): the
    /// tick, the unicycle moved by its command and the clock advanced.
    fn step(agent: &mut Agent, t: &mut f64, p: &mut Pose2) -> Tick {
        let obs = PoseObs {
            pose: *p,
            measured_at: *t,
            received_at: *t,
        };
        let x = Inputs {
            now: *t,
            pose: Some(obs),
            base_ready: true,
            shutdown: false,
        };
        let tick = agent.tick(&x, &mut std::iter::empty());
        *p = arc(*p, tick.out.v, tick.out.w, 0.1);
        *t += 0.1;
        tick
    }

    /// Steps until the end of the path (at most 60 s): each step's reason, whether the start
    /// was flagged out of the slot (forming timed out), and the pose it ends in.
    fn drive(agent: &mut Agent, t: &mut f64, mut p: Pose2) -> (Vec<Reason>, bool, Pose2) {
        let mut reasons = Vec::new();
        let mut timed_out = false;
        for _ in 0..600 {
            let tick = step(agent, t, &mut p);
            timed_out |= tick.events.forming_timed_out;
            reasons.push(tick.out.reason);
            if tick.out.reason == Reason::EndOfPath {
                break;
            }
        }
        (reasons, timed_out, p)
    }

    /// One agent alone in its formation, taking the operator's plans: every plan forms
    /// (drives into its slot) before its start, the first and one after the end of a path
    /// alike; one stopped mid-path stands still until the next plan, which forms.
    #[test]
    fn a_plan_after_the_end_of_a_path_forms_into_its_slot_before_it_starts() {
        let text = "name = \"solo\"\nkey_file = \"k\"\n[agents.1]\ndelta_s = 0.0\n\
                    address = \"127.0.0.1:7101\"\nneighbours = []\n";
        let f = Formation::parse("solo.toml", text, spfc_wire::Key::new(&[1; 32])).unwrap();
        let mut controller = ControllerSettings::new(MpcParams::default());
        controller.forming.slot_s = Some(0.0);
        let settings = AgentSettings {
            id: 1,
            controller,
            sdot_ref: 0.2,
            resume_when_cleared: true,
        };
        let mut a = Agent::new(settings, None, Some((&f, 0.002))).unwrap();
        let straight = |from: Pose2| Path::from_pieces(from, &[(1.0, 0.0)]).unwrap();
        let mut t = 0.0;
        // Placed 6 cm beside and 10° off the first plan's start; then, parked at its end, a
        // second plan starting 6 cm beside and 10° off where it stands.
        let mut p = Pose2::new(0.0, 0.06, 10f64.to_radians());
        for k in 0..2 {
            let from = Pose2::new(p.x, p.y - 0.06, p.theta - 10f64.to_radians());
            a.offer_plan(straight(from), t + 1.0).unwrap();
            assert_eq!(a.team().unwrap().phases().phase(), Phase::Forming);
            let (reasons, timed_out, end) = drive(&mut a, &mut t, p);
            let formed_at = reasons.iter().position(|r| *r == Reason::Tracking);
            assert!(
                reasons.first() == Some(&Reason::Forming) && formed_at.is_some(),
                "plan {k}: {reasons:?}"
            );
            assert!(!timed_out, "plan {k}: started out of its slot");
            assert!(
                reasons[..formed_at.unwrap()]
                    .iter()
                    .all(|r| matches!(r, Reason::Forming | Reason::WaitingForStart)),
                "plan {k}: {reasons:?}"
            );
            assert_eq!(
                a.team().unwrap().phases().phase(),
                Phase::Parked,
                "plan {k}"
            );
            p = end;
        }
        // A third plan, stopped by the operator mid-path: it stands where it is (never forms
        // back to the start slot); a fourth plan releases the stop and forms.
        a.offer_plan(straight(p), t + 0.5).unwrap();
        let mut out = step(&mut a, &mut t, &mut p).out;
        while out.reason != Reason::Tracking || p.x < 0.3 + a.controller().path().start_pose().x {
            out = step(&mut a, &mut t, &mut p).out;
            assert!(t < 200.0, "never drove: {out:?}");
        }
        assert!(a.operator_stop());
        for _ in 0..10 {
            let out = step(&mut a, &mut t, &mut p).out;
            assert_eq!(
                (out.reason, out.v, out.w),
                (Reason::WaitingForStart, 0.0, 0.0)
            );
        }
        assert_eq!(a.team().unwrap().phases().phase(), Phase::Running);
        let from = Pose2::new(p.x - 0.05, p.y + 0.05, p.theta);
        a.offer_plan(straight(from), t + 1.0).unwrap();
        assert!(!a.team().unwrap().operator_stopped());
        assert_eq!(step(&mut a, &mut t, &mut p).out.reason, Reason::Forming);
    }

    /// The station's silence holds an agent that drives (forming or on its path), never one
    /// that stands still anyway, and a resume releases it.
    #[test]
    fn a_silent_station_holds_an_agent_that_drives_and_only_then() {
        let text = "name = \"solo\"\nkey_file = \"k\"\n[agents.1]\ndelta_s = 0.0\n\
                    address = \"127.0.0.1:7101\"\nneighbours = []\n";
        let f = Formation::parse("solo.toml", text, spfc_wire::Key::new(&[1; 32])).unwrap();
        let settings = AgentSettings {
            id: 1,
            controller: ControllerSettings::new(MpcParams::default()),
            sdot_ref: 0.2,
            resume_when_cleared: true,
        };
        let mut a = Agent::new(settings, None, Some((&f, 0.002))).unwrap();
        // No path: nothing to hold, however long the silence.
        assert!(!a.station_silent(100.0, 2.0));
        let (mut t, mut p) = (0.0, Pose2::new(0.0, 0.0, 0.0));
        a.offer_plan(Path::from_pieces(p, &[(2.0, 0.0)]).unwrap(), 0.5)
            .unwrap();
        while step(&mut a, &mut t, &mut p).out.reason != Reason::Tracking {
            assert!(t < 10.0, "never started");
        }
        // Within the limit, or no age at all: driving on.
        assert!(!a.station_silent(1.9, 2.0));
        assert!(!a.station_silent(f64::NAN, 2.0));
        assert!(a.station_silent(2.1, 2.0));
        assert!(a.team().unwrap().operator_stopped());
        // Held already: not held again (logged once).
        assert!(!a.station_silent(3.0, 2.0));
        let out = step(&mut a, &mut t, &mut p).out;
        assert_eq!((out.v, out.w), (0.0, 0.0));
        assert!(a.operator_resume());
        assert!(step(&mut a, &mut t, &mut p).out.v > 0.0);
    }
}
