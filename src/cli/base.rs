//! `spfc base` (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> std::process::ExitCode {
    eprintln!("spfc base: not implemented yet");
    std::process::ExitCode::from(1)
}
