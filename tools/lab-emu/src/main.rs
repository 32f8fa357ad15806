use clap::Parser;

fn main() -> std::process::ExitCode {
    lab_emu::run(lab_emu::Args::parse())
}
