use clap::{Parser, Subcommand};
use spfc::cli;
use std::process::ExitCode;

/// spfc — distributed spatial predictive formation control for iRobot Create teams.
#[derive(Parser)]
#[command(name = "spfc", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan a Dubins path between two poses and print it.
    Plan(cli::plan::Args),
    /// Write a formation's keys: the group key and the operator station's key pair.
    Keygen(cli::operator::KeygenArgs),
    /// Stop every robot of a formation (signed stop-all, repeated for 1 s); they hold until
    /// `spfc resume` or a new plan.
    Stop(cli::operator::CommandArgs),
    /// Let a formation stopped by `spfc stop` drive on (signed resume).
    Resume(cli::operator::CommandArgs),
    /// The lab station in a browser: live map, goal pose, Go, Stop all, Resume.
    Station(cli::station::Args),
    /// Solve MPC problem instances read as JSON lines on stdin.
    Solve(cli::solve::Args),
    /// Talk to one robot over its Open Interface: start-up, drive, print sensors.
    Base(cli::base::Args),
    /// Connect to the motion-capture stream and print decoded frames.
    Mocap(cli::mocap::Args),
    /// Run one robot's executive: mocap in, MPC, serial Open Interface out.
    Run(cli::run::Args),
    /// A lab's files from its facts: `spfc lab init DIR` (formation, keys, agent files,
    /// station command, placement sheet).
    Lab(cli::lab::Args),
    /// Validate agent, formation and scenario files (the kind is told from the keys).
    Check(cli::check::Args),
    /// Is this computer ready to run this agent? One line per check, with the fix.
    Doctor(cli::doctor::Args),
    /// Fit one robot's wheel model (gains, lag, acceleration, wheel base) from a short drive
    /// seen by Motive: the agent file's `[model]` section.
    Identify(cli::identify::Args),
    /// Run a formation scenario in real time on the emulated lab (default: the triangle).
    Demo(cli::demo::Args),
    /// The thesis-vs-spfc table from demo/sim output folders.
    Results(cli::results::Args),
    /// Run a formation scenario lockstep on a virtual clock (faster than real time).
    Sim(cli::sim::Args),
    /// Compare two configurations over the same seeds on the lockstep simulator.
    Sweep(cli::sweep::Args),
    /// The metrics of real runs from the agents' own logs (mocap poses for the truth).
    Metrics(cli::metrics::Args),
    /// Started by `spfc run`: stops the robot if the executive dies without a word.
    #[command(hide = true)]
    Guard(cli::guard::Args),
    /// Run the emulated lab (Creates on pseudo-terminals + Motive stream), as `lab-emu` does.
    LabEmu(Box<lab_emu::Args>),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Plan(a) => cli::plan::run(a),
        Command::Keygen(a) => cli::operator::run_keygen(a),
        Command::Stop(a) => cli::operator::run_command(a, spfc_wire::command::Command::StopAll),
        Command::Resume(a) => cli::operator::run_command(a, spfc_wire::command::Command::Resume),
        Command::Station(a) => cli::station::run(a),
        Command::Solve(a) => cli::solve::run(a),
        Command::Base(a) => cli::base::run(a),
        Command::Mocap(a) => cli::mocap::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::Lab(a) => cli::lab::run(a),
        Command::Check(a) => cli::check::run(a),
        Command::Doctor(a) => cli::doctor::run(a),
        Command::Identify(a) => cli::identify::run(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Results(a) => cli::results::run(a),
        Command::Sweep(a) => cli::sweep::run(a),
        Command::Metrics(a) => cli::metrics::run(a),
        Command::LabEmu(a) => lab_emu::run(*a),
        Command::Sim(a) => cli::sim::run(a),
        Command::Guard(a) => cli::guard::run(a),
    }
}
