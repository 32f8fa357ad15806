//! One control period of one agent.

use super::bias::{BiasEstimator, BiasSettings};
use super::forming::{Forming, FormingSettings};
use super::predict::CommandHistory;
use super::progress::{ProgressMeter, ProgressSettings};
use super::stall::{StallSettings, StallWatch};
use crate::formation::ReferenceBasis;
use crate::mpc::{Mpc, MpcError, MpcInput, MpcParams, MpcStatus, Plan};
use crate::path::{Path, Pose2};
use crate::spatial::{Spatial, Tracker, TrackerSettings};

/// Settings of the control step (the executive fills them from the agent config).
#[derive(Debug, Clone)]
pub struct ControllerSettings {
    pub mpc: MpcParams,
    /// Lateral reference e_y,ref (m).
    pub ey_ref: f64,
    /// Delay from command to wheel motion (s), for latency compensation.
    pub actuation_delay: f64,
    /// A pose received longer ago than this (s) stops the robot.
    pub pose_timeout: f64,
    /// Consecutive shifted fallback plans before stopping.
    pub max_fallback_steps: u32,
    /// Hard caps on |v| (m/s) and |w| (rad/s).
    pub v_cap: f64,
    pub w_cap: f64,
    /// Heading error (rad) above which the robot first turns in place towards the path.
    pub align_threshold: f64,
    /// Deceleration (m/s²) of the reference speed towards the end of the path, so the robot
    /// stops on the end point instead of braking past it.
    pub end_decel: f64,
    /// Where this robot stops, relative to the path's end (m, ≤ 0): a formation's followers
    /// stop in their slots (Δs) when the front agent stops on the end point.
    pub end_offset: f64,
    /// When commanded motion that does not happen counts as a stall (held robot).
    pub stall: StallSettings,
    pub tracker: TrackerSettings,
    /// The turning-bias estimator (offset-free tracking, `bias.rs`).
    pub bias: BiasSettings,
    /// The measured progress told to the neighbours (`progress.rs`).
    pub progress: ProgressSettings,
    /// Driving into the slot before the start (`forming.rs`).
    pub forming: FormingSettings,
    /// Give the MPC a ṡ_ref per horizon step from the consensus law evaluated along the
    /// previous plan's timing ([`StepInput::profile`]; docs/concepts/formation.md); false holds
    /// ṡ_ref constant over the horizon (the thesis).
    pub predict_neighbours: bool,
}

impl ControllerSettings {
    pub fn new(mpc: MpcParams) -> Self {
        ControllerSettings {
            mpc,
            ey_ref: 0.0,
            actuation_delay: 0.03,
            pose_timeout: 0.3,
            max_fallback_steps: 3,
            v_cap: 0.5,
            w_cap: 2.0,
            align_threshold: 1.2,
            end_decel: 0.3,
            end_offset: 0.0,
            stall: StallSettings::default(),
            tracker: TrackerSettings::default(),
            bias: BiasSettings::default(),
            progress: ProgressSettings::default(),
            forming: FormingSettings::default(),
            predict_neighbours: false,
        }
    }
}

/// A pose observation with its times on the executive clock (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseObs {
    pub pose: Pose2,
    /// When the pose was true (receive time minus the mocap's own latency).
    pub measured_at: f64,
    /// When its datagram arrived.
    pub received_at: f64,
}

/// What the step is given each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput {
    /// Now, on the executive clock (s).
    pub now: f64,
    /// Newest pose, if any has arrived.
    pub pose: Option<PoseObs>,
    /// The base can drive (Safe/Full, no wheel drop, port connected).
    pub base_ready: bool,
    /// Reference path speed ṡ_ref (m/s); the formation layer sets it from consensus.
    pub sdot_ref: f64,
    /// The same consensus law ahead of `now` (curvature cap included), for a per-step reference
    /// when `predict_neighbours` is set; `None` holds `sdot_ref` over the horizon.
    pub profile: Option<ReferenceBasis>,
    /// Shutdown requested: stop for good.
    pub shutdown: bool,
    /// Not started yet (no path, or the formation's synchronised start has not come), or held
    /// by the operator: no tracking.
    pub hold: bool,
    /// With `hold`: drive into the path's start slot (forming, [`super::forming`]) instead of
    /// standing still. The agent's phase decides it ([`crate::agent::Phases::motion`]): only a
    /// new path that has not started forms; a hold after the start stands still.
    pub form: bool,
    /// Started in a formation, but no neighbour is heard (and the formation says stop): stop
    /// until one is heard again.
    pub isolated: bool,
}

/// Why the command is what it is. Every non-`Tracking` reason commands a defined motion
/// (a stop, a shifted plan, or a turn in place) and is logged by the executive on change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The MPC's optimised plan.
    Tracking,
    /// The MPC failed; applying its previous plan, shifted.
    Fallback,
    /// No pose yet: stop.
    WaitingForPose,
    /// The newest pose is older than the timeout: stop.
    StalePose,
    /// The base reports Passive, a wheel drop or a lost port: stop, paused.
    BasePaused,
    /// Too many fallbacks in a row or no plan to fall back to: stop.
    SolverStop,
    /// Facing away from the path: turn in place first.
    Aligning,
    /// Reached the end of the path: stop in place, latched.
    EndOfPath,
    /// Shutdown: stop, latched.
    Shutdown,
    /// Waiting for the path or the synchronised start: stop.
    WaitingForStart,
    /// Commanded to move, yet the robot has not moved for a while (held, blocked): stop,
    /// retried after a rest.
    Stalled,
    /// No neighbour heard for the formation's timeout: stop until one is.
    Isolated,
    /// Before the start, driving slowly into the slot.
    Forming,
}

impl Reason {
    pub const ALL: [Reason; 13] = [
        Reason::Tracking,
        Reason::Fallback,
        Reason::WaitingForPose,
        Reason::StalePose,
        Reason::BasePaused,
        Reason::SolverStop,
        Reason::Aligning,
        Reason::EndOfPath,
        Reason::Shutdown,
        Reason::WaitingForStart,
        Reason::Stalled,
        Reason::Isolated,
        Reason::Forming,
    ];

    /// The reason named `s` ([`Reason::as_str`]).
    pub fn parse(s: &str) -> Option<Reason> {
        Reason::ALL.into_iter().find(|r| r.as_str() == s)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Tracking => "tracking",
            Reason::Fallback => "fallback",
            Reason::WaitingForPose => "waiting_for_pose",
            Reason::StalePose => "stale_pose",
            Reason::BasePaused => "base_paused",
            Reason::SolverStop => "solver_stop",
            Reason::Aligning => "aligning",
            Reason::EndOfPath => "end_of_path",
            Reason::Shutdown => "shutdown",
            Reason::WaitingForStart => "waiting_for_start",
            Reason::Stalled => "stalled",
            Reason::Isolated => "isolated",
            Reason::Forming => "forming",
        }
    }
}

/// What the step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    pub v: f64,
    pub w: f64,
    pub reason: Reason,
    /// Spatial coordinates of the compensated pose, if a pose was used.
    pub spatial: Option<Spatial>,
    /// The compensated pose the step controlled from.
    pub pose: Option<Pose2>,
    pub mpc_status: Option<MpcStatus>,
    pub iterations: usize,
    /// Thesis cost of the plan (NaN when no plan).
    pub cost: f64,
    /// Age of the pose at this step (s), NaN without one.
    pub pose_age: f64,
    /// Stalled and not yet seen moving again (also while a retry drives): the robot's real
    /// progress is nil, whatever is commanded, so that is what the neighbours are told.
    pub stalled: bool,
    /// Measured progress (s at `now` m, ṡ m/s) from the mocap poses alone, whenever a fresh
    /// pose exists: what the neighbours are told.
    pub progress: Option<(f64, f64)>,
    /// The turning-bias estimate β̂ (rad/m) the command was corrected by.
    pub beta: f64,
    /// Ready to start as far as the slot goes: within the forming tolerance of it (or forming
    /// timed out, or no forming); true after the start.
    pub formed: bool,
    /// Formed only because forming timed out: the start goes ahead flagged.
    pub forming_timed_out: bool,
    /// The ṡ_ref the MPC tracked on its first step (m/s), NaN when it did not run.
    pub sdot_ref_used: f64,
}

/// One agent's controller: tracker, MPC and the command history, built once.
pub struct Controller {
    settings: ControllerSettings,
    path: Path,
    tracker: Tracker,
    mpc: Mpc,
    kappa: Vec<f64>,
    /// ṡ_ref per horizon step, when `predict_neighbours` (length Np).
    profile: Vec<f64>,
    history: CommandHistory,
    /// The motion the last command is expected to make (the planned one): the MPC's
    /// previous input.
    last: (f64, f64),
    /// The last command sent (bias-corrected).
    sent: (f64, f64),
    fallbacks: u32,
    latched: Option<Reason>,
    stall: StallWatch,
    bias: BiasEstimator,
    meter: ProgressMeter,
    /// The last command was the MPC's or a fallback plan: the motion since is the wheels'.
    tracking: bool,
    forming: Forming,
    /// The last step's forming verdict (true until a hold step says otherwise).
    formed: (bool, bool),
}

impl Controller {
    pub fn new(settings: ControllerSettings, path: Path) -> Result<Self, MpcError> {
        let mpc = Mpc::new(settings.mpc.clone())?;
        let kappa = vec![0.0; settings.mpc.np];
        let profile = vec![0.0; settings.mpc.np];
        Ok(Controller {
            profile,
            meter: ProgressMeter::new(settings.tracker),
            bias: BiasEstimator::default(),
            tracking: false,
            forming: Forming::default(),
            formed: (settings.forming.slot_s.is_none(), false),
            tracker: Tracker::new(settings.tracker),
            settings,
            path,
            mpc,
            kappa,
            history: CommandHistory::default(),
            last: (0.0, 0.0),
            sent: (0.0, 0.0),
            fallbacks: 0,
            latched: None,
            stall: StallWatch::default(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Replace the path (a new plan from the planner): forgets the fix, the plan, the
    /// command history and any end-of-path latch. Shutdown stays latched.
    pub fn set_path(&mut self, path: Path) {
        self.path = path;
        self.tracker.reset();
        self.meter.reset();
        self.forming.reset();
        self.formed = (self.settings.forming.slot_s.is_none(), false);
        self.mpc.reset();
        self.history.clear();
        self.fallbacks = 0;
        if self.latched != Some(Reason::Shutdown) {
            self.latched = None;
        }
    }

    /// The MPC, to read what it last solved (recording instances).
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    pub fn settings(&self) -> &ControllerSettings {
        &self.settings
    }

    /// The last command decided (v, w).
    pub fn last_command(&self) -> (f64, f64) {
        self.sent
    }

    /// The last step's (formed, formed only by the timeout): see [`StepOutput::formed`].
    pub fn formed(&self) -> (bool, bool) {
        self.formed
    }

    /// Progress along the path from the last fix (m), if any.
    pub fn progress(&self) -> Option<f64> {
        self.tracker.last_s()
    }

    fn stop(&mut self, now: f64, reason: Reason, base: StepOutput) -> StepOutput {
        self.mpc.reset();
        self.fallbacks = 0;
        self.emit(
            now,
            0.0,
            0.0,
            StepOutput {
                reason,
                v: 0.0,
                w: 0.0,
                ..base
            },
        )
    }

    /// Send (v, w) as planned, the yaw rate corrected for the turning bias; the history and
    /// `last` keep the motion the robot is expected to make (the planned one), which is what
    /// the latency prediction and the MPC's input-change terms need.
    fn emit(&mut self, now: f64, v: f64, w: f64, out: StepOutput) -> StepOutput {
        let v = v.clamp(-self.settings.v_cap, self.settings.v_cap);
        let beta = self.bias.beta();
        let w_sent = self
            .bias
            .correct(v, w)
            .clamp(-self.settings.w_cap, self.settings.w_cap);
        let w_moved = w_sent + beta * v;
        self.history.push(now, v, w_moved);
        self.last = (v, w_moved);
        self.sent = (v, w_sent);
        self.tracking = matches!(out.reason, Reason::Tracking | Reason::Fallback);
        StepOutput {
            v,
            w: w_sent,
            beta,
            ..out
        }
    }

    /// Held: keep the fix current (the agent reports where it stands) and, told to form
    /// (`form`), drive into the slot; otherwise stand still.
    fn held(&mut self, now: f64, obs: &PoseObs, form: bool, mut out: StepOutput) -> StepOutput {
        let delay = self.settings.actuation_delay;
        self.stall.reset();
        // Keep the fix current so the agent can report where it stands before the start.
        let pose = obs.pose;
        out.pose = Some(pose);
        out.spatial = self.tracker.update(&self.path, pose);
        // No slot without the path: an agent waiting for the planner's path stands still.
        if let Some(slot_s) = self.settings.forming.slot_s
            && self.path.length() > 0.0
            && form
        {
            let (x, y) = crate::spatial::point_at(&self.path, slot_s, self.settings.ey_ref);
            let slot = Pose2::new(x, y, self.path.pose(slot_s).theta);
            let predicted = self
                .history
                .predict(obs.pose, obs.measured_at, now + delay, delay);
            let f = self
                .forming
                .step(&self.settings.forming, now, slot, obs.pose, predicted);
            self.formed = (f.formed, f.timed_out);
            out.formed = f.formed;
            out.forming_timed_out = f.timed_out;
            if let Some((v, w)) = f.command {
                self.mpc.reset();
                let out = StepOutput {
                    reason: Reason::Forming,
                    ..out
                };
                return self.emit(now, v, w, out);
            }
        }
        self.stop(now, Reason::WaitingForStart, out)
    }

    /// On the path: the MPC's plan, its shifted fallback, or a stop.
    fn track(
        &mut self,
        now: f64,
        input: &StepInput,
        sp: Spatial,
        to_go: f64,
        mut out: StepOutput,
    ) -> StepOutput {
        self.path
            .curvature_profile(sp.s, self.settings.mpc.ds, &mut self.kappa);
        let (v_prev, w_prev) = self.last;
        let decel = self.settings.end_decel;
        let sdot_ref = input.sdot_ref.min((2.0 * decel * to_go).sqrt());
        let steps = match input.profile {
            Some(basis) if self.settings.predict_neighbours => {
                self.fill_profile(&basis, to_go);
                self.profile.len()
            }
            _ => 0,
        };
        let sol = self.mpc.solve(&MpcInput {
            kappa: &self.kappa,
            ey: sp.ey,
            epsi: sp.epsi,
            v_prev,
            w_prev,
            sdot_ref,
            sdot_ref_profile: &self.profile[..steps],
            ey_ref: self.settings.ey_ref,
        });
        let (v, w, plan, status, iters, cost) =
            (sol.v, sol.w, sol.plan, sol.status, sol.iterations, sol.cost);
        out.sdot_ref_used = if steps > 0 { self.profile[0] } else { sdot_ref };
        out.mpc_status = Some(status);
        out.iterations = iters;
        out.cost = cost;
        match plan {
            Plan::Optimized => {
                self.fallbacks = 0;
                self.emit(now, v, w, out)
            }
            Plan::Shifted if self.fallbacks < self.settings.max_fallback_steps => {
                self.fallbacks += 1;
                self.emit(
                    now,
                    v,
                    w,
                    StepOutput {
                        reason: Reason::Fallback,
                        ..out
                    },
                )
            }
            _ => self.stop(now, Reason::SolverStop, out),
        }
    }

    /// ṡ_ref per horizon step from the consensus law ahead (`basis`), along the progress the
    /// law itself predicts: the agent driving at its reference, its neighbours at theirs. Step i
    /// covers [i·Δs, (i+1)·Δs] of path; its reference is the law at its middle, at the time
    /// the agent gets there at the law's own speed (a midpoint step in space). The timing does
    /// not come from the previous plan: a reference that depended on the plan it produces
    /// would feed back on itself period after period. The end-of-path deceleration applies per
    /// step, from the step's start. Allocation-free.
    fn fill_profile(&mut self, basis: &ReferenceBasis, to_go: f64) {
        let p = &self.settings.mpc;
        let ds = p.ds;
        // A step at a crawl would push the law's horizon out by minutes; the ṡ guard's floor
        // bounds it as it bounds the MPC's own prediction.
        let floor = p.sdot_min.max(1e-3);
        let decel = self.settings.end_decel;
        let mut t = 0.0;
        for (i, o) in self.profile.iter_mut().enumerate() {
            let d = i as f64 * ds;
            let start = basis.at(t, d);
            let mid = basis.at(t + 0.5 * ds / start.max(floor), d + 0.5 * ds);
            t += ds / mid.max(floor);
            let left = (to_go - d).max(0.0);
            *o = mid.min((2.0 * decel * left).sqrt());
        }
    }

    /// Decide this period's command.
    pub fn step(&mut self, input: &StepInput) -> StepOutput {
        let now = input.now;
        let mut out = StepOutput {
            v: 0.0,
            w: 0.0,
            reason: Reason::Tracking,
            spatial: None,
            pose: None,
            mpc_status: None,
            iterations: 0,
            cost: f64::NAN,
            pose_age: f64::NAN,
            stalled: false,
            progress: None,
            beta: self.bias.beta(),
            formed: true,
            forming_timed_out: false,
            sdot_ref_used: f64::NAN,
        };
        if input.shutdown {
            self.latched = Some(Reason::Shutdown);
        }
        if let Some(r) = self.latched {
            return self.stop(now, r, out);
        }
        let Some(obs) = input
            .pose
            .filter(|o| o.pose.is_finite() && o.measured_at.is_finite())
        else {
            return self.stop(now, Reason::WaitingForPose, out);
        };
        out.pose_age = now - obs.received_at;
        // NaN ages (no valid receive time) count as stale.
        if out.pose_age.is_nan() || out.pose_age > self.settings.pose_timeout {
            return self.stop(now, Reason::StalePose, out);
        }
        let delay = self.settings.actuation_delay;
        out.progress = self.meter.update(
            &self.settings.progress,
            &self.path,
            obs.pose,
            obs.measured_at,
            now,
        );
        self.bias.update(
            &self.settings.bias,
            &self.history,
            delay,
            obs.pose,
            obs.measured_at,
            self.tracking,
        );
        if !input.base_ready {
            self.history.clear();
            self.stall.reset();
            return self.stop(now, Reason::BasePaused, out);
        }
        if input.hold {
            return self.held(now, &obs, input.form, out);
        }
        self.formed = (true, false);
        if input.isolated {
            self.stall.reset();
            let pose = obs.pose;
            out.pose = Some(pose);
            out.spatial = self.tracker.update(&self.path, pose);
            return self.stop(now, Reason::Isolated, out);
        }
        // Where the robot will be when this command starts to act.
        let pose = self
            .history
            .predict(obs.pose, obs.measured_at, now + delay, delay);
        out.pose = Some(pose);
        let Some(sp) = self.tracker.update(&self.path, pose) else {
            return self.stop(now, Reason::WaitingForPose, out);
        };
        out.spatial = Some(sp);
        // Judged on the measured pose: the predicted one moves with the commands.
        let rest = self
            .stall
            .update(&self.settings.stall, now, obs.pose, self.last.0);
        out.stalled = self.stall.stalled();
        if rest {
            return self.stop(now, Reason::Stalled, out);
        }
        let to_go = (self.path.length() + self.settings.end_offset).max(0.0) - sp.s;
        if to_go <= 0.01 {
            self.latched = Some(Reason::EndOfPath);
            return self.stop(now, Reason::EndOfPath, out);
        }
        if sp.epsi.abs() > self.settings.align_threshold {
            self.mpc.reset();
            let w = -sp.epsi.signum() * self.settings.mpc.w_max.min(-self.settings.mpc.w_min);
            return self.emit(
                now,
                0.0,
                w,
                StepOutput {
                    reason: Reason::Aligning,
                    ..out
                },
            );
        }
        self.track(now, input, sp, to_go, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::predict::arc;

    fn straight(len: f64) -> Path {
        Path::from_pieces(Pose2::default(), &[(len, 0.0)]).unwrap()
    }

    fn ctl(path: Path) -> Controller {
        Controller::new(ControllerSettings::new(MpcParams::default()), path).unwrap()
    }

    fn input(now: f64, pose: Pose2) -> StepInput {
        StepInput {
            now,
            pose: Some(PoseObs {
                pose,
                measured_at: now,
                received_at: now,
            }),
            base_ready: true,
            sdot_ref: 0.2,
            profile: None,
            shutdown: false,
            hold: false,
            form: false,
            isolated: false,
        }
    }

    #[test]
    fn on_the_path_it_drives_at_the_reference_speed() {
        // From rest the W_du term ramps v up over a few periods (Δv is penalised against the
        // last command), then it holds ṡ_ref = 0.2 m/s.
        let mut c = ctl(straight(5.0));
        let mut o = c.step(&input(0.0, Pose2::new(1.0, 0.0, 0.0)));
        assert_eq!(o.reason, Reason::Tracking);
        assert!(o.v > 0.05 && o.v < 0.2, "{o:?}");
        for k in 1..30 {
            o = c.step(&input(
                0.1 * k as f64,
                Pose2::new(1.0 + 0.02 * k as f64, 0.0, 0.0),
            ));
        }
        assert!((o.v - 0.2).abs() < 0.005 && o.w.abs() < 1e-6, "{o:?}");
    }

    #[test]
    fn no_pose_stale_pose_and_paused_base_all_stop() {
        let mut c = ctl(straight(5.0));
        let mut i = input(1.0, Pose2::new(1.0, 0.0, 0.0));
        i.pose = None;
        assert_eq!(c.step(&i).reason, Reason::WaitingForPose);
        let mut i = input(1.0, Pose2::new(1.0, 0.0, 0.0));
        i.pose.as_mut().unwrap().received_at = 0.5; // 0.5 s old > 0.3 s timeout
        let o = c.step(&i);
        assert_eq!((o.reason, o.v, o.w), (Reason::StalePose, 0.0, 0.0));
        let mut i = input(1.0, Pose2::new(1.0, 0.0, 0.0));
        i.base_ready = false;
        let o = c.step(&i);
        assert_eq!((o.reason, o.v, o.w), (Reason::BasePaused, 0.0, 0.0));
        // Cleared: tracking again.
        assert_eq!(
            c.step(&input(1.1, Pose2::new(1.0, 0.0, 0.0))).reason,
            Reason::Tracking
        );
    }

    #[test]
    fn end_of_path_and_shutdown_latch_a_stop() {
        let mut c = ctl(straight(2.0));
        let o = c.step(&input(0.0, Pose2::new(2.05, 0.0, 0.0)));
        assert_eq!((o.reason, o.v, o.w), (Reason::EndOfPath, 0.0, 0.0));
        // Even back on the path, it stays stopped.
        assert_eq!(
            c.step(&input(0.1, Pose2::new(1.0, 0.0, 0.0))).reason,
            Reason::EndOfPath
        );
        let mut c = ctl(straight(2.0));
        let mut i = input(0.0, Pose2::new(1.0, 0.0, 0.0));
        i.shutdown = true;
        assert_eq!(c.step(&i).reason, Reason::Shutdown);
        assert_eq!(
            c.step(&input(0.1, Pose2::new(1.0, 0.0, 0.0))).reason,
            Reason::Shutdown
        );
    }

    #[test]
    fn facing_backwards_turns_in_place_first() {
        let mut c = ctl(straight(5.0));
        let o = c.step(&input(0.0, Pose2::new(1.0, 0.0, 3.0)));
        assert_eq!(o.reason, Reason::Aligning);
        assert_eq!(o.v, 0.0);
        assert!(o.w < 0.0, "e_ψ = 3 rad → turn clockwise: {o:?}");
    }

    #[test]
    fn latency_compensation_uses_the_commands_sent() {
        // After driving at 0.2 m/s, a 0.1 s old pose is carried forward ≈ 2 cm (+ delay).
        let mut c = ctl(straight(5.0));
        c.step(&input(0.0, Pose2::new(1.0, 0.0, 0.0)));
        let (v0, w0) = c.last_command();
        let mut i = input(0.2, Pose2::new(1.0, 0.0, 0.0));
        i.pose.as_mut().unwrap().measured_at = 0.1;
        let o = c.step(&i);
        let p = o.pose.unwrap();
        // Command issued at 0 acts from 0.03: from 0.1 to 0.23 → 0.13 s at v0.
        let want = arc(Pose2::new(1.0, 0.0, 0.0), v0, w0, 0.13);
        assert!((p.x - want.x).abs() < 1e-9, "{p:?} vs {want:?}");
        assert!(p.x > 1.01);
    }

    #[test]
    fn a_held_robot_reports_its_measured_progress_not_its_command() {
        // Driving at 0.2 m/s, then held still while still commanded (before the stall
        // detector's 0.5 s): the measured ṡ falls to ~0 within 0.3 s, while the commanded
        // path speed stays at ~0.2 m/s; s stays where the robot is.
        let mut c = ctl(straight(5.0));
        let mut x = 1.0;
        let mut o = c.step(&input(0.0, Pose2::new(x, 0.0, 0.0)));
        for k in 1..30 {
            x += 0.02;
            o = c.step(&input(0.1 * k as f64, Pose2::new(x, 0.0, 0.0)));
        }
        let (s, sdot) = o.progress.unwrap();
        assert!((sdot - 0.2).abs() < 0.01 && (s - x).abs() < 0.005, "{o:?}");
        for k in 30..34 {
            o = c.step(&input(0.1 * k as f64, Pose2::new(x, 0.0, 0.0)));
        }
        assert_eq!(o.reason, Reason::Tracking, "not yet stalled: {o:?}");
        assert!(o.v > 0.15, "still commanded: {o:?}");
        let (s, sdot) = o.progress.unwrap();
        assert!(sdot.abs() < 0.02 && (s - x).abs() < 0.002, "{o:?}");
    }

    #[test]
    fn the_reference_profile_is_used_only_when_asked_and_flat_in_formation() {
        use crate::formation::ReferenceBasis;
        let on_path = |now| input(now, Pose2::new(1.0, 0.0, 0.0));
        let with = |basis: ReferenceBasis, now: f64| StepInput {
            sdot_ref: basis.at(0.0, 0.0),
            profile: Some(basis),
            ..on_path(now)
        };
        let mut settings = ControllerSettings::new(MpcParams::default());
        let mut off = Controller::new(settings.clone(), straight(10.0)).unwrap();
        let mut plain = Controller::new(settings.clone(), straight(10.0)).unwrap();
        settings.predict_neighbours = true;
        let mut on = Controller::new(settings, straight(10.0)).unwrap();
        // 0.2 m behind the slot (g = 0.3: raw 0.26), neighbours at 0.2 m/s: the law falls
        // along the horizon as the plan closes the gap.
        let behind = ReferenceBasis {
            raw: 0.26,
            rate: 0.3 * 0.2,
            gain: 0.3,
            max: 0.5,
        };
        for k in 0..5 {
            let now = k as f64 * 0.1;
            let a = off.step(&with(behind, now));
            let b = plain.step(&StepInput {
                sdot_ref: 0.26,
                ..on_path(now)
            });
            let c = on.step(&with(behind, now));
            // Off: the profile is ignored, bit for bit.
            assert_eq!(
                (a.v.to_bits(), a.w.to_bits()),
                (b.v.to_bits(), b.w.to_bits())
            );
            assert_eq!(a.sdot_ref_used, 0.26);
            // On: the first step's reference is the law half a step ahead, below 0.26.
            assert!(c.sdot_ref_used < 0.26 - 1e-4, "{c:?}");
            if k > 0 {
                assert!(c.v < a.v - 1e-4, "k {k}: on {} off {}", c.v, a.v);
            }
        }
        // In formation (everyone at 0.2 m/s, no gap) the profile is flat: the same commands
        // up to rounding.
        let level = ReferenceBasis { raw: 0.2, ..behind };
        let mut settings = ControllerSettings::new(MpcParams::default());
        let mut off = Controller::new(settings.clone(), straight(10.0)).unwrap();
        settings.predict_neighbours = true;
        let mut on = Controller::new(settings, straight(10.0)).unwrap();
        let a = off.step(&with(level, 0.0));
        let c = on.step(&with(level, 0.0));
        assert!(
            (a.v - c.v).abs() < 1e-9 && (a.w - c.w).abs() < 1e-9,
            "{a:?} {c:?}"
        );
    }

    #[test]
    fn a_closed_loop_run_converges_to_the_lane() {
        // Unicycle plant at 20 Hz, controller at 10 Hz, start 10 cm right of a straight path.
        let mut s = ControllerSettings::new(MpcParams::default());
        s.ey_ref = 0.0;
        s.actuation_delay = 0.0;
        let mut c = Controller::new(s, straight(6.0)).unwrap();
        let mut p = Pose2::new(0.0, -0.1, 0.0);
        let mut t = 0.0;
        let mut last = (0.0, 0.0);
        for k in 0..800 {
            if k % 2 == 0 {
                let o = c.step(&input(t, p));
                last = (o.v, o.w);
                if o.reason == Reason::EndOfPath {
                    break;
                }
            }
            p = arc(p, last.0, last.1, 0.05);
            t += 0.05;
        }
        assert!(p.x > 5.9, "reached the end: {p:?}");
        assert!(p.y.abs() < 0.01, "converged onto the path: {p:?}");
    }

    #[test]
    fn forming_waits_for_the_path() {
        // Placed 5 cm beside and 10° off its slot at s = 1, waiting for the planner's path:
        // it stands still; with the path it drives in.
        let mut s = ControllerSettings::new(MpcParams::default());
        s.forming.slot_s = Some(1.0);
        s.ey_ref = 0.0;
        let mut c = Controller::new(s, Path::empty()).unwrap();
        let held = |t| StepInput {
            hold: true,
            form: true,
            ..input(t, Pose2::new(1.0, 0.05, 0.17))
        };
        for k in 0..10 {
            let o = c.step(&held(k as f64 * 0.1));
            assert_eq!(
                (o.reason, o.v, o.w),
                (Reason::WaitingForStart, 0.0, 0.0),
                "{o:?}"
            );
        }
        c.set_path(straight(5.0));
        let o = c.step(&held(1.0));
        assert_eq!(o.reason, Reason::Forming, "{o:?}");
        assert!(o.v != 0.0 || o.w != 0.0, "{o:?}");
    }

    #[test]
    fn a_hold_forms_only_when_told_and_a_new_path_forms_from_the_start() {
        // Formed, started, driven 10 cm past the slot, then held without forming (the
        // operator's stop-all after the start): it stops where it is instead of backing into
        // the start slot. Told to form (a new plan's phase), it drives into the slot.
        let mut s = ControllerSettings::new(MpcParams::default());
        s.forming.slot_s = Some(1.0);
        s.ey_ref = 0.0;
        let mut c = Controller::new(s, straight(2.0)).unwrap();
        let hold = |t, x, form| StepInput {
            hold: true,
            form,
            ..input(t, Pose2::new(x, 0.0, 0.0))
        };
        assert_eq!(
            c.step(&hold(0.0, 1.0, true)).reason,
            Reason::WaitingForStart
        );
        assert_eq!(
            c.step(&input(0.1, Pose2::new(1.0, 0.0, 0.0))).reason,
            Reason::Tracking
        );
        let o = c.step(&hold(0.2, 1.1, false));
        assert_eq!(
            (o.reason, o.v, o.w),
            (Reason::WaitingForStart, 0.0, 0.0),
            "{o:?}"
        );
        // A new plan, after the end of the path too: forming again.
        let o = c.step(&input(0.3, Pose2::new(2.05, 0.0, 0.0)));
        assert_eq!(o.reason, Reason::EndOfPath);
        c.set_path(straight(5.0));
        assert_eq!(c.step(&hold(0.4, 1.1, true)).reason, Reason::Forming);
    }
}
