//! The robot side of the Open Interface: modes, command parser, sensor values, stream.
//!
//! Behaviour per the specs (C1 pp.6–14, C2 pp.7–22; C1 and C2 as in `spfc_hal::oi`): Off until
//! Start; drive and LED commands
//! ignored in Off and Passive; Safe → Passive (motors stopped) on a wheel drop or a cliff
//! while moving forward; incomplete commands wait for their data bytes; Sensors (142), Query
//! List (149) and Stream (148, every 15 ms, checksummed, header included) with Pause/Resume
//! (150); Stop (173) and Reset (7, with a boot banner) on Create 2; distance and angle reset
//! on every read, Create 1 angle truncated to whole degrees per read (the fraction is lost, as
//! on the real robot, create_robot#28); Create 2 encoders that wrap at 2¹⁶ and count in the
//! commanded direction (square wave, C2 pp.30–31); a battery that drains with current.
//! Pure: no clock, no I/O; the caller passes time and takes the output bytes.

use spfc_hal::oi::command::{Command, IdList, ParseError};
use spfc_hal::oi::model::Model;
use spfc_hal::oi::packet::{self, bumps, id};
use spfc_hal::oi::stream::FrameWriter;

/// OI mode as packet 35 reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Off = 0,
    Passive = 1,
    Safe = 2,
    Full = 3,
}

/// Stream period (C1 p.14, C2 p.22).
pub const STREAM_PERIOD_S: f64 = 0.015;

/// Boot text a Create 2 sends after Reset (YARC `roomba.py` timeline, compressed).
const BANNER: &[u8] = b"Soft reset!\n\xfeRoomba by iRobot!\r\nstm32\r\n2015-02-10-1409-L\r\n\
battery-current-zero 254\r\nr3-robot/tags/release-stm32-3.7.1:6174 CLEAN\r\n";

pub struct Robot {
    pub model: Model,
    pub mode: Mode,
    pending: Vec<u8>,
    /// Requested wheel speeds (right, left), mm/s.
    pub cmd: (i16, i16),
    req_velocity: i16,
    req_radius: i16,
    stream: Option<IdList>,
    paused: bool,
    dist_mm: f64,
    angle_deg: f64,
    /// Encoder counts (left, right), unwrapped.
    enc: [f64; 2],
    pub charge_mah: f64,
    pub capacity_mah: f64,
    current_ma: f64,
    pub wheel_drop: bool,
    pub cliff: bool,
    /// Both bumpers pressed (reported in packet 7; no mode reacts to it).
    pub bump: bool,
    /// Frames sent, for the over-budget corruption rule.
    frames: u64,
    /// Added to the reported OI mode (1 emulates the 600-series "+1" quirk).
    pub mode_report_offset: u8,
    /// The wheels swapped (a set-up mistake): the right command drives the left wheel and the
    /// left command the right one. Odometry follows the wheels, requested speeds the commands.
    pub wheels_swapped: bool,
}

impl Robot {
    pub fn new(model: Model) -> Self {
        Robot {
            model,
            mode: Mode::Off,
            pending: Vec::with_capacity(64),
            cmd: (0, 0),
            req_velocity: 0,
            req_radius: 0,
            stream: None,
            paused: false,
            dist_mm: 0.0,
            angle_deg: 0.0,
            enc: [0.0; 2],
            // The figures a real Create 2 printed (captures B, D; pycreate2#12).
            charge_mah: 1902.0,
            capacity_mah: 2068.0,
            current_ma: -180.0,
            wheel_drop: false,
            cliff: false,
            bump: false,
            frames: 0,
            mode_report_offset: 0,
            wheels_swapped: false,
        }
    }

    /// What drives the physical wheels `[right, left]`: the commands in mm/s, exchanged when
    /// the wheels are swapped.
    fn wheel_cmd(&self) -> (i16, i16) {
        match self.wheels_swapped {
            true => (self.cmd.1, self.cmd.0),
            false => self.cmd,
        }
    }

    /// Speeds the physical wheels `[right, left]` are driven at, m/s (0 unless in Safe/Full).
    pub fn commanded_mps(&self) -> [f64; 2] {
        let (r, l) = self.wheel_cmd();
        match self.mode {
            Mode::Safe | Mode::Full => [r as f64 / 1000.0, l as f64 / 1000.0],
            _ => [0.0; 2],
        }
    }

    /// Encoder counts as packets 43/44 report them (left, right).
    pub fn encoders(&self) -> (u16, u16) {
        let w = |c: f64| (c.floor() as i64).rem_euclid(65_536) as u16;
        (w(self.enc[0]), w(self.enc[1]))
    }

    fn set_mode(&mut self, m: Mode) {
        self.mode = m;
        self.cmd = (0, 0);
        self.req_velocity = 0;
        self.req_radius = 0;
    }

    /// Bytes from the host; replies (Sensors, Query List, banner) are appended to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        self.pending.extend_from_slice(bytes);
        let mut at = 0;
        while at < self.pending.len() {
            match Command::parse(&self.pending[at..], self.model) {
                Ok((c, n)) => {
                    at += n;
                    self.execute(c, out);
                }
                // The robot waits for the missing data bytes (C1 p.7, C2 p.8).
                Err(ParseError::Incomplete { .. }) => break,
                Err(ParseError::UnknownOpcode(_)) => at += 1,
            }
        }
        self.pending.drain(..at);
    }

    fn execute(&mut self, c: Command, out: &mut Vec<u8>) {
        let active = matches!(self.mode, Mode::Safe | Mode::Full);
        if self.mode == Mode::Off
            && !matches!(c, Command::Start | Command::Reset | Command::Baud(_))
        {
            return;
        }
        match c {
            Command::Start => self.set_mode(Mode::Passive),
            Command::Safe | Command::Control => {
                // A dropped wheel or a cliff trips Safe straight back to Passive.
                if self.wheel_drop {
                    self.set_mode(Mode::Passive)
                } else {
                    self.set_mode(Mode::Safe)
                }
            }
            Command::Full => self.set_mode(Mode::Full),
            Command::Power => self.set_mode(Mode::Passive),
            Command::Stop => {
                self.set_mode(Mode::Off);
                self.stream = None;
            }
            Command::Reset => {
                self.set_mode(Mode::Off);
                self.stream = None;
                out.extend_from_slice(BANNER);
            }
            Command::Baud(_) => {}
            Command::Drive { velocity, radius } if active => {
                self.req_velocity = velocity;
                self.req_radius = radius;
                self.cmd = drive_to_wheels(velocity, radius, self.model.wheel_base_m() * 1000.0);
            }
            Command::DriveDirect { right, left } if active => {
                self.cmd = (right.clamp(-500, 500), left.clamp(-500, 500));
            }
            Command::DrivePwm { right, left } if active => {
                // PWM ±255 ≈ ±500 mm/s unloaded (inference; no spec figure).
                let s = |p: i16| (p.clamp(-255, 255) as i32 * 500 / 255) as i16;
                self.cmd = (s(right), s(left));
            }
            Command::Sensors(pid) => {
                self.reply(&[pid], out);
            }
            Command::QueryList(ids) => self.reply(ids.as_slice(), out),
            Command::Stream(ids) => {
                let ok = ids
                    .as_slice()
                    .iter()
                    .all(|&i| packet::size(i, self.model).is_some());
                if ids.as_slice().is_empty() {
                    self.stream = None;
                } else if ok {
                    self.stream = Some(ids);
                    self.paused = false;
                }
            }
            Command::PauseResume(on) => self.paused = !on,
            Command::Other { opcode, .. } => {
                // Cleaning / demo / dock opcodes switch to Passive (C1 p.8, C2 p.11).
                if matches!(opcode, 134 | 135 | 136 | 143) {
                    self.set_mode(Mode::Passive);
                }
            }
            Command::Drive { .. }
            | Command::DriveDirect { .. }
            | Command::DrivePwm { .. }
            | Command::Leds { .. } => {}
        }
    }

    fn reply(&mut self, ids: &[u8], out: &mut Vec<u8>) {
        // A request with an unknown id gets no reply.
        if ids.iter().any(|&i| packet::size(i, self.model).is_none()) {
            return;
        }
        for &i in ids {
            match packet::group_members(i, self.model) {
                Some(members) => {
                    for m in members {
                        self.value(m, out);
                    }
                }
                None => self.value(i, out),
            }
        }
    }

    /// Append the data bytes of single packet `pid`; reading 19/20 resets them.
    fn value(&mut self, pid: u8, out: &mut Vec<u8>) {
        let size = packet::single_size(pid, self.model).unwrap_or(1);
        let v: i32 = match pid {
            id::BUMPS_WHEEL_DROPS => {
                let mut b = 0;
                if self.wheel_drop {
                    b |= bumps::WHEEL_DROP_LEFT | bumps::WHEEL_DROP_RIGHT;
                }
                if self.bump {
                    b |= bumps::BUMP_LEFT | bumps::BUMP_RIGHT;
                }
                b as i32
            }
            id::CLIFF_FRONT_LEFT => self.cliff as i32,
            id::IR_OMNI => match self.model {
                Model::Create1 => 255,
                Model::Create2 => 0,
            },
            id::DISTANCE => {
                let d = self.dist_mm.trunc().clamp(-32768.0, 32767.0);
                self.dist_mm -= d;
                d as i32
            }
            id::ANGLE => {
                let a = self.angle_deg.trunc().clamp(-32768.0, 32767.0);
                // Create 1 loses the fraction on every read; Create 2 (fw ≥ 3.4.1) carries it.
                self.angle_deg = match self.model {
                    Model::Create1 => 0.0,
                    Model::Create2 => self.angle_deg - a,
                };
                a as i32
            }
            id::VOLTAGE => self.voltage_mv() as i32,
            id::CURRENT => self.current_ma.round() as i32,
            id::TEMPERATURE => 20,
            id::CHARGE => self.charge_mah.max(0.0) as i32,
            id::CAPACITY => self.capacity_mah as i32,
            28..=31 => {
                if pid == 29 && self.cliff {
                    10
                } else {
                    2400
                }
            }
            id::OI_MODE => self.mode as i32 + self.mode_report_offset as i32,
            id::STREAM_PACKETS => self.stream.map_or(0, |s| s.as_slice().len() as i32),
            id::REQUESTED_VELOCITY => self.req_velocity as i32,
            id::REQUESTED_RADIUS => self.req_radius as i32,
            id::REQUESTED_RIGHT => self.cmd.0 as i32,
            id::REQUESTED_LEFT => self.cmd.1 as i32,
            id::ENCODER_LEFT => self.encoders().0 as i32,
            id::ENCODER_RIGHT => self.encoders().1 as i32,
            // Motor currents 54/55: roughly proportional to speed (inference).
            54 => (self.cmd.1 as i32).abs(),
            55 => (self.cmd.0 as i32).abs(),
            id::STASIS => (self.cmd.0 > 0 && self.cmd.1 > 0) as i32,
            _ => 0,
        };
        if size == 2 {
            out.extend_from_slice(&(v as u16).to_be_bytes());
        } else {
            out.push(v as u8);
        }
    }

    fn voltage_mv(&self) -> f64 {
        // 13.0 V empty … 16.0 V full, minus a 0.1 Ω sag (inference, Li-ion-like).
        let frac = (self.charge_mah / self.capacity_mah).clamp(0.0, 1.0);
        (13_000.0 + 3_000.0 * frac + 0.1 * self.current_ma).max(0.0)
    }

    /// If streaming and not paused, append one stream frame to `out`. Frames larger than the
    /// model's 15 ms budget get one byte corrupted in every tenth frame ("the data stream will
    /// eventually become corrupted", C1 p.14, C2 p.22).
    pub fn stream_frame(&mut self, out: &mut Vec<u8>) {
        let Some(ids) = self.stream else { return };
        if self.paused || self.mode == Mode::Off {
            return;
        }
        let mut data = Vec::with_capacity(256);
        let mut buf = [0u8; 600];
        let mut w = match FrameWriter::new(&mut buf) {
            Ok(w) => w,
            Err(_) => return,
        };
        for &i in ids.as_slice() {
            data.clear();
            self.reply(&[i], &mut data);
            if w.push(i, &data).is_err() {
                return;
            }
        }
        let n = w.finish();
        self.frames += 1;
        if n > self.model.stream_budget_bytes() && self.frames.is_multiple_of(10) {
            buf[n / 2] ^= 0x5a;
        }
        out.extend_from_slice(&buf[..n]);
    }

    /// Physical events, called each tick before motion.
    pub fn set_hazards(&mut self, wheel_drop: bool, cliff: bool) {
        let moving_forward = self.cmd.0 as i32 + self.cmd.1 as i32 > 0;
        self.wheel_drop = wheel_drop;
        self.cliff = cliff;
        if self.mode == Mode::Safe && (wheel_drop || (cliff && moving_forward)) {
            self.set_mode(Mode::Passive);
        }
    }

    /// Account for `dt` s of wheel surface motion `[right, left]` (m/s): distance/angle
    /// accumulators, encoders, battery.
    pub fn on_motion(&mut self, wheel: [f64; 2], dt: f64) {
        let r = wheel[0] * dt * 1000.0;
        let l = wheel[1] * dt * 1000.0;
        self.dist_mm += (r + l) / 2.0;
        self.angle_deg += ((r - l) / (self.model.wheel_base_m() * 1000.0)).to_degrees();
        if self.model.has_encoders() {
            let per_mm = 1.0 / (self.model.metres_per_count() * 1000.0);
            // Square-wave encoders: the direction is the commanded one, zero counts up.
            let dir = |c: i16| if c < 0 { -1.0 } else { 1.0 };
            let (cr, cl) = self.wheel_cmd();
            self.enc[0] += l.abs() * per_mm * dir(cl);
            self.enc[1] += r.abs() * per_mm * dir(cr);
        }
        self.current_ma = -(180.0 + 1.0 * (wheel[0].abs() + wheel[1].abs()) * 1000.0);
        self.charge_mah = (self.charge_mah + self.current_ma * dt / 3600.0).max(0.0);
    }
}

/// Drive (137) velocity and radius to wheel speeds (right, left) in mm/s.
fn drive_to_wheels(v: i16, radius: i16, base_mm: f64) -> (i16, i16) {
    let v = v.clamp(-500, 500) as f64;
    let (r, l) = match radius {
        i16::MIN | 0x7FFF => (v, v),
        -1 => (-v, v),
        1 => (v, -v),
        rad => {
            let rad = rad.clamp(-2000, 2000) as f64;
            (
                v * (rad + base_mm / 2.0) / rad,
                v * (rad - base_mm / 2.0) / rad,
            )
        }
    };
    let c = |x: f64| x.round().clamp(-500.0, 500.0) as i16;
    (c(r), c(l))
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_hal::oi::stream::{Frame, StreamDecoder};

    fn feed(r: &mut Robot, b: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        r.feed(b, &mut out);
        out
    }

    #[test]
    fn off_until_start_and_passive_ignores_drive() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[131, 145, 0, 100, 0, 100]);
        assert_eq!((r.mode, r.cmd), (Mode::Off, (0, 0)));
        feed(&mut r, &[128, 145, 0, 100, 0, 100]);
        assert_eq!((r.mode, r.cmd), (Mode::Passive, (0, 0)));
        feed(&mut r, &[131, 145, 0, 100, 0, 50]);
        assert_eq!((r.mode, r.cmd), (Mode::Safe, (100, 50)));
    }

    #[test]
    fn swapped_wheels_turn_the_other_way_and_odometry_follows_the_wheels() {
        for swapped in [false, true] {
            let mut r = Robot::new(Model::Create2);
            r.wheels_swapped = swapped;
            // Drive Direct right +100, left −100 mm/s: counter-clockwise when right.
            feed(&mut r, &[128, 131, 145, 0, 100, 255, 156]);
            assert_eq!(r.cmd, (100, -100), "the request is kept as asked");
            let w = r.commanded_mps();
            assert_eq!(w, if swapped { [-0.1, 0.1] } else { [0.1, -0.1] });
            let (l0, r0) = r.encoders();
            r.on_motion(w, 0.5);
            let (l1, r1) = r.encoders();
            let turned_ccw = r.angle_deg > 0.0;
            assert_eq!(turned_ccw, !swapped, "swapped {swapped}: {}", r.angle_deg);
            // The right encoder counts forward exactly when the right wheel drives forward.
            let right_forward = r1.wrapping_sub(r0) < 32_768 && r1 != r0;
            let left_forward = l1.wrapping_sub(l0) < 32_768 && l1 != l0;
            assert_eq!((right_forward, left_forward), (!swapped, swapped));
        }
    }

    #[test]
    fn incomplete_command_waits_for_its_bytes() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 131, 145, 0]);
        assert_eq!(r.cmd, (0, 0));
        feed(&mut r, &[200, 255, 56]);
        assert_eq!(r.cmd, (200, -200));
    }

    #[test]
    fn wheel_drop_trips_safe_to_passive_but_not_full() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 131, 145, 0, 100, 0, 100]);
        r.set_hazards(true, false);
        assert_eq!((r.mode, r.cmd), (Mode::Passive, (0, 0)));
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 132, 145, 0, 100, 0, 100]);
        r.set_hazards(true, false);
        assert_eq!(r.mode, Mode::Full);
        // Cliff trips Safe only while moving forward.
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 131, 145, 255, 156, 255, 156]);
        r.set_hazards(false, true);
        assert_eq!(r.mode, Mode::Safe);
        feed(&mut r, &[145, 0, 100, 0, 100]);
        r.set_hazards(false, true);
        assert_eq!(r.mode, Mode::Passive);
    }

    #[test]
    fn sensors_reply_and_distance_resets_on_read() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128]);
        r.on_motion([0.1, 0.1], 0.1); // 10 mm
        assert_eq!(feed(&mut r, &[142, 19]), [0, 10]);
        assert_eq!(feed(&mut r, &[142, 19]), [0, 0]);
        assert_eq!(feed(&mut r, &[142, 35]), [1]);
        assert_eq!(feed(&mut r, &[142, 100]).len(), 80);
        assert_eq!(feed(&mut r, &[149, 2, 35, 26]), [1, 0x08, 0x14]);
        assert!(feed(&mut r, &[142, 200]).is_empty());
    }

    #[test]
    fn stream_frames_decode_pause_and_stop() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 148, 3, 35, 43, 22]);
        let mut out = Vec::new();
        r.stream_frame(&mut out);
        let f = Frame::new_checked(&out[..]).unwrap();
        assert_eq!(f.payload_len(), 3 + 1 + 2 + 2);
        let mut d = StreamDecoder::expecting(Model::Create2, &[35, 43, 22]).unwrap();
        let mut n = 0;
        d.push(&out, |_| n += 1);
        assert_eq!(n, 1);
        feed(&mut r, &[150, 0]);
        out.clear();
        r.stream_frame(&mut out);
        assert!(out.is_empty());
        feed(&mut r, &[150, 1]);
        r.stream_frame(&mut out);
        assert!(!out.is_empty());
        feed(&mut r, &[173]);
        out.clear();
        r.stream_frame(&mut out);
        assert!(out.is_empty() && r.mode == Mode::Off);
    }

    #[test]
    fn encoders_wrap_and_follow_commanded_direction() {
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 131, 145, 255, 56, 255, 56]); // −200 both
        // 1 m backwards = −2249.4 counts per wheel: wraps below zero.
        r.on_motion([-0.2, -0.2], 5.0);
        let (l, _) = r.encoders();
        assert_eq!(l, (65_536 - 2250) as u16);
        // Wheels pushed backwards while commanded forward count up (C2 p.30).
        let mut r = Robot::new(Model::Create2);
        feed(&mut r, &[128, 131, 145, 0, 100, 0, 100]);
        r.on_motion([-0.1, -0.1], 1.0);
        assert!(r.encoders().0 > 200);
    }

    #[test]
    fn create1_angle_loses_fraction_on_read() {
        let mut r = Robot::new(Model::Create1);
        feed(&mut r, &[128]);
        // 0.5° of spin per read is never reported.
        let per = (0.5f64).to_radians() * 0.258 / 2.0;
        for _ in 0..10 {
            r.on_motion([per, -per], 1.0);
            assert_eq!(feed(&mut r, &[142, 20]), [0, 0]);
        }
    }

    #[test]
    fn reset_sends_banner_and_battery_drains() {
        let mut r = Robot::new(Model::Create2);
        let out = feed(&mut r, &[128, 7]);
        assert!(out.starts_with(b"Soft reset!"));
        assert_eq!(r.mode, Mode::Off);
        let c0 = r.charge_mah;
        r.on_motion([0.2, 0.2], 60.0);
        // 580 mA for one minute ≈ 9.7 mAh.
        assert!((c0 - r.charge_mah - 580.0 / 60.0).abs() < 0.01);
    }

    #[test]
    fn drive_radius_converts_to_wheels() {
        assert_eq!(drive_to_wheels(-200, 500, 235.0), (-247, -153));
        assert_eq!(drive_to_wheels(100, -1, 235.0), (-100, 100));
        assert_eq!(drive_to_wheels(100, i16::MIN, 235.0), (100, 100));
    }

    proptest::proptest! {
        #[test]
        fn any_host_bytes_never_panic_and_stream_stays_valid(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600),
            c2 in proptest::prelude::any::<bool>(),
        ) {
            let model = if c2 { Model::Create2 } else { Model::Create1 };
            let mut r = Robot::new(model);
            let mut out = Vec::new();
            for c in bytes.chunks(7) {
                r.feed(c, &mut out);
                r.on_motion([0.1, -0.1], 0.015);
            }
            out.clear();
            r.stream_frame(&mut out);
            if !out.is_empty() && out.len() <= model.stream_budget_bytes() {
                proptest::prop_assert!(Frame::new_checked(&out[..]).is_ok());
            }
            proptest::prop_assert!(r.cmd.0.abs() <= 500 && r.cmd.1.abs() <= 500);
        }
    }
}
