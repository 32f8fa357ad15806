//! One simulated agent: what one `spfc run` process does each control period — drain its
//! consensus inbox into the neighbour table, decide start and ṡ_ref with the executive's own
//! [`peers::decide`], run the pure [`Controller::step`], and report its state with
//! [`peers::report`] — around a simulated robot. It records its truth trace and its time series.

use super::robot::{Observation, Robot};
use crate::control::{Controller, PoseObs, Reason, StepInput, StepOutput};
use crate::executive::peers::{self, Decision};
use crate::formation::{ConsensusSettings, NeighbourTable, SpeedCap};
use crate::metrics::{Sample, Trace};
use crate::mpc::MpcParams;
use crate::path::{Path, Pose2};
use crate::plots::{Point, Series};
use spfc_hal::peer::message;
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
    pub instance: crate::mpc::Instance,
}

pub struct Agent {
    /// Every MPC solve, when recording.
    pub mpc_log: Option<Vec<MpcRecord>>,
    /// (t, s, ṡ) of the last step, to carry its progress to the next one.
    own: Option<(f64, f64, f64)>,
    /// Last known (s, e_y), reported while the robot has no fix.
    last_position: Option<(f64, f64)>,
    pub id: u32,
    pub delta_s: f64,
    pub ey_ref: f64,
    pub controller: Controller,
    pub table: NeighbourTable,
    consensus: ConsensusSettings,
    cap: SpeedCap,
    pub started: bool,
    /// Indices (into the sim's agent list) of this agent's neighbours.
    pub neighbours: Vec<usize>,
    pub inbox: Vec<(message::Repr, f64)>,
    pub robot: Robot,
    pose: Option<Observation>,
    /// Observations on their way (arrive at `received_at`).
    pending: Vec<Observation>,
    path_hash: u64,
    seq: u64,
    pub trace: Trace,
    pub series: Series,
    /// Wall-clock durations of the control steps (µs): solve time.
    pub step_us: Vec<f64>,
    limits: MpcParams,
    pose_timeout: f64,
    pub last_reason: Option<Reason>,
    /// Started while not in its slot: forming timed out (issue 19: started, flagged).
    pub forming_timed_out: bool,
}

impl Agent {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: u32,
        delta_s: f64,
        ey_ref: f64,
        controller: Controller,
        table: NeighbourTable,
        consensus: ConsensusSettings,
        cap: SpeedCap,
        robot: Robot,
        path_hash: u64,
    ) -> Agent {
        let limits = controller.settings().mpc.clone();
        let pose_timeout = controller.settings().pose_timeout;
        Agent {
            mpc_log: None,
            own: None,
            last_position: None,
            id,
            delta_s,
            ey_ref,
            controller,
            table,
            consensus,
            cap,
            started: false,
            neighbours: Vec::new(),
            inbox: Vec::new(),
            robot,
            pose: None,
            pending: Vec::new(),
            path_hash,
            seq: 0,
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
            step_us: Vec::new(),
            limits,
            pose_timeout,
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

    /// One control period at `now` (s): returns the state message to send, if any.
    pub fn step(&mut self, now: f64, base_ready: bool, path: &Path) -> Option<message::Repr> {
        let t0 = Instant::now();
        for (m, at) in self.inbox.drain(..) {
            // The lockstep clock stands in for the wall clock (UNIX ns = virtual ns).
            let _ = self.table.accept(&m, at, (at * 1e9) as u64);
        }
        let pose = self.pose;
        let pose_ok = pose.is_some_and(|p| now - p.received_at <= self.pose_timeout);
        let own_ready = pose_ok && base_ready;
        let (decision, _, started_now) = peers::decide(
            &mut self.table,
            &self.consensus,
            &self.cap,
            self.delta_s,
            &mut self.started,
            own_ready,
            self.controller.formed().0,
            now,
            peers::own_progress(self.own, now, self.controller.progress()),
            path,
        );
        if started_now {
            self.forming_timed_out = self.controller.formed().1;
        }
        let input = StepInput {
            now,
            pose: pose.map(|p| PoseObs {
                pose: Pose2::new(p.x, p.y, p.theta),
                measured_at: p.measured_at,
                received_at: p.received_at,
            }),
            base_ready,
            sdot_ref: decision.sdot_ref,
            shutdown: false,
            hold: decision.hold,
            isolated: decision.isolated,
        };
        let out = self.controller.step(&input);
        if let Some(log) = &mut self.mpc_log
            && out.mpc_status.is_some()
        {
            let (inst, warm) = self.controller.mpc().last_input();
            log.push(MpcRecord {
                agent: self.id,
                t: now,
                warm,
                iterations: out.iterations,
                instance: inst.clone(),
            });
        }
        self.own = peers::own_state(&out, now);
        let report = peers::report(&out, own_ready, &mut self.last_position);
        self.step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        self.robot.drive(out.v, out.w);
        self.account(now, &out, &decision);
        let r = report?;
        self.seq += 1;
        Some(message::Repr {
            agent: self.id,
            epoch: 1,
            sequence: self.seq,
            sent_ns: (now * 1e9) as u64,
            path_hash: self.path_hash,
            s: r.s,
            sdot: r.sdot,
            ey: r.ey,
            status: r.status.with_formed_depth(decision.formed_depth),
        })
    }

    fn account(&mut self, now: f64, out: &StepOutput, d: &Decision) {
        self.last_reason = Some(out.reason);
        if matches!(out.reason, Reason::Tracking | Reason::Fallback) {
            self.trace.steps += 1;
            if self.at_bound(out.v, out.w) {
                self.trace.saturated_steps += 1;
            }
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
