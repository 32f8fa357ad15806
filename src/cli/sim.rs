//! `spfc sim`: a scenario lockstep on a virtual clock (see [`crate::sim`]), then
//! `OUT/metrics.json`, the plots, and the table with the thesis's numbers beside ours.

use crate::plots::{self, ScalePoint};
use crate::scenario::{self, Scenario};
use crate::sim::{self, SimOptions, SimResult, thesis};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario name (in config/scenarios/) or path to a scenario file.
    #[arg(long, default_value = "triangle")]
    pub scenario: String,
    /// Replace the scenario's formation by N agents in rows of three (scale runs).
    #[arg(long, value_name = "N")]
    pub agents: Option<usize>,
    /// Seed of every random draw (wheel bias, start error, mocap noise, losses).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (metrics.json and the PNGs). Default: sim-out/<scenario>.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Scale run: one generated formation per N (comma-separated, e.g. 3,6,12,24,50);
    /// writes OUT/scale.json and OUT/scale.png plus OUT/N/ for each run.
    #[arg(
        long,
        value_name = "N,N,..",
        value_delimiter = ',',
        conflicts_with = "agents"
    )]
    pub scale: Vec<usize>,
    /// Skip the plots (metrics only).
    #[arg(long)]
    pub no_plots: bool,
}

fn write_run(dir: &Path, sc: &Scenario, r: &SimResult, plots_too: bool) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let json = serde_json::to_string_pretty(&r.metrics).map_err(|e| e.to_string())?;
    let f = dir.join("metrics.json");
    std::fs::write(&f, json + "\n").map_err(|e| format!("{}: {e}", f.display()))?;
    if plots_too {
        plots::write_all(dir, sc, &r.traces, &r.series).map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn speed_line(r: &SimResult) -> String {
    let mut us = r.step_us.clone();
    format!(
        "simulated {:.1} s in {:.2} s wall: {:.1}× real time; control step p50 {:.0} µs, p99 {:.0} µs \
         over {} steps; {} consensus messages, {} lost",
        r.sim_s,
        r.wall_s,
        r.realtime_ratio(),
        sim::quantile(&mut us, 0.5),
        sim::quantile(&mut us, 0.99),
        us.len(),
        r.messages_sent,
        r.messages_lost
    )
}

pub fn run(args: Args) -> ExitCode {
    let file = scenario::resolve(&args.scenario);
    let base = match Scenario::load(&file) {
        Ok(s) => s,
        Err(e) => return crate::cli::usage_error(e),
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("sim-out").join(&base.name));
    let opts = SimOptions { seed: args.seed };
    if !args.scale.is_empty() {
        return scale(&base, &args.scale, &out, opts, !args.no_plots);
    }
    let sc = match args.agents {
        Some(n) => match sim::generate::scale(&base, n) {
            Ok(s) => s,
            Err(e) => return crate::cli::usage_error(e),
        },
        None => base,
    };
    let r = match sim::run(&sc, &opts) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = write_run(&out, &sc, &r, !args.no_plots) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    print!("{}", thesis::table(&r.metrics));
    println!("{}", speed_line(&r));
    println!("wrote {}", out.display());
    ExitCode::SUCCESS
}

fn scale(base: &Scenario, ns: &[usize], out: &Path, opts: SimOptions, plots_too: bool) -> ExitCode {
    let mut points = Vec::new();
    println!(
        "{:>6} {:>10} {:>10} {:>14} {:>12}",
        "agents", "step p50", "step p99", "formation cm", "× real time"
    );
    for &n in ns {
        let sc = match sim::generate::scale(base, n) {
            Ok(s) => s,
            Err(e) => return crate::cli::usage_error(e),
        };
        let r = match sim::run(&sc, &opts) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: {n} agents: {e}");
                return ExitCode::FAILURE;
            }
        };
        if let Err(e) = write_run(&out.join(n.to_string()), &sc, &r, plots_too) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
        let mut us = r.step_us.clone();
        let f = &r.metrics.worst_formed;
        let p = ScalePoint {
            agents: n,
            step_p50_us: sim::quantile(&mut us, 0.5),
            step_p99_us: sim::quantile(&mut us, 0.99),
            formation_max_m: f.formation_path_max_m.max(f.formation_plane_max_m),
            realtime_ratio: r.realtime_ratio(),
        };
        println!(
            "{:>6} {:>8.0}µs {:>8.0}µs {:>14.2} {:>12.1}",
            n,
            p.step_p50_us,
            p.step_p99_us,
            p.formation_max_m * 100.0,
            p.realtime_ratio
        );
        points.push(p);
    }
    let json = serde_json::to_string_pretty(&points).unwrap_or_default();
    if let Err(e) = std::fs::write(out.join("scale.json"), json + "\n") {
        eprintln!("error: {}: {e}", out.join("scale.json").display());
        return ExitCode::FAILURE;
    }
    if plots_too && let Err(e) = plots::write_scale(out, &points) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    println!("wrote {}", out.display());
    ExitCode::SUCCESS
}
