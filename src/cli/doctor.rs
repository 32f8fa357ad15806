//! `spfc doctor --config FILE`: is this computer ready to run this agent? One line per check,
//! ✓ / ✗ / ⚠ and, for each ✗ or ⚠, the fix. Exit 0 only when every check the executive needs
//! passes (✗ is such a check failing; ⚠ is advice: Wi-Fi power saving, CPU governor, clock,
//! neighbour latency, which degrade a run but do not stop it; the clock offsets to the
//! neighbours and the station fail only when beyond the formation's `clock_tolerance`, and
//! warn when a peer does not answer). `--json` prints one object.
//!
//! It tests rather than guesses where it can: it starts the robot (and stops it again, as
//! `spfc base` does), asks the kernel for SCHED_FIFO on a scratch thread, and reads the mocap
//! stream for this agent's rigid body. Run it as the user the service runs as (`sudo -u spfc`):
//! the serial permissions and real-time limits it reports are this process's.

mod clock;
pub(crate) mod drive;
mod files;
mod limits;
mod mocap;
mod peers;
mod serial;

use spfc_config::{self as config, AgentConfig};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The agent's configuration file (as `spfc run --config`).
    #[arg(long)]
    pub config: PathBuf,
    /// Print one JSON object instead of lines.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the robot and for the rigid body in the mocap stream (s).
    #[arg(long, default_value_t = 3.0, value_parser = parse_wait)]
    pub wait: f64,
    /// After the checks pass, drive the robot about 8 cm forward and turn it about 29° on the
    /// spot (0.1 m/s, 0.5 rad/s) and compare with what Motive saw: names another robot's body,
    /// a wrong or mirrored up axis, swapped wheels or a rotated rigid body. Wheels on the
    /// floor, one robot, 0.3 m of free floor; Ctrl-C stops it.
    #[arg(long)]
    pub drive_check: bool,
}

fn parse_wait(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.5..=60.0).contains(&v) => Ok(v),
        _ => Err(format!("expected seconds in 0.5 ..= 60, got {s:?}")),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Fail,
    Warn,
    Skip,
}

/// One check's verdict.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub check: &'static str,
    pub status: Status,
    /// Whether the executive needs it (a failure makes the exit code 1).
    pub required: bool,
    pub detail: String,
    pub fix: Option<String>,
}

impl Check {
    pub(super) fn ok(check: &'static str, detail: impl Into<String>) -> Check {
        Check {
            check,
            status: Status::Ok,
            required: true,
            detail: detail.into(),
            fix: None,
        }
    }
    pub(super) fn fail(
        check: &'static str,
        detail: impl Into<String>,
        fix: impl Into<String>,
    ) -> Check {
        Check {
            status: Status::Fail,
            fix: Some(fix.into()),
            ..Check::ok(check, detail)
        }
    }
    pub(super) fn skip(check: &'static str, because: &str) -> Check {
        Check {
            status: Status::Skip,
            ..Check::ok(check, format!("not checked: {because}"))
        }
    }
    /// Advice, not a requirement: a failure becomes ⚠ and leaves the exit code alone.
    fn advisory(mut self) -> Check {
        self.required = false;
        if self.status == Status::Fail {
            self.status = Status::Warn;
        }
        self
    }
    fn mark(&self) -> &'static str {
        match self.status {
            Status::Ok => "✓",
            Status::Fail => "✗",
            Status::Warn => "⚠",
            Status::Skip => "-",
        }
    }
}

pub fn run(a: Args) -> ExitCode {
    let mut checks = diagnose(&a.config, Duration::from_secs_f64(a.wait));
    if a.drive_check {
        checks.push(drive::after(&a.config, &checks));
    }
    let ok = checks
        .iter()
        .all(|c| !c.required || c.status != Status::Fail);
    if a.json {
        let o = serde_json::json!({
            "config": a.config.display().to_string(),
            "ok": ok,
            "checks": checks,
        });
        println!("{o}");
    } else {
        for c in &checks {
            match &c.fix {
                Some(f) => println!("{} {}: {} — fix: {f}", c.mark(), c.check, c.detail),
                None => println!("{} {}: {}", c.mark(), c.check, c.detail),
            }
        }
        let failed = checks.iter().filter(|c| c.status == Status::Fail).count();
        let warned = checks.iter().filter(|c| c.status == Status::Warn).count();
        println!(
            "{}: {failed} failed, {warned} advisory",
            if ok { "ready" } else { "NOT READY" }
        );
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// Every check, in the order printed.
pub fn diagnose(file: &Path, wait: Duration) -> Vec<Check> {
    let cfg = match load(file) {
        Ok(c) => c,
        Err(e) => {
            return vec![Check::fail(
                "config",
                e,
                "correct the file (`spfc check FILE` names the key; docs/reference/agent-file.md lists them)",
            )];
        }
    };
    let mut out = vec![Check::ok("config", format!("{} is valid", file.display()))];
    let port = cfg.resolve(&cfg.robot.port);
    let port_check = serial::serial_port(&port);
    let port_ok = port_check.status == Status::Ok;
    out.push(port_check);
    let iface = mocap::mocap_interface(&cfg);
    let iface_ok = iface.status == Status::Ok;
    let iface_name = mocap::iface_name_of(&cfg);
    out.push(iface);
    // The robot and the mocap stream each wait up to `wait`; side by side, not one after the other.
    let (robot, mocap) = std::thread::scope(|s| {
        let r = s.spawn(|| {
            if port_ok {
                serial::robot(&cfg, wait)
            } else {
                Check::skip("robot", "the serial port failed")
            }
        });
        let m = if iface_ok {
            mocap::mocap_stream(&cfg, wait)
        } else {
            Check::skip("mocap stream", "the mocap interface failed")
        };
        let r = r
            .join()
            .unwrap_or_else(|_| Check::fail("robot", "check panicked", "report a bug"));
        (r, m)
    });
    out.push(robot);
    out.push(mocap);
    out.push(limits::realtime(cfg.threads.priority.top()));
    out.push(limits::memlock(cfg.threads.mlockall));
    out.push(files::log_disk(&cfg));
    out.push(files::key_file(&cfg));
    out.push(peers::neighbours(&cfg).advisory());
    out.push(clock::offsets(&cfg));
    out.push(peers::clock().advisory());
    out.push(mocap::wifi_power_save(iface_name.as_deref()).advisory());
    out.push(limits::cpu_governor().advisory());
    out
}

/// The agent file, its path and its formation, validated as `spfc run` does.
pub(crate) fn load(file: &Path) -> Result<AgentConfig, String> {
    let cfg = config::load(file).map_err(|e| e.to_string())?;
    let path = config::build_path(&cfg).map_err(|e| e.to_string())?;
    let formation = config::load_formation(&cfg, path.as_ref()).map_err(|e| e.to_string())?;
    if path.is_none() && formation.is_none() {
        // As `spfc run` refuses it: the planner's path messages are authenticated with the key.
        return Err(format!(
            "{}: path.source = \"planner\" needs a [formation]",
            cfg.source_file
        ));
    }
    Ok(cfg)
}
