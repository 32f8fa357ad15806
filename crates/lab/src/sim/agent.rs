//! One simulated agent: the core [`spfc_core::agent::Agent`] a `spfc run` process runs, called
//! with [`Agent::tick`](spfc_core::agent::Agent::tick) at its control period around a
//! simulated robot, with the lockstep clock for its own. It records its truth trace and its
//! time series.

use super::robot::{Observation, Robot};
use crate::metrics::{ChatterSum, Sample, Trace};
use crate::plots::{Point, Series};
use spfc_core::agent::{self as core_agent, Decision, Inbound, Inputs};
use spfc_core::control::{PoseObs, Reason, StepOutput};
use spfc_core::mpc::MpcParams;
use spfc_core::path::Pose2;
use spfc_wire::message;
use std::time::Instant;

/// Tolerance for "an input at its bound".
const AT_BOUND: f64 = 1e-4;

/// One MPC solve as the agent met it (recorded by [`super::run_recording`]).
#[derive(Debug, Clone)]
pub struct MpcRecord {
    pub agent: u32,
    /// Sim clock (s).
    pub t: f64,
    /// The solve started from the previous plan (false: the MPC had just been reset).
    pub warm: bool,
    pub iterations: usize,
    pub instance: spfc_core::mpc::Instance,
}

pub struct Agent {
    /// Every MPC solve, when recording.
    pub mpc_log: Option<Vec<MpcRecord>>,
    pub id: u32,
    pub delta_s: f64,
    pub ey_ref: f64,
    /// What a robot runs.
    pub core: core_agent::Agent,
    pub started: bool,
    /// Indices (into the sim's agent list) of this agent's neighbours.
    pub neighbours: Vec<usize>,
    pub inbox: Vec<(message::Repr, f64)>,
    pub robot: Robot,
    /// This agent's clock, deadlines, mocap link and command delay ([`super::realism`]).
    pub lab: super::realism::AgentLab,
    pose: Option<Observation>,
    /// Observations on their way (arrive at `received_at`).
    pending: Vec<Observation>,
    pub trace: Trace,
    pub series: Series,
    /// The commands' chatter after the start.
    pub chatter: ChatterSum,
    /// Wall-clock durations of the control steps (µs): solve time.
    pub step_us: Vec<f64>,
    limits: MpcParams,
    pub last_reason: Option<Reason>,
    /// Started while not in its slot: forming timed out (started, flagged).
    pub forming_timed_out: bool,
}

impl Agent {
    pub fn new(id: u32, delta_s: f64, ey_ref: f64, core: core_agent::Agent, robot: Robot) -> Agent {
        let limits = core.controller().settings().mpc.clone();
        Agent {
            mpc_log: None,
            id,
            delta_s,
            ey_ref,
            core,
            started: false,
            neighbours: Vec::new(),
            inbox: Vec::new(),
            robot,
            lab: Default::default(),
            pose: None,
            pending: Vec::new(),
            trace: Trace {
                id,
                ds: delta_s,
                ey_ref,
                samples: Vec::new(),
                steps: 0,
                saturated_steps: 0,
            },
            series: Series {
                id,
                points: Vec::new(),
            },
            chatter: ChatterSum::default(),
            step_us: Vec::new(),
            limits,
            last_reason: None,
            forming_timed_out: false,
        }
    }

    /// A mocap frame was exposed now; it reaches this agent after the mocap latency.
    pub fn frame(&mut self, obs: Observation) {
        self.pending.push(obs);
    }

    /// Frames that have arrived by `now` become the newest pose (the executive's latest-value
    /// pose slot).
    pub fn receive_frames(&mut self, now: f64) {
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].received_at <= now + 1e-9 {
                let o = self.pending.remove(i);
                if self.pose.is_none_or(|p| o.measured_at >= p.measured_at) {
                    self.pose = Some(o);
                }
            } else {
                i += 1;
            }
        }
    }

    pub fn record_truth(&mut self, t: f64) {
        let (x, y, theta) = self.robot.pose;
        self.trace.samples.push(Sample {
            t,
            x,
            y,
            theta,
            v: self.robot.v,
        });
    }

    /// One control period at `now` (s, this agent's clock): returns the state message to
    /// send, if any.
    pub fn step(&mut self, now: f64, base_ready: bool) -> Option<message::Repr> {
        let t0 = Instant::now();
        let inputs = Inputs {
            now,
            pose: self.pose.map(|p| self.lab.believed(p)).map(|p| PoseObs {
                pose: Pose2::new(p.x, p.y, p.theta),
                measured_at: p.measured_at,
                received_at: p.received_at,
            }),
            base_ready,
            shutdown: false,
        };
        // The lockstep clock stands in for the wall clock (UNIX ns = virtual ns).
        let mut inbox = self.inbox.drain(..).map(|(msg, at)| Inbound {
            msg,
            received_at: at,
            received_unix_ns: (at * 1e9) as u64,
        });
        let t = self.core.tick(&inputs, &mut inbox);
        drop(inbox);
        let was_started = self.started;
        self.started = self.core.team().is_some_and(|t| t.started());
        // The start's event says whether forming timed out (the controller's own flag is
        // cleared by the step that starts).
        if self.started && !was_started {
            self.forming_timed_out = t.events.forming_timed_out;
        }
        if let Some(log) = &mut self.mpc_log
            && t.out.mpc_status.is_some()
        {
            let (inst, warm) = self.core.controller().mpc().last_input();
            log.push(MpcRecord {
                agent: self.id,
                t: now,
                warm,
                iterations: t.out.iterations,
                instance: inst.clone(),
            });
        }
        let solve_s = t0.elapsed().as_secs_f64();
        self.step_us.push(solve_s * 1e6);
        self.lab.command(t.out.v, t.out.w, solve_s);
        if let Some(d) = &t.decision {
            self.account(now, &t.out, d);
        }
        let r = t.report?;
        self.core.state_message(&r, 1, (now * 1e9) as u64)
    }

    fn account(&mut self, now: f64, out: &StepOutput, d: &Decision) {
        self.last_reason = Some(out.reason);
        if matches!(out.reason, Reason::Tracking | Reason::Fallback) {
            self.trace.steps += 1;
            if self.at_bound(out.v, out.w) {
                self.trace.saturated_steps += 1;
            }
        }
        if self.started {
            let mpc = matches!(out.reason, Reason::Tracking | Reason::Fallback);
            self.chatter.step(mpc.then_some((out.sdot_ref_used, out.v)));
        }
        if let Some(sp) = out.spatial
            && self.started
        {
            self.series.points.push(Point {
                t: now,
                ey: sp.ey - self.ey_ref,
                epsi: sp.epsi,
                v: out.v,
                w: out.w,
                formation_error: d.formation_error,
            });
        }
    }

    /// Any input at a bound the robot cannot exceed: v at v_max, w at w_min/w_max, a wheel at
    /// wheel_speed_max. The lower bound v_min is not counted: it is the floor the reference
    /// speed decelerates to at the end of the path and while waiting for a held neighbour, not
    /// a limit of what the robot can do.
    pub fn at_bound(&self, v: f64, w: f64) -> bool {
        let p = &self.limits;
        let wheel = (v.abs() + (w * p.wheel_base / 2.0).abs())
            >= p.wheel_speed_max.unwrap_or(f64::INFINITY) - AT_BOUND;
        v >= p.v_max - AT_BOUND || w >= p.w_max - AT_BOUND || w <= p.w_min + AT_BOUND || wheel
    }
}
