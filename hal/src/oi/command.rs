//! Host → robot commands: a validated value ([`Command`]) with `emit` into a caller's buffer
//! and `parse` from the robot's point of view (the emulator uses it; incomplete commands
//! report [`ParseError::Incomplete`] so the parser "waits" as the robot does, C1 p.7, C2 p.8).
//!
//! Opcodes and data bytes: C1 pp.7–16, C2 pp.8–22. All 16-bit values are two's complement, high
//! byte first. Drive Direct and Drive PWM send the **right** wheel first (C1 p.9, C2 p.14).

use super::model::Model;

/// Opcodes.
pub mod op {
    pub const RESET: u8 = 7;
    pub const START: u8 = 128;
    pub const BAUD: u8 = 129;
    pub const CONTROL: u8 = 130;
    pub const SAFE: u8 = 131;
    pub const FULL: u8 = 132;
    pub const POWER: u8 = 133;
    pub const SPOT: u8 = 134;
    pub const CLEAN: u8 = 135;
    /// Create 1 Demo (1 data byte) / Create 2 Max (no data byte).
    pub const DEMO_MAX: u8 = 136;
    pub const DRIVE: u8 = 137;
    pub const LEDS: u8 = 139;
    pub const SONG: u8 = 140;
    pub const SENSORS: u8 = 142;
    pub const DOCK: u8 = 143;
    pub const DRIVE_DIRECT: u8 = 145;
    pub const DRIVE_PWM: u8 = 146;
    pub const STREAM: u8 = 148;
    pub const QUERY_LIST: u8 = 149;
    pub const PAUSE_RESUME: u8 = 150;
    pub const SCRIPT: u8 = 152;
    pub const STOP: u8 = 173;
}

/// Special radii of Drive (137), C1 p.9, C2 p.13.
pub mod radius {
    /// Straight (0x8000); 0x7FFF is accepted as straight too.
    pub const STRAIGHT: i16 = i16::MIN;
    pub const STRAIGHT_ALT: i16 = 0x7FFF;
    /// Spin in place clockwise (0xFFFF).
    pub const SPIN_CW: i16 = -1;
    /// Spin in place counter-clockwise (0x0001).
    pub const SPIN_CCW: i16 = 1;
}

/// Most ids one Stream (148) or Query List (149) can carry: the count is one byte.
pub const MAX_IDS: usize = 255;

/// The packet ids of a Stream or Query List command, stored inline (no allocation).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct IdList {
    len: u8,
    ids: [u8; MAX_IDS],
}

impl IdList {
    /// Returns `None` if there are more than 255 ids.
    pub fn new(ids: &[u8]) -> Option<Self> {
        let len = u8::try_from(ids.len()).ok()?;
        let mut l = IdList {
            len,
            ids: [0; MAX_IDS],
        };
        l.ids[..ids.len()].copy_from_slice(ids);
        Some(l)
    }
    pub fn as_slice(&self) -> &[u8] {
        &self.ids[..self.len as usize]
    }
}

impl std::fmt::Debug for IdList {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_slice().fmt(f)
    }
}

/// One Open Interface command with its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Start,
    /// Baud code 0–11 (300 … 115200).
    Baud(u8),
    Control,
    Safe,
    Full,
    /// Create 2: power down (→ Passive).
    Power,
    /// Drive at `velocity` mm/s (−500..500) on `radius` mm (−2000..2000 or a [`radius`] special).
    Drive {
        velocity: i16,
        radius: i16,
    },
    Leds {
        bits: u8,
        color: u8,
        intensity: u8,
    },
    /// Ask once for packet `id` (single or group).
    Sensors(u8),
    /// Wheel speeds in mm/s, −500..500; right wheel first on the wire.
    DriveDirect {
        right: i16,
        left: i16,
    },
    /// Create 2: wheel PWM −255..255; right first.
    DrivePwm {
        right: i16,
        left: i16,
    },
    /// Stream these packets every 15 ms; an empty list stops the stream.
    Stream(IdList),
    QueryList(IdList),
    /// `true` resumes, `false` pauses the stream without forgetting its list.
    PauseResume(bool),
    /// Create 2: stop the OI (→ Off).
    Stop,
    /// Create 2: soft reset (→ Off, boot banner).
    Reset,
    /// Any other known opcode; its data bytes are consumed and ignored.
    Other {
        opcode: u8,
        len: usize,
    },
}

/// Why bytes did not make a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// The opcode is known but not all its data bytes have arrived yet.
    #[error("incomplete command: {needed} bytes needed")]
    Incomplete { needed: usize },
    /// The byte is no opcode of this model; a robot ignores it.
    #[error("unknown opcode {0}")]
    UnknownOpcode(u8),
}

/// Why a command could not be emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EmitError {
    #[error("buffer too small: {needed} bytes needed")]
    BufferTooSmall { needed: usize },
    #[error("Other commands carry no data to emit")]
    NotEmittable,
}

/// Fixed data lengths of opcodes the driver never sends but a robot must skip correctly.
fn fixed_data_len(opcode: u8, model: Model) -> Option<usize> {
    Some(match (opcode, model) {
        (op::DEMO_MAX, Model::Create1) => 1,
        (op::POWER | op::SPOT | op::CLEAN | op::DEMO_MAX | op::DOCK, _) => 0,
        // 138 low-side drivers / motors, 141 Play, 147 digital outputs, 151 send IR.
        (138 | 141 | 147 | 151, _) => 1,
        // 144 PWM low-side drivers / PWM motors.
        (144, _) => 3,
        // Create 1 scripts: 153 play, 154 show; 155 wait time, 156 wait distance,
        // 157 wait angle, 158 wait event.
        (153 | 154, Model::Create1) => 0,
        (155 | 158, Model::Create1) => 1,
        (156 | 157, Model::Create1) => 2,
        // Create 2: 162 scheduling LEDs, 163/164 digit LEDs, 165 buttons, 167 schedule,
        // 168 set day/time.
        (162, Model::Create2) => 2,
        (163 | 164, Model::Create2) => 4,
        (165, Model::Create2) => 1,
        (167, Model::Create2) => 15,
        (168, Model::Create2) => 3,
        _ => return None,
    })
}

fn be(b: &[u8], at: usize) -> i16 {
    i16::from_be_bytes([b[at], b[at + 1]])
}

impl Command {
    /// Number of bytes [`Command::emit`] writes.
    pub fn buffer_len(&self) -> usize {
        match self {
            Command::Start
            | Command::Control
            | Command::Safe
            | Command::Full
            | Command::Power
            | Command::Stop
            | Command::Reset => 1,
            Command::Baud(_) | Command::Sensors(_) | Command::PauseResume(_) => 2,
            Command::Leds { .. } => 4,
            Command::Drive { .. } | Command::DriveDirect { .. } | Command::DrivePwm { .. } => 5,
            Command::Stream(l) | Command::QueryList(l) => 2 + l.as_slice().len(),
            Command::Other { len, .. } => 1 + len,
        }
    }

    /// Write the command's bytes into `buf`; returns how many were written.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        let n = self.buffer_len();
        if buf.len() < n {
            return Err(EmitError::BufferTooSmall { needed: n });
        }
        let two = |buf: &mut [u8], opcode: u8, a: i16, b: i16| {
            buf[0] = opcode;
            buf[1..3].copy_from_slice(&a.to_be_bytes());
            buf[3..5].copy_from_slice(&b.to_be_bytes());
        };
        match *self {
            Command::Start => buf[0] = op::START,
            Command::Control => buf[0] = op::CONTROL,
            Command::Safe => buf[0] = op::SAFE,
            Command::Full => buf[0] = op::FULL,
            Command::Power => buf[0] = op::POWER,
            Command::Stop => buf[0] = op::STOP,
            Command::Reset => buf[0] = op::RESET,
            Command::Baud(c) => buf[..2].copy_from_slice(&[op::BAUD, c]),
            Command::Sensors(id) => buf[..2].copy_from_slice(&[op::SENSORS, id]),
            Command::PauseResume(on) => buf[..2].copy_from_slice(&[op::PAUSE_RESUME, on as u8]),
            Command::Leds {
                bits,
                color,
                intensity,
            } => buf[..4].copy_from_slice(&[op::LEDS, bits, color, intensity]),
            Command::Drive { velocity, radius } => two(buf, op::DRIVE, velocity, radius),
            Command::DriveDirect { right, left } => two(buf, op::DRIVE_DIRECT, right, left),
            Command::DrivePwm { right, left } => two(buf, op::DRIVE_PWM, right, left),
            Command::Stream(ref l) | Command::QueryList(ref l) => {
                buf[0] = if matches!(self, Command::Stream(_)) {
                    op::STREAM
                } else {
                    op::QUERY_LIST
                };
                let ids = l.as_slice();
                buf[1] = ids.len() as u8;
                buf[2..2 + ids.len()].copy_from_slice(ids);
            }
            Command::Other { .. } => return Err(EmitError::NotEmittable),
        }
        Ok(n)
    }

    /// Parse one command from the start of `bytes` as a robot of `model` would; returns it
    /// and the number of bytes it used. Never panics.
    pub fn parse(bytes: &[u8], model: Model) -> Result<(Command, usize), ParseError> {
        let Some(&opcode) = bytes.first() else {
            return Err(ParseError::Incomplete { needed: 1 });
        };
        let need = |n: usize| -> Result<(), ParseError> {
            if bytes.len() < n {
                Err(ParseError::Incomplete { needed: n })
            } else {
                Ok(())
            }
        };
        let c2 = model == Model::Create2;
        let cmd = match opcode {
            op::START => (Command::Start, 1),
            op::CONTROL => (Command::Control, 1),
            op::SAFE => (Command::Safe, 1),
            op::FULL => (Command::Full, 1),
            op::POWER if c2 => (Command::Power, 1),
            op::STOP if c2 => (Command::Stop, 1),
            op::RESET if c2 => (Command::Reset, 1),
            op::BAUD => {
                need(2)?;
                (Command::Baud(bytes[1]), 2)
            }
            op::SENSORS => {
                need(2)?;
                (Command::Sensors(bytes[1]), 2)
            }
            op::PAUSE_RESUME => {
                need(2)?;
                (Command::PauseResume(bytes[1] != 0), 2)
            }
            op::LEDS => {
                need(4)?;
                let (bits, color, intensity) = (bytes[1], bytes[2], bytes[3]);
                (
                    Command::Leds {
                        bits,
                        color,
                        intensity,
                    },
                    4,
                )
            }
            op::DRIVE | op::DRIVE_DIRECT => {
                need(5)?;
                let (a, b) = (be(bytes, 1), be(bytes, 3));
                let c = if opcode == op::DRIVE {
                    Command::Drive {
                        velocity: a,
                        radius: b,
                    }
                } else {
                    Command::DriveDirect { right: a, left: b }
                };
                (c, 5)
            }
            op::DRIVE_PWM if c2 => {
                need(5)?;
                (
                    Command::DrivePwm {
                        right: be(bytes, 1),
                        left: be(bytes, 3),
                    },
                    5,
                )
            }
            op::STREAM | op::QUERY_LIST => {
                need(2)?;
                let n = bytes[1] as usize;
                need(2 + n)?;
                // Cannot fail: n ≤ 255.
                let l = IdList::new(&bytes[2..2 + n]).unwrap_or(IdList {
                    len: 0,
                    ids: [0; MAX_IDS],
                });
                let c = if opcode == op::STREAM {
                    Command::Stream(l)
                } else {
                    Command::QueryList(l)
                };
                (c, 2 + n)
            }
            // [140][song][length][note, duration]×length
            op::SONG => {
                need(3)?;
                let n = 3 + 2 * bytes[2] as usize;
                need(n)?;
                (Command::Other { opcode, len: n - 1 }, n)
            }
            // Create 1 script: [152][length][bytes…]
            op::SCRIPT if !c2 => {
                need(2)?;
                let n = 2 + bytes[1] as usize;
                need(n)?;
                (Command::Other { opcode, len: n - 1 }, n)
            }
            _ => match fixed_data_len(opcode, model) {
                Some(len) => {
                    need(1 + len)?;
                    (Command::Other { opcode, len }, 1 + len)
                }
                None => return Err(ParseError::UnknownOpcode(opcode)),
            },
        };
        Ok(cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn emitted(c: Command) -> Vec<u8> {
        let mut buf = [0xa5u8; 300]; // poisoned
        let n = c.emit(&mut buf).unwrap();
        assert_eq!(buf[n], 0xa5, "emit wrote past its length");
        buf[..n].to_vec()
    }

    #[test]
    fn drive_matches_spec_example() {
        // C1 p.9, C2 p.13: −200 mm/s at radius 500 mm = 137 255 56 1 244.
        let c = Command::Drive {
            velocity: -200,
            radius: 500,
        };
        assert_eq!(emitted(c), [137, 255, 56, 1, 244]);
        assert_eq!(
            Command::parse(&[137, 255, 56, 1, 244], Model::Create2),
            Ok((c, 5))
        );
    }

    #[test]
    fn drive_special_radii() {
        let straight = Command::Drive {
            velocity: 100,
            radius: radius::STRAIGHT,
        };
        assert_eq!(emitted(straight), [137, 0, 100, 0x80, 0x00]);
        let cw = Command::Drive {
            velocity: 100,
            radius: radius::SPIN_CW,
        };
        assert_eq!(emitted(cw), [137, 0, 100, 0xff, 0xff]);
        let ccw = Command::Drive {
            velocity: 100,
            radius: radius::SPIN_CCW,
        };
        assert_eq!(emitted(ccw), [137, 0, 100, 0x00, 0x01]);
        let alt = Command::Drive {
            velocity: 0,
            radius: radius::STRAIGHT_ALT,
        };
        assert_eq!(emitted(alt), [137, 0, 0, 0x7f, 0xff]);
    }

    #[test]
    fn drive_direct_is_right_wheel_first() {
        // CleanIt drivers/tests/utils.rs: right −200, left 500 = 145 255 56 1 244.
        let c = Command::DriveDirect {
            right: -200,
            left: 500,
        };
        assert_eq!(emitted(c), [145, 255, 56, 1, 244]);
        assert_eq!(
            Command::parse(&[145, 255, 56, 1, 244], Model::Create1),
            Ok((c, 5))
        );
        let p = Command::DrivePwm {
            right: -255,
            left: 255,
        };
        assert_eq!(emitted(p), [146, 0xff, 0x01, 0x00, 0xff]);
    }

    #[test]
    fn one_byte_and_short_commands() {
        assert_eq!(emitted(Command::Start), [128]);
        assert_eq!(emitted(Command::Baud(11)), [129, 11]);
        assert_eq!(emitted(Command::Control), [130]);
        assert_eq!(emitted(Command::Safe), [131]);
        assert_eq!(emitted(Command::Full), [132]);
        assert_eq!(emitted(Command::Stop), [173]);
        assert_eq!(emitted(Command::Reset), [7]);
        assert_eq!(emitted(Command::Sensors(100)), [142, 100]);
        assert_eq!(emitted(Command::PauseResume(false)), [150, 0]);
        assert_eq!(emitted(Command::PauseResume(true)), [150, 1]);
        let leds = Command::Leds {
            bits: 0x0a,
            color: 0,
            intensity: 128,
        };
        assert_eq!(emitted(leds), [139, 10, 0, 128]);
    }

    #[test]
    fn stream_and_query_list() {
        // C1 p.13 example Query List [149][2][9][13]; C1 p.14 Stream [148][2][29][13].
        let q = Command::QueryList(IdList::new(&[9, 13]).unwrap());
        assert_eq!(emitted(q), [149, 2, 9, 13]);
        let s = Command::Stream(IdList::new(&[29, 13]).unwrap());
        assert_eq!(emitted(s), [148, 2, 29, 13]);
        assert_eq!(
            Command::parse(&[148, 2, 29, 13, 128], Model::Create2),
            Ok((s, 4))
        );
        let stop = Command::Stream(IdList::new(&[]).unwrap());
        assert_eq!(emitted(stop), [148, 0]);
    }

    #[test]
    fn incomplete_commands_wait() {
        assert_eq!(
            Command::parse(&[145, 0, 100], Model::Create2),
            Err(ParseError::Incomplete { needed: 5 })
        );
        assert_eq!(
            Command::parse(&[148, 3, 7], Model::Create2),
            Err(ParseError::Incomplete { needed: 5 })
        );
        assert_eq!(
            Command::parse(&[140, 0, 2, 60, 32], Model::Create2),
            Err(ParseError::Incomplete { needed: 7 })
        );
    }

    #[test]
    fn opcode_136_differs_by_model() {
        // C1 p.8 Demo has one data byte, C2 p.11 Max none.
        assert_eq!(Command::parse(&[136, 1], Model::Create2).unwrap().1, 1);
        assert_eq!(Command::parse(&[136, 1], Model::Create1).unwrap().1, 2);
        assert_eq!(
            Command::parse(&[173], Model::Create1),
            Err(ParseError::UnknownOpcode(173))
        );
    }

    #[test]
    fn emit_rejects_small_buffer() {
        let mut b = [0u8; 4];
        assert_eq!(
            Command::DriveDirect { right: 0, left: 0 }.emit(&mut b),
            Err(EmitError::BufferTooSmall { needed: 5 })
        );
    }

    proptest::proptest! {
        #[test]
        fn parse_never_panics(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..300)) {
            for m in [Model::Create1, Model::Create2] {
                if let Ok((_, n)) = Command::parse(&bytes, m) {
                    proptest::prop_assert!(n >= 1 && n <= bytes.len());
                }
            }
        }
    }
}
