//! Bringing the lab up: ports, the network namespaces, the optional recorder, the formation
//! and agent files, the emulator, one `spfc run` per robot, the station, and the planner's
//! path; then the forgers a run asks for.

use super::{DemoOptions, Procs, forge, log_tail, netns, record, setup, spfc_exe, wait_ready};
use crate::scenario::Scenario;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The planner's start ~4 s after the emulator: agents start, connect, get the path. The
/// formation starts then or, forming before the start, once every robot is in its slot.
const START_IN_S: f64 = 4.0;

/// A lab that is up. Fields drop in order: the processes before the namespaces they run in.
pub struct Launched {
    /// The emulator first, then one agent per formation member, in formation order.
    pub procs: Procs,
    pub net: Option<lab_emu::net::NetLab>,
    pub recorder: Option<record::Recorder>,
    pub station: Option<crate::station::Running>,
    /// `spfc-bridge`, when asked for (`out/bridge.log`, `out/bridge.json`).
    pub bridge: Option<std::process::Child>,
    pub agent_files: Vec<PathBuf>,
    /// Every agent's consensus address, in formation order.
    pub addrs: Vec<SocketAddr>,
    pub emu_t0: Instant,
    /// `emu_t0` as Unix ns.
    pub emu_t0_unix_ns: u64,
    pub emu_log: PathBuf,
    /// The emulator's stdin: the start is announced there (`lab-emu --faults-after-start`).
    pub emu_stdin: Option<std::process::ChildStdin>,
    /// The planner's start instant on the emulator's clock (s).
    pub planned_start_emu_s: f64,
    /// When the path went out, on the emulator's clock (s): forming starts then.
    pub path_sent_emu_s: f64,
    /// The synchronised start on the emulator's clock (s), once an agent's log has said when
    /// it came ([`Launched::note_start`]).
    pub actual_start_emu_s: Option<f64>,
}

impl Launched {
    /// The synchronised start on the emulator's clock (s): the actual one once known, the
    /// planned one before.
    pub fn start_emu_s(&self) -> f64 {
        self.actual_start_emu_s.unwrap_or(self.planned_start_emu_s)
    }

    /// Whether an agent has reported the start.
    pub fn started(&self) -> bool {
        self.actual_start_emu_s.is_some()
    }

    /// Learn the actual start from the agents' logs (the earliest start line: the start spreads
    /// through the graph within a period or two), and announce it to the emulator, whose
    /// scripted faults count from it. Returns whether the start is known.
    pub fn note_start(&mut self, logs: &[PathBuf]) -> bool {
        if self.started() {
            return true;
        }
        let first = logs
            .iter()
            .filter_map(|f| spfc_logs::start::find(&std::fs::read_to_string(f).ok()?))
            .min();
        let Some(unix_ns) = first else {
            return false;
        };
        self.actual_start_emu_s = Some((unix_ns as f64 - self.emu_t0_unix_ns as f64) / 1e9);
        if let Some(w) = &mut self.emu_stdin {
            use std::io::Write;
            if let Err(e) = writeln!(w, "start {unix_ns}").and_then(|_| w.flush()) {
                eprintln!("spfc demo: cannot tell lab-emu the start: {e}");
            }
        }
        true
    }
}

/// Bring the lab of scenario `s` up in `out`.
pub fn launch(s: &Scenario, o: &DemoOptions, out: &Path) -> Result<Launched, String> {
    let n = s.formation.members().len();
    let mut ports = setup::Ports::pick(n).map_err(|e| format!("ports: {e}"))?;
    let net = match &o.netns {
        Some(no) => Some(netns::create(n, no, o.seed, &mut ports.hosts)?),
        None => None,
    };
    let recorder = match o.record_replay {
        true if net.is_some() => {
            return Err("--record-replay runs on loopback only (not with --netns)".into());
        }
        true => Some(start_recorder(&mut ports)?),
        false => None,
    };
    setup::write_formation(s, &ports, out).map_err(|e| format!("formation: {e}"))?;
    if o.station.is_some() && o.bridge.is_some() {
        return Err(
            "--station and --bridge: the bridge takes the station's place (the agents' \
                    state address); run one of them"
                .into(),
        );
    }
    if o.bridge.is_some() && o.netns.is_some() {
        return Err("--bridge runs on loopback only (not with --netns)".into());
    }
    if o.station.is_some() || o.bridge.is_some() {
        super::station_in_formation(s, out)?;
    }
    let agent_files =
        setup::write_agents(s, &ports, out).map_err(|e| format!("agent files: {e}"))?;
    let emu_t0 = Instant::now();
    let emu_t0_unix_ns = spfc_hal::clock::unix_ns();
    let emu_log = out.join("lab-emu.log");
    let mut procs = Procs(Vec::new());
    let emu_stdin = start_emulator(s, o, &ports, out, &emu_log, net.as_ref(), &mut procs)?;
    start_agents(s, out, &agent_files, net.as_ref(), &mut procs)?;
    // Give the agents a moment to bind their sockets and start the robots, then plan.
    std::thread::sleep(Duration::from_millis(1500));
    // Up before the plan goes out, so the station hears it (and draws it) too. Kept to the end
    // of the run: dropping it would not stop its threads, `shutdown` does.
    let station = match o.station {
        Some(http) => Some(super::start_station(out, &ports, http, emu_t0_unix_ns)?),
        None => None,
    };
    let bridge = match &o.bridge {
        Some(b) => Some(start_bridge(b, out, &ports)?),
        None => None,
    };
    let remaining = (START_IN_S - emu_t0.elapsed().as_secs_f64()).max(1.0);
    let path_sent_emu_s = emu_t0.elapsed().as_secs_f64();
    match &net {
        // The planner is a machine on the lab network too: it sends from the emulator's host.
        Some(l) => {
            let (path, files) = (s.path.clone(), agent_files.clone());
            lab_emu::net::ns::within(&l.emu.ns, move || {
                crate::operator::send_path(&path, &files, remaining, None)
                    .map_err(std::io::Error::other)
            })
            .map_err(|e| e.to_string())?;
        }
        None => {
            crate::operator::send_path(&s.path, &agent_files, remaining, None)?;
        }
    }
    let planned_start_emu_s = path_sent_emu_s + remaining;
    let addrs = ports
        .agents
        .iter()
        .zip(&ports.hosts.agents)
        .map(|(p, h)| SocketAddr::from((*h, *p)))
        .collect();
    Ok(Launched {
        procs,
        net,
        recorder,
        station,
        bridge,
        agent_files,
        addrs,
        emu_t0,
        emu_t0_unix_ns,
        emu_log,
        emu_stdin,
        planned_start_emu_s,
        path_sent_emu_s,
        actual_start_emu_s: None,
    })
}

/// `--record-replay`: a relay per agent that records what reaches it (the formation file
/// names the relays' ports).
fn start_recorder(ports: &mut setup::Ports) -> Result<record::Recorder, String> {
    let socks: Vec<std::net::UdpSocket> = (0..ports.agents.len())
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()
        .map_err(|e| format!("recorder: {e}"))?;
    ports.relays = socks
        .iter()
        .map(|s| s.local_addr().map(|a| a.port()))
        .collect::<Result<_, _>>()
        .map_err(|e| format!("recorder: {e}"))?;
    let to = ports
        .agents
        .iter()
        .map(|p| SocketAddr::from(([127, 0, 0, 1], *p)))
        .collect();
    Ok(record::Recorder::start(socks, to))
}

fn start_emulator(
    s: &Scenario,
    o: &DemoOptions,
    ports: &setup::Ports,
    out: &Path,
    emu_log: &Path,
    net: Option<&lab_emu::net::NetLab>,
    procs: &mut Procs,
) -> Result<Option<std::process::ChildStdin>, String> {
    let mut emu_args = setup::lab_emu_args(s, ports, out, o.seed);
    // Held: the emulator runs for a day (the demo ends it on Ctrl-C).
    if o.hold
        && let Some(i) = emu_args.iter().position(|a| a == "--duration")
    {
        emu_args[i + 1] = "86400".into();
    }
    let mut emu_cmd = Command::new(spfc_exe());
    emu_cmd
        .args(emu_args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(emu_log).map_err(|e| e.to_string())?);
    if let Some(l) = net {
        netns::enter_on_spawn(&mut emu_cmd, netns::open(&l.emu)?);
    }
    let mut emu = emu_cmd.spawn().map_err(|e| format!("lab-emu: {e}"))?;
    let stdin = emu.stdin.take();
    let ready = wait_ready(&mut emu, emu_log, "lab-emu", Duration::from_secs(10));
    procs.0.push(emu);
    ready.map_err(|e| format!("{e}\n{}", log_tail(emu_log, 10)))?;
    Ok(stdin)
}

fn start_agents(
    s: &Scenario,
    out: &Path,
    agent_files: &[PathBuf],
    net: Option<&lab_emu::net::NetLab>,
    procs: &mut Procs,
) -> Result<(), String> {
    for (i, (m, f)) in s.formation.members().iter().zip(agent_files).enumerate() {
        let log = std::fs::File::create(out.join(format!("agent{}.log", m.id)))
            .map_err(|e| e.to_string())?;
        let mut cmd = Command::new(spfc_exe());
        cmd.args(["run", "--config"])
            .arg(f)
            .current_dir(out)
            .stdout(Stdio::null())
            .stderr(log);
        if let Some(l) = net {
            netns::enter_on_spawn(&mut cmd, netns::open(&l.agents[i])?);
        }
        let child = cmd
            .spawn()
            .map_err(|e| format!("spfc run agent {}: {e}", m.id))?;
        procs.0.push(child);
    }
    Ok(())
}

/// The forgers a run asks for (`--spoof`, `--replay`, `--forge-operator`), each a thread.
pub struct Forgers {
    stop: Arc<AtomicBool>,
    spoof: Option<JoinHandle<u64>>,
    replay: Option<JoinHandle<u64>>,
    operator: Option<JoinHandle<u64>>,
}

/// Datagrams each forger sent.
#[derive(Debug, Clone, Copy, Default)]
pub struct Forged {
    pub spoofed: u64,
    pub replayed: u64,
    pub operator: u64,
}

impl Forgers {
    pub fn start(s: &Scenario, o: &DemoOptions, out: &Path, l: &Launched) -> Forgers {
        let stop = Arc::new(AtomicBool::new(false));
        let ns = || l.net.as_ref().and_then(|n| netns::open(&n.emu).ok());
        let spawn = |kind, to: Vec<SocketAddr>, hz| forge::spawn(kind, to, hz, ns(), stop.clone());
        let spoof = o
            .spoof_hz
            .map(|hz| spawn(forge::Kind::WrongKey, l.addrs.clone(), hz));
        let replay = o.replay_hz.map(|hz| {
            // Agent 1's message from before it started (so older than anything it sends),
            // sent from one second after the start on, when every neighbour has its newer ones.
            let kind = forge::Kind::Replay {
                key: s.formation.key.clone(),
                sequence: spfc_hal::clock::unix_ns(),
                path_hash: spfc_core::formation::path_hash(&s.path),
                from: l.emu_t0 + Duration::from_secs_f64(l.start_emu_s() + 1.0),
            };
            let others = s.formation.members().iter().zip(&l.addrs);
            let to = others.filter(|(m, _)| m.id != 1).map(|(_, a)| *a).collect();
            spawn(kind, to, hz)
        });
        let operator = o.forge_operator_hz.map(|hz| {
            let group = std::fs::read_to_string(out.join("formation.key"))
                .ok()
                .and_then(|t| spfc_wire::parse_hex32(&t).ok())
                .unwrap_or([0; 32]);
            spawn(forge::Kind::Operator { group }, l.addrs.clone(), hz)
        });
        Forgers {
            stop,
            spoof,
            replay,
            operator,
        }
    }

    /// Stop every forger and count what it sent.
    pub fn finish(self) -> Forged {
        self.stop.store(true, Ordering::SeqCst);
        let join = |h: Option<JoinHandle<u64>>| h.and_then(|h| h.join().ok()).unwrap_or(0);
        Forged {
            spoofed: join(self.spoof),
            replayed: join(self.replay),
            operator: join(self.operator),
        }
    }
}

/// `spfc-bridge` (beside this executable) on the run's formation and mocap stream, up before
/// the plan goes out so it hears it: it says so by writing `out/bridge.json`.
fn start_bridge(
    b: &super::BridgeOptions,
    out: &Path,
    ports: &setup::Ports,
) -> Result<std::process::Child, String> {
    let exe = spfc_exe().with_file_name("spfc-bridge");
    let info = out.join("bridge.json");
    let log = std::fs::File::create(out.join("bridge.log")).map_err(|e| e.to_string())?;
    let mut cmd = Command::new(&exe);
    cmd.arg("--formation")
        .arg(out.join("formation.toml"))
        .args(["--connect", &b.connect])
        .arg("--mocap")
        .arg(format!("{}:{}", ports.hosts.emu, ports.mocap_command))
        .args(["--mocap-data-port", &ports.mocap_data.to_string()])
        .arg("--info")
        .arg(&info)
        .current_dir(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log);
    if let Some(f) = b.foxglove {
        cmd.arg("--foxglove").arg(f.to_string());
    }
    let mut child = cmd.spawn().map_err(|e| {
        format!(
            "{}: {e} (build it: cargo build --release -p spfc-bridge)",
            exe.display()
        )
    })?;
    let t0 = Instant::now();
    while !info.exists() {
        if let Ok(Some(st)) = child.try_wait() {
            return Err(format!(
                "spfc-bridge exited ({st}):\n{}",
                super::log_tail(&out.join("bridge.log"), 10)
            ));
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            let _ = child.wait();
            return Err("spfc-bridge did not come up within 20 s (out/bridge.log)".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    eprintln!("spfc demo: spfc-bridge up (out/bridge.log)");
    Ok(child)
}

/// SIGTERM the bridge (it withdraws its ROS 2 node) and reap it; killed after 5 s.
pub fn stop_bridge(mut b: std::process::Child) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(b.id() as i32, libc::SIGTERM) };
    let t0 = Instant::now();
    while b.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = b.kill();
    let _ = b.wait();
}
