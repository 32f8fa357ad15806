//! `spfc demo`: the README's main command — a formation scenario in real time on the
//! emulated lab, with the metrics table and the thesis's numbers beside ours.

use spfc_lab::demo::{self, DemoOptions};
use spfc_lab::scenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario name (config/scenarios/NAME.toml) or a scenario file.
    #[arg(long, default_value = "triangle")]
    pub scenario: String,
    /// Output folder (configs, logs, truth, metrics.json, plots); an existing one is cleared
    /// only if spfc made it. Default: a new demo-out/SCENARIO-YYYYMMDD-HHMMSS (UTC).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the emulator's noise and start errors.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also send forged (unauthenticated) consensus messages to every agent at HZ.
    #[arg(long, value_name = "HZ")]
    pub spoof: Option<f64>,
    /// Also replay an old authentic state message of agent 1 to the other agents at HZ.
    #[arg(long, value_name = "HZ")]
    pub replay: Option<f64>,
    /// Also send operator commands and plans forged with the group key (what any netbook
    /// could make) to every agent at HZ.
    #[arg(long, value_name = "HZ")]
    pub forge_operator: Option<f64>,
    /// Record every datagram sent to the agents; once the formation is parked at the end,
    /// play it all back, then restart agent 2 and play it back again (docs/concepts/security.md).
    #[arg(long)]
    pub record_replay: bool,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Drive the scenario's path out and back N times in one run (a soak: the same processes
    /// for the whole time; memory, descriptors and latency per minute in metrics.json).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub round_trips: usize,
    /// Each process on a host of its own: the emulator and every robot in a network
    /// namespace, robots on impaired links through one bridge (root only).
    #[arg(long)]
    pub netns: bool,
    /// Each robot's outgoing link with --netns: DELAY_MS,JITTER_MS,LOSS_PERCENT, or none.
    #[arg(long, value_name = "D,J,LOSS", default_value = "4,2,2", requires = "netns",
          value_parser = lab_emu::net::Impairment::parse)]
    pub netem: lab_emu::net::Impairment,
    /// Each robot's incoming link with --netns, same form.
    #[arg(long, value_name = "D,J,LOSS", default_value = "none", requires = "netns",
          value_parser = lab_emu::net::Impairment::parse)]
    pub netem_in: lab_emu::net::Impairment,
    /// Also run the lab station and serve its page at IP:PORT (prints the URL and token).
    #[arg(long, value_name = "IP:PORT")]
    pub station: Option<std::net::SocketAddr>,
    /// Also run spfc-bridge in the station's place, connected over Zenoh to ENDPOINT
    /// (a ROS 2 lab's router, e.g. tcp/127.0.0.1:7447): ROS 2 sees the formation, sends goals
    /// and stops it (docs/guide/ros2.md).
    #[arg(long, value_name = "ENDPOINT", conflicts_with = "station")]
    pub bridge: Option<String>,
    /// With --bridge: also serve Foxglove live at IP:PORT (ws://IP:PORT).
    #[arg(long, value_name = "IP:PORT", requires = "bridge")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// Keep the lab running after the path until Ctrl-C (set goals from the station's page).
    #[arg(long)]
    pub hold: bool,
    /// Realism preset laid over the scenario's `[realism]`, as in `spfc sim` ("hand", "lab");
    /// the demo names the keys it cannot apply to real processes.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Set one `[realism]` key after the preset (repeatable), e.g. --realism mocap_jitter_ms=4.
    #[arg(long = "realism", value_name = "KEY=VALUE")]
    pub realism: Vec<String>,
    /// Change one key for this run (repeatable), as in `spfc sim`: controller.w_ey=300,
    /// formation_file.gain=1.5, scenario.duration=60.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Args) -> ExitCode {
    let s = match super::sim::load_scenario(&a.scenario, a.preset.as_deref(), &a.set, &a.realism) {
        Ok(s) => s,
        Err(e) => return super::usage_error(e),
    };
    for why in scenario::realism::demo_cannot_apply(&s.realism) {
        eprintln!("spfc demo: note: [realism] {why}: simulated by spfc sim only");
    }
    let s = match a.round_trips {
        1 => s,
        n => match s.round_trips(n) {
            Ok(s) => s,
            Err(e) => return super::usage_error(e),
        },
    };
    for (flag, hz) in [
        ("--spoof", a.spoof),
        ("--replay", a.replay),
        ("--forge-operator", a.forge_operator),
    ] {
        if let Some(hz) = hz
            && !(hz.is_finite() && hz > 0.0 && hz <= 10_000.0)
        {
            return super::usage_error(format!("{flag} {hz}: allowed 0 < HZ ≤ 10000"));
        }
    }
    let out = a.out.unwrap_or_else(|| {
        spfc_lab::demo::out_dir::fresh(std::path::Path::new("demo-out"), &s.name)
    });
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    eprintln!(
        "spfc demo: scenario {} ({} robots, {:.2} m path), output in {}",
        s.name,
        s.formation.members().len(),
        s.path.length(),
        out.display()
    );
    if a.netns {
        eprintln!(
            "spfc demo: one network namespace per host; robot links: out {}, in {}",
            a.netem, a.netem_in
        );
    }
    match demo::run(
        &s,
        &DemoOptions {
            out: out.clone(),
            seed: a.seed,
            spoof_hz: a.spoof,
            replay_hz: a.replay,
            forge_operator_hz: a.forge_operator,
            record_replay: a.record_replay,
            quiet: a.quiet,
            netns: a.netns.then_some(demo::netns::NetnsOptions {
                egress: a.netem,
                ingress: a.netem_in,
            }),
            station: a.station,
            hold: a.hold,
            bridge: a.bridge.map(|connect| demo::BridgeOptions {
                connect,
                foxglove: a.foxglove,
            }),
        },
        stop,
    ) {
        Ok(o) if o.complete() => {
            print!("{}", demo::table(&o.metrics));
            print!("{}", o.forming);
            print!("{}", o.realtime);
            println!("metrics: {}", o.out.join("metrics.json").display());
            ExitCode::SUCCESS
        }
        Ok(o) => {
            // No table: its numbers would describe a run that did not happen.
            for why in &o.incomplete {
                eprintln!("spfc demo: incomplete: {why}");
            }
            eprintln!(
                "spfc demo: the run is incomplete; logs and metrics.json (\"complete\": false) in {}",
                o.out.display()
            );
            ExitCode::from(if o.interrupted { 130 } else { 1 })
        }
        Err(e) => {
            eprintln!("spfc demo: {e}");
            ExitCode::from(1)
        }
    }
}
