//! The executive: one process per robot, fixed-rate threads, lock-free hand-offs.
//!
//! | thread | does | rate | SCHED_FIFO (default) |
//! |---|---|---|---|
//! | `spfc-serial` | owns the serial port: writes commands, polls the robot's stream | on command, else 100 Hz | 80 |
//! | `spfc-mocap` | blocks on the NatNet data socket, validates, publishes the pose | per frame (120 Hz) | 79 |
//! | `spfc-control` | the control step on absolute deadlines | `controller.period` | 78 |
//! | `spfc-consensus` | neighbours' messages (formation runs) | per message | 70 |
//! | `spfc-latency` | HdrHistograms, interval log, summaries | 20 Hz, not real time | normal |
//! | `spfc-log` | telemetry CSV, reason changes | 20 Hz, not real time | normal |
//!
//! Priorities follow `[threads] priority` (the serial thread's); why each ranks where it
//! does is at [`rt::Role`]. Refusals are reported once, in one warning with the fix.
//!
//! Hand-offs, and why each is what it is:
//! - pose (mocap → control): latest-value triple buffer. Only the newest pose matters; the
//!   control loop must never wait for the mocap thread or see a torn pose.
//! - robot state (serial → control): latest-value triple buffer, for the same reason.
//! - commands (control → serial): bounded crossbeam channel of 4, `try_send` on the control
//!   side (never blocks; a full channel is counted). A channel, not a slot, because the serial
//!   thread must wake the instant a command exists (it is the end-to-end latency) and no command
//!   may be lost: a stop must always reach the wheels.
//! - latency samples (every RT thread → monitor): one lossless SPSC ring per producer
//!   (ringbuf); full rings count drops instead of blocking.
//! - telemetry rows (control → logger): lossless SPSC ring, same policy.
//! - shutdown: an atomic flag set by SIGINT/SIGTERM or a thread's panic; the control loop turns
//!   it into a stop command, the serial thread then leaves Safe/Full.

pub mod latency;
pub mod peers;
pub mod phase;
pub mod rotate;
pub mod rt;
pub mod say;
pub mod telemetry;

use crate::config::AgentConfig;
use crate::control::{Controller, ControllerSettings, PoseObs, Reason, StepInput};
use crate::path::{Path, Pose2};
use crossbeam_channel::RecvTimeoutError;
use latency::{Monitor, Sample, Stage, StageSummary};
use ringbuf::HeapRb;
use ringbuf::traits::{Producer, Split};
use spfc_hal::base::{Base, BaseError, BaseState, OiMode};
use spfc_hal::pose::{PoseError, PoseErrorKind, PoseSample, PoseSource};
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A command on its way to the wheels, with the stamps the latency monitor needs.
#[derive(Debug, Clone, Copy)]
struct Command {
    v: f64,
    w: f64,
    step_end: Instant,
    pose_received: Option<Instant>,
}

/// How a run ended and what it measured.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// A thread panicked or the robot could not be driven.
    pub faulted: bool,
    pub steps: u64,
    pub overruns: u64,
    pub telemetry_rows: u64,
    /// Telemetry rows or flushes that failed to reach the file (full disk, I/O error).
    pub telemetry_write_errors: u64,
    /// Operator messages dropped because stderr could not take them (blocked pipe).
    pub messages_dropped: u64,
    pub dropped_samples: u64,
    pub dropped_commands: u64,
    pub last_reason: Option<Reason>,
    pub latency: Vec<StageSummary>,
    /// The robot's last reported state (decoder counters, reconnects, battery).
    pub base: Option<BaseState>,
    /// Consensus counters (formation runs only).
    pub consensus: Option<crate::formation::Counters>,
    /// The receiver thread's counters ([`peers::WireCounters::to_json`]).
    pub wire: Option<serde_json::Value>,
    /// What each real-time thread asked for and got.
    pub realtime: Vec<rt::Grant>,
    /// mlockall: not asked (`None`), done, or refused with the reason.
    pub memory_lock: Option<Result<(), String>>,
}

impl RunReport {
    /// The report as JSON, written to `LOG_DIR/summary.json` at exit for tools and tests.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "faulted": self.faulted,
            "steps": self.steps,
            "overruns": self.overruns,
            "telemetry_rows": self.telemetry_rows,
            "telemetry_write_errors": self.telemetry_write_errors,
            "messages_dropped": self.messages_dropped,
            "dropped_samples": self.dropped_samples,
            "dropped_commands": self.dropped_commands,
            "last_reason": self.last_reason.map(|r| r.as_str()),
            "latency": self.latency.iter().map(|s| serde_json::json!({
                "stage": s.stage.tag(), "count": s.count, "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us
            })).collect::<Vec<_>>(),
            "consensus": self.consensus.map(|c| serde_json::json!({
                "accepted": c.accepted, "bad_mac": c.bad_mac, "unknown_agent": c.unknown_agent,
                "not_neighbour": c.not_neighbour, "replay": c.replay, "stale": c.stale, "other_path": c.other_path,
                "non_finite": c.non_finite, "timeouts": c.timeouts, "rejoins": c.rejoins
            })),
            "wire": self.wire,
            "base": self.base.map(|b| serde_json::json!({
                "frames_good": b.frames_good, "bad_checksums": b.bad_checksums,
                "skipped_bytes": b.skipped_bytes, "reconnects": b.reconnects,
                "voltage_v": b.voltage_v, "charge_ah": b.charge_ah
            })),
            "realtime": self.realtime_json(),
        })
    }
}

impl RunReport {
    /// `"realtime"` of summary.json: `granted` is true when every thread and the memory lock
    /// got what the agent file asked for (false also when it asked for nothing).
    fn realtime_json(&self) -> serde_json::Value {
        let all_fifo = !self.realtime.is_empty()
            && self
                .realtime
                .iter()
                .all(|g| g.granted.is_some() && g.error.is_none());
        let locked = self.memory_lock.as_ref().is_some_and(|r| r.is_ok());
        serde_json::json!({
            "granted": all_fifo && locked,
            "threads": self.realtime.iter().map(rt::Grant::to_json).collect::<Vec<_>>(),
            "mlockall": match &self.memory_lock {
                None => serde_json::json!({"asked": false, "locked": false}),
                Some(Ok(())) => serde_json::json!({"asked": true, "locked": true}),
                Some(Err(e)) => serde_json::json!({"asked": true, "locked": false, "error": e}),
            },
        })
    }
}

/// What an agent needs to take part in a formation: the validated table and its bound socket.
pub struct FormationSetup {
    pub formation: crate::formation::Formation,
    pub latency: f64,
    pub socket: std::net::UdpSocket,
    /// The agent's state file for the operator number, and the number read from it.
    pub state_file: std::path::PathBuf,
    pub operator_last: u64,
}

/// Options that are not part of the agent file.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Exit once the end of the path is reached (tests, demo).
    pub exit_at_end: bool,
    /// Stop after this many seconds (benchmarks).
    pub duration: Option<f64>,
}

fn spawn<T: Send + 'static>(
    name: &str,
    fault: &Arc<AtomicBool>,
    stop: &Arc<AtomicBool>,
    f: impl FnOnce() -> T + Send + 'static,
) -> std::thread::JoinHandle<Option<T>> {
    let (fault, stop) = (fault.clone(), stop.clone());
    let n = name.to_string();
    std::thread::Builder::new()
        .name(name.into())
        .spawn(
            move || match std::panic::catch_unwind(AssertUnwindSafe(f)) {
                Ok(v) => Some(v),
                Err(_) => {
                    // Stop first: reporting can fail (stderr gone), stopping must not wait.
                    fault.store(true, Ordering::SeqCst);
                    stop.store(true, Ordering::SeqCst);
                    crate::say!("{n}: thread panicked; stopping the robot");
                    None
                }
            },
        )
        .expect("spawn thread")
}

/// May the robot drive: connected, in Safe/Full, and no sensor the agent file makes a stop
/// condition (bumper, cliff, wheel drop) triggered.
fn base_ready(s: &BaseState, safety: &crate::config::SafetySection) -> bool {
    s.connected
        && matches!(s.mode, OiMode::Safe | OiMode::Full)
        && !(safety.stop_on_wheel_drop && s.wheel_drop)
        && !(safety.stop_on_bump && (s.bump_left || s.bump_right))
        && !(safety.stop_on_cliff && s.cliff)
}

/// The control step's settings from an agent file (and its formation's lane, if any); the
/// lockstep simulator builds its controllers with this too.
pub fn controller_settings(
    cfg: &AgentConfig,
    formation: Option<&crate::formation::Formation>,
) -> ControllerSettings {
    let mut settings = ControllerSettings::new(cfg.mpc_params());
    let member = formation.and_then(|f| f.member(cfg.agent.id));
    settings.ey_ref = member.map_or(cfg.controller.ey_ref, |m| m.ey_ref);
    // A follower stops in its slot when the front agent stops at the end of the path.
    settings.end_offset = member.map_or(0.0, |m| m.delta_s.min(0.0));
    // The slot it forms into before the start: the front agent's slot at the arc length that
    // puts every follower on the path (as `Scenario::slots`).
    settings.forming.slot_s = formation
        .zip(member)
        .filter(|_| cfg.controller.forming)
        .map(|(f, m)| {
            let s0 = f.members().iter().map(|m| -m.delta_s).fold(0.0, f64::max);
            s0 + m.delta_s
        });
    settings.actuation_delay = cfg.controller.actuation_delay;
    settings.bias.distance = cfg.controller.bias_distance;
    settings.pose_timeout = cfg.safety.pose_timeout;
    settings.max_fallback_steps = cfg.safety.max_fallback_steps;
    settings.v_cap = cfg.safety.v_cap;
    settings.w_cap = cfg.safety.w_cap;
    settings.stall.after = match cfg.safety.stall_after {
        a if a > 0.0 => a,
        _ => f64::INFINITY,
    };
    settings
}

/// Run one agent until `stop` (SIGINT/SIGTERM), a panic, or (with `exit_at_end`) the end of
/// the path. `open_base` runs on the serial thread, which owns the port from then on.
pub fn run<B, FB, P>(
    cfg: &AgentConfig,
    path: Option<Path>,
    mut open_base: FB,
    mut pose_source: P,
    formation: Option<FormationSetup>,
    stop: Arc<AtomicBool>,
    opts: RunOptions,
) -> Result<RunReport, String>
where
    B: Base,
    FB: FnMut() -> Result<B, B::Error> + Send + 'static,
    P: PoseSource + Send + 'static,
{
    let prefix = format!("agent{}", cfg.agent.id);
    let settings = controller_settings(cfg, formation.as_ref().map(|f| &f.formation));
    let have_path = path.is_some();
    let path =
        path.unwrap_or_else(|| Path::from_pieces(Pose2::default(), &[]).expect("empty path"));
    let mpc_params = settings.mpc.clone();
    let mut controller = Controller::new(settings, path).map_err(|e| format!("controller: {e}"))?;

    let log_dir = cfg.resolve(&cfg.log.dir);
    std::fs::create_dir_all(&log_dir).map_err(|e| format!("log.dir {}: {e}", log_dir.display()))?;
    match rotate::previous_run(&log_dir) {
        Ok(Some(kept)) => crate::say!(
            "{prefix}: the previous run's logs are in {}",
            kept.display()
        ),
        Ok(None) => {}
        Err(e) => {
            return Err(format!(
                "log.dir {}: keeping the previous run's logs: {e}",
                log_dir.display()
            ));
        }
    }
    let telemetry_file = std::fs::File::create(log_dir.join("telemetry.csv"))
        .map_err(|e| format!("{}: {e}", log_dir.join("telemetry.csv").display()))?;
    let latency_file = std::fs::File::create(log_dir.join(latency_hist::stages::LOG_FILE_NAME))
        .map_err(|e| {
            format!(
                "{}: {e}",
                log_dir.join(latency_hist::stages::LOG_FILE_NAME).display()
            )
        })?;
    let memory_lock = cfg.threads.mlockall.then(rt::lock_memory);

    let epoch = Instant::now();
    let fault = Arc::new(AtomicBool::new(false));
    let dropped_samples = Arc::new(AtomicU64::new(0));
    let dropped_commands = Arc::new(AtomicU64::new(0));
    let (mut pose_in, mut pose_out) = triple_buffer::triple_buffer::<Option<PoseSample>>(&None);
    let (mut state_in, mut state_out) = triple_buffer::triple_buffer(&BaseState::default());
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded::<Command>(4);
    // "A new pose is in the slot" tokens, so a step due just before a frame can wait for it.
    let (fresh_tx, fresh_rx) = crossbeam_channel::bounded::<()>(1);
    let (mut lat_mocap, c1) = HeapRb::<Sample>::new(4096).split();
    let (mut lat_ctl, c2) = HeapRb::<Sample>::new(4096).split();
    let (mut lat_ser, c3) = HeapRb::<Sample>::new(4096).split();
    let (mut rows_in, rows_out) = HeapRb::<telemetry::Row>::new(4096).split();
    // The recording (log thread): poses as received, lossless ring like the rows; latency
    // intervals from the monitor over a bounded channel.
    let (mut poses_rec, poses_out) = HeapRb::<PoseSample>::new(1024).split();
    let (intervals_tx, intervals_rx) = crossbeam_channel::bounded(256);
    let recording = crate::recording::agent::AgentRecorder::create(
        &log_dir,
        cfg.agent.id,
        epoch,
        poses_out,
        intervals_rx,
        have_path.then(|| controller.path()),
    )
    .map_err(|e| crate::say!("{prefix}: warning: no MCAP recording: {e}"))
    .ok();
    let rt_prio = cfg.threads.priority.top();
    // Each real-time thread reports what it got, once, at its start.
    let (grant_tx, grant_rx) = crossbeam_channel::bounded::<rt::Grant>(8);
    let mut rt_threads = 3;
    let (lat_peer, c4) = HeapRb::<Sample>::new(4096).split();
    let wire = Arc::new(peers::WireCounters::default());
    let mut consensus_thread = None;
    let mut peers = None;
    if let Some(f) = formation {
        let (inbox_tx, inbox_rx) = HeapRb::<peers::Inbound>::new(1024).split();
        let (path_tx, path_rx) = crossbeam_channel::bounded(4);
        // Two sockets, not a clone: O_NONBLOCK belongs to the open file, so a non-blocking
        // clone for sending would turn the receiver's blocking recv into a busy loop (which,
        // under SCHED_FIFO, starved the whole machine).
        let rx_sock = f.socket;
        let local_ip = rx_sock
            .local_addr()
            .map_err(|e| format!("consensus socket: {e}"))?
            .ip();
        let tx_sock = std::net::UdpSocket::bind((local_ip, 0))
            .map_err(|e| format!("consensus send socket {local_ip}:0: {e}"))?;
        let cap = crate::formation::SpeedCap::for_formation(
            &f.formation,
            crate::formation::CapLimits::from_mpc(&mpc_params),
        );
        peers = Some(
            peers::Peers::new(
                &f.formation,
                cfg.agent.id,
                f.latency,
                have_path.then(|| controller.path()),
                cap,
                inbox_rx,
                path_rx,
                tx_sock,
                wire.clone(),
                prefix.clone(),
            )
            .ok_or_else(|| {
                format!(
                    "agent {} is not in formation {:?}",
                    cfg.agent.id, f.formation.name
                )
            })?,
        );
        let key = f.formation.key.clone();
        let operator = peers::OperatorIn {
            key: f.formation.operator.clone(),
            gate: crate::formation::operator::Gate::new(
                f.operator_last,
                f.formation.clock_tolerance,
            ),
            state_file: f.state_file.clone(),
        };
        let (stop2, wire2) = (stop.clone(), wire.clone());
        let grants = grant_tx.clone();
        rt_threads += 1;
        consensus_thread = Some(spawn("spfc-consensus", &fault, &stop, move || {
            let _ = grants.try_send(rt::make_realtime(rt::Role::Consensus, rt_prio, None));
            peers::receive(
                rx_sock, key, operator, inbox_tx, path_tx, lat_peer, wire2, stop2, epoch,
            )
        }));
    }
    let mut have_path = have_path;

    // NatNet ingest.
    let mocap = {
        let (stop, drops, prefix) = (stop.clone(), dropped_samples.clone(), prefix.clone());
        let grants = grant_tx.clone();
        spawn("spfc-mocap", &fault, &stop.clone(), move || {
            let _ = grants.try_send(rt::make_realtime(rt::Role::Mocap, rt_prio, None));
            let mut last_err = None;
            while !stop.load(Ordering::Relaxed) {
                match pose_source.next(Duration::from_millis(100)) {
                    Ok(s) => {
                        pose_in.write(Some(s));
                        // Wake a control step that is waiting for this frame (never blocks).
                        let _ = fresh_tx.try_send(());
                        if poses_rec.try_push(s).is_err() {
                            drops.fetch_add(1, Ordering::Relaxed);
                        }
                        if lat_mocap
                            .try_push(Sample::between(
                                Stage::DatagramToParsed,
                                s.received,
                                s.parsed,
                            ))
                            .is_err()
                        {
                            drops.fetch_add(1, Ordering::Relaxed);
                        }
                        last_err = None;
                    }
                    Err(e) if e.kind() == PoseErrorKind::Timeout => {}
                    Err(e) => {
                        let msg = e.to_string();
                        if last_err.as_ref() != Some(&msg) {
                            crate::say!("{prefix}: mocap: {msg}");
                            last_err = Some(msg);
                        }
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            }
        })
    };

    // Serial driver: owns the port.
    let serial = {
        let (stop2, drops, prefix) = (stop.clone(), dropped_samples.clone(), prefix.clone());
        let grants = grant_tx.clone();
        spawn("spfc-serial", &fault, &stop, move || {
            let _ = grants.try_send(rt::make_realtime(rt::Role::Serial, rt_prio, None));
            let mut backoff = Duration::from_millis(100);
            let mut base = loop {
                match open_base() {
                    Ok(b) => break b,
                    Err(e) => {
                        crate::say!(
                            "{prefix}: robot: {e} (retrying in {:.1} s)",
                            backoff.as_secs_f64()
                        );
                        // Asked to stop before the robot ever answered: nothing was driven,
                        // so this is no fault (Ctrl-C while waiting for the robot exits 0).
                        let until = Instant::now() + backoff;
                        while Instant::now() < until && !stop2.load(Ordering::Relaxed) {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        if stop2.load(Ordering::Relaxed) {
                            crate::say!(
                                "{prefix}: robot: stopped before it answered; nothing was driven"
                            );
                            return Some(BaseState::default());
                        }
                        backoff = (backoff * 2).min(Duration::from_secs(2));
                    }
                }
            };
            // Commands decided before the robot answered waited for its start-up, not for the
            // serial path: their latency would only measure the start-up (tens of ms), so the
            // steady-state figures leave them out.
            let opened_at = Instant::now();
            let mut last_err: Option<String> = None;
            let mut last_state = BaseState::default();
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                loop {
                    match cmd_rx.recv_timeout(Duration::from_millis(10)) {
                        Ok(mut c) => {
                            // Only the newest command matters (a queued stop is newest at shutdown);
                            // older ones queued while the port was opening are stale.
                            while let Ok(n) = cmd_rx.try_recv() {
                                c = n;
                            }
                            let res = base.drive(c.v, c.w);
                            let t = Instant::now();
                            if res.is_ok() && c.step_end >= opened_at {
                                let mut push = |s| {
                                    if lat_ser.try_push(s).is_err() {
                                        drops.fetch_add(1, Ordering::Relaxed);
                                    }
                                };
                                push(Sample::between(Stage::StepToSerial, c.step_end, t));
                                if let Some(r) = c.pose_received {
                                    push(Sample::between(Stage::E2e, r, t));
                                }
                            } else if let Err(e) = res {
                                let m = format!("drive: {e} ({:?})", e.kind());
                                if last_err.as_ref() != Some(&m) {
                                    crate::say!("{prefix}: robot: {m}");
                                    last_err = Some(m);
                                }
                            }
                        }
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    match base.poll() {
                        Ok(s) => {
                            last_state = s;
                            state_in.write(s)
                        }
                        Err(e) => {
                            state_in.write(BaseState {
                                connected: false,
                                ..*state_in.input_buffer()
                            });
                            let m = format!("poll: {e} ({:?})", e.kind());
                            if last_err.as_ref() != Some(&m) {
                                crate::say!("{prefix}: robot: {m}");
                                last_err = Some(m);
                            }
                        }
                    }
                }
            }));
            // Whatever happened above, leave the robot stopped and out of Safe/Full.
            if let Err(e) = base.shutdown() {
                crate::say!("{prefix}: robot: shutdown: {e}");
            }
            if r.is_err() {
                std::panic::resume_unwind(Box::new("serial loop panicked"));
            }
            Some(last_state)
        })
    };

    // Control loop.
    let control = {
        let (stop, drops, dcmd) = (
            stop.clone(),
            dropped_samples.clone(),
            dropped_commands.clone(),
        );
        let period = Duration::from_secs_f64(cfg.controller.period);
        let pose_wait = Duration::from_secs_f64(cfg.controller.pose_wait);
        let cfg_safety = cfg.safety.clone();
        let max_latency = cfg.mocap.max_latency;
        let pose_timeout = cfg.safety.pose_timeout;
        let (sdot_ref, phase_lock, resume) = (
            cfg.controller.sdot_ref,
            cfg.controller.phase_lock,
            cfg.safety.resume_when_cleared,
        );
        let cpu = cfg.threads.control_cpu;
        let exit_at_end = opts.exit_at_end;
        let deadline = opts.duration.map(|d| epoch + Duration::from_secs_f64(d));
        let grants = grant_tx;
        spawn("spfc-control", &fault, &stop.clone(), move || {
            let _ = grants.try_send(rt::make_realtime(rt::Role::Control, rt_prio, cpu));
            let mut timer =
                rt::Periodic::new(period, Duration::from_micros(300), Instant::now() + period);
            let mut steps = 0u64;
            let mut paused_latch = false;
            // Frames should arrive 0.3 ms after the deadline (age at the deadline −0.3 ms).
            let mut lock = phase::PhaseLock::new(-0.0003);
            let mut own: Option<(f64, f64, f64)> = None;
            let secs = |t: Instant| t.saturating_duration_since(epoch).as_secs_f64();
            loop {
                let tick = timer.wait();
                // Use a pose that arrived after the deadline: wait (bounded, an in-process event,
                // not I/O) for the frame the phase lock expects right after it.
                while fresh_rx.try_recv().is_ok() {}
                let fresh = |p: &Option<PoseSample>| p.is_some_and(|p| p.received >= tick.deadline);
                if !fresh(pose_out.read()) && !pose_wait.is_zero() {
                    let _ = fresh_rx.recv_timeout(pose_wait);
                }
                let shutdown =
                    stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| tick.woke >= d);
                let pose = *pose_out.read();
                let state = *state_out.read();
                let ready = base_ready(&state, &cfg_safety);
                if !ready && !resume {
                    paused_latch = true;
                }
                let t0 = Instant::now();
                let now = secs(t0);
                let moving = controller.last_command() != (0.0, 0.0);
                if let Some(p) = peers.as_mut()
                    && let Some(np) = p.take_path(now, moving)
                {
                    controller.set_path(np);
                    have_path = true;
                }
                let pose_ok = pose.is_some_and(|p| now - secs(p.received) <= pose_timeout);
                let own_ready = have_path && pose_ok && ready && !paused_latch;
                let own_s = peers::own_progress(own, now, controller.progress());
                let decision = peers.as_mut().map(|p| {
                    let formed = controller.formed();
                    p.before_step(now, own_ready, formed, own_s, controller.path())
                });
                let input = StepInput {
                    now,
                    pose: pose.map(|p| PoseObs {
                        pose: Pose2::new(p.x, p.y, p.theta),
                        // A bad frame stamp must not move the predicted pose by metres.
                        measured_at: secs(p.received) - p.latency_s.clamp(0.0, max_latency),
                        received_at: secs(p.received),
                    }),
                    base_ready: ready && !paused_latch,
                    sdot_ref: decision.map_or(sdot_ref, |d| d.sdot_ref),
                    shutdown,
                    hold: !have_path || decision.is_some_and(|d| d.hold),
                    isolated: decision.is_some_and(|d| d.isolated),
                };
                let out = controller.step(&input);
                let t1 = Instant::now();
                if let Some(p) = peers.as_mut() {
                    p.after_step(&out, own_ready);
                }
                own = peers::own_state(&out, now);
                let cmd = Command {
                    v: out.v,
                    w: out.w,
                    step_end: t1,
                    pose_received: pose.map(|p| p.received),
                };
                if cmd_tx.try_send(cmd).is_err() {
                    dcmd.fetch_add(1, Ordering::Relaxed);
                }
                let mut push = |s| {
                    if lat_ctl.try_push(s).is_err() {
                        drops.fetch_add(1, Ordering::Relaxed);
                    }
                };
                push(Sample::between(Stage::Jitter, tick.deadline, tick.woke));
                push(Sample::between(Stage::ControlStep, t0, t1));
                if let Some(p) = pose {
                    push(Sample::between(Stage::PoseAge, p.received, t0));
                }
                let (x, y, theta) = out
                    .pose
                    .map_or((f64::NAN, f64::NAN, f64::NAN), |p| (p.x, p.y, p.theta));
                let sp = out.spatial;
                let row = telemetry::Row {
                    t: input.now,
                    x,
                    y,
                    theta,
                    s: sp.map_or(f64::NAN, |s| s.s),
                    ey: sp.map_or(f64::NAN, |s| s.ey),
                    epsi: sp.map_or(f64::NAN, |s| s.epsi),
                    v: out.v,
                    w: out.w,
                    sdot_ref: input.sdot_ref,
                    neighbours: decision.map_or(0, |d| d.active_neighbours as u32),
                    degraded: decision.is_some_and(|d| d.degraded),
                    formation_error: decision.map_or(f64::NAN, |d| d.formation_error),
                    solve_us: (t1 - t0).as_secs_f64() * 1e6,
                    pose_age_ms: out.pose_age * 1e3,
                    reason: out.reason,
                    mpc: out.mpc_status,
                };
                if rows_in.try_push(row).is_err() {
                    drops.fetch_add(1, Ordering::Relaxed);
                }
                steps += 1;
                // Phase-lock the deadline to just after mocap frame arrivals, so the pose the
                // step uses is fresh (see `phase::PhaseLock`).
                if phase_lock && let Some(p) = pose {
                    timer.shift(lock.correction(secs(p.received), p.frame, secs(tick.deadline)));
                }
                if out.reason == Reason::Shutdown
                    || (exit_at_end && out.reason == Reason::EndOfPath)
                {
                    stop.store(true, Ordering::SeqCst);
                    break;
                }
            }
            let pc = peers.as_ref().map(|p| p.counters());
            (steps, timer.overruns(), pc)
        })
    };

    let logger_stop = Arc::new(AtomicBool::new(false));
    let logger = {
        let (ls, prefix) = (logger_stop.clone(), prefix.clone());
        spawn("spfc-log", &fault, &stop, move || {
            telemetry::run_logger(rows_out, Some(telemetry_file), recording, prefix, ls)
        })
    };
    let monitor = {
        let (ls, prefix) = (logger_stop.clone(), prefix.clone());
        let period = Duration::from_secs_f64(cfg.log.summary_period);
        spawn("spfc-latency", &fault, &stop, move || {
            let log = std::io::BufWriter::new(latency_file);
            let c = vec![c1, c2, c3, c4];
            latency::run_monitor(Monitor::new(c), log, period, prefix, ls, Some(intervals_tx))
        })
    };

    // Every real-time thread reports first thing; a thread that panicked before reporting is
    // not waited for beyond a second.
    let mut realtime = Vec::new();
    let wait_until = Instant::now() + Duration::from_secs(1);
    while realtime.len() < rt_threads {
        match grant_rx.recv_deadline(wait_until) {
            Ok(g) => realtime.push(g),
            Err(_) => break,
        }
    }
    let order = [
        rt::Role::Serial,
        rt::Role::Mocap,
        rt::Role::Control,
        rt::Role::Consensus,
    ];
    realtime.sort_by_key(|g| order.iter().position(|r| r.thread_name() == g.thread));
    let mlock = memory_lock.clone().unwrap_or(Ok(()));
    if let Some(w) = rt::refusal_warning(&realtime, &mlock, memory_lock.is_some()) {
        crate::say!("{prefix}: warning: {w}");
    }

    let control_result = control.join().ok().flatten();
    // The control loop has sent its last command (a stop); the serial thread drains the
    // channel, then shuts the robot down.
    let serial_ok = serial.join().ok().flatten();
    stop.store(true, Ordering::SeqCst);
    let _ = mocap.join();
    if let Some(t) = consensus_thread {
        let _ = t.join();
    }
    logger_stop.store(true, Ordering::SeqCst);
    let log_result = logger.join().ok().flatten();
    let lat = monitor.join().ok().flatten().unwrap_or_default();
    let (steps, overruns, consensus) = control_result.unwrap_or((0, 0, None));
    let log = log_result.unwrap_or_default();
    let (rows, last_reason) = (log.rows, log.last);
    Ok(RunReport {
        faulted: fault.load(Ordering::SeqCst)
            || control_result.is_none()
            || !matches!(serial_ok, Some(Some(_))),
        steps,
        overruns,
        telemetry_rows: rows,
        telemetry_write_errors: log.write_errors,
        messages_dropped: say::dropped(),
        dropped_samples: dropped_samples.load(Ordering::Relaxed),
        dropped_commands: dropped_commands.load(Ordering::Relaxed),
        last_reason,
        latency: lat,
        base: serial_ok.flatten(),
        consensus,
        wire: consensus.map(|_| wire.to_json()),
        realtime,
        memory_lock,
    })
}
