//! `spfc guard` (started by `spfc run`, not by hand): the robot's stop for the deaths no signal
//! handler sees — SIGKILL, the OOM killer, an abort. `spfc run` starts it before its threads,
//! holding the write end of its stdin; when that end closes without the word `clean` (the
//! executive shut the robot down itself), the executive is gone and this process writes the
//! stop sequence over the port, then exits.
//!
//! The port is opened at start, before the executive opens it, and held: a killed executive's
//! TIOCEXCL outlives it for as long as anyone else keeps the tty open (an emulator's pty, a
//! modem prober), and then only root may open it. The first line on stdout tells `spfc run`
//! whether the port is held (`held`) or why not; without it, the stop opens the port after the
//! death (`spfc_hal::oi::halt`), as it does when writing on the held port fails (a replugged
//! cable).

use super::base::stop;
use spfc_hal::oi;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The word `spfc run` writes on a clean exit.
pub const CLEAN: &[u8] = b"clean\n";

/// The guardian's first line when it holds the port.
pub const HELD: &str = "held\n";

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
    let held = stop::open_raw(&a.port, a.model);
    let said_held = match &held {
        Ok(_) => HELD.to_string(),
        Err(e) => format!("not held: {e}\n"),
    };
    {
        let mut out = std::io::stdout().lock();
        let _ = out
            .write_all(said_held.as_bytes())
            .and_then(|_| out.flush());
    }
    let mut said = Vec::new();
    let _ = std::io::stdin().lock().read_to_end(&mut said);
    if said.ends_with(CLEAN) {
        return ExitCode::SUCCESS;
    }
    let t0 = Instant::now();
    let on_held = held
        .map_err(|e| e.to_string())
        .and_then(|f| stop::write_stop(&f, &a.port, a.model).map_err(|e| e.to_string()));
    let reopened = match on_held {
        Ok(_) => Ok(None),
        Err(why) => {
            let s = oi::Settings::new(a.port.clone(), a.model);
            oi::halt::halt(&s, Duration::from_secs(2))
                .map(|_| Some(why))
                .map_err(|e| e.to_string())
        }
    };
    let took = t0.elapsed().as_secs_f64() * 1e3;
    let code = match reopened {
        Ok(None) => {
            spfc_logs::say!(
                "{}: guardian: the executive died; wrote stop to {} ({took:.1} ms after)",
                a.name,
                a.port.display(),
            );
            ExitCode::SUCCESS
        }
        Ok(Some(why)) => {
            spfc_logs::say!(
                "{}: guardian: the executive died; wrote stop to {}, opened again ({why}; {took:.1} ms after)",
                a.name,
                a.port.display(),
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            spfc_logs::say!(
                "{}: guardian: the executive died; could not stop the robot: {e}",
                a.name
            );
            ExitCode::from(1)
        }
    };
    spfc_logs::say::flush(Duration::from_millis(200));
    code
}
