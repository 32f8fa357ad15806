//! `spfc run --config agent.toml`: one robot's executive against real (or emulated) hardware.

use spfc_agent::{self as executive, RunOptions};
use spfc_config::{self as config, AgentConfig, BodyRef, Model, OiModeSetting, UpAxis};
use spfc_hal::natnet::{self, Client, ClientSettings, Transport};
use spfc_hal::oi;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The agent's configuration file (see docs/reference/agent-file.md).
    #[arg(long)]
    pub config: PathBuf,
    /// Exit once the end of the path is reached (robot stopped, OI left).
    #[arg(long)]
    pub exit_at_end: bool,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Change one key of the agent file (`controller.w_ey=300`) or of its formation file
    /// (`formation_file.gain=1.5`) for this run, checked as the file is (repeatable;
    /// docs/reference/set.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// The NatNet client settings an agent file asks for.
pub fn mocap_settings(cfg: &AgentConfig) -> Result<ClientSettings, String> {
    let m = &cfg.mocap;
    let file = &cfg.source_file;
    let server: SocketAddrV4 = m.server.parse().map_err(|_| {
        format!(
            "{file}: mocap.server = {:?}: expected IPv4 host:port, e.g. \"192.168.1.10:1510\"",
            m.server
        )
    })?;
    // "auto" is 0.0.0.0 to the client: the address of the route to the server.
    let iface: Ipv4Addr = match m.interface.as_str() {
        "auto" => Ipv4Addr::UNSPECIFIED,
        s => s.parse().map_err(|_| {
            format!(
                "{file}: mocap.interface = {s:?}: expected \"auto\" or an IPv4 address of this computer"
            )
        })?,
    };
    let transport = match m.multicast.as_str() {
        "" => Transport::Unicast,
        "auto" => Transport::AsServer {
            data_port: m.data_port,
        },
        s => Transport::Multicast {
            group: s.parse().map_err(|_| {
                format!(
                    "{file}: mocap.multicast = {s:?}: expected \"auto\", an IPv4 multicast group or \"\""
                )
            })?,
            data_port: m.data_port.unwrap_or(natnet::DEFAULT_DATA_PORT),
        },
    };
    let version = match &m.natnet_version {
        None => None,
        Some(v) => Some(
            v.parse::<natnet::Version>()
                .map_err(|e| format!("{file}: mocap.natnet_version = {v:?}: {}", e.0))?,
        ),
    };
    let s = ClientSettings {
        server,
        iface,
        transport,
        version,
        body_id: match cfg.agent.rigid_body {
            Some(BodyRef::Id(i)) => i,
            _ => cfg.agent.id as i32,
        },
        up_axis: match m.up_axis {
            UpAxis::Y => natnet::UpAxis::Y,
            UpAxis::Z => natnet::UpAxis::Z,
        },
        max_jump_m: m.max_jump,
        connect_timeout: std::time::Duration::from_secs_f64(m.connect_timeout),
        ..ClientSettings::default()
    };
    s.validate().map_err(|e| format!("{file}: mocap: {e}"))?;
    Ok(s)
}

/// The serial driver settings an agent file asks for.
pub fn base_settings(cfg: &AgentConfig) -> oi::Settings {
    let model = match cfg.robot.model {
        Model::Create1 => oi::Model::Create1,
        Model::Create2 => oi::Model::Create2,
    };
    let mut s = oi::Settings::new(cfg.resolve(&cfg.robot.port), model);
    s.mode = match cfg.robot.mode {
        OiModeSetting::Safe => oi::ModeRequest::Safe,
        OiModeSetting::Full => oi::ModeRequest::Full,
    };
    s.latch = Duration::from_secs_f64(cfg.safety.command_latch);
    // The wheel base the MPC plans with is the one the wheels are driven with.
    s.wheel_base = Some(cfg.wheel_base());
    s.wheel_gain = cfg.wheel_gain();
    // The serial thread polls between commands; a short read keeps a new command's wait
    // short: a command that arrives while it reads waits at most this (ppoll: ns precision).
    s.read_timeout = Duration::from_secs_f64(cfg.robot.read_timeout_ms / 1000.0);
    s
}

/// The formation member's `rigid_body` (what the station tracks) is the agent's when its
/// agent file names none; both naming different bodies is an error.
fn body_from_formation(
    cfg: &mut AgentConfig,
    f: Option<&spfc_core::formation::Formation>,
) -> Result<(), String> {
    let Some(b) = f
        .and_then(|f| f.member(cfg.agent.id))
        .and_then(|m| m.rigid_body.clone())
    else {
        return Ok(());
    };
    match &cfg.agent.rigid_body {
        None => cfg.agent.rigid_body = Some(b),
        Some(a) if *a == b => {}
        Some(a) => {
            let show = |b: &BodyRef| match b {
                BodyRef::Id(i) => i.to_string(),
                BodyRef::Name(n) => format!("{n:?}"),
            };
            return Err(format!(
                "{}: agent.rigid_body = {}, but the formation file names {} for agent {}: \
                 name the same rigid body in both (or in one)",
                cfg.source_file,
                show(a),
                show(&b),
                cfg.agent.id
            ));
        }
    }
    Ok(())
}

/// Connect to the mocap server, resolving a rigid body name to its id.
pub fn connect_mocap(cfg: &AgentConfig) -> Result<Client, String> {
    let mut settings = mocap_settings(cfg)?;
    // Socket errors say which addresses were asked for (os error 99 alone names none).
    let place = format!(
        "mocap (server {}, interface {}, {})",
        settings.server,
        if settings.iface.is_unspecified() {
            "from the route".to_string()
        } else {
            settings.iface.to_string()
        },
        settings.transport
    );
    let mut client = Client::connect(settings).map_err(|e| format!("{place}: {e}"))?;
    // Reconnect with what was resolved (interface, transport), only the body changed.
    settings = *client.settings();
    if let Some(BodyRef::Name(name)) = &cfg.agent.rigid_body {
        let names = client
            .rigid_body_names(Duration::from_secs(2))
            .map_err(|e| format!("mocap: model definitions: {e}"))?;
        let Some((id, _)) = names.iter().find(|(_, n)| n == name) else {
            let known: Vec<&str> = names.iter().map(|(_, n)| n.as_str()).collect();
            return Err(format!(
                "{}: agent.rigid_body = {name:?}: Motive has no such rigid body (it has {known:?})",
                cfg.source_file
            ));
        };
        settings.body_id = *id;
        client = Client::connect(settings).map_err(|e| format!("{place}: {e}"))?;
    }
    Ok(client)
}

/// What the executive tracks and how: `body 2 (agent.rigid_body = "create2"), multicast
/// 239.255.42.99:1511 on 10.0.0.11 from 10.0.0.2:1510`.
pub fn describe_mocap(cfg: &AgentConfig, s: &ClientSettings) -> String {
    let why = match &cfg.agent.rigid_body {
        Some(BodyRef::Name(n)) => format!("agent.rigid_body = {n:?}"),
        Some(BodyRef::Id(_)) => "agent.rigid_body".to_string(),
        None => "the agent id".to_string(),
    };
    format!(
        "body {} ({why}), {} on {} from {}",
        s.body_id, s.transport, s.iface, s.server
    )
}

/// Write `LOG_DIR/summary.json` (every exit path has one, so a tool never mistakes a failed
/// start for a run that is still going or one that left no trace).
fn write_summary(cfg: &AgentConfig, json: &serde_json::Value) {
    let dir = cfg.resolve(&cfg.log.dir);
    let file = dir.join("summary.json");
    let written =
        std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(&file, json.to_string()));
    if let Err(e) = written {
        spfc_logs::say!("agent{}: {}: {e}", cfg.agent.id, file.display());
    }
}

/// The guardian process (`spfc guard`) watching this one; see `cli/guard.rs`.
struct Guardian {
    child: std::process::Child,
}

impl Guardian {
    /// This process shut the robot down itself: tell the guardian, which then exits quietly.
    fn dismiss(mut self) {
        use std::io::Write;
        if let Some(mut w) = self.child.stdin.take() {
            let _ = w.write_all(super::guard::CLEAN);
        }
        let _ = self.child.wait();
    }
}

fn start_guardian(cfg: &AgentConfig) -> std::io::Result<Guardian> {
    let exe = std::env::current_exe()?;
    let model = match cfg.robot.model {
        Model::Create1 => "create1",
        Model::Create2 => "create2",
    };
    let mut child = std::process::Command::new(exe)
        .arg("guard")
        .arg("--port")
        .arg(cfg.resolve(&cfg.robot.port))
        .args([
            "--model",
            model,
            "--name",
            &format!("agent{}", cfg.agent.id),
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()?;
    // Its first line says whether it holds the port; the executive opens the port only after
    // (exclusively), so wait for it, bounded: a guardian that does not answer still watches.
    let (tx, rx) = std::sync::mpsc::channel();
    if let Some(out) = child.stdout.take() {
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(out), &mut line);
            let _ = tx.send(line);
        });
    }
    let port = cfg.resolve(&cfg.robot.port);
    match rx.recv_timeout(Duration::from_secs(2)) {
        Ok(l) if l == super::guard::HELD => {}
        Ok(l) => spfc_logs::say!(
            "agent{}: warning: the guardian does not hold {} ahead ({}); after a SIGKILL it must open it again, which only root can while another process keeps it open",
            cfg.agent.id,
            port.display(),
            l.trim().trim_start_matches("not held: ")
        ),
        Err(_) => spfc_logs::say!(
            "agent{}: warning: the guardian did not say within 2 s whether it holds {}",
            cfg.agent.id,
            port.display()
        ),
    }
    Ok(Guardian { child })
}

/// Run `work` (a blocking start-up step) on a thread of its own and return its result, or
/// `None` as soon as `stop` is set (Ctrl-C), polled every 20 ms: nothing the robot needs is
/// open yet, so the step is abandoned with the process. A thread that cannot start or ends
/// without an answer is an error, never taken for a stop.
fn until_stopped<T: Send + 'static>(
    stop: &AtomicBool,
    work: impl FnOnce() -> Result<T, String> + Send + 'static,
) -> Option<Result<T, String>> {
    let (tx, rx) = std::sync::mpsc::channel();
    if let Err(e) = std::thread::Builder::new()
        .name("start-up".into())
        .spawn(move || {
            let _ = tx.send(work());
        })
    {
        return Some(Err(format!("start-up thread: {e}")));
    }
    loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(v) => return Some(v),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                if stop.load(std::sync::atomic::Ordering::Relaxed) {
                    return None;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Some(Err("the start-up thread ended without an answer".into()));
            }
        }
    }
}

pub fn run(a: Args) -> ExitCode {
    let (cfg, path, setup) = match prepare(&a) {
        Ok(p) => p,
        Err(code) => return code,
    };
    let stop = Arc::new(AtomicBool::new(false));
    if let Err(code) = install_handlers(&stop) {
        return code;
    }
    let guardian = match start_guardian(&cfg) {
        Ok(g) => g,
        Err(e) => {
            spfc_logs::say!("agent{}: cannot start the guardian: {e}", cfg.agent.id);
            spfc_logs::say::flush(Duration::from_secs(1));
            return ExitCode::from(1);
        }
    };
    let connecting = cfg.clone();
    let client = match until_stopped(&stop, move || connect_mocap(&connecting)) {
        None => {
            guardian.dismiss();
            write_summary(
                &cfg,
                &serde_json::json!({"faulted": false, "steps": 0, "ended": "stopped while waiting for Motive"}),
            );
            spfc_logs::say!(
                "agent{}: stopped while waiting for Motive at {}; the robot was not started",
                cfg.agent.id,
                cfg.mocap.server
            );
            spfc_logs::say::flush(Duration::from_secs(1));
            return ExitCode::SUCCESS;
        }
        Some(Ok(c)) => c,
        Some(Err(e)) => {
            guardian.dismiss();
            write_summary(
                &cfg,
                &serde_json::json!({"faulted": true, "steps": 0, "error": e}),
            );
            spfc_logs::say!("agent{}: {e}", cfg.agent.id);
            spfc_logs::say::flush(Duration::from_secs(1));
            return ExitCode::from(1);
        }
    };
    let bs = base_settings(&cfg);
    let opts = RunOptions {
        exit_at_end: a.exit_at_end,
        duration: a.duration,
    };
    spfc_logs::say!(
        "agent{}: running: path {}, period {} s, robot {}, mocap {}",
        cfg.agent.id,
        path.as_ref()
            .map_or("from the planner".to_string(), |p| format!(
                "{:.2} m",
                p.length()
            )),
        cfg.controller.period,
        bs.port.display(),
        describe_mocap(&cfg, client.settings())
    );
    let report = executive::run(
        &cfg,
        path,
        move || oi::Create::open(bs.clone()),
        client,
        setup,
        stop,
        opts,
    );
    // executive::run returned: its serial thread has shut the robot down (or never opened it),
    // so the guardian may go without touching the port.
    guardian.dismiss();
    let report = match report {
        Ok(r) => r,
        Err(e) => {
            write_summary(
                &cfg,
                &serde_json::json!({"faulted": true, "steps": 0, "error": e}),
            );
            spfc_logs::say!("agent{}: {e}", cfg.agent.id);
            spfc_logs::say::flush(Duration::from_secs(1));
            return ExitCode::from(1);
        }
    };
    report_done(&cfg, &report, &a.set);
    spfc_logs::say::flush(Duration::from_secs(1));
    if report.faulted {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// The agent file, its path and its formation set-up (socket bound, operator number read);
/// a problem is a usage error (exit 2), a socket that cannot be bound exit 1.
fn prepare(
    a: &Args,
) -> Result<
    (
        AgentConfig,
        Option<spfc_core::path::Path>,
        Option<executive::FormationSetup>,
    ),
    ExitCode,
> {
    use config::set::{self, Target};
    let sets = match set::parse_all(&a.set) {
        Ok(s) => s,
        Err(e) => return Err(super::usage_error(e)),
    };
    if let Some(s) = sets.iter().find(|s| s.target == Target::Scenario) {
        return Err(super::usage_error(format!(
            "--set {}: spfc run reads no scenario file; allowed: agent file keys \
             (controller.w_ey=300) and formation file keys (formation_file.gain=1.5)",
            s.typed
        )));
    }
    let cfg = match config::load_with(&a.config, &set::of(&sets, Target::Agent)) {
        Ok(c) => c,
        Err(e) => return Err(super::usage_error(e)),
    };
    let path = match config::build_path(&cfg) {
        Ok(p) => p,
        Err(e) => return Err(super::usage_error(e)),
    };
    for s in &sets {
        eprintln!("agent{}: --set {}", cfg.agent.id, s.typed);
    }
    let formation = match config::load_formation_with(
        &cfg,
        path.as_ref(),
        &set::of(&sets, Target::FormationFile),
    ) {
        Ok(f) => f,
        Err(e) => return Err(super::usage_error(e)),
    };
    let mut cfg = cfg;
    if let Err(e) = body_from_formation(&mut cfg, formation.as_ref()) {
        return Err(super::usage_error(e));
    }
    if path.is_none() && formation.is_none() {
        return Err(super::usage_error(format!(
            "{}: path.source = \"planner\": needs a [formation] (the planner's messages are authenticated with its key)",
            cfg.source_file
        )));
    }
    let setup = match (&cfg.formation, formation) {
        (Some(sec), Some(f)) => {
            let addr = match sec.bind_addr(&cfg.source_file, &f, cfg.agent.id) {
                Ok(a) => a,
                Err(e) => return Err(super::usage_error(e)),
            };
            let socket = match std::net::UdpSocket::bind(addr) {
                Ok(s) => s,
                Err(e) => {
                    spfc_logs::say!("agent{}: consensus socket {addr}: {e}", cfg.agent.id);
                    return Err(ExitCode::from(1));
                }
            };
            let state_file = cfg
                .resolve(sec.state_dir.as_deref().unwrap_or(&cfg.log.dir))
                .join("operator.last");
            let operator_last = match config::operator_number::load_operator_number(&state_file) {
                Ok(n) => n,
                Err(e) => return Err(super::usage_error(e)),
            };
            if f.test_keys {
                eprintln!(
                    "agent{}: warning: formation {:?} uses test keys (test_keys = true): anyone \
                     with the spfc repository can command it; for a real lab run `spfc keygen`",
                    cfg.agent.id, f.name
                );
            }
            Some(executive::FormationSetup {
                formation: f,
                latency: sec.latency,
                socket,
                state_file,
                operator_last,
            })
        }
        _ => None,
    };
    Ok((cfg, path, setup))
}

/// SIGINT, SIGTERM, SIGHUP and SIGQUIT set `stop`; a panic sets it before anything is said.
fn install_handlers(stop: &Arc<AtomicBool>) -> Result<(), ExitCode> {
    // A dropped ssh session (SIGHUP) or Ctrl-\\ (SIGQUIT) ends the run like SIGTERM: robot
    // stopped, OI left, logs and summary.json written. SIGPIPE is already ignored by Rust's
    // runtime, and nothing here writes to stderr except through `say!`.
    use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};
    for sig in [SIGINT, SIGTERM, SIGHUP, SIGQUIT] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            spfc_logs::say!("spfc run: cannot install signal handler: {e}");
            return Err(ExitCode::from(1));
        }
    }
    // A panic anywhere stops the robot before anything is reported: the flag first (the control
    // loop turns it into a stop command within a period), then the message.
    {
        let stop = stop.clone();
        std::panic::set_hook(Box::new(move |info| {
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
            spfc_logs::say!("spfc run: {info}; stopping the robot");
        }));
    }
    Ok(())
}

/// The run's end in words, and `summary.json`.
fn report_done(cfg: &AgentConfig, report: &executive::RunReport, sets: &[String]) {
    spfc_logs::say!(
        "agent{}: done: {} steps, {} overruns, {} telemetry rows, {} dropped samples, {} dropped commands, last: {}",
        cfg.agent.id,
        report.steps,
        report.overruns,
        report.telemetry_rows,
        report.dropped_samples,
        report.dropped_commands,
        report.last_reason.map_or("none", |r| r.as_str())
    );
    if let Some(c) = report.consensus {
        spfc_logs::say!(
            "agent{}: consensus: {} accepted, rejected: {} bad MAC, {} unknown agent, {} not a neighbour, {} replayed, {} other path, {} non-finite; {} timeouts, {} rejoins",
            cfg.agent.id,
            c.accepted,
            c.bad_mac,
            c.unknown_agent,
            c.not_neighbour,
            c.replay,
            c.other_path,
            c.non_finite,
            c.timeouts,
            c.rejoins
        );
    }
    let summary = cfg.resolve(&cfg.log.dir).join("summary.json");
    let mut json = report.to_json();
    // The overrides as typed, so a run's summary says how it differed from its file.
    json["settings"] = serde_json::json!({ "set": sets, "config": cfg.source_file });
    if let Err(e) = std::fs::write(&summary, json.to_string()) {
        spfc_logs::say!("agent{}: {}: {e}", cfg.agent.id, summary.display());
    }
    for s in &report.latency {
        spfc_logs::say!(
            "agent{}: latency {:<20} n={:<6} p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us",
            cfg.agent.id,
            s.stage.tag(),
            s.count,
            s.p50_us,
            s.p99_us,
            s.max_us
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configured_wheel_base_reaches_the_driver() {
        let text = "[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\nwheel_base = 0.3\n\
                    [path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n";
        let cfg = config::parse("a.toml", text).unwrap();
        assert_eq!(base_settings(&cfg).wheel_base, Some(0.3));
        assert_eq!(cfg.mpc_params().wheel_base, 0.3);
    }

    #[test]
    fn the_formation_names_the_rigid_body_unless_the_agent_file_does_otherwise() {
        use spfc_config::BodyRef;
        let text = include_str!("../../config/triangle/formation.toml").replacen(
            "[agents.2]",
            "[agents.2]\nrigid_body = \"create2\"",
            1,
        );
        let f =
            spfc_core::formation::Formation::parse("f.toml", &text, spfc_wire::Key::new(&[1; 32]))
                .unwrap();
        let agent = |id: u32, body: &str| {
            let t = format!(
                "[agent]\nid = {id}\n{body}[robot]\nport = \"/dev/null\"\n\
                             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n"
            );
            config::parse("a.toml", &t).unwrap()
        };
        let mut c = agent(2, "");
        body_from_formation(&mut c, Some(&f)).unwrap();
        assert_eq!(c.agent.rigid_body, Some(BodyRef::Name("create2".into())));
        assert_eq!(mocap_settings(&agent(1, "")).unwrap().body_id, 1);
        let mut c = agent(2, "rigid_body = \"create2\"\n");
        body_from_formation(&mut c, Some(&f)).unwrap();
        let mut c = agent(2, "rigid_body = 5\n");
        let e = body_from_formation(&mut c, Some(&f)).unwrap_err();
        assert!(
            e.contains("agent.rigid_body = 5, but") && e.contains("\"create2\" for agent 2"),
            "{e}"
        );
        // Agent 1: the formation names nothing; the agent file's choice stands.
        let mut c = agent(1, "rigid_body = 9\n");
        body_from_formation(&mut c, Some(&f)).unwrap();
        assert_eq!(c.agent.rigid_body, Some(BodyRef::Id(9)));
    }
}
