//! `spfc sim`: the formation scenarios lockstep on a virtual clock, faster than real time.
//!
//! Each agent is what one `spfc run` process is: the core [`spfc_core::agent::Agent`] (neighbour
//! table, consensus law, curvature cap, synchronised start, control step, report), ticked at
//! its control period on the lockstep clock. Around it: the
//! emulator's wheel model at 200 Hz ([`robot`]), the mocap's noise, latency and losses, an
//! in-memory network with the scenario's delay and loss ([`network`]), and the scenario's
//! faults. Deterministic for a seed.
//!
//! - [`agent`]: one agent's control period and its records.
//! - [`robot`]: the simulated Create and what the mocap reports of it.
//! - [`network`]: consensus messages with delay, jitter and loss.
//! - [`realism`]: each agent's own clock, phase, mocap delay and command delay.
//! - [`lockstep`]: the virtual-clock loop.
//! - [`generate`]: rows-of-three formations for scale runs.
//! - [`thesis`]: the thesis's numbers beside ours, and the scenario goals.

pub mod agent;
pub mod generate;
pub mod lockstep;
pub mod network;
pub mod realism;
pub mod robot;
pub mod thesis;

use spfc_config::{self as config, ConfigError};

use crate::metrics::{self, Hold, Metrics, Trace};
use crate::plots::Series;
use crate::scenario::Scenario;
use agent::Agent;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::time::Instant;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SimError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("agent {id}: {why}")]
    Agent { id: u32, why: String },
    #[error("no agent started: the synchronised start never came")]
    NeverStarted,
}

/// Options of one run.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    pub seed: u64,
}

/// A finished run.
pub struct SimResult {
    pub metrics: Metrics,
    pub traces: Vec<Trace>,
    pub series: Vec<Series>,
    /// When the formation started (s on the sim clock) and the simulated time (s).
    pub start_s: f64,
    pub sim_s: f64,
    /// Wall-clock time of the run (s).
    pub wall_s: f64,
    /// Every control step's wall-clock duration (µs), all agents.
    pub step_us: Vec<f64>,
    pub messages_sent: u64,
    pub messages_lost: u64,
    /// Agents that started out of their slot because forming timed out. The forming phase
    /// itself lasts from 0 to `start_s`: robots are placed at t = 0.
    pub forming_timeouts: usize,
}

impl SimResult {
    /// Simulated seconds per wall-clock second.
    pub fn realtime_ratio(&self) -> f64 {
        self.sim_s / self.wall_s.max(1e-9)
    }
}

/// The agent file the demo would generate for agent `id`: the scenario's `[controller]` table
/// over the defaults, the scenario's agent-file `--set` overrides over that, parsed and
/// validated by [`config::parse`].
pub fn agent_config(sc: &Scenario, id: u32) -> Result<config::AgentConfig, ConfigError> {
    let mut t = toml::Table::new();
    let mut agent = toml::Table::new();
    agent.insert("id".into(), toml::Value::Integer(i64::from(id)));
    let mut robot = toml::Table::new();
    robot.insert("port".into(), toml::Value::String("sim".into()));
    let mut path = toml::Table::new();
    path.insert("source".into(), toml::Value::String("planner".into()));
    t.insert("agent".into(), toml::Value::Table(agent));
    t.insert("robot".into(), toml::Value::Table(robot));
    t.insert("path".into(), toml::Value::Table(path));
    t.insert(
        "controller".into(),
        toml::Value::Table(sc.controller.clone()),
    );
    let mut formation = toml::Table::new();
    formation.insert(
        "file".into(),
        toml::Value::String(sc.formation_file.display().to_string()),
    );
    t.insert("formation".into(), toml::Value::Table(formation));
    let text = toml::to_string(&t).map_err(|e| ConfigError {
        file: sc.file.display().to_string(),
        line: None,
        key: "controller".into(),
        value: String::new(),
        allowed: e.to_string(),
    })?;
    let sets = config::set::of(&sc.sets, config::set::Target::Agent);
    config::set::parse_with(
        &format!("{} [controller]", sc.file.display()),
        &text,
        &sets,
        |name, text| {
            let cfg = config::parse(name, text)?;
            // The checks the executive makes of its `[formation]` section on start.
            if let Some(f) = &cfg.formation {
                f.bind_addr(name, &sc.formation, id)?;
            }
            Ok(cfg)
        },
    )
}

/// Run `sc` lockstep to its end (every agent at the end of the path) or its duration.
pub fn run(sc: &Scenario, opts: &SimOptions) -> Result<SimResult, SimError> {
    run_inner(sc, opts, false).map(|(r, _)| r)
}

/// [`run`], also returning every MPC solve every agent made, in order per agent (the
/// benchmark's hard instances are drawn from these).
pub fn run_recording(
    sc: &Scenario,
    opts: &SimOptions,
) -> Result<(SimResult, Vec<agent::MpcRecord>), SimError> {
    run_inner(sc, opts, true)
}

fn run_inner(
    sc: &Scenario,
    opts: &SimOptions,
    record: bool,
) -> Result<(SimResult, Vec<agent::MpcRecord>), SimError> {
    let wall = Instant::now();
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let r = &sc.realism;
    let placed = realism::placement(sc, &mut rng);
    let members = sc.formation.members();
    let mut agents = Vec::with_capacity(members.len());
    let mut period = None;
    for (((id, _), m), (pose, robot_seed)) in sc.slots().into_iter().zip(members).zip(placed) {
        let cfg = agent_config(sc, id)?;
        period.get_or_insert(cfg.controller.period);
        // The agent file's assumed consensus latency (`[formation] latency`).
        let latency = cfg.formation.as_ref().map_or(0.002, |f| f.latency);
        let core = spfc_core::agent::Agent::new(
            cfg.agent_settings(Some(&sc.formation)),
            Some(sc.path.clone()),
            Some((&sc.formation, latency)),
        )
        .map_err(|e| SimError::Agent {
            id,
            why: e.to_string(),
        })?;
        let mut robot = robot::Robot::new(pose, cfg.wheel_base(), r, robot_seed);
        if r.identified_model {
            // The robot's own wheels through the identification run, with this lab's mocap
            // noise on a stream of its own (the run's other draws stay put).
            let (cmds, poses, _) = crate::identify::record_emulated(
                &robot.params,
                r.mocap_rate,
                r.mocap_noise_pos,
                r.mocap_noise_rot,
                robot_seed ^ 0x1d3e_7f00,
            );
            let nominal = crate::identify::WheelModel {
                wheel_base: cfg.wheel_base(),
                ..crate::identify::WheelModel::nominal()
            };
            let fit =
                crate::identify::fit(&cmds, &poses, nominal).map_err(|e| SimError::Agent {
                    id,
                    why: format!("identification: {e}"),
                })?;
            robot.gain = fit.model.gain;
        }
        let mut a = Agent::new(id, m.delta_s, m.ey_ref, core, robot);
        if record {
            a.mpc_log = Some(Vec::new());
        }
        a.neighbours = m
            .neighbours
            .iter()
            .filter_map(|n| sc.formation.index_of(*n))
            .collect();
        agents.push(a);
    }
    let period_ms = ((period.unwrap_or(0.1) * 1000.0).round() as u64).max(1);
    // The agents' deadlines are not aligned (separate processes on separate machines), unless
    // the scenario says so; the phases are drawn either way, so the other draws stay put.
    let phases: Vec<u64> = agents
        .iter()
        .map(|_| rng.random_range(0..period_ms))
        .collect();
    let labs = realism::draw(r, opts.seed, agents.len());
    for ((a, lab), phase) in agents.iter_mut().zip(labs).zip(phases) {
        a.lab = lab;
        let phase = if r.control_phase == "aligned" {
            0
        } else {
            phase
        };
        a.lab.start(phase, period_ms);
    }
    let mut net = network::Network::new(r.net_delay_ms, r.net_loss, rng.random())
        .with_jitter(r.net_jitter_ms);
    let end = lockstep::run(sc, &mut agents, &mut net);
    let start_s = end.start_s.ok_or(SimError::NeverStarted)?;
    let hold = sc.faults.iter().find(|f| f.kind == "hold").map(|f| Hold {
        agent: f.agent,
        from_s: start_s + f.from,
        to_s: start_s + f.to,
    });
    let mut traces = Vec::with_capacity(agents.len());
    let mut series = Vec::with_capacity(agents.len());
    let mut step_us = Vec::new();
    let mut log = Vec::new();
    let forming_timeouts = agents.iter().filter(|a| a.forming_timed_out).count();
    let chatter = metrics::ChatterSum::worst(agents.iter().map(|a| &a.chatter));
    for a in agents {
        log.extend(a.mpc_log.unwrap_or_default());
        traces.push(a.trace);
        series.push(a.series);
        step_us.extend(a.step_us);
    }
    let mut metrics = metrics::compute(&sc.name, &sc.path, &traces, start_s, sc.formed_after, hold);
    metrics.chatter = Some(chatter);
    let result = SimResult {
        metrics,
        traces,
        series,
        start_s,
        sim_s: end.end_s,
        wall_s: wall.elapsed().as_secs_f64(),
        step_us,
        messages_sent: net.sent,
        messages_lost: net.lost,
        forming_timeouts,
    };
    Ok((result, log))
}

/// The `q`-quantile (0..=1) of `v` (sorted in place); NaN when empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v[i]
}
