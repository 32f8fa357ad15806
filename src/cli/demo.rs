//! `spfc demo`: the README's main command — a formation scenario in real time on the
//! emulated lab, with the metrics table and the thesis's numbers beside ours.

use crate::demo::{self, DemoOptions};
use crate::scenario::{self, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario name (config/scenarios/NAME.toml) or a scenario file.
    #[arg(long, default_value = "triangle")]
    pub scenario: String,
    /// Output folder (configs, logs, truth, metrics.json, plots).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the emulator's noise and start errors.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also send forged (unauthenticated) consensus messages to every agent at HZ.
    #[arg(long, value_name = "HZ")]
    pub spoof: Option<f64>,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> ExitCode {
    let file = scenario::resolve(&a.scenario);
    let s = match Scenario::load(&file) {
        Ok(s) => s,
        Err(e) => return super::usage_error(e),
    };
    if let Some(hz) = a.spoof
        && !(hz.is_finite() && hz > 0.0 && hz <= 10_000.0)
    {
        return super::usage_error(format!("--spoof {hz}: allowed 0 < HZ ≤ 10000"));
    }
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from(format!("demo-out/{}", s.name)));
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
    match demo::run(
        &s,
        &DemoOptions {
            out: out.clone(),
            seed: a.seed,
            spoof_hz: a.spoof,
            quiet: a.quiet,
        },
        stop,
    ) {
        Ok(m) => {
            print!("{}", demo::table(&m));
            println!("metrics: {}", out.join("metrics.json").display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("spfc demo: {e}");
            ExitCode::from(1)
        }
    }
}
