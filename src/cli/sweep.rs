//! `spfc sweep`: a scenario on many seeds under one configuration (A) and, with `--vs`, a
//! second (B: A with those changes), paired seed by seed on the lockstep simulator; a table per
//! metric, `OUT/sweep.json`, `OUT/sweep.png` and each run's folder (`OUT/a/seed-N/`).

use spfc_lab::plots::{self, SweepPanel};
use spfc_lab::scenario::Scenario;
use spfc_lab::sweep::{self, METRICS, stats};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario name (in config/scenarios/) or path to a scenario file.
    #[arg(long, default_value = "triangle")]
    pub scenario: String,
    /// The seeds: A-B (inclusive) or a list (1,2,5-9); every configuration runs on each.
    #[arg(long, default_value = "1-20")]
    pub seeds: String,
    /// Realism preset of both configurations, as in `spfc sim` ("hand", "lab").
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Change one key of both configurations (repeatable), as in `spfc sim --set`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Change one key of the second configuration only (repeatable): B is A with these.
    /// Without --vs, one configuration is swept and no comparison made.
    #[arg(long = "vs", value_name = "KEY=VALUE")]
    pub vs: Vec<String>,
    /// Output folder; an existing one is cleared only if spfc made it. Default: a new
    /// sweep-out/SCENARIO-YYYYMMDD-HHMMSS (UTC).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Runs at a time (threads). Default: the CPUs this process may use.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

/// A p-value as a reader compares it: three decimals, or two significant digits below 0.001.
fn p_value(p: f64) -> String {
    if p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// Each side's folder under OUT, and its name in sweep.json.
const SIDE_DIRS: [&str; 2] = ["a", "b"];

/// Each side's label: A with the `--set` changes of both, B with its `--vs` changes.
fn labels(a: &Args) -> Vec<String> {
    let mut v = vec![if a.set.is_empty() {
        "A: the scenario as it is".to_string()
    } else {
        format!("A: {}", a.set.join(" "))
    }];
    if !a.vs.is_empty() {
        v.push(format!("B: {}", a.vs.join(" ")));
    }
    v
}

pub fn run(a: Args) -> ExitCode {
    let seeds = match sweep::parse_seeds(&a.seeds) {
        Ok(s) => s,
        Err(e) => return super::usage_error(e),
    };
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return super::usage_error("--jobs 0: allowed N ≥ 1");
    }
    let load = |extra: &[String]| {
        let all: Vec<String> = a.set.iter().chain(extra).cloned().collect();
        super::sim::load_scenario(&a.scenario, a.preset.as_deref(), &all, &[])
    };
    let mut sides = vec![match load(&[]) {
        Ok(s) => s,
        Err(e) => return super::usage_error(e),
    }];
    if !a.vs.is_empty() {
        match load(&a.vs) {
            Ok(s) => sides.push(s),
            Err(e) => return super::usage_error(e),
        }
    }
    let out = match super::sim::out_folder(a.out.as_deref(), "sweep-out", &sides[0].name) {
        Ok(o) => o,
        Err(e) => return super::usage_error(e),
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    let labels = labels(&a);
    eprintln!(
        "spfc sweep: {} on {} seeds × {} configuration(s), {jobs} at a time; output in {}",
        sides[0].name,
        seeds.len(),
        sides.len(),
        out.display()
    );
    let t0 = std::time::Instant::now();
    let total = seeds.len() * sides.len();
    let finished = AtomicUsize::new(0);
    // (side, seed) → the run's metrics.json, or why there is none.
    let runs: Vec<(usize, u64, Result<serde_json::Value, String>)> =
        sweep::run(&sides, &seeds, jobs, &stop, |d| {
            let dir = out.join(SIDE_DIRS[d.side]).join(format!("seed-{}", d.seed));
            let json = d
                .result
                .map_err(|e| e.to_string())
                .and_then(|r| super::sim::write_metrics(&dir, d.scenario, d.seed, &r));
            if let Err(e) = &json {
                eprintln!("spfc sweep: {} seed {}: {e}", labels[d.side], d.seed);
            }
            let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
            eprint!("\rspfc sweep: {n}/{total} runs");
            (d.side, d.seed, json)
        });
    eprintln!();
    let wall_s = t0.elapsed().as_secs_f64();
    let interrupted = runs.len() < total;
    report(
        &a,
        &sides,
        &labels,
        &seeds,
        &runs,
        &out,
        jobs,
        wall_s,
        interrupted,
    )
}

/// The table, sweep.json and sweep.png of the finished runs.
#[allow(clippy::too_many_arguments)]
fn report(
    a: &Args,
    sides: &[Scenario],
    labels: &[String],
    seeds: &[u64],
    runs: &[(usize, u64, Result<serde_json::Value, String>)],
    out: &Path,
    jobs: usize,
    wall_s: f64,
    interrupted: bool,
) -> ExitCode {
    let value = |side: usize, seed: u64, m: &sweep::Metric| {
        runs.iter()
            .find(|r| r.0 == side && r.1 == seed)
            .and_then(|r| r.2.as_ref().ok())
            .map_or(f64::NAN, |j| m.of(j))
    };
    let mut table = Vec::new();
    let mut panels = Vec::new();
    for m in &METRICS {
        panels.push(SweepPanel {
            title: m.name.to_string(),
            unit: m.unit.to_string(),
            sides: (0..sides.len())
                .map(|s| seeds.iter().map(|&k| (k, value(s, k, m))).collect())
                .collect(),
        });
        if sides.len() == 2 {
            let pairs: Vec<(f64, f64)> = seeds
                .iter()
                .map(|&k| (value(0, k, m), value(1, k, m)))
                .collect();
            table.push(stats::paired(m.name, m.unit, &pairs));
        }
    }
    for l in labels {
        println!("{l}");
    }
    if sides.len() == 2 {
        println!(
            "\n| metric (lower is better) | A median | A worst | B median | B worst | median B − A | seeds A better | seeds B better | ties | sign test p |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for p in &table {
            println!(
                "| {} ({}) | {:.2} | {:.2} | {:.2} | {:.2} | {:+.2} | {} | {} | {} | {} |",
                p.metric,
                p.unit,
                p.a_median,
                p.a_worst,
                p.b_median,
                p.b_worst,
                p.median_change,
                p.a_wins,
                p.b_wins,
                p.ties,
                p_value(p.p)
            );
        }
    } else {
        println!("\n| metric (lower is better) | median | worst | seeds |");
        println!("|---|---|---|---|");
        for p in &panels {
            let v: Vec<f64> = p.sides[0]
                .iter()
                .map(|q| q.1)
                .filter(|x| !x.is_nan())
                .collect();
            println!(
                "| {} ({}) | {:.2} | {:.2} | {} |",
                p.title,
                p.unit,
                stats::median(&v),
                v.iter().copied().fold(f64::NAN, f64::max),
                v.len()
            );
        }
    }
    let failed = runs.iter().filter(|r| r.2.is_err()).count();
    let json = serde_json::json!({
        "scenario": sides[0].name,
        "scenario_file": sides[0].file.display().to_string(),
        "preset": a.preset,
        "set": a.set,
        "vs": a.vs,
        "labels": labels,
        "seeds": seeds,
        "jobs": jobs,
        "wall_s": wall_s,
        "interrupted": interrupted,
        "runs": runs.iter().map(|(side, seed, r)| serde_json::json!({
            "side": SIDE_DIRS[*side],
            "seed": seed,
            "error": r.as_ref().err(),
            "metrics": METRICS.iter().map(|m| (m.name.to_string(), r.as_ref().ok().map(|j| m.of(j)).filter(|x| !x.is_nan()).into())).collect::<serde_json::Map<String, serde_json::Value>>(),
        })).collect::<Vec<_>>(),
        "table": table,
    });
    let f = out.join("sweep.json");
    if let Err(e) = std::fs::write(&f, format!("{json:#}\n")) {
        eprintln!("spfc sweep: {}: {e}", f.display());
        return ExitCode::FAILURE;
    }
    if let Err(e) = plots::write_sweep(out, labels, &panels) {
        eprintln!("spfc sweep: plot: {e}");
    }
    println!(
        "\n{} runs in {wall_s:.2} s wall, {jobs} at a time{}{}; wrote {}",
        runs.len(),
        match failed {
            0 => String::new(),
            n => format!(", {n} failed"),
        },
        if interrupted {
            " (interrupted: the finished runs only)"
        } else {
            ""
        },
        out.display()
    );
    if interrupted {
        ExitCode::from(130)
    } else if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
