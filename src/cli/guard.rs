//! `spfc guard` (started by `spfc run`, not by hand): the robot's stop for the deaths no signal
//! handler sees — SIGKILL, the OOM killer, an abort. `spfc run` starts it before its threads,
//! holding the write end of its stdin; when that end closes without the word `clean` (the
//! executive shut the robot down itself), the executive is gone and this process writes the
//! stop sequence over the port (`spfc_hal::oi::halt`), then exits.

use spfc_hal::oi;
use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The word `spfc run` writes on a clean exit.
pub const CLEAN: &[u8] = b"clean\n";

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Serial device of the robot.
    #[arg(long)]
    pub port: PathBuf,
    /// Robot model (baud rate and stop sequence).
    #[arg(long, default_value = "create2")]
    pub model: oi::Model,
    /// Prefix of its messages (the agent's name).
    #[arg(long, default_value = "guard")]
    pub name: String,
}

pub fn run(a: Args) -> ExitCode {
    // Terminal and session signals go to the whole process group: this process must outlive
    // the executive it watches, so it ends only by its stdin's end.
    for sig in [libc::SIGINT, libc::SIGHUP, libc::SIGTERM, libc::SIGQUIT] {
        // SAFETY: setting a signal's disposition to SIG_IGN before any thread exists.
        unsafe { libc::signal(sig, libc::SIG_IGN) };
    }
    let mut said = Vec::new();
    let _ = std::io::stdin().lock().read_to_end(&mut said);
    if said.ends_with(CLEAN) {
        return ExitCode::SUCCESS;
    }
    let s = oi::Settings::new(a.port.clone(), a.model);
    match oi::halt::halt(&s, Duration::from_secs(2)) {
        Ok(took) => {
            spfc_logs::say!(
                "{}: guardian: the executive died; wrote stop to {} ({:.1} ms after)",
                a.name,
                a.port.display(),
                took.as_secs_f64() * 1e3
            );
            spfc_logs::say::flush(Duration::from_millis(200));
            ExitCode::SUCCESS
        }
        Err(e) => {
            spfc_logs::say!(
                "{}: guardian: the executive died; could not stop the robot: {e}",
                a.name
            );
            spfc_logs::say::flush(Duration::from_millis(200));
            ExitCode::from(1)
        }
    }
}
