//! `spfc solve` (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> std::process::ExitCode {
    eprintln!("spfc solve: not implemented yet");
    std::process::ExitCode::from(1)
}
