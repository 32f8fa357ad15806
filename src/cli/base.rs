//! `spfc base`: the lab's "does this robot answer?" tool. Runs the driver's start-up sequence,
//! optionally drives at (V, W) for SECS seconds, prints the decoded sensor state, and always
//! leaves the robot stopped and out of Safe/Full on exit (also on SIGINT/SIGTERM).
//! `--stop` only sends the stop sequence (see [`stop`]), for the service's `ExecStopPost=`.

pub mod stop;

use spfc_hal::base::BaseError as _;
use spfc_hal::base::{Base, BaseErrorKind, BaseState, OiMode};
use spfc_hal::oi::{Create, ModeRequest, Model, Settings};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Serial device of the robot (e.g. /dev/ttyUSB0 or an emulator's DIR/create1).
    #[arg(long, required_unless_present = "config", conflicts_with = "config")]
    pub port: Option<PathBuf>,
    /// Take the port and model from this agent file (`[robot] port`, `model`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot model: create1 (57600 baud) or create2 (115200 baud).
    #[arg(long, default_value = "create2", conflicts_with = "config")]
    pub model: Model,
    /// Only stop: send Drive Direct 0,0, Start and (Create 2) Stop over the port, even while
    /// another process holds it (as root), and exit. No start-up, no reading.
    #[arg(long, conflicts_with_all = ["drive", "for_secs", "sensors", "json"])]
    pub stop: bool,
    /// Mode to run in: safe or full.
    #[arg(long, default_value = "safe")]
    pub mode: ModeRequest,
    /// Drive at V m/s forward and W rad/s counter-clockwise (needs --for).
    #[arg(long, value_name = "V,W", value_parser = parse_vw, allow_hyphen_values = true)]
    pub drive: Option<(f64, f64)>,
    /// How long to run (s). Without --drive the robot only streams.
    #[arg(long = "for", value_name = "SECS", value_parser = parse_secs)]
    pub for_secs: Option<f64>,
    /// Print the decoded sensor state (one line per stream frame).
    #[arg(long)]
    pub sensors: bool,
    /// Print one JSON object per stream frame instead of text.
    #[arg(long)]
    pub json: bool,
    /// Subtract 1 from the reported OI mode (some 600-series robots report mode + 1).
    #[arg(long)]
    pub mode_workaround: bool,
}

fn parse_vw(s: &str) -> Result<(f64, f64), String> {
    let err = || format!("expected V,W (m/s, rad/s), got {s:?}");
    let (a, b) = s.split_once(',').ok_or_else(err)?;
    let v: f64 = a.trim().parse().map_err(|_| err())?;
    let w: f64 = b.trim().parse().map_err(|_| err())?;
    if !(v.is_finite() && w.is_finite()) || v.abs() > 0.5 || w.abs() > 4.3 {
        return Err(format!("{s:?}: need |V| ≤ 0.5 m/s and |W| ≤ 4.3 rad/s"));
    }
    Ok((v, w))
}

fn parse_secs(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 86_400.0 => Ok(v),
        _ => Err(format!("expected seconds in (0, 86400], got {s:?}")),
    }
}

fn mode_name(m: OiMode) -> &'static str {
    match m {
        OiMode::Unknown => "unknown",
        OiMode::Off => "off",
        OiMode::Passive => "passive",
        OiMode::Safe => "safe",
        OiMode::Full => "full",
    }
}

fn print_state(s: &BaseState, json: bool) {
    if json {
        let o = serde_json::json!({
            "mode": mode_name(s.mode),
            "connected": s.connected,
            "bump_left": s.bump_left,
            "bump_right": s.bump_right,
            "wheel_drop": s.wheel_drop,
            "cliff": s.cliff,
            "voltage_v": s.voltage_v,
            "current_a": s.current_a,
            "charge_ah": s.charge_ah,
            "capacity_ah": s.capacity_ah,
            "distance_m": s.distance_m,
            "angle_rad": s.angle_rad,
            "encoder_left": s.encoder_left,
            "encoder_right": s.encoder_right,
            "requested_right_mps": s.requested_right_mps,
            "requested_left_mps": s.requested_left_mps,
            "frames_good": s.frames_good,
            "bad_checksums": s.bad_checksums,
            "skipped_bytes": s.skipped_bytes,
            "reconnects": s.reconnects,
        });
        println!("{o}");
    } else {
        println!(
            "mode={} bumps(l,r)={},{} drop={} cliff={} V={:.2} I={:.3}A charge={:.3}/{:.3}Ah dist={:.4}m angle={:.4}rad enc={},{} req(r,l)={:.3},{:.3} frames={} bad={} skipped={}",
            mode_name(s.mode),
            s.bump_left as u8,
            s.bump_right as u8,
            s.wheel_drop as u8,
            s.cliff as u8,
            s.voltage_v,
            s.current_a,
            s.charge_ah,
            s.capacity_ah,
            s.distance_m,
            s.angle_rad,
            s.encoder_left,
            s.encoder_right,
            s.requested_right_mps,
            s.requested_left_mps,
            s.frames_good,
            s.bad_checksums,
            s.skipped_bytes
        );
    }
}

/// The port and model asked for: from `--config`, else `--port`/`--model`.
fn port_and_model(args: &Args) -> Result<(PathBuf, Model), ExitCode> {
    let Some(file) = &args.config else {
        let port = args.port.clone().unwrap_or_default();
        return Ok((port, args.model));
    };
    let cfg = spfc_config::load(file).map_err(super::usage_error)?;
    let model = match cfg.robot.model {
        spfc_config::Model::Create1 => Model::Create1,
        spfc_config::Model::Create2 => Model::Create2,
    };
    Ok((cfg.resolve(&cfg.robot.port), model))
}

pub fn run(mut args: Args) -> ExitCode {
    let (port, model) = match port_and_model(&args) {
        Ok(pm) => pm,
        Err(code) => return code,
    };
    if args.stop {
        return match stop::stop_over_port(&port, model) {
            Ok(bytes) => {
                println!("{}: sent stop {bytes:?}", port.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("spfc base --stop: {e}");
                ExitCode::from(1)
            }
        };
    }
    args.model = model;
    if args.drive.is_some() && args.for_secs.is_none() {
        return super::usage_error("--drive needs --for SECS (the robot must not drive unbounded)");
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("spfc base: cannot install signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    let mut settings = Settings::new(&port, args.model);
    settings.mode = args.mode;
    settings.mode_report_offset = args.mode_workaround as u8;
    let mut robot = match Create::open(settings) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("spfc base: {e}");
            return ExitCode::from(1);
        }
    };
    let first = robot.state();
    if !args.sensors && !args.json {
        println!(
            "{}: {} answers, mode {}",
            port.display(),
            args.model,
            mode_name(first.mode)
        );
    }
    let verbose = args.sensors || args.json;
    let t0 = Instant::now();
    let period = Duration::from_millis(10);
    let mut deadline = Instant::now();
    let mut printed = 0;
    let mut code = ExitCode::SUCCESS;
    let run_for = args.for_secs.map(Duration::from_secs_f64);
    // Without --for and without printing, one check is all that was asked.
    let once = run_for.is_none() && !verbose;
    while !stop.load(Ordering::Relaxed) && !once && run_for.is_none_or(|d| t0.elapsed() < d) {
        match robot.poll() {
            Ok(s) => {
                if verbose && s.frames_good != printed {
                    printed = s.frames_good;
                    print_state(&s, args.json);
                }
            }
            Err(e)
                if e.kind() == BaseErrorKind::Disconnected
                    || e.kind() == BaseErrorKind::Timeout =>
            {
                eprintln!("spfc base: {e}; reconnecting");
            }
            Err(e) => {
                eprintln!("spfc base: {e}");
                code = ExitCode::from(1);
                break;
            }
        }
        if let Some((v, w)) = args.drive
            && let Err(e) = robot.drive(v, w)
            && e.kind() != BaseErrorKind::Disconnected
        {
            eprintln!("spfc base: {e}");
        }
        deadline += period;
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        } else {
            deadline = now;
        }
    }
    if let Err(e) = robot.shutdown() {
        eprintln!("spfc base: shutdown: {e}");
        code = ExitCode::from(1);
    }
    if !verbose {
        let s = robot.state();
        println!(
            "distance {:.4} m, angle {:.4} rad, battery {:.2} V {:.3} Ah, frames {} (bad {}, skipped bytes {})",
            s.distance_m,
            s.angle_rad,
            s.voltage_v,
            s.charge_ah,
            s.frames_good,
            s.bad_checksums,
            s.skipped_bytes
        );
    }
    code
}
