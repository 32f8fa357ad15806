//! `spfc demo`: a formation scenario in real time on the emulated lab — one `spfc lab-emu`
//! (Creates on pseudo-terminals + the NatNet stream) and one `spfc run` per robot, as N
//! netbooks would run it; the path comes from the central planner (`plan --send`).

pub mod collect;
pub mod forge;
mod launch;
pub mod netns;
pub mod operator;
pub mod out_dir;
pub mod realtime;
pub mod record;
pub mod report;
pub mod setup;
pub mod soak;
mod watch;

pub use report::{table, thesis_row};

use crate::metrics::{self, Hold, Metrics};
use crate::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of one demo run.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub out: PathBuf,
    pub seed: u64,
    /// Send forged (unauthenticated) state messages to every agent at this rate (Hz).
    pub spoof_hz: Option<f64>,
    /// Replay an old authentic state message of agent 1 to the others at this rate (Hz).
    pub replay_hz: Option<f64>,
    /// Send stop-all, resume and plans forged with the group key to every agent (Hz).
    pub forge_operator_hz: Option<f64>,
    /// Record every datagram to the agents and play it all back once parked ([`record`]).
    pub record_replay: bool,
    pub quiet: bool,
    /// Every process in a network namespace of its own, robots behind impaired links.
    pub netns: Option<netns::NetnsOptions>,
    /// Also run the lab station (`spfc station`), its page served here.
    pub station: Option<std::net::SocketAddr>,
    /// Keep the lab running after the path (until Ctrl-C), so goals can be set from the page.
    pub hold: bool,
    /// Also run `spfc-bridge` (the lab's ROS 2 face) in the station's place.
    pub bridge: Option<BridgeOptions>,
}

/// `spfc demo --bridge`: the Zenoh endpoint of the ROS 2 lab's router, and where Foxglove
/// live is served (if anywhere).
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    pub connect: String,
    pub foxglove: Option<std::net::SocketAddr>,
}

struct Procs(Vec<Child>);

impl Procs {
    fn signal_all(&mut self, sig: i32) {
        for c in &mut self.0 {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(c.id() as i32, sig) };
        }
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spfc_exe() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| PathBuf::from("spfc"))
}

/// Wait until `log` (the child's stderr) says "ready".
fn wait_ready(child: &mut Child, log: &Path, what: &str, limit: Duration) -> Result<(), String> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if std::fs::read_to_string(log).is_ok_and(|t| t.contains("ready")) {
            return Ok(());
        }
        if child.try_wait().ok().flatten().is_some() {
            return Err(format!(
                "{what} exited before it was ready (see {})",
                log.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(format!(
        "{what} not ready within {limit:?} (see {})",
        log.display()
    ))
}

/// What a demo run produced: its metrics and whether the run really happened as planned.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub metrics: Metrics,
    /// Why the run is not a whole one (an agent died or never drove, Ctrl-C); empty = complete.
    pub incomplete: Vec<String>,
    /// Stopped by SIGINT/SIGTERM before the end.
    pub interrupted: bool,
    /// The output folder, absolute.
    pub out: PathBuf,
    /// The processes' real time and the agents' steady-state latency, as printed.
    pub realtime: String,
    /// The forming phase, as printed.
    pub forming: String,
}

impl Outcome {
    pub fn complete(&self) -> bool {
        self.incomplete.is_empty()
    }
}

/// Run the scenario; returns its metrics (also written to `out/metrics.json`, with
/// `"complete"` and the reasons when it is not).
pub fn run(s: &Scenario, o: &DemoOptions, stop: Arc<AtomicBool>) -> Result<Outcome, String> {
    let out = &out_dir::prepare(&o.out)?;
    let mut lab = launch::launch(s, o, out)?;
    let forgers = launch::Forgers::start(s, o, out, &lab);
    let watched = watch::watch(s, o, out, &mut lab, &stop)?;
    if let Some(r) = lab.station.take() {
        r.shutdown();
    }
    if let Some(b) = lab.bridge.take() {
        launch::stop_bridge(b);
    }
    // A run that did not happen as planned says so, with the evidence, before anything else.
    let interrupted = stop.load(Ordering::Relaxed);
    let incomplete = watched.incomplete(s, out, &lab.emu_log, interrupted);
    let forged = forgers.finish();
    let links = stop_lab(&mut lab);
    let (m, realtime, forming) = results(s, o, out, lab, watched, forged, links, &incomplete)?;
    Ok(Outcome {
        metrics: m,
        incomplete,
        interrupted,
        out: out.clone(),
        realtime,
        forming,
    })
}

/// Stop the agents (each stops its robot and leaves the OI), then the emulator; returns the
/// network's link counters (`--netns`).
fn stop_lab(lab: &mut launch::Launched) -> Option<Vec<lab_emu::net::LinkStats>> {
    let mut agents = Procs(lab.procs.0.split_off(1));
    agents.signal_all(libc::SIGTERM);
    let t0 = Instant::now();
    for c in &mut agents.0 {
        while c.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    lab.procs.signal_all(libc::SIGTERM);
    drop(agents);
    drop(std::mem::replace(&mut lab.procs, Procs(Vec::new())));
    lab.net.as_mut().map(|l| l.finish())
}

/// The run's metrics, plots, `lab.mcap` and `metrics.json`; returns the metrics, the
/// real-time summary and the forming line as printed.
#[allow(clippy::too_many_arguments)]
fn results(
    s: &Scenario,
    o: &DemoOptions,
    out: &Path,
    lab: launch::Launched,
    mut watched: watch::Watch,
    forged: launch::Forged,
    links: Option<Vec<lab_emu::net::LinkStats>>,
    incomplete: &[String],
) -> Result<(Metrics, String, String), String> {
    let (start_emu_s, planned_start_emu_s) = (lab.start_emu_s(), lab.planned_start_emu_s);
    let (started, path_sent_emu_s) = (lab.started(), lab.path_sent_emu_s);
    let params = agent_params(&lab.agent_files[0])?;
    drop(lab.net);
    let traces = collect::traces(s, out, &params);
    let hold = s.faults.iter().find(|f| f.kind == "hold").map(|f| Hold {
        agent: f.agent,
        from_s: start_emu_s + f.from,
        to_s: start_emu_s + f.to,
    });
    let mut m = metrics::compute(&s.name, &s.path, &traces, start_emu_s, s.formed_after, hold);
    if let Some(h) = &mut m.failure
        && let Some(r) = &mut h.rejoin_s
    {
        *r = r.max(0.0);
    }
    if let Err(e) = crate::plots::write_all(out, s, &traces, &collect::series(s, out)) {
        eprintln!("spfc demo: plots: {e}");
    }
    if let Err(e) = crate::recording::write_demo(out, s) {
        eprintln!("spfc demo: lab.mcap: {e}");
    }
    let mut json = serde_json::to_value(&m).map_err(|e| e.to_string())?;
    json["spoofed_messages"] = serde_json::json!(forged.spoofed);
    json["replayed_messages"] = serde_json::json!(forged.replayed);
    json["forged_operator_messages"] = serde_json::json!(forged.operator);
    json["settings"] = crate::scenario::settings::record(s, o.seed);
    json["start_emu_s"] = serde_json::json!(start_emu_s);
    json["planned_start_emu_s"] = serde_json::json!(planned_start_emu_s);
    // Forming before the start, as `spfc sim` reports it: from the path's
    // arrival (the robots were placed before) to the synchronised start.
    let (forming_s, timed_out) = (
        started.then_some(start_emu_s - path_sent_emu_s),
        forming_timed_out(s, out),
    );
    json["forming"] = serde_json::json!({
        "duration_s": forming_s,
        "timed_out_agents": timed_out,
    });
    let forming = format!(
        "forming: {} from the path to the synchronised start{}\n",
        forming_s.map_or("no start".into(), |f| format!("{f:.1} s")),
        match timed_out.as_slice() {
            [] => String::new(),
            ids => format!("; agent(s) {ids:?} NOT in their slot (forming timed out)"),
        }
    );
    json["killed"] = serde_json::json!(watched.killed);
    json["operator"] = watched.operator.finish();
    json["replay_recording"] = watched.replay_report;
    if let Some(r) = lab.recorder {
        r.finish();
    }
    json["complete"] = serde_json::json!(incomplete.is_empty());
    json["incomplete"] = serde_json::json!(incomplete);
    json["consensus"] = serde_json::json!(consensus_counters(s, out));
    // Memory and descriptors from 30 s on (start-up allocations done); latency per minute.
    json["processes"] = watched.monitor.report(start_emu_s + 30.0);
    json["latency_e2e_by_minute"] = serde_json::json!(
        s.formation
            .members()
            .iter()
            .map(|m| serde_json::json!({
                "id": m.id,
                "minutes": soak::latency_by_minute(&out.join(format!("agent{}/latency.hlog", m.id))),
            }))
            .collect::<Vec<_>>()
    );
    // Steady state: from the formation's start (agents start ~1 s after the emulator, so this
    // is a few seconds into their own clocks, after the phase lock has converged).
    let (rt_json, rt_text) = realtime::report(
        &watched.rt_snapshot.unwrap_or_default(),
        out,
        start_emu_s + 2.0,
    );
    json["realtime"] = rt_json;
    if let (Some(no), Some(links)) = (&o.netns, &links) {
        json["network"] = netns::report(no, links);
    }
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|e| format!("metrics.json: {e}"))?;
    Ok((m, rt_text, forming))
}

/// The agents whose log says they started out of their slot (forming timed out).
fn forming_timed_out(s: &Scenario, out: &Path) -> Vec<u32> {
    s.formation
        .members()
        .iter()
        .filter(|m| {
            std::fs::read_to_string(out.join(format!("agent{}.log", m.id)))
                .is_ok_and(|t| t.contains(spfc_logs::start::NOT_IN_SLOT))
        })
        .map(|m| m.id)
        .collect()
}

/// (operator datagrams, distinct ones) among `rec`: the station repeats each byte for byte.
fn operator_datagrams(rec: &[Vec<u8>]) -> (usize, usize) {
    let op: Vec<&Vec<u8>> = rec
        .iter()
        .filter(|d| d.len() > 5 && matches!(d[5], spfc_wire::KIND_PATH | spfc_wire::KIND_COMMAND))
        .collect();
    let mut distinct = op.clone();
    distinct.sort();
    distinct.dedup();
    (op.len(), distinct.len())
}

/// Per sending agent, how many of its recorded state messages acknowledge a stop-all
/// (`OPERATOR_STOP`), decoded with the run's group key.
fn stop_acks(rec: &record::Recording, out: &Path) -> serde_json::Value {
    let Ok(f) = spfc_config::read_formation(&out.join("formation.toml")) else {
        return serde_json::Value::Null;
    };
    let mut acks = std::collections::BTreeMap::<u32, u64>::new();
    for d in rec.iter().flatten() {
        if let Ok(m) = spfc_wire::message::Repr::parse_bytes(d, &f.key)
            && m.status.contains(spfc_wire::message::Status::OPERATOR_STOP)
        {
            *acks.entry(m.agent).or_default() += 1;
        }
    }
    serde_json::json!(acks)
}

/// The `--record-replay` phase, with the formation parked at the end: play the recording back
/// to every agent, restart one agent (agent 2, or the only one) with its state folder kept and
/// a log folder of its own (`agentN-restart/`), play it back again. Returns what was played
/// when, for metrics.json.
fn replay_phase(
    rec: &record::Recorder,
    s: &Scenario,
    out: &Path,
    agent_files: &[PathBuf],
    procs: &mut Procs,
    emu_t0: Instant,
    to: &[std::net::SocketAddr],
) -> Result<serde_json::Value, String> {
    let recording = rec.freeze();
    let emu = || emu_t0.elapsed().as_secs_f64();
    // Parked is standing: the agents say end_of_path when they command the stop, and the
    // emulated wheels still brake for a while after (`--wheel-accel`), which a replay would
    // be blamed for. Bounded: a robot that never stands is the replay check's to report.
    let t = Instant::now();
    while !standing(s.formation.members().len(), out) && t.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let first = emu();
    record::play(&recording, to).map_err(|e| format!("replay: {e}"))?;
    std::thread::sleep(Duration::from_millis(1500));
    let idx = 1.min(s.formation.members().len() - 1);
    let id = s.formation.members()[idx].id;
    let child = &mut procs.0[1 + idx];
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t = Instant::now();
    while child.try_wait().ok().flatten().is_none() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let log_dir = out.join(format!("agent{id}"));
    let text = std::fs::read_to_string(&agent_files[idx]).map_err(|e| e.to_string())?;
    let text = text
        .replace(
            &format!("dir = \"{}\"", log_dir.display()),
            &format!("dir = \"{}-restart\"", log_dir.display()),
        )
        .replace(
            "file = \"formation.toml\"\n",
            &format!(
                "file = \"formation.toml\"\nstate_dir = \"{}\"\n",
                log_dir.display()
            ),
        );
    let restart_file = out.join(format!("agent{id}.restart.toml"));
    std::fs::write(&restart_file, text).map_err(|e| e.to_string())?;
    let log = std::fs::File::create(out.join(format!("agent{id}.restart.log")))
        .map_err(|e| e.to_string())?;
    let new = Command::new(spfc_exe())
        .args(["run", "--config"])
        .arg(&restart_file)
        .current_dir(out)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .map_err(|e| format!("restart agent {id}: {e}"))?;
    let _ = std::mem::replace(child, new).wait();
    // Connected to Motive and the robot, neighbours heard.
    std::thread::sleep(Duration::from_secs(3));
    let second = emu();
    record::play(&recording, to).map_err(|e| format!("replay: {e}"))?;
    std::thread::sleep(Duration::from_millis(1500));
    Ok(serde_json::json!({
        "recorded": recording.iter().map(Vec::len).collect::<Vec<_>>(),
        "recorded_operator": recording.iter().map(|r| operator_datagrams(r).0).collect::<Vec<_>>(),
        "distinct_operator": recording.iter().map(|r| operator_datagrams(r).1).collect::<Vec<_>>(),
        "operator_stop_acks": stop_acks(&recording, out),
        "played_emu_s": [first, second],
        "ended_emu_s": emu(),
        "restarted": id,
    }))
}

/// Add the station's address (a free loopback port) and the scenario's turning radius to
/// `out/formation.toml`, before the agents read it.
fn station_in_formation(s: &Scenario, out: &Path) -> Result<(), String> {
    let file = out.join("formation.toml");
    let text = std::fs::read_to_string(&file).map_err(|e| e.to_string())?;
    // The scenario's formation may name the station's address already (kept by
    // `write_formation`).
    let station = match s.formation.station {
        Some(_) => String::new(),
        None => {
            let port = setup::free_port().map_err(|e| format!("station port: {e}"))?;
            format!("\nstation = \"127.0.0.1:{port}\"")
        }
    };
    let text = text.replacen(
        "\nkey_file = ",
        &format!(
            "{station}\nturning_radius = {}\nkey_file = ",
            s.path_spec.radius
        ),
        1,
    );
    std::fs::write(&file, text).map_err(|e| e.to_string())
}

/// Start the lab station on the run's formation and mocap stream; print its URL and token and
/// write them, with the emulator's time 0 in UNIX ns, to `out/station.json` (for tests).
fn start_station(
    out: &Path,
    ports: &setup::Ports,
    http: std::net::SocketAddr,
    emu_t0_unix_ns: u64,
) -> Result<crate::station::Running, String> {
    let f = spfc_config::read_formation(&out.join("formation.toml")).map_err(|e| e.to_string())?;
    let st = crate::operator::Station::for_formation(&f, None)?;
    let mocap = crate::station::mocap_settings(
        std::net::SocketAddrV4::new(ports.hosts.emu, ports.mocap_command),
        std::net::Ipv4Addr::LOCALHOST,
        spfc_hal::natnet::Transport::Multicast {
            group: spfc_hal::natnet::DEFAULT_MULTICAST_GROUP,
            data_port: ports.mocap_data,
        },
    );
    let r = crate::station::start(crate::station::Options {
        formation: f,
        station: st,
        mocap,
        http,
        token: None,
    })?;
    eprintln!("spfc demo: station {}?token={}", r.url, r.token);
    eprintln!("spfc demo: station operator token {}", r.token);
    let info =
        serde_json::json!({"url": r.url, "token": r.token, "emu_t0_unix_ns": emu_t0_unix_ns});
    std::fs::write(out.join("station.json"), info.to_string()).map_err(|e| e.to_string())?;
    Ok(r)
}

/// The last `n` lines of a log file (or why it cannot be read), indented for stderr.
pub fn log_tail(file: &Path, n: usize) -> String {
    match std::fs::read_to_string(file) {
        Ok(t) => {
            let lines: Vec<&str> = t.lines().collect();
            let tail = &lines[lines.len().saturating_sub(n)..];
            if tail.is_empty() {
                "    (empty)".to_string()
            } else {
                tail.iter()
                    .map(|l| format!("    {l}"))
                    .collect::<Vec<_>>()
                    .join("\n")
            }
        }
        Err(e) => format!("    ({e})"),
    }
}

fn agent_params(file: &Path) -> Result<spfc_core::mpc::MpcParams, String> {
    spfc_config::load(file)
        .map(|c| c.mpc_params())
        .map_err(|e| e.to_string())
}

/// Each agent's consensus counters from its summary.json.
fn consensus_counters(s: &Scenario, out: &Path) -> Vec<serde_json::Value> {
    s.formation
        .members()
        .iter()
        .map(|m| {
            std::fs::read_to_string(out.join(format!("agent{}/summary.json", m.id)))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .map(|v| serde_json::json!({"id": m.id, "consensus": v["consensus"], "wire": v["wire"], "faulted": v["faulted"]}))
                .unwrap_or(serde_json::json!({"id": m.id}))
        })
        .collect()
}

/// Whether each of the `n` robots' newest truth row shows it standing (|v| and |ω| below
/// 1 mm/s and 1 mrad/s).
fn standing(n: usize, out: &Path) -> bool {
    let tail = collect::tail(&out.join("truth.csv"), 16384 * n as u64);
    let mut still: Vec<Option<bool>> = vec![None; n];
    for line in tail.lines() {
        let f: Vec<&str> = line.split(',').collect();
        if let (Some(Ok(r)), Some(Ok(v)), Some(Ok(w))) = (
            f.get(1).map(|x| x.parse::<usize>()),
            f.get(5).map(|x| x.parse::<f64>()),
            f.get(6).map(|x| x.parse::<f64>()),
        ) && (1..=n).contains(&r)
        {
            still[r - 1] = Some(v.abs() < 1e-3 && w.abs() < 1e-3);
        }
    }
    still.iter().all(|s| *s == Some(true))
}

/// Current worst formation error along the path, from the tail of the truth CSV. One tracker
/// per robot, so a path that passes the same place twice (`--round-trips`) is not ambiguous.
fn progress_error(
    s: &Scenario,
    out: &Path,
    trackers: &mut [spfc_core::spatial::Tracker],
) -> Option<f64> {
    let n = s.formation.members().len();
    let tail = collect::tail(&out.join("truth.csv"), 16384 * n as u64);
    let mut last: Vec<Option<(f64, f64)>> = vec![None; n];
    for line in tail.lines() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 5 {
            continue;
        }
        if let (Ok(r), Ok(x), Ok(y)) = (
            f[1].parse::<usize>(),
            f[2].parse::<f64>(),
            f[3].parse::<f64>(),
        ) && r >= 1
            && r <= n
        {
            last[r - 1] = Some((x, y));
        }
    }
    let sp: Vec<f64> = last
        .iter()
        .zip(trackers.iter_mut())
        .map(|(p, t)| {
            let (x, y) = (*p)?;
            t.update(&s.path, spfc_core::path::Pose2::new(x, y, 0.0))
                .map(|sp| sp.s)
        })
        .collect::<Option<_>>()?;
    let lead = s
        .formation
        .members()
        .iter()
        .position(|m| m.delta_s == 0.0)?;
    Some(
        s.formation
            .members()
            .iter()
            .zip(&sp)
            .map(|(m, si)| ((si - sp[lead]) - m.delta_s).abs())
            .fold(0.0, f64::max),
    )
}
