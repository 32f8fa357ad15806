//! latency-hist: reports and plots of spfc's latency logs, and the round-trip probe.
use clap::Parser;

fn main() -> std::process::ExitCode {
    latency_hist::cli::run(latency_hist::cli::Cli::parse())
}
