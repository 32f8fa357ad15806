//! `spfc sim`: a scenario lockstep on a virtual clock (see [`spfc_lab::sim`]), then
//! `OUT/metrics.json`, the plots, and the table with the thesis's numbers beside ours.

use spfc_lab::plots::{self, ScalePoint};
use spfc_lab::scenario::{self, Scenario};
use spfc_lab::sim::{self, SimOptions, SimResult, thesis};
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
    /// Realism preset laid over the scenario's `[realism]`: "hand" (placed by hand, σ 5 cm /
    /// 10°) or "lab" (a typical lab: hand placement, wheel bias σ 2 %, 10 % message loss at
    /// 10 ± 5 ms, mocap 12 ± 4 ms with 5 % drops, clocks ±20 ms / ±50 ppm, 0.3 ms solve delay).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Set one `[realism]` key after the preset (repeatable), e.g. --realism net_loss=0.2
    /// (the same as --set scenario.realism.net_loss=0.2).
    #[arg(long = "realism", value_name = "KEY=VALUE")]
    pub realism: Vec<String>,
    /// Change one key for this run (repeatable), checked as its file is: agent file keys as
    /// they are (controller.w_ey=300), formation file keys under formation_file.
    /// (formation_file.gain=1.5), scenario keys under scenario. (scenario.duration=60).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output folder (metrics.json and the PNGs); an existing one is cleared only if spfc made
    /// it. Default: a new sim-out/SCENARIO-YYYYMMDD-HHMMSS (UTC).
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
    /// Soak: run the scenario N times (seeds S, S+1, …) in this process and report memory,
    /// open files and the worst metrics per run; fails if RSS or descriptors keep growing.
    #[arg(long, value_name = "N", conflicts_with = "scale")]
    pub repeat: Option<usize>,
}

/// (RSS kB, open file descriptors) of this process.
fn rss_and_fds() -> (u64, usize) {
    let rss = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        })
        .unwrap_or(0);
    let fds = std::fs::read_dir("/proc/self/fd")
        .map(|d| d.count())
        .unwrap_or(0);
    (rss, fds)
}

/// The soak: `n` lockstep runs back to back; memory and descriptors must stay flat after the
/// first run (allocator warm-up), within 10 % and ±2.
fn soak(sc: &Scenario, n: usize, seed: u64) -> ExitCode {
    let mut first: Option<(u64, usize)> = None;
    let mut worst = (0u64, 0usize);
    let t0 = std::time::Instant::now();
    let mut simulated = 0.0;
    println!(
        "{:>4} {:>6} {:>10} {:>6} {:>12} {:>12}",
        "run", "seed", "RSS kB", "fds", "path cm", "formation cm"
    );
    for k in 0..n {
        let r = match sim::run(
            sc,
            &SimOptions {
                seed: seed + k as u64,
            },
        ) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("spfc sim: run {k}: {e}");
                return ExitCode::from(1);
            }
        };
        simulated += r.metrics.duration_s;
        let (rss, fds) = rss_and_fds();
        println!(
            "{:>4} {:>6} {rss:>10} {fds:>6} {:>12.2} {:>12.2}",
            k + 1,
            seed + k as u64,
            r.metrics.worst_formed.ey_max_m * 100.0,
            r.metrics.worst_formed.formation_plane_max_m * 100.0
        );
        if k == 0 {
            first = Some((rss, fds));
        } else {
            worst = (worst.0.max(rss), worst.1.max(fds));
        }
    }
    let Some((r1, f1)) = first else {
        return ExitCode::SUCCESS;
    };
    println!(
        "soak: {n} runs, {simulated:.0} s simulated in {:.1} s; RSS after run 1 {r1} kB, max later {} kB; fds {f1} → max {}",
        t0.elapsed().as_secs_f64(),
        worst.0,
        worst.1
    );
    if n > 1 && (worst.0 as f64 > r1 as f64 * 1.10 || worst.1 > f1 + 2) {
        eprintln!("spfc sim: soak: memory or descriptors grew");
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}

/// `dir/metrics.json` of one run: its metrics, its forming phase and the settings it ran with.
pub fn write_metrics(
    dir: &Path,
    sc: &Scenario,
    seed: u64,
    r: &SimResult,
) -> Result<serde_json::Value, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut json = serde_json::to_value(&r.metrics).map_err(|e| e.to_string())?;
    json["forming"] = serde_json::json!({
        "duration_s": r.start_s,
        "timed_out_agents": r.forming_timeouts,
    });
    json["settings"] = scenario::settings::record(sc, seed);
    let f = dir.join("metrics.json");
    std::fs::write(&f, format!("{json:#}\n")).map_err(|e| format!("{}: {e}", f.display()))?;
    Ok(json)
}

/// One run's files in `dir`: metrics.json (with the settings it ran with), run.json, the
/// plots (unless `plots_too` is false) and sim.mcap.
pub fn write_run(
    dir: &Path,
    sc: &Scenario,
    seed: u64,
    r: &SimResult,
    plots_too: bool,
) -> Result<(), String> {
    write_metrics(dir, sc, seed, r)?;
    // When the synchronised start came, and the lab it ran in (for sweeps).
    let run = serde_json::json!({
        "start_s": r.start_s,
        "sim_s": r.sim_s,
        "messages_sent": r.messages_sent,
        "messages_lost": r.messages_lost,
        "realism": sc.realism,
    });
    let f = dir.join("run.json");
    std::fs::write(&f, format!("{run:#}\n")).map_err(|e| format!("{}: {e}", f.display()))?;
    if plots_too {
        plots::write_all(dir, sc, &r.traces, &r.series).map_err(|e| e.to_string())?;
    }
    spfc_lab::recording::write_sim(dir, sc, &r.traces, &r.series)?;
    Ok(())
}

/// The forming phase, reported on its own: placement to synchronised start.
fn forming_line(r: &SimResult) -> String {
    format!(
        "forming: {:.1} s from placement to the synchronised start{}",
        r.start_s,
        match r.forming_timeouts {
            0 => String::new(),
            n => format!("; {n} agent(s) NOT in their slot (forming timed out)"),
        }
    )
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

/// The scenario `name_or_path` with a preset, `--set` overrides and `--realism` overrides laid
/// over it, every one checked; shared by `sim`, `demo` and `sweep`.
pub fn load_scenario(
    name_or_path: &str,
    preset: Option<&str>,
    sets: &[String],
    realism: &[String],
) -> Result<Scenario, spfc_config::ConfigError> {
    let sets = spfc_config::set::parse_all(sets)?;
    let mut sc = Scenario::load_with(&scenario::resolve(name_or_path), preset, &sets)?;
    scenario::realism::apply(&mut sc, None, realism)?;
    Ok(sc)
}

/// The output folder: `--out` (cleared only if spfc made it), else a new one under `root`.
pub fn out_folder(out: Option<&Path>, root: &str, name: &str) -> Result<PathBuf, String> {
    use spfc_lab::demo::out_dir;
    match out {
        Some(o) => out_dir::prepare(o),
        None => out_dir::prepare(&out_dir::fresh(Path::new(root), name)),
    }
}

pub fn run(args: Args) -> ExitCode {
    let base = match load_scenario(
        &args.scenario,
        args.preset.as_deref(),
        &args.set,
        &args.realism,
    ) {
        Ok(s) => s,
        Err(e) => return crate::cli::usage_error(e),
    };
    // The soak writes nothing: no folder for it.
    if let Some(n) = args.repeat {
        if n == 0 {
            return crate::cli::usage_error("--repeat 0: allowed N ≥ 1");
        }
        return soak(&base, n, args.seed);
    }
    let sc = match args.agents {
        Some(n) => match sim::generate::scale(&base, n) {
            Ok(s) => s,
            Err(e) => return crate::cli::usage_error(e),
        },
        None => base,
    };
    let out = match out_folder(args.out.as_deref(), "sim-out", &sc.name) {
        Ok(o) => o,
        Err(e) => return crate::cli::usage_error(e),
    };
    let opts = SimOptions { seed: args.seed };
    if !args.scale.is_empty() {
        return scale(&sc, &args.scale, &out, opts, !args.no_plots);
    }
    let r = match sim::run(&sc, &opts) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = write_run(&out, &sc, args.seed, &r, !args.no_plots) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    print!("{}", thesis::table(&r.metrics));
    println!("{}", forming_line(&r));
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
        if let Err(e) = write_run(&out.join(n.to_string()), &sc, opts.seed, &r, plots_too) {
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
