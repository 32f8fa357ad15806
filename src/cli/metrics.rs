//! `spfc metrics DIR… --out OUT`: the metrics of runs from the agents' own logs (mocap poses
//! standing in for the ground truth), one run per plan, in the same `metrics.json` the demo and
//! the simulator write, so `spfc results` reads real runs too.

use spfc_lab::from_logs::{self, AgentLog};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Agent log folders (each with telemetry.csv and run.mcap), or folders holding them as
    /// agent*/ (a demo's output; a lab's logs gathered as LAB/agentN/).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The scenario the runs drove: its path, formation slots and formed_after (the logs do
    /// not hold them); name or file, as in `spfc sim`.
    #[arg(long, default_value = "triangle")]
    pub scenario: String,
    /// Change one key of the scenario, its formation or the agent file, as in `spfc sim`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output folder: OUT/metrics.json and the plots for one run, OUT/run-K/ for each of
    /// several; cleared only if spfc made it.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

pub fn run(a: Args) -> ExitCode {
    let sc = match super::sim::load_scenario(&a.scenario, None, &a.set, &[]) {
        Ok(s) => s,
        Err(e) => return super::usage_error(e),
    };
    let dirs = from_logs::agent_dirs(&a.dirs);
    if dirs.is_empty() {
        return super::usage_error(
            "no agent log folder (telemetry.csv and run.mcap) in the folders given",
        );
    }
    let logs: Vec<AgentLog> = match dirs.iter().map(|d| AgentLog::read(d)).collect() {
        Ok(l) => l,
        Err(e) => return super::usage_error(e),
    };
    let runs = match from_logs::runs(&sc, &logs) {
        Ok(r) => r,
        Err(e) => return super::usage_error(e),
    };
    let out = match super::sim::out_folder(Some(&a.out), "", &sc.name) {
        Ok(o) => o,
        Err(e) => return super::usage_error(e),
    };
    let many = runs.len() > 1;
    for (k, r) in runs.iter().enumerate() {
        let dir = if many {
            out.join(format!("run-{}", k + 1))
        } else {
            out.clone()
        };
        let mut json = match serde_json::to_value(&r.metrics) {
            Ok(j) => j,
            Err(e) => return super::usage_error(e),
        };
        json["source"] = serde_json::json!({
            "kind": "agent logs: telemetry.csv poses (mocap) for the truth",
            "agents": dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
            "start_unix_ns": r.start_unix_ns as u64,
            "run": k + 1,
            "runs": runs.len(),
        });
        json["settings"] = spfc_lab::scenario::settings::record(&sc, 0);
        json["settings"]["seed"] = serde_json::Value::Null;
        if let Err(e) = std::fs::create_dir_all(&dir)
            .and_then(|()| std::fs::write(dir.join("metrics.json"), format!("{json:#}\n")))
        {
            eprintln!("spfc metrics: {}: {e}", dir.display());
            return ExitCode::FAILURE;
        }
        if let Err(e) = spfc_lab::plots::write_all(&dir, &sc, &r.traces, &r.series) {
            eprintln!("spfc metrics: plots: {e}");
        }
        println!("run {}: {}", k + 1, dir.join("metrics.json").display());
        print!("{}", spfc_lab::sim::thesis::table(&r.metrics));
    }
    ExitCode::SUCCESS
}
