//! `spfc identify --config AGENT.toml [--area M] [--out FILE]`: drive one robot through a short
//! excitation (speed steps, spins and arcs, each undone, ~29 s), record its wheel commands and
//! Motive's poses of it, and fit its wheel model (per-wheel gain, lag, acceleration limit, wheel
//! base: [`spfc_lab::identify`]). The result is the agent file's `[model]` section, printed or
//! written to FILE.
//!
//! Every step goes through the drive check's guarded step (`doctor::drive::Drive`):
//! Ctrl-C or SIGTERM, the station's stop-all, a bump, wheel drop or cliff, the robot leaving
//! Safe mode, Motive silent for 0.5 s, or the robot leaving the area stop the wheels at once;
//! the robot is left in Passive on every path.

use super::doctor::drive::{Drive, Mocap, StopAll};
use spfc_hal::base::Base;
use spfc_lab::identify::{self, Command, PoseSample, WheelModel};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The robot's agent file (its serial port, mocap body and limits).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Side of the free square of floor around the robot (m): the drive stops if the robot gets
    /// farther than half of it from where it started. The excitation needs 0.8 m at least.
    #[arg(long, value_name = "M", default_value_t = 1.5)]
    pub area: f64,
    /// Write the `[model]` section to FILE (default: print it), and beside it FILE.png: the
    /// measured path and the identified model's.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// The excitation's fastest wheel speed (m/s), also capped by the agent file's limit.
const WHEEL_MAX: f64 = 0.3;

pub fn run(a: Args) -> ExitCode {
    if !(a.area.is_finite() && (0.8..=20.0).contains(&a.area)) {
        return super::usage_error(format!(
            "--area {}: allowed 0.8 ..= 20 m (the excitation goes up to 0.35 m from its start)",
            a.area
        ));
    }
    let cfg = match super::doctor::load(&a.config) {
        Ok(c) => c,
        Err(e) => return super::usage_error(e),
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("error: the signal handler that stops the drive: {e}");
            return ExitCode::FAILURE;
        }
    }
    match identify_robot(&cfg, &a, &stop) {
        Ok(text) => {
            match &a.out {
                Some(f) => {
                    if let Err(e) = std::fs::write(f, &text) {
                        eprintln!("error: {}: {e}", f.display());
                        return ExitCode::FAILURE;
                    }
                    eprintln!(
                        "spfc identify: [model] written to {} (append it to {} to use it)",
                        f.display(),
                        a.config.display()
                    );
                }
                None => print!("{text}"),
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Drive, record, fit; the `[model]` text with a comment saying what it came from.
fn identify_robot(
    cfg: &spfc_config::AgentConfig,
    a: &Args,
    stop: &AtomicBool,
) -> Result<String, String> {
    let client = super::run::connect_mocap(cfg)?;
    let body = client.settings().body_id;
    let up = client.settings().up_axis;
    let mocap = Mocap::start(client);
    // The nominal robot drives the excitation: no identified gain or wheel base of an earlier
    // fit may shape the commands this fit is made from.
    let mut s = super::run::base_settings(cfg);
    let nominal_b = match cfg.robot.model {
        spfc_config::Model::Create1 => 0.258,
        spfc_config::Model::Create2 => 0.235,
    };
    let b = cfg.robot.wheel_base.unwrap_or(nominal_b);
    s.wheel_base = Some(b);
    s.wheel_gain = [1.0; 2];
    s.startup_timeout = Duration::from_secs(5);
    if let Some(who) = super::base::stop::exclusive_holder(&s.port) {
        return Err(format!(
            "{} is in use by {who}: stop it first (systemctl stop spfc@NAME)",
            s.port.display()
        ));
    }
    let mut robot = spfc_hal::oi::Create::open(s).map_err(|e| format!("robot: {e}"))?;
    let formation = spfc_config::build_path(cfg)
        .and_then(|p| spfc_config::load_formation(cfg, p.as_ref()))
        .ok()
        .flatten();
    let mut stop_all = formation
        .as_ref()
        .and_then(|f| StopAll::listen(f, cfg.agent.id).ok());
    let wheel_max = cfg
        .controller
        .wheel_speed_max
        .map_or(WHEEL_MAX, |m| m.min(WHEEL_MAX));
    let recorded = excite(
        &mut robot,
        &mocap,
        stop,
        stop_all.as_mut(),
        body,
        b,
        wheel_max,
        a.area / 2.0,
    );
    let shutdown = robot.shutdown();
    let track = mocap.lock().track.take().unwrap_or_default();
    drop(mocap);
    let (t0, cmds) = recorded.map_err(|why| {
        format!("stopped: {why}; the wheels were stopped and the robot left in Passive")
    })?;
    shutdown.map_err(|e| format!("could not stop the robot cleanly: {e}"))?;
    let poses: Vec<PoseSample> = track
        .iter()
        .filter(|(at, _, _)| *at >= t0)
        .map(|(at, p, q)| {
            let f = up.to_floor(*p, *q);
            PoseSample {
                t: at.duration_since(t0).as_secs_f64(),
                x: f.x,
                y: f.y,
                theta: f.theta,
            }
        })
        .collect();
    let start = WheelModel {
        wheel_base: b,
        ..WheelModel::nominal()
    };
    let fit = identify::fit(&cmds, &poses, start).map_err(|e| e.to_string())?;
    let m = fit.model;
    eprintln!(
        "spfc identify: body {body}, {} poses over {:.1} s: gain right {:.4} left {:.4}, lag \
         {:.1} ms, acceleration {:.3} m/s², wheel base {:.4} m; residuals {:.1} mm, {:.2}°",
        poses.len(),
        poses.last().map_or(0.0, |p| p.t),
        m.gain[0],
        m.gain[1],
        m.lag * 1e3,
        m.accel,
        m.wheel_base,
        fit.rms_position_m * 1e3,
        fit.rms_heading_rad.to_degrees()
    );
    if let Some(out) = &a.out {
        let png = out.with_extension("png");
        let measured: Vec<(f64, f64)> = poses.iter().map(|p| (p.x, p.y)).collect();
        let predicted: Vec<(f64, f64)> = identify::rollout(&m, &cmds, &poses)
            .iter()
            .map(|p| (p.x, p.y))
            .collect();
        let title = format!(
            "spfc identify: body {body}, residuals {:.1} mm, {:.2}°",
            fit.rms_position_m * 1e3,
            fit.rms_heading_rad.to_degrees()
        );
        match spfc_lab::plots::write_identify(&png, &title, &measured, &predicted) {
            Ok(f) => eprintln!("spfc identify: plot {}", f.display()),
            Err(e) => eprintln!("spfc identify: no plot: {e}"),
        }
    }
    Ok(format!(
        "# spfc identify on {} (body {body}, {} poses, {} iterations)\n{}",
        a.config.display(),
        fit.samples,
        fit.iterations,
        fit.model_toml()
    ))
}

/// Drive the excitation (10 ms guarded steps); the instant it started and the wheel commands
/// from then on (piecewise constant: one per leg).
#[allow(clippy::too_many_arguments)]
fn excite<B: Base>(
    robot: &mut B,
    mocap: &Mocap,
    stop: &AtomicBool,
    stop_all: Option<&mut StopAll>,
    body: i32,
    wheel_base: f64,
    wheel_max: f64,
    limit_m: f64,
) -> Result<(Instant, Vec<Command>), String> {
    let mut d = Drive::new(robot, mocap, stop, stop_all, body, limit_m)?;
    mocap.lock().track = Some(Vec::with_capacity(4096));
    let t0 = Instant::now();
    let mut timer = spfc_hal::rt::Periodic::new(Duration::from_millis(10), Duration::ZERO, t0);
    let mut cmds = Vec::new();
    let mut leg_start = 0.0;
    for (secs, [r, l]) in identify::excitation(wheel_max) {
        cmds.push(Command {
            t: leg_start,
            wheels: [r, l],
        });
        let (v, w) = ((r + l) / 2.0, (r - l) / wheel_base);
        let end = leg_start + secs;
        while t0.elapsed().as_secs_f64() < end {
            d.step(v, w)?;
            timer.wait();
        }
        leg_start = end;
    }
    d.step(0.0, 0.0)?;
    Ok((t0, cmds))
}
