//! Emulated iRobot Creates: one pseudo-terminal per robot (`DIR/create1`, `DIR/create2`, …)
//! playing the robot side of the Open Interface, a motion model integrated at 200 Hz that
//! writes each robot's ground truth into the shared [`World`], scripted faults, and an
//! optional ground-truth CSV. Nothing is printed per frame.
//!
//! - [`robot`]: OI modes, command parser, sensors, stream (pure).
//! - [`motion`]: wheel dynamics and pose integration (pure).
//! - [`fault`]: the `--fault` script.
//! - [`pty`]: the pseudo-terminal and its symlink.

pub mod fault;
pub mod motion;
pub mod pty;
pub mod robot;

use crate::world::{Truth, World};
use fault::{Fault, Kind, Rng};
use robot::{Robot, STREAM_PERIOD_S};
use spfc_hal::oi::model::Model;
use spfc_hal::rt::Periodic;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Integration period of the motion model (200 Hz).
pub const TICK_S: f64 = 0.005;

#[derive(clap::Args, Debug, Clone)]
#[command(after_long_help = FAULT_HELP)]
#[group(id = "creates")]
pub struct Args {
    /// Folder for the pty symlinks DIR/create1, DIR/create2, … (created if missing).
    #[arg(long = "pty-dir", value_name = "DIR", default_value = "/tmp/lab-emu")]
    pub pty_dir: PathBuf,
    /// Robot model of every emulated Create: create1 or create2.
    #[arg(long, default_value = "create2", value_parser = parse_model)]
    pub model: Model,
    /// Write ground truth (200 Hz rows: t,robot,x,y,theta,v,w,mode,cmd_right,cmd_left,
    /// right,left,enc_left,enc_right) to this CSV file.
    #[arg(long = "truth-csv", value_name = "FILE")]
    pub truth_csv: Option<PathBuf>,
    /// Scripted fault ROBOT:KIND:START or ROBOT:KIND:START:ARG (repeatable): hold:T0:T1,
    /// wheeldrop, cliff, garbage, corrupt and drop as KIND:T0 or KIND:T0:T1, unplug:T0:SECS.
    /// Times in seconds since start; e.g. --fault 3:hold:14:22 --fault 2:unplug:4:3.
    #[arg(long = "fault", value_name = "SPEC", value_parser = fault::parse)]
    pub faults: Vec<Fault>,
    /// Wheel acceleration limit (m/s²).
    #[arg(long = "wheel-accel", default_value_t = 0.5, value_parser = positive)]
    pub wheel_accel: f64,
    /// Wheel speed first-order lag time constant (s; 0 = none).
    #[arg(long = "wheel-lag", default_value_t = 0.05, value_parser = non_negative)]
    pub wheel_lag: f64,
    /// Wheel speed quantum (m/s; 0 = continuous).
    #[arg(long = "wheel-quantum", default_value_t = 0.001, value_parser = non_negative)]
    pub wheel_quantum: f64,
    /// Per-robot wheel speed bias ROBOT:RIGHT,LEFT as fractions (0.02 = 2 % fast); repeatable.
    #[arg(long = "wheel-bias", value_name = "R:RIGHT,LEFT", value_parser = parse_pair)]
    pub wheel_bias: Vec<(usize, [f64; 2])>,
    /// Per-robot wheel slip ROBOT:RIGHT,LEFT, fraction of wheel travel lost on the floor.
    #[arg(long = "wheel-slip", value_name = "R:RIGHT,LEFT", value_parser = parse_pair)]
    pub wheel_slip: Vec<(usize, [f64; 2])>,
    /// Give every robot a random wheel bias with this standard deviation (fraction), so no
    /// two robots are identical; deterministic per --creates-seed.
    #[arg(long = "wheel-spread", default_value_t = 0.0, value_parser = non_negative)]
    pub wheel_spread: f64,
    /// Report the OI mode one too high (packet 35), as some Roomba 600-series units do
    /// (create_robot#64); the driver's mode workaround (`spfc base --mode-workaround`) undoes it.
    #[arg(long = "mode-plus-one")]
    pub mode_plus_one: bool,
    /// Robot ROBOT (from 1) has its wheels swapped: the right wheel command drives its left
    /// wheel and the other way round (a set-up mistake for `spfc doctor --drive-check`).
    /// Repeatable.
    #[arg(long = "wheels-swapped", value_name = "ROBOT", value_parser = clap::value_parser!(u32).range(1..))]
    pub wheels_swapped: Vec<u32>,
    /// Seed of the garbage bytes and the wheel spread.
    #[arg(long = "creates-seed", default_value_t = 1)]
    pub creates_seed: u64,
}

const FAULT_HELP: &str = "\
Faults (--fault ROBOT:KIND:START[:ARG], times in s since the emulator started, ROBOT from 1):
  R:hold:T0:T1        wheels blocked (robot held still) from T0 to T1
  R:wheeldrop:T0[:T1] both wheel drops set from T0 (to T1); Safe -> Passive, motors stop
  R:cliff:T0[:T1]     front-left cliff; Safe -> Passive if moving forward
  R:bump:T0[:T1]      both bumpers pressed (the OI reports it; Safe mode does not stop)
  R:garbage:T0[:T1]   random bytes and a 'bat:' text line between frames (default 1 s)
  R:corrupt:T0[:T1]   one byte flipped in every write to the host (default 1 s)
  R:drop:T0[:T1]      one byte dropped from every write to the host (default 1 s)
  R:unplug:T0:SECS    pty closed and symlink removed at T0, a new pty after SECS";

fn parse_model(s: &str) -> Result<Model, String> {
    s.parse()
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("expected a positive number, got {s:?}")),
    }
}

fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected a number ≥ 0, got {s:?}")),
    }
}

fn parse_pair(s: &str) -> Result<(usize, [f64; 2]), String> {
    let err = || format!("expected ROBOT:RIGHT,LEFT (e.g. 2:0.01,-0.01), got {s:?}");
    let (r, rest) = s.split_once(':').ok_or_else(err)?;
    let (a, b) = rest.split_once(',').ok_or_else(err)?;
    let robot: usize = r.parse().ok().filter(|&r| r >= 1).ok_or_else(err)?;
    let f = |x: &str| {
        x.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && v.abs() < 1.0)
            .ok_or_else(err)
    };
    Ok((robot - 1, [f(a)?, f(b)?]))
}

/// Truth rows go to a writer thread: file I/O in a robot's 200 Hz loop stalled it for up to
/// 0.7 s on a loaded machine, which the driver rightly took for a lost robot.
type Csv = std::sync::mpsc::Sender<String>;

/// Start one thread per robot. Fails if a pty or the CSV cannot be created.
pub fn spawn(
    args: &Args,
    world: Arc<World>,
    stop: Arc<AtomicBool>,
) -> io::Result<Vec<JoinHandle<()>>> {
    std::fs::create_dir_all(&args.pty_dir)?;
    let mut writer = None;
    let csv: Option<Csv> = match &args.truth_csv {
        Some(p) => {
            let mut w = BufWriter::new(File::create(p)?);
            writeln!(w, "{}", crate::truth::HEADER)?;
            w.flush()?;
            let (tx, rx) = std::sync::mpsc::channel::<String>();
            writer = Some(
                std::thread::Builder::new()
                    .name("lab-emu-truth".into())
                    .spawn(move || {
                        // Ends when every robot thread has dropped its sender.
                        for rows in rx {
                            let _ = w.write_all(rows.as_bytes());
                            let _ = w.flush();
                        }
                    })?,
            );
            Some(tx)
        }
        None => None,
    };
    let mut rng = Rng::new(args.creates_seed);
    let mut handles = Vec::new();
    for i in 0..world.robots.len() {
        let mut p = motion::Params::new(args.model.wheel_base_m());
        p.accel = args.wheel_accel;
        p.lag = args.wheel_lag;
        p.quantum = args.wheel_quantum;
        if args.wheel_spread > 0.0 {
            // Sum of 12 uniforms − 6 ≈ N(0, 1).
            let mut n = || {
                (0..12)
                    .map(|_| (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
                    .sum::<f64>()
                    - 6.0
            };
            p.bias = [n() * args.wheel_spread, n() * args.wheel_spread];
        }
        if let Some((_, b)) = args.wheel_bias.iter().rev().find(|(r, _)| *r == i) {
            p.bias = *b;
        }
        if let Some((_, s)) = args.wheel_slip.iter().rev().find(|(r, _)| *r == i) {
            p.slip = *s;
        }
        let link = args.pty_dir.join(&world.robots[i].name);
        let plug = pty::Plug::new(&link)?;
        let faults: Vec<Fault> = args
            .faults
            .iter()
            .filter(|f| f.robot == i)
            .copied()
            .collect();
        let mut robot = Robot::new(args.model);
        robot.mode_report_offset = args.mode_plus_one as u8;
        robot.wheels_swapped = args.wheels_swapped.contains(&(i as u32 + 1));
        let emu = Emulated {
            i,
            world: world.clone(),
            stop: stop.clone(),
            robot,
            params: p,
            faults,
            link,
            plug: Some(plug),
            csv: csv.clone(),
            rng: Rng::new(args.creates_seed.wrapping_add(i as u64 + 1)),
        };
        handles.push(
            std::thread::Builder::new()
                .name(format!("create{}", i + 1))
                .spawn(move || {
                    crate::realtime_thread(crate::CREATE_PRIORITY);
                    emu.run()
                })?,
        );
    }
    // Joined last: it ends once every robot thread has dropped its sender, after the last row.
    drop(csv);
    handles.extend(writer);
    Ok(handles)
}

struct Emulated {
    i: usize,
    world: Arc<World>,
    stop: Arc<AtomicBool>,
    robot: Robot,
    params: motion::Params,
    faults: Vec<Fault>,
    link: PathBuf,
    plug: Option<pty::Plug>,
    csv: Option<Csv>,
    rng: Rng,
}

impl Emulated {
    fn active(&self, kind: Kind, t: f64) -> bool {
        self.faults.iter().any(|f| f.kind == kind && f.active(t))
    }

    fn run(mut self) {
        let mut wheels = motion::Wheels::default();
        let mut rx = [0u8; 4096];
        let mut out = Vec::with_capacity(4096);
        let mut rows = String::with_capacity(64 * 1024);
        let mut last_t = self.world.now();
        let mut next_stream = last_t;
        let mut next_garbage = last_t;
        let mut bat_line_sent = false;
        let period = Duration::from_secs_f64(TICK_S);
        // Absolute deadlines, missed slots skipped (not made up in a burst); sleep only.
        let mut timer = Periodic::new(period, Duration::ZERO, Instant::now() + period);
        let mut tick: u64 = 0;
        while !self.stop.load(Ordering::Relaxed) {
            let t = self.world.now();
            let ft = self.world.fault_t();
            // Unplug / re-plug.
            let unplugged = self.active(Kind::Unplug, ft);
            if unplugged && self.plug.is_some() {
                self.plug = None;
            } else if !unplugged && self.plug.is_none() {
                // On failure (e.g. folder removed) try again next tick.
                self.plug = pty::Plug::new(&self.link).ok();
            }
            // Host → robot. A host at the wrong baud rate (the pty's termios speed; a host
            // that leaves it at 9600 is taken as "unset" and accepted) gets its bytes lost
            // and hears noise, as with a real baud mismatch.
            let mut baud_ok = true;
            if let Some(p) = self.plug.as_mut() {
                baud_ok = p
                    .host_baud()
                    .is_none_or(|b| b == 9_600 || b == self.robot.model.baud());
                loop {
                    let n = p.read(&mut rx);
                    if n == 0 {
                        break;
                    }
                    if baud_ok {
                        self.robot.feed(&rx[..n], &mut out);
                    }
                }
            }
            // Physics.
            let hold = self.active(Kind::Hold, ft);
            let drop = self.active(Kind::WheelDrop, ft);
            let cliff = self.active(Kind::Cliff, ft);
            self.robot.set_hazards(drop, cliff);
            self.robot.bump = self.active(Kind::Bump, ft);
            let dt = (t - last_t).clamp(0.0, 0.1);
            last_t = t;
            let steps = (dt / TICK_S).ceil().max(1.0) as usize;
            let h = dt / steps as f64;
            let mut truth = self.world.truth(self.i);
            let mut wheel = [0.0; 2];
            for _ in 0..steps {
                wheel = wheels.step(self.robot.commanded_mps(), h, &self.params, hold);
                self.robot.on_motion(wheel, h);
                // A lifted robot (wheel drop) spins its wheels in the air.
                let (v, w) = if drop {
                    (0.0, 0.0)
                } else {
                    motion::body_velocity(wheel, &self.params)
                };
                let (x, y, th) = motion::integrate((truth.x, truth.y, truth.theta), v, w, h);
                truth = Truth {
                    x,
                    y,
                    theta: th,
                    v,
                    w,
                };
            }
            if steps == 0 || dt == 0.0 {
                truth.v = 0.0;
                truth.w = 0.0;
            }
            self.world.set_truth(self.i, truth);
            // Robot → host: stream every 15 ms, skipping missed slots.
            if t >= next_stream {
                self.robot.stream_frame(&mut out);
                next_stream += STREAM_PERIOD_S;
                if next_stream < t {
                    next_stream = t + STREAM_PERIOD_S;
                }
            }
            if self.active(Kind::Garbage, ft) && t >= next_garbage {
                next_garbage = t + 0.05;
                if !bat_line_sent {
                    bat_line_sent = true;
                    out.extend_from_slice(b"bat:   min 3  sec 21  mV 15558  mA 1491  deg-C 24\r\n");
                }
                for _ in 0..1 + self.rng.below(32) {
                    out.push(self.rng.next_u64() as u8);
                }
            }
            if !out.is_empty() {
                if !baud_ok {
                    for b in out.iter_mut() {
                        *b = self.rng.next_u64() as u8;
                    }
                }
                if self.active(Kind::Corrupt, ft) {
                    let k = self.rng.below(out.len());
                    out[k] ^= 1 << self.rng.below(8);
                }
                if self.active(Kind::Drop, ft) {
                    let k = self.rng.below(out.len());
                    out.remove(k);
                }
                if let Some(p) = self.plug.as_mut() {
                    p.write(&out);
                }
                out.clear();
            }
            // Ground truth.
            if self.csv.is_some() {
                use std::fmt::Write as _;
                let (el, er) = self.robot.encoders();
                let _ = writeln!(
                    rows,
                    "{t:.4},{},{:.6},{:.6},{:.6},{:.5},{:.5},{},{},{},{:.4},{:.4},{el},{er}",
                    self.i + 1,
                    truth.x,
                    truth.y,
                    truth.theta,
                    truth.v,
                    truth.w,
                    self.robot.mode as u8,
                    self.robot.commanded_mps()[0] * 1000.0,
                    self.robot.commanded_mps()[1] * 1000.0,
                    wheel[0],
                    wheel[1],
                );
                if tick % 10 == 9 {
                    self.flush_rows(&mut rows);
                }
            }
            tick += 1;
            timer.wait();
        }
        self.flush_rows(&mut rows);
        // Remove the symlink on exit.
        self.plug = None;
    }

    fn flush_rows(&self, rows: &mut String) {
        if let Some(c) = &self.csv {
            let _ = c.send(std::mem::take(rows));
        }
        rows.clear();
    }
}
