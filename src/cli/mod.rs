//! The `spfc` subcommands: one module each, holding its clap `Args` and its `run`.

pub mod base;
pub mod check;
pub mod demo;
pub mod doctor;
pub mod footprint;
pub mod guard;
pub mod identify;
pub mod lab;
pub mod metrics;
pub mod mocap;
pub mod operator;
pub mod plan;
pub mod results;
pub mod run;
pub mod sim;
pub mod solve;
pub mod station;
pub mod sweep;

/// Print a one-line error naming what was wrong and return exit code 2 (bad usage/input).
pub fn usage_error(msg: impl std::fmt::Display) -> std::process::ExitCode {
    eprintln!("error: {msg}");
    std::process::ExitCode::from(2)
}
