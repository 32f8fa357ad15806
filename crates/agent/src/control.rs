//! The `spfc-control` thread: on absolute deadlines, it reads the newest pose and robot
//! state, calls the core [`Agent::tick`] (the same call the lockstep simulator makes), sends
//! the command to the serial thread, the state to the neighbours, and the telemetry row and
//! latency samples to the non-real-time threads. It never blocks on I/O, never allocates in
//! steady state and never prints (events go through `say!`'s writer thread).

use crate::latency::{Sample, Stage};
use crate::link::Link;
use crate::phase::PhaseLock;
use crate::serial::Command;
use ringbuf::HeapProd;
use ringbuf::traits::Producer;
use spfc_config::SafetySection;
use spfc_core::agent::{Agent, Inputs, Tick};
use spfc_core::control::{PoseObs, Reason};
use spfc_core::formation::Counters;
use spfc_core::path::Pose2;
use spfc_core::telemetry::Row;
use spfc_hal::base::{BaseState, OiMode};
use spfc_hal::pose::PoseSample;
use spfc_hal::rt::Periodic;
use spfc_handoff::{Event, LatestTx};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The control loop's timing and safety settings (from the agent file and run options).
pub struct ControlSettings {
    pub period: Duration,
    /// Longest wait (after the deadline) for the frame the phase lock expects.
    pub pose_wait: Duration,
    pub phase_lock: bool,
    /// Mocap latency stamps are clamped to this (s): a bad stamp must not move the pose.
    pub max_latency: f64,
    pub safety: SafetySection,
    pub exit_at_end: bool,
    /// Stop at this instant (benchmarks).
    pub deadline: Option<Instant>,
}

/// The control loop's channels.
pub struct ControlIo {
    pub pose: triple_buffer::Output<Option<PoseSample>>,
    /// Bumped by the mocap thread after each pose it puts in the slot.
    pub fresh: Arc<Event>,
    pub state: triple_buffer::Output<BaseState>,
    /// Dropped when this thread ends (or unwinds): the serial thread then shuts down.
    pub commands: LatestTx<Command>,
    pub latency: HeapProd<Sample>,
    pub rows: HeapProd<Row>,
    pub drops: Arc<AtomicU64>,
    pub dropped_commands: Arc<AtomicU64>,
    /// The status report's board (formation with a station), filled after each step.
    pub status: Option<Arc<crate::status::Board>>,
}

/// What the control loop counted.
pub struct ControlOutcome {
    pub steps: u64,
    pub overruns: u64,
    /// Steps whose awaited frame had not arrived after `pose_wait`: a frame the mocap dropped
    /// or lost, or one the mocap thread took longer to hand over. Such a step uses the frame
    /// before (pose age ≈ a frame period + pose_wait), so these steps are the pose-age tail.
    pub frames_missed: u64,
    pub consensus: Option<Counters>,
}

/// May the robot drive: connected, in Safe/Full, and no sensor the agent file makes a stop
/// condition (bumper, cliff, wheel drop) triggered.
pub fn base_ready(s: &BaseState, safety: &SafetySection) -> bool {
    s.connected
        && matches!(s.mode, OiMode::Safe | OiMode::Full)
        && !(safety.stop_on_wheel_drop && s.wheel_drop)
        && !(safety.stop_on_bump && (s.bump_left || s.bump_right))
        && !(safety.stop_on_cliff && s.cliff)
}

/// The core agent's inputs of one period: the newest pose (with its receive time on the
/// executive clock, s) and robot state, now, and whether to shut down.
pub fn inputs(
    pose: Option<(PoseSample, f64)>,
    state: &BaseState,
    c: &ControlSettings,
    now: f64,
    shutdown: bool,
) -> Inputs {
    Inputs {
        now,
        pose: pose.map(|(p, received_at)| PoseObs {
            pose: Pose2::new(p.x, p.y, p.theta),
            // A bad frame stamp must not move the predicted pose by metres.
            measured_at: received_at - p.latency_s.clamp(0.0, c.max_latency),
            received_at,
        }),
        base_ready: base_ready(state, &c.safety),
        shutdown,
    }
}

/// One period of the agent: the operator's datagrams, then the tick on the neighbours'
/// messages. The executive/simulator equivalence test (`tests/agent_equivalence.rs`) calls
/// this and [`tell`] beside the simulator's agent.
pub fn period(agent: &mut Agent, link: Option<&mut Link>, x: &Inputs) -> Tick {
    match link {
        Some(l) => {
            l.operator(agent, x.now);
            agent.tick(x, &mut l.inbox())
        }
        None => agent.tick(x, &mut std::iter::empty()),
    }
}

/// After the command is on its way: log the formation's events and send this agent's state.
pub fn tell(agent: &mut Agent, link: Option<&mut Link>, t: &Tick) {
    if let Some(l) = link {
        l.log(t.input.now, &t.events);
        if let Some(r) = &t.report {
            l.send(agent, r);
        }
    }
}

/// Body of `spfc-control`, until shutdown (then its last command is a stop) or, with
/// `exit_at_end`, the end of the path. `epoch` is the executive clock's zero.
pub fn run(
    mut agent: Agent,
    mut link: Option<Link>,
    mut io: ControlIo,
    c: ControlSettings,
    stop: &AtomicBool,
    epoch: Instant,
) -> ControlOutcome {
    let mut timer = Periodic::new(
        c.period,
        Duration::from_micros(300),
        Instant::now() + c.period,
    );
    let mut steps = 0u64;
    let mut frames_missed = 0u64;
    // Frames should arrive 0.3 ms after the deadline (age at the deadline −0.3 ms).
    let mut lock = PhaseLock::new(-0.0003);
    let secs = |t: Instant| t.saturating_duration_since(epoch).as_secs_f64();
    loop {
        let tick = timer.wait();
        // Use this period's frame: wait (bounded, an in-process event, not I/O) for the frame
        // the phase lock expects right after the deadline. A frame up to half a frame period
        // early is that frame arriving early (the emulator's or the network's jitter), not
        // the previous one: waiting for another would cost the whole pose_wait.
        let seen = io.fresh.seen();
        // The estimate comes from the stream's frame numbers: clamped, it can never panic here.
        let half = lock.frame_period().map_or(0.002, |p| p / 2.0);
        let early = Duration::from_secs_f64(if half.is_finite() {
            half.clamp(0.0, 0.05)
        } else {
            0.002
        });
        let fresh = |p: &Option<PoseSample>| p.is_some_and(|p| p.received + early >= tick.deadline);
        if !fresh(io.pose.read()) && !c.pose_wait.is_zero() {
            io.fresh.wait_past(seen, c.pose_wait);
            if !fresh(io.pose.read()) {
                frames_missed += 1;
            }
        }
        let shutdown = stop.load(Ordering::Relaxed) || c.deadline.is_some_and(|d| tick.woke >= d);
        let pose = *io.pose.read();
        let state = *io.state.read();
        let t0 = Instant::now();
        let now = secs(t0);
        let pose_at = pose.map(|p| (p, secs(p.received)));
        let inputs = inputs(pose_at, &state, &c, now, shutdown);
        let t = period(&mut agent, link.as_mut(), &inputs);
        let t1 = Instant::now();
        let cmd = Command {
            v: t.out.v,
            w: t.out.w,
            step_end: t1,
            pose_received: pose.map(|p| p.received),
        };
        // The serial thread takes the newest; one it had not taken yet is superseded.
        if !io.commands.send(cmd) {
            io.dropped_commands.fetch_add(1, Ordering::Relaxed);
        }
        tell(&mut agent, link.as_mut(), &t);
        let mut push = |s| {
            if io.latency.try_push(s).is_err() {
                io.drops.fetch_add(1, Ordering::Relaxed);
            }
        };
        push(Sample::between(Stage::Jitter, tick.deadline, tick.woke));
        push(Sample::between(Stage::ControlStep, t0, t1));
        if let Some(p) = pose {
            push(Sample::between(Stage::PoseAge, p.received, t0));
        }
        let row = Row {
            solve_us: (t1 - t0).as_secs_f64() * 1e6,
            ..t.row
        };
        if io.rows.try_push(row).is_err() {
            io.drops.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(b) = &io.status {
            let facts = crate::status::StepFacts {
                reason: t.out.reason,
                stalled: t.out.stalled || t.out.reason == Reason::Stalled,
                degraded: row.degraded,
                neighbours_heard: row.neighbours as usize,
                neighbours_total: agent.team().map_or(0, |m| m.table.len()),
                consensus: link.as_ref().map(|l| l.counters(&agent)),
            };
            b.publish(&facts, &state);
        }
        steps += 1;
        // Phase-lock the deadline to just after mocap frame arrivals, so the pose the
        // step uses is fresh (see `phase::PhaseLock`).
        if c.phase_lock
            && let Some(p) = pose
        {
            timer.shift(lock.correction(secs(p.received), p.frame, secs(tick.deadline)));
        }
        if t.out.reason == Reason::Shutdown || (c.exit_at_end && t.out.reason == Reason::EndOfPath)
        {
            stop.store(true, Ordering::SeqCst);
            break;
        }
    }
    ControlOutcome {
        steps,
        overruns: timer.overruns(),
        frames_missed,
        consensus: link.as_ref().map(|l| l.counters(&agent)),
    }
}
