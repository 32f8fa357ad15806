//! [`run`]: build the core agent, open the logs, start every thread with its channels, wait
//! for the control loop to end, then stop the rest in order and gather the report.

use super::*;
use crate::consensus::{Inbound, OperatorIn, OperatorOut, Taken, WireCounters};
use crate::control::{ControlIo, ControlOutcome, ControlSettings};
use crate::link::Link;
use crate::mocap::MocapOut;
use crate::serial::{Command, SerialIo};
use spfc_handoff::Event;
use std::sync::OnceLock;

/// Run one agent until `stop` (SIGINT/SIGTERM), a panic, or (with `exit_at_end`) the end of
/// the path. `open_base` runs on the serial thread, which owns the port from then on.
///
/// Long on purpose: every hand-off (channel, ring, buffer) is made here and its two ends are
/// given to their threads here, so the wiring the module documentation describes reads in
/// one place; the threads' bodies are in their own files.
pub fn run<B, FB, P>(
    cfg: &AgentConfig,
    path: Option<Path>,
    open_base: FB,
    pose_source: P,
    formation: Option<FormationSetup>,
    stop: Arc<AtomicBool>,
    opts: RunOptions,
) -> Result<RunReport, String>
where
    B: Base,
    FB: FnMut() -> Result<B, B::Error> + Send + 'static,
    P: PoseSource + Send + 'static,
{
    // The message sink's writer exists before any real-time thread speaks.
    spfc_logs::say::init();
    let prefix = format!("agent{}", cfg.agent.id);
    let have_path = path.is_some();
    let agent = Agent::new(
        cfg.agent_settings(formation.as_ref().map(|f| &f.formation)),
        path,
        formation.as_ref().map(|f| (&f.formation, f.latency)),
    )
    .map_err(|e| e.to_string())?;
    let files = open_logs(cfg, &prefix)?;
    let memory_lock = cfg.threads.mlockall.then(rt::lock_memory);

    let epoch = Instant::now();
    let fault = Arc::new(AtomicBool::new(false));
    let drops = Arc::new(AtomicU64::new(0));
    let dropped_commands = Arc::new(AtomicU64::new(0));
    let (pose_in, pose_out) = triple_buffer::triple_buffer::<Option<PoseSample>>(&None);
    let (state_in, state_out) = triple_buffer::triple_buffer(&BaseState::default());
    let (cmd_tx, cmd_rx) = spfc_handoff::latest(&Command {
        v: 0.0,
        w: 0.0,
        step_end: epoch,
        pose_received: None,
    });
    // "A new pose is in the slot", so a step due just before a frame can wait for it.
    let fresh = Arc::new(Event::new());
    let (lat_mocap, c1) = HeapRb::<Sample>::new(4096).split();
    let (lat_ctl, c2) = HeapRb::<Sample>::new(4096).split();
    let (lat_ser, c3) = HeapRb::<Sample>::new(4096).split();
    let (lat_peer, c4) = HeapRb::<Sample>::new(4096).split();
    let (rows_in, rows_out) = HeapRb::<spfc_core::telemetry::Row>::new(4096).split();
    // The recording (log thread): poses as received, lossless ring like the rows; latency
    // intervals from the monitor over a bounded channel.
    let (poses_rec, poses_out) = HeapRb::<PoseSample>::new(1024).split();
    let (intervals_tx, intervals_rx) = crossbeam_channel::bounded(256);
    let recording = recording::AgentRecorder::create(
        &files.dir,
        cfg.agent.id,
        epoch,
        poses_out,
        intervals_rx,
        have_path.then(|| agent.controller().path()),
    )
    .map_err(|e| spfc_logs::say!("{prefix}: warning: no MCAP recording: {e}"))
    .ok();
    // Each real-time thread reports what it got, once, at its start, in a slot of its own.
    let grants: Grants = Arc::new(Default::default());
    let threads = Spawner {
        fault: fault.clone(),
        stop: stop.clone(),
        rt_prio: cfg.threads.priority.top(),
        rt_cpu: cfg.threads.cpu.affinity(),
        grants: grants.clone(),
    };
    let wire = Arc::new(WireCounters::default());
    // The lab station's status report: the control loop fills the board.
    let step_p99 = Arc::new(AtomicU64::new(0));
    let (link, consensus_thread, persist_thread, status) = match formation {
        Some(f) => {
            let (link, t, persist, st) =
                start_formation(f, cfg.agent.id, &prefix, &wire, &step_p99, &threads, epoch)?;
            (Some(link), Some(t(lat_peer)), Some(persist), st)
        }
        None => (None, None, None, None),
    };
    let rt_threads = 3 + usize::from(consensus_thread.is_some());

    let mocap = {
        let out = MocapOut {
            pose: pose_in,
            fresh: fresh.clone(),
            recording: poses_rec,
            latency: lat_mocap,
            drops: drops.clone(),
        };
        let (stop, prefix) = (stop.clone(), prefix.clone());
        threads.rt(rt::Role::Mocap, None, move || {
            mocap::run(pose_source, out, &stop, &prefix)
        })
    };
    let serial = {
        let io = SerialIo {
            commands: cmd_rx,
            state: state_in,
            latency: lat_ser,
            drops: drops.clone(),
        };
        let (stop, prefix) = (stop.clone(), prefix.clone());
        threads.rt(rt::Role::Serial, None, move || {
            serial::run(open_base, io, &stop, &prefix)
        })
    };
    let control = {
        let io = ControlIo {
            pose: pose_out,
            fresh,
            state: state_out,
            commands: cmd_tx,
            latency: lat_ctl,
            rows: rows_in,
            drops: drops.clone(),
            dropped_commands: dropped_commands.clone(),
            status: status.as_ref().map(|(b, _)| b.clone()),
        };
        let settings = control_settings(cfg, &opts, epoch);
        let stop = stop.clone();
        let cpu = cfg.threads.control_cpu.map(rt::Affinity::Cpu);
        threads.rt(rt::Role::Control, cpu, move || {
            control::run(agent, link, io, settings, &stop, epoch)
        })
    };

    let logger_stop = Arc::new(AtomicBool::new(false));
    let logger = {
        let (ls, prefix) = (logger_stop.clone(), prefix.clone());
        let file = files.telemetry;
        threads.normal("spfc-log", move || {
            telemetry::run_logger(rows_out, Some(file), recording, prefix, ls)
        })
    };
    let monitor = {
        let (ls, prefix) = (logger_stop.clone(), prefix.clone());
        let period = Duration::from_secs_f64(cfg.log.summary_period);
        let log = std::io::BufWriter::new(files.latency);
        threads.normal("spfc-latency", move || {
            let m = Monitor::new(vec![c1, c2, c3, c4]).with_step_p99(step_p99);
            latency::run_monitor(m, log, period, prefix, ls, Some(intervals_tx))
        })
    };

    let realtime = gather_grants(&grants, rt_threads);
    let mlock = memory_lock.clone().unwrap_or(Ok(()));
    if let Some(w) = rt::refusal_warning(&realtime, &mlock, memory_lock.is_some()) {
        spfc_logs::say!("{prefix}: warning: {w}");
    }
    let running = Running {
        control,
        serial,
        mocap,
        consensus: consensus_thread,
        persist: persist_thread,
        status: status.map(|(_, t)| t),
        logger,
        monitor,
        logger_stop,
    };
    let mut report = running.join(&stop, &fault);
    report.dropped_samples = drops.load(Ordering::Relaxed);
    report.dropped_commands = dropped_commands.load(Ordering::Relaxed);
    report.wire = report.consensus.map(|_| wire.to_json());
    report.realtime = realtime;
    report.memory_lock = memory_lock;
    Ok(report)
}

type Thread<T> = std::thread::JoinHandle<Option<T>>;

/// The threads of a running agent, joined in the order that leaves the robot stopped.
struct Running {
    control: Thread<ControlOutcome>,
    serial: Thread<Option<BaseState>>,
    mocap: Thread<()>,
    consensus: Option<Thread<()>>,
    persist: Option<Thread<()>>,
    status: Option<Thread<u64>>,
    logger: Thread<telemetry::LogOutcome>,
    monitor: Thread<Vec<StageSummary>>,
    logger_stop: Arc<AtomicBool>,
}

impl Running {
    /// Wait for the control loop to end, then stop the rest in order; the report's counters
    /// of the shared rings and the real-time grants are the caller's to fill.
    fn join(self, stop: &AtomicBool, fault: &AtomicBool) -> RunReport {
        let control = self.control.join().ok().flatten();
        // The control loop has sent its last command (a stop); the serial thread drains the
        // channel, then shuts the robot down.
        let serial = self.serial.join().ok().flatten();
        stop.store(true, Ordering::SeqCst);
        let _ = self.mocap.join();
        if let Some(t) = self.consensus {
            let _ = t.join();
        }
        if let Some(t) = self.persist {
            let _ = t.join();
        }
        if let Some(t) = self.status {
            let _ = t.join();
        }
        self.logger_stop.store(true, Ordering::SeqCst);
        let log = self.logger.join().ok().flatten().unwrap_or_default();
        let latency = self.monitor.join().ok().flatten().unwrap_or_default();
        let faulted =
            fault.load(Ordering::SeqCst) || control.is_none() || !matches!(serial, Some(Some(_)));
        let c = control.unwrap_or(ControlOutcome {
            steps: 0,
            overruns: 0,
            frames_missed: 0,
            consensus: None,
        });
        RunReport {
            faulted,
            steps: c.steps,
            overruns: c.overruns,
            frames_missed: c.frames_missed,
            telemetry_rows: log.rows,
            telemetry_write_errors: log.write_errors,
            messages_dropped: spfc_logs::say::dropped(),
            dropped_samples: 0,
            dropped_commands: 0,
            last_reason: log.last,
            latency,
            base: serial.flatten(),
            consensus: c.consensus,
            wire: None,
            realtime: Vec::new(),
            memory_lock: None,
        }
    }
}

/// The formation's side: the control loop's link, a starter for the consensus thread (given
/// its latency ring), the operator-number persister (started) and the status reporter (when
/// the formation has a station).
#[allow(clippy::type_complexity)]
fn start_formation(
    f: FormationSetup,
    me: u32,
    prefix: &str,
    wire: &Arc<WireCounters>,
    step_p99: &Arc<AtomicU64>,
    threads: &Spawner,
    epoch: Instant,
) -> Result<
    (
        Link,
        impl FnOnce(ringbuf::HeapProd<Sample>) -> Thread<()>,
        Thread<()>,
        Option<status::Started>,
    ),
    String,
> {
    let ip = f
        .socket
        .local_addr()
        .map_err(|e| format!("consensus socket: {e}"))?
        .ip();
    let st = status::start(
        &f.formation,
        ip,
        me,
        step_p99,
        (&threads.fault, &threads.stop),
        prefix,
    )?;
    let (link, body, persister) = formation_link(f, me, prefix, wire, &threads.stop, epoch)?;
    let persist = threads.normal("spfc-persist", persister);
    let start = move |lat: ringbuf::HeapProd<Sample>| {
        threads.rt(rt::Role::Consensus, None, move || body(lat))
    };
    Ok((link, start, persist, st))
}

/// Starts the executive's threads: each catches its own panic (a fault that stops the robot),
/// and a real-time one first asks for its priority and reports what the OS granted.
struct Spawner {
    fault: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    rt_prio: Option<u8>,
    /// `[threads] cpu`, for every real-time thread without an affinity of its own.
    rt_cpu: rt::Affinity,
    grants: Grants,
}

/// One slot per real-time role ([`ROLES`] order), each set once by its own thread.
type Grants = Arc<[OnceLock<rt::Grant>; 4]>;

const ROLES: [rt::Role; 4] = [
    rt::Role::Serial,
    rt::Role::Mocap,
    rt::Role::Control,
    rt::Role::Consensus,
];

impl Spawner {
    fn rt<T: Send + 'static>(
        &self,
        role: rt::Role,
        affinity: Option<rt::Affinity>,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> std::thread::JoinHandle<Option<T>> {
        let (grants, prio) = (self.grants.clone(), self.rt_prio);
        let affinity = affinity.unwrap_or(self.rt_cpu);
        spawn(role.thread_name(), &self.fault, &self.stop, move || {
            let grant = rt::make_realtime(role, prio, affinity);
            if let Some(slot) = ROLES.iter().position(|r| *r == role) {
                let _ = grants[slot].set(grant);
            }
            f()
        })
    }

    fn normal<T: Send + 'static>(
        &self,
        name: &str,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> std::thread::JoinHandle<Option<T>> {
        spawn(name, &self.fault, &self.stop, f)
    }
}

fn control_settings(cfg: &AgentConfig, opts: &RunOptions, epoch: Instant) -> ControlSettings {
    ControlSettings {
        period: Duration::from_secs_f64(cfg.controller.period),
        pose_wait: Duration::from_secs_f64(cfg.controller.pose_wait),
        phase_lock: cfg.controller.phase_lock,
        max_latency: cfg.mocap.max_latency,
        safety: cfg.safety.clone(),
        exit_at_end: opts.exit_at_end,
        deadline: opts.duration.map(|d| epoch + Duration::from_secs_f64(d)),
    }
}

/// The run's log folder (the previous run's logs kept) and its two files.
struct LogFiles {
    dir: std::path::PathBuf,
    telemetry: std::fs::File,
    latency: std::fs::File,
}

fn open_logs(cfg: &AgentConfig, prefix: &str) -> Result<LogFiles, String> {
    let dir = cfg.resolve(&cfg.log.dir);
    std::fs::create_dir_all(&dir).map_err(|e| format!("log.dir {}: {e}", dir.display()))?;
    match rotate::previous_run(&dir) {
        Ok(Some(kept)) => spfc_logs::say!(
            "{prefix}: the previous run's logs are in {}",
            kept.display()
        ),
        Ok(None) => {}
        Err(e) => {
            return Err(format!(
                "log.dir {}: keeping the previous run's logs: {e}",
                dir.display()
            ));
        }
    }
    let create = |name: &str| {
        let f = dir.join(name);
        std::fs::File::create(&f).map_err(|e| format!("{}: {e}", f.display()))
    };
    Ok(LogFiles {
        telemetry: create("telemetry.csv")?,
        latency: create(spfc_logs::stages::LOG_FILE_NAME)?,
        dir,
    })
}

/// The control loop's [`Link`], the consensus thread's body (run on its own thread with its
/// latency ring) and the operator-number persister's body.
#[allow(clippy::type_complexity)]
fn formation_link(
    f: FormationSetup,
    me: u32,
    prefix: &str,
    wire: &Arc<WireCounters>,
    stop: &Arc<AtomicBool>,
    epoch: Instant,
) -> Result<
    (
        Link,
        impl FnOnce(ringbuf::HeapProd<Sample>) + Send + 'static,
        impl FnOnce() + Send + 'static,
    ),
    String,
> {
    let (inbox_tx, inbox_rx) = HeapRb::<Inbound>::new(1024).split();
    // Operator: consensus -> persister (stores the number) -> control; stop-all beside them.
    let (taken_tx, taken_rx) = HeapRb::<Taken>::new(8).split();
    let (ops_tx, ops_rx) = HeapRb::<Taken>::new(8).split();
    let stop_all = Arc::new(AtomicU64::new(0));
    let wake = Arc::new(Event::new());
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
    let heartbeat_at = Arc::new(AtomicU64::new(0));
    let link = Link::new(
        &f.formation,
        me,
        inbox_rx,
        (ops_rx, stop_all.clone()),
        tx_sock,
        wire.clone(),
        prefix.to_string(),
    )
    .ok_or_else(|| format!("agent {me} is not in formation {:?}", f.formation.name))?
    .watch_station(heartbeat_at.clone(), f.formation.station_heartbeat);
    let key = f.formation.key.clone();
    let operator = OperatorIn {
        key: f.formation.operator.clone(),
        gate: spfc_core::formation::operator::Gate::new(
            f.operator_last,
            f.formation.clock_tolerance,
        ),
        heartbeat: spfc_core::formation::operator::HeartbeatGate::new(f.formation.clock_tolerance),
        stop_keys: f.formation.stop_keys.clone(),
        stop_gate: spfc_core::formation::operator::HeartbeatGate::new(f.formation.clock_tolerance),
    };
    let persister = {
        let (wake, stop_all, wire, stop) =
            (wake.clone(), stop_all.clone(), wire.clone(), stop.clone());
        let (file, last) = (f.state_file.clone(), f.operator_last);
        move || consensus::persist(taken_rx, wake, stop_all, ops_tx, file, last, wire, stop)
    };
    let out = OperatorOut {
        queue: taken_tx,
        wake,
        stop_all,
        heartbeat_at,
    };
    let (stop, wire) = (stop.clone(), wire.clone());
    let body = move |lat: ringbuf::HeapProd<Sample>| {
        consensus::receive(
            rx_sock, key, me, operator, inbox_tx, out, lat, wire, stop, epoch,
        )
    };
    Ok((link, body, persister))
}

/// Every real-time thread reports first thing; a thread that panicked before reporting is
/// not waited for beyond a second. In rank order.
fn gather_grants(grants: &Grants, n: usize) -> Vec<rt::Grant> {
    let wait_until = Instant::now() + Duration::from_secs(1);
    while grants.iter().filter(|g| g.get().is_some()).count() < n && Instant::now() < wait_until {
        std::thread::sleep(Duration::from_millis(1));
    }
    grants.iter().filter_map(|g| g.get().cloned()).collect()
}
