//! The command line: `latency-hist [report] FILE...`, `--compare A B`, `ping`, `echo`.
//!
//! Exit codes: 0 success; 1 the run itself failed (ping got no reply, a socket broke);
//! 2 bad usage or unusable input (a missing, truncated or foreign log), with a one-line error.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use clap::{Args, Parser, Subcommand};

use crate::log::{Log, Window, merge_stages};
use crate::plot::{self, Format};
use crate::probe::{self, PingSettings};
use crate::report::{self, Run};
use crate::stages;

#[derive(Debug, Parser)]
#[command(
    name = "latency-hist",
    version,
    about = "Latency reports and plots from spfc's HdrHistogram interval logs, and a UDP round-trip probe",
    args_conflicts_with_subcommands = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no subcommand, `latency-hist FILE...` is `latency-hist report FILE...`.
    #[command(flatten)]
    pub report: ReportArgs,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Per-stage percentiles and histograms of one or more logs (pooled), or two side by side.
    Report(ReportArgs),
    /// Send echo requests and log round trips (tags `rtt`, `rtt_half`).
    Ping(PingArgs),
    /// Answer echo requests until stopped.
    Echo(EchoArgs),
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Interval logs (`latency.hlog` from `spfc run`, or `ping --log`); several are pooled.
    #[arg(value_name = "FILE", conflicts_with = "compare")]
    pub files: Vec<PathBuf>,
    /// Two logs side by side, with B − A differences.
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    pub compare: Option<Vec<PathBuf>>,
    /// Only intervals starting at or after this many seconds into the run.
    #[arg(long, value_name = "S")]
    pub from: Option<f64>,
    /// Only intervals starting before this many seconds into the run.
    #[arg(long, value_name = "S")]
    pub to: Option<f64>,
    /// Print the report as JSON (all figures in nanoseconds) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write the plots as PNG to this file.
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
    /// Write the plots as SVG to this file.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Rows of the text histogram, before the overflow row.
    #[arg(long, default_value_t = report::DEFAULT_ROWS as u16, value_parser = clap::value_parser!(u16).range(1..=1000))]
    pub rows: u16,
    /// Width of a text-histogram row in µs (default: a 1-2-5 width reaching p99).
    #[arg(long, value_name = "US")]
    pub width: Option<f64>,
}

#[derive(Debug, Args)]
pub struct PingArgs {
    /// Address of the echo (`latency-hist echo`, or a running `spfc run`'s consensus socket).
    #[arg(long, value_name = "ADDR")]
    pub to: SocketAddr,
    /// Requests to send.
    #[arg(long, default_value_t = 1000)]
    pub count: u64,
    /// Requests per second.
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
    pub rate: f64,
    /// Bytes per request, header (24) included.
    #[arg(long, value_name = "BYTES", default_value_t = 64)]
    pub size: usize,
    /// Write round trips to this interval log.
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
    /// Seconds to wait for late replies after the last request.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub wait: f64,
    /// Seconds per histogram interval in the log.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub interval: f64,
}

#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Address to listen on (port 0 picks one; the first line printed says which).
    #[arg(long, value_name = "ADDR")]
    pub bind: SocketAddr,
    /// Stop after this many seconds (default: until interrupted).
    #[arg(long = "for", value_name = "SECS")]
    pub for_secs: Option<f64>,
}

/// `print!` that ignores a closed stdout (`latency-hist … | head` must not panic).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// Print a one-line error and return exit code 2 (bad usage or input).
pub fn usage_error(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Some(Command::Report(a)) => run_report(a),
        Some(Command::Ping(a)) => run_ping(a),
        Some(Command::Echo(a)) => run_echo(a),
        None => run_report(cli.report),
    }
}

fn seconds(key: &str, s: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| format!("invalid --{key}={s}: expected a non-negative number of seconds"))
}

pub fn run_report(args: ReportArgs) -> ExitCode {
    for (key, v) in [("from", args.from), ("to", args.to)] {
        if let Some(v) = v
            && !(v.is_finite() && v >= 0.0)
        {
            return usage_error(format!(
                "invalid --{key}={v}: expected seconds ≥ 0 into the run"
            ));
        }
    }
    if let (Some(f), Some(t)) = (args.from, args.to)
        && f >= t
    {
        return usage_error(format!("--from {f} must be before --to {t}"));
    }
    let width_ns = match args.width {
        Some(w) if w.is_finite() && w > 0.0 && w <= 1e9 => {
            Some(((w * 1000.0).round() as u64).max(1))
        }
        Some(w) => return usage_error(format!("invalid --width={w}: expected µs above 0")),
        None => None,
    };
    let rows = report::Rows {
        rows: args.rows.into(),
        width_ns,
    };
    let window = Window {
        from_s: args.from,
        to_s: args.to,
    };
    let groups: Vec<Vec<PathBuf>> = match (&args.compare, args.files.is_empty()) {
        (Some(pair), _) => pair.iter().map(|p| vec![p.clone()]).collect(),
        (None, false) => vec![args.files.clone()],
        (None, true) => {
            return usage_error(
                "no log given: latency-hist [report] FILE... | --compare A B | ping | echo (see --help)",
            );
        }
    };
    let mut runs = Vec::new();
    let mut all_notes: Vec<Vec<String>> = Vec::new();
    for group in &groups {
        let mut logs = Vec::new();
        for path in group {
            match Log::read(path) {
                Ok(log) => logs.push(log),
                Err(e) => return usage_error(e),
            }
        }
        let label = group
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(" + ");
        let notes: Vec<String> = logs
            .iter()
            .flat_map(|l| {
                l.notes
                    .iter()
                    .map(move |n| format!("{}: {n}", l.path.display()))
            })
            .collect();
        all_notes.push(notes);
        let stages = merge_stages(&logs, window);
        if stages.is_empty() {
            return usage_error(format!(
                "{label} has no samples in the window from {} s to {} (the run spans {:.1} s)",
                args.from.unwrap_or(0.0),
                args.to.map_or("the end".to_string(), |t| format!("{t} s")),
                logs.iter().map(Log::span_s).fold(0.0, f64::max)
            ));
        }
        runs.push(Run { label, stages });
    }
    if args.json {
        let mut v = report::render_json(&runs, rows, &window);
        if let Some(list) = v["runs"].as_array_mut() {
            for (run, notes) in list.iter_mut().zip(&all_notes) {
                run["notes"] = serde_json::json!(notes);
            }
        }
        say!("{v}");
    } else {
        for note in all_notes.iter().flatten() {
            say!("{note}");
        }
        say!("{}", report::render_text(&runs, rows));
    }
    for (path, format) in [(&args.png, Format::Png), (&args.svg, Format::Svg)] {
        if let Some(path) = path {
            if let Err(e) = plot::write(path, format, &runs) {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
            if !args.json {
                say!("wrote {}", path.display());
            }
        }
    }
    ExitCode::SUCCESS
}

/// SIGINT/SIGTERM set the flag so runs stop cleanly and still print their counts.
fn stop_flag() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    stop
}

pub fn run_ping(args: PingArgs) -> ExitCode {
    let wait = match seconds("wait", args.wait) {
        Ok(d) => d,
        Err(e) => return usage_error(e),
    };
    let interval = match seconds("interval", args.interval) {
        Ok(d) => d,
        Err(e) => return usage_error(e),
    };
    let settings = PingSettings {
        to: args.to,
        count: args.count,
        rate_hz: args.rate,
        size: args.size,
        wait,
        interval,
        log: args.log.clone(),
    };
    if let Err(e) = settings.validate() {
        return usage_error(e);
    }
    let started = Instant::now();
    let out = match probe::ping(&settings, &stop_flag()) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    say!(
        "ping {}: {} in {:.2} s ({} bytes at {} Hz)",
        args.to,
        out.counters(),
        started.elapsed().as_secs_f64(),
        args.size,
        args.rate
    );
    if out.received == 0 {
        eprintln!(
            "error: no reply from {} (is `latency-hist echo` running there?)",
            args.to
        );
        return ExitCode::from(1);
    }
    let run = Run {
        label: format!("ping {}", args.to),
        stages: vec![
            (stages::RTT.to_owned(), out.rtt),
            (stages::RTT_HALF.to_owned(), out.rtt_half),
        ],
    };
    say!("{}", report::render_text(&[run], report::Rows::default()));
    if let Some(path) = &args.log {
        say!("wrote {}", path.display());
    }
    ExitCode::SUCCESS
}

pub fn run_echo(args: EchoArgs) -> ExitCode {
    let until = match args.for_secs.map(|s| seconds("for", s)).transpose() {
        Ok(d) => d.map(|d| Instant::now() + d),
        Err(e) => return usage_error(e),
    };
    let socket = match probe::bind_echo(args.bind) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    match socket.local_addr() {
        // Tests and scripts read the port from this first line.
        Ok(addr) => say!("echo: listening on {addr}"),
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    }
    match probe::echo(&socket, until, &stop_flag()) {
        Ok(out) => {
            say!("echo: answered={} ignored={}", out.answered, out.ignored);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
