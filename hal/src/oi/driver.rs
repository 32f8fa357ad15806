//! [`Create`]: the serial Open Interface driver behind [`crate::base::Base`].
//!
//! Start-up (as libcreate `src/serial.cpp`/`src/create.cpp` and turtlebot_create
//! `create_driver.py` do it): open 8N1 at the model's baud, send Start (128), after a settle
//! time Safe (131) or Full (132) and the Stream request (148), then wait for a checksummed
//! frame whose OI mode (packet 35) is the one asked for, re-sending on silence. Afterwards the
//! driver only relays: every `drive` becomes one Drive Direct (145, right wheel first). It
//! stops the wheels itself when no command came for the latch time (0.2 s, create_robot
//! `create_bringup/config/default.yaml` `latch_cmd_duration`), when the robot reports Passive
//! or a wheel drop, and on shutdown (145 0 0, then 128 and, on Create 2, 173, as libcreate's
//! `disconnect()` does). A vanished port is reported once, then reopened with back-off and the
//! start-up re-run. `poll` and `drive` block at most one short read timeout.

use super::command::{Command, IdList};
use super::model::Model;
use super::packet::{Packet, bumps, id};
use super::stream::{Frame, StreamDecoder};
use crate::base::{Base, BaseError, BaseErrorKind, BaseState, OiMode};
use serialport::SerialPort as _;
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Which operating mode the driver puts the robot in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModeRequest {
    /// Safe (131): the robot's own cliff / wheel-drop / charger stops stay active.
    #[default]
    Safe,
    /// Full (132): no robot-side safety stops.
    Full,
}

impl std::str::FromStr for ModeRequest {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "safe" => Ok(ModeRequest::Safe),
            "full" => Ok(ModeRequest::Full),
            _ => Err(format!("unknown mode {s:?}; allowed: safe, full")),
        }
    }
}

/// Driver settings; validated once by [`Create::new`].
#[derive(Debug, Clone)]
pub struct Settings {
    /// Serial device (e.g. `/dev/ttyUSB0`, or an emulator's `DIR/create1`).
    pub port: PathBuf,
    pub model: Model,
    /// Mode to enter and to verify from packet 35. Default Safe.
    pub mode: ModeRequest,
    /// Subtracted from the reported OI mode (0 per spec; 1 for 600-series units that report
    /// mode + 1, create_robot#64 / libcreate PR #67). Default 0.
    pub mode_report_offset: u8,
    /// Baud rate; `None` = the model's default (57600 / 115200).
    pub baud: Option<u32>,
    /// Wheel base (m) for Drive Direct and odometry; `None` = the model's (0.258 / 0.235).
    /// The agent file's `robot.wheel_base` comes here, so the MPC and the wheels agree.
    pub wheel_base: Option<f64>,
    /// Per-wheel gains `[right, left]` (an identified model): each wheel is commanded its
    /// speed divided by its gain. Default 1 (x / 1 is x: the nominal commands exactly).
    pub wheel_gain: [f64; 2],
    /// Stop the wheels when no `drive` came for this long. Default 0.2 s.
    pub latch: Duration,
    /// Longest a read in `poll` waits for bytes. Default 2 ms.
    pub read_timeout: Duration,
    /// Time between Start and the mode command (SA's Create 2 driver waits 0.15 s). Default 0.15 s.
    pub start_settle: Duration,
    /// Re-send Start/mode/Stream if no good frame in the wanted mode came for this long.
    /// Default 0.5 s.
    pub resend_after: Duration,
    /// Give up a start-up attempt after this long and reopen. Default 3 s.
    pub startup_timeout: Duration,
    /// While running, no good frame for this long counts as a lost link. Default 0.5 s.
    pub stall_timeout: Duration,
    /// First and largest reconnect back-off. Defaults 0.1 s and 0.2 s: a failed open costs
    /// microseconds, and a re-plugged robot that kept its last command must hear the stop at once.
    pub backoff_min: Duration,
    pub backoff_max: Duration,
}

impl Settings {
    pub fn new(port: impl Into<PathBuf>, model: Model) -> Self {
        Settings {
            port: port.into(),
            model,
            mode: ModeRequest::Safe,
            mode_report_offset: 0,
            baud: None,
            wheel_base: None,
            wheel_gain: [1.0; 2],
            latch: Duration::from_millis(200),
            read_timeout: Duration::from_millis(2),
            start_settle: Duration::from_millis(150),
            resend_after: Duration::from_millis(500),
            startup_timeout: Duration::from_secs(3),
            stall_timeout: Duration::from_millis(500),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_millis(200),
        }
    }

    fn validate(&self) -> Result<(), Error> {
        let bad = |key: &'static str, value: String, allowed: &'static str| {
            Err(Error::Config {
                key,
                value,
                allowed,
            })
        };
        if self.mode_report_offset > 1 {
            return bad(
                "mode_report_offset",
                self.mode_report_offset.to_string(),
                "0 or 1",
            );
        }
        if self.read_timeout > Duration::from_millis(20) || self.read_timeout.is_zero() {
            return bad(
                "read_timeout",
                format!("{:?}", self.read_timeout),
                "1..=20 ms",
            );
        }
        if self.latch.is_zero() {
            return bad("latch", format!("{:?}", self.latch), "> 0");
        }
        if self.backoff_min.is_zero() || self.backoff_max < self.backoff_min {
            return bad(
                "backoff_min/backoff_max",
                format!("{:?}/{:?}", self.backoff_min, self.backoff_max),
                "0 < min <= max",
            );
        }
        if let Some(b) = self.baud
            && ![19_200, 57_600, 115_200].contains(&b)
        {
            return bad("baud", b.to_string(), "19200, 57600, 115200");
        }
        Ok(())
    }
}

/// Driver errors.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("invalid setting {key} = {value}; allowed: {allowed}")]
    Config {
        key: &'static str,
        value: String,
        allowed: &'static str,
    },
    #[error("cannot open {port}: {reason}")]
    Open { port: String, reason: String },
    #[error("serial port {port} vanished: {reason}")]
    Disconnected { port: String, reason: String },
    #[error(
        "no valid stream frame from {port} within {secs:.1} s (robot powered? baud/model right?)"
    )]
    StartupTimeout { port: String, secs: f64 },
    #[error(
        "robot on {port} reports {got:?} after being asked for {want:?} (wheel drop? charger?)"
    )]
    ModeRefused {
        port: String,
        got: OiMode,
        want: ModeRequest,
    },
    #[error("no stream frame from {port} for {secs:.1} s")]
    Stalled { port: String, secs: f64 },
    #[error("robot on {0} is not connected")]
    NotConnected(String),
}

impl BaseError for Error {
    fn kind(&self) -> BaseErrorKind {
        match self {
            Error::Open { .. } | Error::Disconnected { .. } | Error::NotConnected(_) => {
                BaseErrorKind::Disconnected
            }
            Error::StartupTimeout { .. } | Error::Stalled { .. } => BaseErrorKind::Timeout,
            Error::ModeRefused { .. } => BaseErrorKind::Protocol,
            Error::Config { .. } => BaseErrorKind::Other,
        }
    }
}

/// The packets the driver streams. Create 2: bumps/drops, 4 cliffs, distance, angle, voltage,
/// current, charge, capacity, OI mode, requested right/left, encoders — 16 ids, 28 data bytes,
/// a 47-byte frame (budget 172 B per 15 ms at 115200). Create 1: no encoders — 14 ids, 24
/// data bytes, 41-byte frame (budget 86 B at 57600). See `stream_frame_fits_budget` below.
pub fn stream_ids(model: Model) -> &'static [u8] {
    const C2: [u8; 16] = [
        id::BUMPS_WHEEL_DROPS,
        id::CLIFF_LEFT,
        id::CLIFF_FRONT_LEFT,
        id::CLIFF_FRONT_RIGHT,
        id::CLIFF_RIGHT,
        id::DISTANCE,
        id::ANGLE,
        id::VOLTAGE,
        id::CURRENT,
        id::CHARGE,
        id::CAPACITY,
        id::OI_MODE,
        id::REQUESTED_RIGHT,
        id::REQUESTED_LEFT,
        id::ENCODER_LEFT,
        id::ENCODER_RIGHT,
    ];
    match model {
        Model::Create2 => &C2,
        Model::Create1 => &C2[..14],
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Down {
        retry_at: Instant,
    },
    Starting {
        opened: Instant,
        start_sent: Instant,
        mode_sent: Option<Instant>,
    },
    Up {
        last_frame: Instant,
    },
    Shut,
}

/// Per-frame sensor bookkeeping, kept apart from the port so the decoder callback can borrow it.
#[derive(Debug, Default)]
struct Sensors {
    state: BaseState,
    raw_mode: Option<u8>,
    encoders: Option<(u16, u16)>,
    /// Direction bookkeeping per wheel (left, right) for the square-wave encoders.
    coast: [Coast; 2],
    got_frame: bool,
}

/// Create 2 encoders are square waves, not quadrature: the robot signs the counts by the
/// *commanded* direction and counts up when the command is 0 (C2 pp.30–31). A wheel still
/// rolling backwards after a stop command would therefore count forwards. The driver signs a
/// delta that accrued under a zero command by the wheel's last non-zero commanded direction
/// (it is coasting to a halt in that direction); otherwise it takes the robot's sign.
#[derive(Debug, Clone, Copy, Default)]
struct Coast {
    /// Requested speed (mm/s) of the previous frame.
    prev_req: i32,
    /// Sign of the last non-zero requested speed (+1 if none yet).
    last_dir: i8,
}

impl Coast {
    fn signed(&self, raw: i16) -> f64 {
        if self.prev_req == 0 {
            let dir = if self.last_dir < 0 { -1.0 } else { 1.0 };
            (raw as f64).abs() * dir
        } else {
            raw as f64
        }
    }

    fn update(&mut self, req: Option<i32>) {
        if let Some(r) = req {
            self.prev_req = r;
            if r != 0 {
                self.last_dir = r.signum() as i8;
            }
        }
    }
}

impl Sensors {
    fn apply(&mut self, frame: Frame<&[u8]>, model: Model, offset: u8) {
        let s = &mut self.state;
        let (mut dist_mm, mut angle_raw, mut enc) = (None, None, (None, None));
        let mut cliffs = false;
        let mut req: (Option<i32>, Option<i32>) = (None, None);
        for Packet { id: pid, data } in frame.packets(model) {
            let v = Packet { id: pid, data }.value();
            match pid {
                id::BUMPS_WHEEL_DROPS => {
                    let b = v as u8;
                    s.bump_right = b & bumps::BUMP_RIGHT != 0;
                    s.bump_left = b & bumps::BUMP_LEFT != 0;
                    s.wheel_drop = b
                        & (bumps::WHEEL_DROP_LEFT
                            | bumps::WHEEL_DROP_RIGHT
                            | bumps::WHEEL_DROP_CASTER)
                        != 0;
                }
                id::CLIFF_LEFT..=id::CLIFF_RIGHT => cliffs |= v != 0,
                id::DISTANCE => dist_mm = Some(v),
                id::ANGLE => angle_raw = Some(v),
                id::VOLTAGE => s.voltage_v = v as f64 / 1000.0,
                id::CURRENT => s.current_a = v as f64 / 1000.0,
                id::CHARGE => s.charge_ah = v as f64 / 1000.0,
                id::CAPACITY => s.capacity_ah = v as f64 / 1000.0,
                id::OI_MODE => {
                    self.raw_mode = Some(v as u8);
                    s.mode = match (v as u8).checked_sub(offset) {
                        Some(0) => OiMode::Off,
                        Some(1) => OiMode::Passive,
                        Some(2) => OiMode::Safe,
                        Some(3) => OiMode::Full,
                        _ => OiMode::Unknown,
                    };
                }
                id::REQUESTED_RIGHT => {
                    s.requested_right_mps = v as f64 / 1000.0;
                    req.1 = Some(v);
                }
                id::REQUESTED_LEFT => {
                    s.requested_left_mps = v as f64 / 1000.0;
                    req.0 = Some(v);
                }
                id::ENCODER_LEFT => enc.0 = Some(v as u16),
                id::ENCODER_RIGHT => enc.1 = Some(v as u16),
                _ => {}
            }
        }
        s.cliff = cliffs;
        // Odometry increment of this frame: encoders on Create 2 (distance/angle are wrong on
        // firmware < 3.3.0 / 3.4.1, C2 p.41), distance/angle on Create 1.
        let (dd, da) = if let (true, (Some(l), Some(r))) = (model.has_encoders(), enc) {
            s.encoder_left = l;
            s.encoder_right = r;
            match self.encoders.replace((l, r)) {
                // Deltas modulo 2¹⁶ (U690 §5.7), not 65535 as libcreate/turtlebot do.
                Some((pl, pr)) => {
                    let m = model.metres_per_count();
                    let dl = self.coast[0].signed(l.wrapping_sub(pl) as i16) * m;
                    let dr = self.coast[1].signed(r.wrapping_sub(pr) as i16) * m;
                    ((dl + dr) / 2.0, (dr - dl) / model.wheel_base_m())
                }
                None => (0.0, 0.0),
            }
        } else {
            (
                dist_mm.unwrap_or(0) as f64 / 1000.0,
                (angle_raw.unwrap_or(0) as f64).to_radians(),
            )
        };
        // The counts above accrued under the previous frame's requested speeds; now remember
        // this frame's for the next one.
        self.coast[0].update(req.0);
        self.coast[1].update(req.1);
        // turtlebot_create compute_odom: drop start-up junk (> 1 m or > 1 rad in one frame).
        if dd.abs() <= 1.0 && da.abs() <= 1.0 {
            s.distance_m += dd;
            s.angle_rad += da;
        }
        self.got_frame = true;
    }
}

/// The serial driver. Construct with [`Create::new`] (non-blocking, connects on `poll`) or
/// [`Create::open`] (blocks until the robot is in the wanted mode or start-up fails).
/// Dropping it runs [`Base::shutdown`] (wheels stopped, robot left in Passive/Off).
pub struct Create {
    settings: Settings,
    port: Option<serialport::TTYPort>,
    phase: Phase,
    backoff: Duration,
    decoder: StreamDecoder,
    sensors: Sensors,
    /// Last wheel speeds sent (right, left), mm/s.
    wheels: (i16, i16),
    last_drive: Option<Instant>,
    last_mode_retry: Option<Instant>,
    ever_up: bool,
    /// Good-frame count when the port was last opened.
    good_at_open: u64,
    rx: Box<[u8; 1024]>,
}

impl Create {
    /// Validate settings; no I/O yet.
    pub fn new(settings: Settings) -> Result<Self, Error> {
        settings.validate()?;
        let ids = stream_ids(settings.model);
        let decoder = StreamDecoder::expecting(settings.model, ids).ok_or(Error::Config {
            key: "model",
            value: settings.model.to_string(),
            allowed: "create1, create2",
        })?;
        Ok(Create {
            backoff: settings.backoff_min,
            settings,
            port: None,
            phase: Phase::Down {
                retry_at: Instant::now(),
            },
            decoder,
            sensors: Sensors::default(),
            wheels: (0, 0),
            last_drive: None,
            last_mode_retry: None,
            ever_up: false,
            good_at_open: 0,
            rx: Box::new([0; 1024]),
        })
    }

    /// Open the port and run the start-up sequence, blocking up to `startup_timeout`.
    pub fn open(settings: Settings) -> Result<Self, Error> {
        let mut c = Create::new(settings)?;
        // The first open failure is reported as is (a wrong path is a usage error).
        c.try_open(Instant::now())?;
        // Polling ends in Up, or in the start-up timeout error of the Starting phase.
        loop {
            c.poll()?;
            if matches!(c.phase, Phase::Up { .. }) {
                return Ok(c);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Latest state without I/O.
    pub fn state(&self) -> BaseState {
        let mut s = self.sensors.state;
        let k = self.decoder.counters();
        s.frames_good = k.good;
        s.bad_checksums = k.bad_checksum;
        s.skipped_bytes = k.skipped;
        s.connected = matches!(self.phase, Phase::Up { .. });
        s
    }

    /// The raw OI mode byte of the last frame (before the offset workaround).
    pub fn raw_mode(&self) -> Option<u8> {
        self.sensors.raw_mode
    }

    fn port_name(&self) -> String {
        self.settings.port.display().to_string()
    }

    fn try_open(&mut self, now: Instant) -> Result<(), Error> {
        let baud = self.settings.baud.unwrap_or(self.settings.model.baud());
        let path = self.settings.port.to_string_lossy().into_owned();
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(self.settings.read_timeout)
            .open_native()
            .map_err(|e| Error::Open {
                port: self.port_name(),
                reason: e.to_string(),
            })?;
        // Stale bytes (an earlier session's stream) would only be skipped; drop them now.
        let _ = port.clear(serialport::ClearBuffer::All);
        self.port = Some(port);
        self.decoder.clear();
        self.good_at_open = self.decoder.counters().good;
        self.sensors.encoders = None;
        self.sensors.got_frame = false;
        self.wheels = (0, 0);
        // A robot that kept its Safe mode across the glitch would still drive its last
        // command: wheels to 0 first (ignored in Off/Passive), then Start (→ Passive).
        self.send(&[Command::DriveDirect { right: 0, left: 0 }, Command::Start])?;
        self.phase = Phase::Starting {
            opened: now,
            start_sent: now,
            mode_sent: None,
        };
        Ok(())
    }

    fn mode_command(&self) -> Command {
        match self.settings.mode {
            ModeRequest::Safe => Command::Safe,
            ModeRequest::Full => Command::Full,
        }
    }

    fn wanted_mode(&self) -> OiMode {
        match self.settings.mode {
            ModeRequest::Safe => OiMode::Safe,
            ModeRequest::Full => OiMode::Full,
        }
    }

    /// Write commands back to back in one `write`.
    fn send(&mut self, cmds: &[Command]) -> Result<(), Error> {
        let mut buf = [0u8; 300];
        let mut n = 0;
        for c in cmds {
            // Our commands are at most 2 + 16 bytes; buffer is ample.
            n += c.emit(&mut buf[n..]).unwrap_or(0);
        }
        let Some(port) = self.port.as_mut() else {
            return Err(Error::NotConnected(
                self.settings.port.display().to_string(),
            ));
        };
        match write_now(port, &buf[..n]).and_then(|_| port.flush()) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.lost(&e.to_string())),
        }
    }

    /// Close the port, schedule a reconnect, and return the error to report. Before letting
    /// go, one best-effort Drive Direct 0,0: a stalled stream or a failed read often leaves the
    /// write side working, and a Create keeps driving its last command until told otherwise.
    fn lost(&mut self, reason: &str) -> Error {
        if let Some(port) = self.port.as_mut() {
            let mut stop = [0u8; 5];
            if let Ok(n) = (Command::DriveDirect { right: 0, left: 0 }).emit(&mut stop) {
                let _ = write_now(port, &stop[..n]).and_then(|_| port.flush());
            }
        }
        self.wheels = (0, 0);
        self.port = None;
        let now = Instant::now();
        self.phase = Phase::Down {
            retry_at: now + self.backoff,
        };
        self.backoff = (self.backoff * 2).min(self.settings.backoff_max);
        Error::Disconnected {
            port: self.port_name(),
            reason: reason.to_string(),
        }
    }

    /// Read whatever is there (at most one read timeout of waiting) into the decoder.
    fn read_available(&mut self) -> Result<(), Error> {
        let model = self.settings.model;
        let offset = self.settings.mode_report_offset;
        for _ in 0..16 {
            let Some(port) = self.port.as_mut() else {
                return Ok(());
            };
            // Read only what the line discipline already holds (TIOCINQ). With nothing there,
            // read(2) and poll(2) on a tty wait for its flip-buffer work (n_tty_poll →
            // __flush_work), which runs on a normal-priority kworker: with the CPUs busy the
            // SCHED_FIFO serial thread sat in it for up to 80 ms, and a command waited behind it
            // (sampled from /proc/PID/task/TID/stack, docs/concepts/realtime.md). A hung-up port (the
            // cable pulled, the pty's other end closed) answers TIOCINQ with EIO.
            match port.bytes_to_read() {
                Ok(0) => return Ok(()),
                Ok(_) => {}
                Err(e) => return Err(self.lost(&e.to_string())),
            }
            match port.read(&mut self.rx[..]) {
                Ok(0) => return Err(self.lost("end of file")),
                Ok(n) => {
                    let Create {
                        decoder,
                        sensors,
                        rx,
                        ..
                    } = self;
                    decoder.push(&rx[..n], |f| sensors.apply(f, model, offset));
                    if n < self.rx.len() {
                        return Ok(());
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.lost(&e.to_string())),
            }
        }
        Ok(())
    }

    fn send_wheels(&mut self, right: i16, left: i16) -> Result<(), Error> {
        self.send(&[Command::DriveDirect { right, left }])?;
        self.wheels = (right, left);
        Ok(())
    }

    /// Driver-side safety rules, applied on every poll while running.
    fn safety(&mut self, now: Instant) -> Result<(), Error> {
        let s = self.sensors.state;
        let robot_stopped_us = matches!(s.mode, OiMode::Passive | OiMode::Off) || s.wheel_drop;
        let latched = self
            .last_drive
            .is_none_or(|t| now.duration_since(t) > self.settings.latch);
        if self.wheels != (0, 0) && (robot_stopped_us || latched) {
            self.send_wheels(0, 0)?;
        }
        Ok(())
    }
}

impl Base for Create {
    type Error = Error;

    /// One Drive Direct per call. Refused (wheels kept at 0) while a wheel is dropped; in
    /// Passive without a wheel drop the driver re-sends Start + mode at most every 0.5 s
    /// (turtlebot_create `turtlebot_node.py` does the same on a velocity command).
    fn drive(&mut self, v: f64, w: f64) -> Result<(), Error> {
        let now = Instant::now();
        self.last_drive = Some(now);
        if !matches!(self.phase, Phase::Up { .. }) {
            return Err(Error::NotConnected(self.port_name()));
        }
        let s = self.sensors.state;
        if s.wheel_drop {
            return self.send_wheels(0, 0);
        }
        if matches!(s.mode, OiMode::Passive | OiMode::Off) {
            if self
                .last_mode_retry
                .is_none_or(|t| now.duration_since(t) > Duration::from_millis(500))
            {
                self.last_mode_retry = Some(now);
                let m = self.mode_command();
                self.send(&[Command::Start, m])?;
            }
            return Ok(());
        }
        let b = self
            .settings
            .wheel_base
            .unwrap_or(self.settings.model.wheel_base_m());
        let (r, l) = super::model::wheel_speeds_with_gain(b, self.settings.wheel_gain, v, w);
        self.send_wheels(r, l)
    }

    fn stop(&mut self) -> Result<(), Error> {
        if self.port.is_none() {
            return Err(Error::NotConnected(self.port_name()));
        }
        self.send_wheels(0, 0)
    }

    fn poll(&mut self) -> Result<BaseState, Error> {
        let now = Instant::now();
        match self.phase {
            Phase::Shut => {}
            Phase::Down { retry_at } => {
                if now >= retry_at
                    && let Err(_e) = self.try_open(now)
                {
                    self.phase = Phase::Down {
                        retry_at: now + self.backoff,
                    };
                    self.backoff = (self.backoff * 2).min(self.settings.backoff_max);
                }
            }
            Phase::Starting {
                opened,
                start_sent,
                mode_sent,
            } => {
                self.sensors.got_frame = false;
                self.read_available()?;
                let in_mode =
                    self.sensors.got_frame && self.sensors.state.mode == self.wanted_mode();
                if mode_sent.is_some() && in_mode {
                    self.phase = Phase::Up { last_frame: now };
                    self.backoff = self.settings.backoff_min;
                    if self.ever_up {
                        self.sensors.state.reconnects += 1;
                    }
                    self.ever_up = true;
                } else if now.duration_since(opened) > self.settings.startup_timeout {
                    let answered = self.decoder.counters().good > self.good_at_open;
                    let got = self.sensors.state.mode;
                    let port = self.port_name();
                    let _ = self.lost("start-up timed out");
                    return Err(if answered {
                        Error::ModeRefused {
                            port,
                            got,
                            want: self.settings.mode,
                        }
                    } else {
                        Error::StartupTimeout {
                            port,
                            secs: self.settings.startup_timeout.as_secs_f64(),
                        }
                    });
                } else if mode_sent.is_none()
                    && now.duration_since(start_sent) >= self.settings.start_settle
                {
                    let ids = IdList::new(stream_ids(self.settings.model))
                        .ok_or(Error::NotConnected(self.port_name()))?;
                    let m = self.mode_command();
                    self.send(&[m, Command::Stream(ids)])?;
                    self.phase = Phase::Starting {
                        opened,
                        start_sent,
                        mode_sent: Some(now),
                    };
                } else if let Some(t) = mode_sent
                    && now.duration_since(t) > self.settings.resend_after
                {
                    let ids = IdList::new(stream_ids(self.settings.model))
                        .ok_or(Error::NotConnected(self.port_name()))?;
                    let m = self.mode_command();
                    self.send(&[Command::Start, m, Command::Stream(ids)])?;
                    self.phase = Phase::Starting {
                        opened,
                        start_sent,
                        mode_sent: Some(now),
                    };
                }
            }
            Phase::Up { last_frame } => {
                self.sensors.got_frame = false;
                self.read_available()?;
                if self.sensors.got_frame {
                    self.phase = Phase::Up { last_frame: now };
                } else if now.duration_since(last_frame) > self.settings.stall_timeout {
                    let secs = now.duration_since(last_frame).as_secs_f64();
                    let _ = self.lost("stream stalled");
                    return Err(Error::Stalled {
                        port: self.port_name(),
                        secs,
                    });
                }
                if matches!(self.phase, Phase::Up { .. }) {
                    self.safety(now)?;
                }
            }
        }
        Ok(self.state())
    }

    fn shutdown(&mut self) -> Result<(), Error> {
        if matches!(self.phase, Phase::Shut) {
            return Ok(());
        }
        self.phase = Phase::Shut;
        if self.port.is_none() {
            return Ok(());
        }
        // Wheels off, then Start (→ Passive) and on Create 2 Stop (→ Off, stream ends).
        let mut cmds = vec![Command::DriveDirect { right: 0, left: 0 }, Command::Start];
        if self.settings.model == Model::Create2 {
            cmds.push(Command::Stop);
        }
        let r = self.send(&cmds);
        self.phase = Phase::Shut;
        self.wheels = (0, 0);
        self.port = None;
        r
    }
}

impl Drop for Create {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// write(2) straight to the port's descriptor (blocking). serialport's `Write` first waits in
/// poll(2) for POLLOUT, and a tty's poll waits for its flip-buffer work on a normal-priority
/// kworker (n_tty_poll → __flush_work) whatever events are asked for: under CPU load a
/// SCHED_FIFO writer sat there for milliseconds. A write of a few bytes never needs that.
fn write_now(port: &serialport::TTYPort, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::fd::{AsRawFd, FromRawFd};
    // SAFETY: the descriptor stays owned by `port` (ManuallyDrop never closes it), and is open
    // for as long as this borrow of `port` lasts.
    let mut f =
        std::mem::ManuallyDrop::new(unsafe { std::fs::File::from_raw_fd(port.as_raw_fd()) });
    f.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oi::packet;
    use crate::oi::stream::FrameWriter;

    #[test]
    fn stream_frame_fits_budget() {
        for m in [Model::Create1, Model::Create2] {
            let n: usize = stream_ids(m)
                .iter()
                .map(|&i| 1 + packet::single_size(i, m).unwrap())
                .sum();
            assert!(n + 3 <= m.stream_budget_bytes(), "{m}: {} bytes", n + 3);
        }
        assert_eq!(stream_ids(Model::Create1).len(), 14);
        assert!(!stream_ids(Model::Create1).contains(&id::ENCODER_LEFT));
    }

    fn frame(model: Model, vals: &[(u8, i32)]) -> Vec<u8> {
        let mut buf = [0u8; 258];
        let mut w = FrameWriter::new(&mut buf).unwrap();
        for &(i, v) in vals {
            match packet::single_size(i, model).unwrap() {
                1 => w.push(i, &[v as u8]).unwrap(),
                _ => w.push(i, &(v as i16).to_be_bytes()).unwrap(),
            }
        }
        let n = w.finish();
        buf[..n].to_vec()
    }

    fn apply(s: &mut Sensors, model: Model, f: &[u8], offset: u8) {
        s.apply(Frame::new_checked(f).unwrap(), model, offset);
    }

    #[test]
    fn encoder_odometry_wraps_modulo_2_16() {
        let m = Model::Create2;
        let mut s = Sensors::default();
        apply(
            &mut s,
            m,
            &frame(m, &[(43, 65_500u16 as i16 as i32), (44, 100)]),
            0,
        );
        // Left wraps 65500 → 64 (+100 counts), right 100 → 200 (+100): straight 100 counts.
        apply(&mut s, m, &frame(m, &[(43, 64), (44, 200)]), 0);
        let want = 100.0 * m.metres_per_count();
        assert!(
            (s.state.distance_m - want).abs() < 1e-9,
            "{}",
            s.state.distance_m
        );
        assert!(s.state.angle_rad.abs() < 1e-12);
        // Right wheel only: +100 counts is a turn.
        apply(&mut s, m, &frame(m, &[(43, 64), (44, 300)]), 0);
        let dtheta = 100.0 * m.metres_per_count() / m.wheel_base_m();
        assert!((s.state.angle_rad - dtheta).abs() < 1e-9);
    }

    #[test]
    fn coasting_wheel_keeps_its_last_commanded_direction() {
        let m = Model::Create2;
        let mut s = Sensors::default();
        // Spinning: right +, left − commanded.
        apply(
            &mut s,
            m,
            &frame(m, &[(41, 100), (42, -100), (43, 1000), (44, 1000)]),
            0,
        );
        apply(
            &mut s,
            m,
            &frame(m, &[(41, 0), (42, 0), (43, 990), (44, 1010)]),
            0,
        );
        // Stopped: the robot counts both wheels up while they coast to a halt.
        apply(
            &mut s,
            m,
            &frame(m, &[(41, 0), (42, 0), (43, 995), (44, 1015)]),
            0,
        );
        // Left: −10 then coasting +5 counted up, i.e. really −5; right +10 +5.
        let per = m.metres_per_count();
        let want = ((15.0 + 15.0) * per) / m.wheel_base_m();
        assert!(
            (s.state.angle_rad - want).abs() < 1e-9,
            "{} vs {want}",
            s.state.angle_rad
        );
        assert!(s.state.distance_m.abs() < 1e-12);
    }

    #[test]
    fn create1_uses_distance_and_angle_and_mode_offset() {
        let m = Model::Create1;
        let mut s = Sensors::default();
        apply(
            &mut s,
            m,
            &frame(m, &[(19, -12), (20, 45), (35, 3), (7, 0x04)]),
            1,
        );
        assert!((s.state.distance_m + 0.012).abs() < 1e-12);
        assert!((s.state.angle_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert_eq!(s.state.mode, OiMode::Safe, "raw 3 with offset 1 is Safe");
        assert!(s.state.wheel_drop);
        // Junk (> 1 m in one frame) is dropped.
        apply(&mut s, m, &frame(m, &[(19, 5000), (20, 0)]), 0);
        assert!((s.state.distance_m + 0.012).abs() < 1e-12);
    }

    #[test]
    fn settings_are_validated() {
        let mut s = Settings::new("/dev/null", Model::Create2);
        s.mode_report_offset = 2;
        let e = Create::new(s).err().unwrap();
        assert_eq!(e.kind(), BaseErrorKind::Other);
        assert!(e.to_string().contains("mode_report_offset"));
    }

    #[test]
    fn open_missing_port_is_a_clear_error() {
        let s = Settings::new("/nonexistent/create9", Model::Create2);
        let e = Create::open(s).err().unwrap();
        assert_eq!(e.kind(), BaseErrorKind::Disconnected);
        assert!(e.to_string().contains("/nonexistent/create9"));
    }
}
