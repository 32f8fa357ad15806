//! The agent status report: what the lab station shows about one agent that the
//! consensus state message does not carry — battery, OI mode, control-step p99, neighbours
//! heard, consensus loss, degraded and the command's reason. Sent by a non-real-time thread of
//! each agent to the formation's `station` address only, a few times a second; neighbours
//! never receive it and the consensus never reads it.
//!
//! Layout (little-endian; header and tag as in [`crate`], HMAC-SHA256 with the group key):
//!
//! ```text
//!  0      4   5   6     7     8        12      20         28        36      44      52
//! +------+---+---+-----+-----+--------+-------+----------+---------+-------+-------+---------
//! |"SPFC"| 2 | 4 |flags|mode |agent id| epoch | sequence | sent    |voltage|charge |capacity
//! |      |   |   | u8  | u8  |  u32   |  u64  |   u64    | UNIX ns | V f64 |Ah f64 | Ah f64
//! +------+---+---+-----+-----+--------+-------+----------+---------+-------+-------+---------
//!
//!  60          68          76        84     85      86      87    88    120
//! +-----------+-----------+---------+------+-------+-------+-----+-----+
//! | step p99  | accepted  | lost    |reason| heard | total |rsvd | tag |
//! | µs f64    |   u64     |  u64    |  u8  |  u8   |  u8   |  0  | 32  |
//! +-----------+-----------+---------+------+-------+-------+-----+-----+
//! ```
//!
//! - `flags`: 0x01 degraded (some neighbour silent), 0x02 stalled (commanded to move, not
//!   moving), 0x04 base connected; other bits are refused.
//! - `mode`: the robot's Open Interface mode, 0 unknown, 1 off, 2 passive, 3 safe, 4 full.
//! - `epoch`, `sequence`, `sent`: as in the state message ([`crate::message`]): the reporter's
//!   boot instant (UNIX ns), its report counter from 1, its wall clock at sending.
//! - `voltage`, `charge`, `capacity`: the battery as the robot reports it (V, Ah, Ah).
//! - `step p99`: the control step's 99th percentile over the latency monitor's last 1 s
//!   interval (µs); NaN before the first interval.
//! - `accepted`, `lost`: neighbours' state messages taken, and skipped in their sequence
//!   numbers (lost on the way), since the agent started.
//! - `reason`: the code of the last control step's reason (the executive's table; 0 = no step
//!   yet); carried as a byte, named by the receiver.
//! - `heard`, `total`: neighbours heard within the formation's timeout, and neighbours.
//!
//! Floats are carried bit for bit (NaN = not known).

use crate::{Error, KIND_REPORT, Key, TAG_LEN, check_frame, emit_header, le_f64, le_u64, seal};

/// The robot's Open Interface mode as the report carries it (the wire crate is pure: the
/// agent maps the driver's mode onto this).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OiMode {
    #[default]
    Unknown,
    Off,
    Passive,
    Safe,
    Full,
}

/// Length of every status report datagram.
pub const LEN: usize = field::TAG.end;

mod field {
    use core::ops::Range;

    pub const FLAGS: usize = 6;
    pub const MODE: usize = 7;
    pub const AGENT: Range<usize> = 8..12;
    pub const EPOCH: Range<usize> = 12..20;
    pub const SEQUENCE: Range<usize> = 20..28;
    pub const SENT_NS: Range<usize> = 28..36;
    pub const VOLTAGE: Range<usize> = 36..44;
    pub const CHARGE: Range<usize> = 44..52;
    pub const CAPACITY: Range<usize> = 52..60;
    pub const STEP_P99: Range<usize> = 60..68;
    pub const ACCEPTED: Range<usize> = 68..76;
    pub const LOST: Range<usize> = 76..84;
    pub const REASON: usize = 84;
    pub const HEARD: usize = 85;
    pub const TOTAL: usize = 86;
    pub const RESERVED: usize = 87;
    pub const TAG: Range<usize> = 88..88 + super::TAG_LEN;
}

const DEGRADED: u8 = 0x01;
const STALLED: u8 = 0x02;
const CONNECTED: u8 = 0x04;
const FLAGS_ALL: u8 = 0x07;

/// The wire code of an OI mode.
pub const fn mode_code(m: OiMode) -> u8 {
    match m {
        OiMode::Unknown => 0,
        OiMode::Off => 1,
        OiMode::Passive => 2,
        OiMode::Safe => 3,
        OiMode::Full => 4,
    }
}

/// The OI mode of a wire code; `None` for a code this version does not define.
pub const fn mode_from_code(c: u8) -> Option<OiMode> {
    Some(match c {
        0 => OiMode::Unknown,
        1 => OiMode::Off,
        2 => OiMode::Passive,
        3 => OiMode::Safe,
        4 => OiMode::Full,
        _ => return None,
    })
}

/// The meaning of one status report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Repr {
    pub agent: u32,
    /// Reporter's boot instant (UNIX ns).
    pub epoch: u64,
    /// Report counter within the epoch, from 1.
    pub sequence: u64,
    /// Send time, UNIX ns on the reporter's wall clock.
    pub sent_ns: u64,
    pub degraded: bool,
    pub stalled: bool,
    pub base_connected: bool,
    pub mode: OiMode,
    pub voltage_v: f64,
    pub charge_ah: f64,
    pub capacity_ah: f64,
    /// Control-step p99 over the last second (µs), NaN before the first.
    pub step_p99_us: f64,
    /// Neighbours' state messages taken and lost (sequence gaps).
    pub accepted: u64,
    pub lost: u64,
    /// The executive's code of the last step's reason (0: no step yet).
    pub reason: u8,
    pub neighbours_heard: u8,
    pub neighbours_total: u8,
}

impl Repr {
    /// Authenticate a received datagram with `key` and extract its meaning. Never panics,
    /// never allocates.
    pub fn parse_bytes(b: &[u8], key: &Key) -> Result<Repr, Error> {
        check_frame(b, KIND_REPORT, LEN, key)?;
        let flags = b[field::FLAGS];
        if flags & !FLAGS_ALL != 0 {
            return Err(Error::UnknownFlags { found: flags });
        }
        let mode = mode_from_code(b[field::MODE]).ok_or(Error::UnknownMode {
            found: b[field::MODE],
        })?;
        if b[field::RESERVED] != 0 {
            return Err(Error::Reserved {
                found: b[field::RESERVED],
            });
        }
        let mut agent = [0; 4];
        agent.copy_from_slice(&b[field::AGENT]);
        Ok(Repr {
            agent: u32::from_le_bytes(agent),
            epoch: le_u64(&b[field::EPOCH]),
            sequence: le_u64(&b[field::SEQUENCE]),
            sent_ns: le_u64(&b[field::SENT_NS]),
            degraded: flags & DEGRADED != 0,
            stalled: flags & STALLED != 0,
            base_connected: flags & CONNECTED != 0,
            mode,
            voltage_v: le_f64(&b[field::VOLTAGE]),
            charge_ah: le_f64(&b[field::CHARGE]),
            capacity_ah: le_f64(&b[field::CAPACITY]),
            step_p99_us: le_f64(&b[field::STEP_P99]),
            accepted: le_u64(&b[field::ACCEPTED]),
            lost: le_u64(&b[field::LOST]),
            reason: b[field::REASON],
            neighbours_heard: b[field::HEARD],
            neighbours_total: b[field::TOTAL],
        })
    }

    /// Write the report, tag included, into the first [`LEN`] bytes of `buf`; returns [`LEN`].
    pub fn emit(&self, buf: &mut [u8], key: &Key) -> Result<usize, Error> {
        if buf.len() < LEN {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: LEN,
            });
        }
        let b = &mut buf[..LEN];
        emit_header(b, KIND_REPORT);
        let flag = |on: bool, bit: u8| if on { bit } else { 0 };
        b[field::FLAGS] = flag(self.degraded, DEGRADED)
            | flag(self.stalled, STALLED)
            | flag(self.base_connected, CONNECTED);
        b[field::MODE] = mode_code(self.mode);
        b[field::AGENT].copy_from_slice(&self.agent.to_le_bytes());
        b[field::EPOCH].copy_from_slice(&self.epoch.to_le_bytes());
        b[field::SEQUENCE].copy_from_slice(&self.sequence.to_le_bytes());
        b[field::SENT_NS].copy_from_slice(&self.sent_ns.to_le_bytes());
        b[field::VOLTAGE].copy_from_slice(&self.voltage_v.to_le_bytes());
        b[field::CHARGE].copy_from_slice(&self.charge_ah.to_le_bytes());
        b[field::CAPACITY].copy_from_slice(&self.capacity_ah.to_le_bytes());
        b[field::STEP_P99].copy_from_slice(&self.step_p99_us.to_le_bytes());
        b[field::ACCEPTED].copy_from_slice(&self.accepted.to_le_bytes());
        b[field::LOST].copy_from_slice(&self.lost.to_le_bytes());
        b[field::REASON] = self.reason;
        b[field::HEARD] = self.neighbours_heard;
        b[field::TOTAL] = self.neighbours_total;
        b[field::RESERVED] = 0;
        seal(b, LEN, key);
        Ok(LEN)
    }
}

const _: () = assert!(LEN == 88 + TAG_LEN);

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    use crate::tests::golden_key as key;

    fn sample() -> Repr {
        Repr {
            agent: 3,
            epoch: 1_700_000_000_000_000_000,
            sequence: 7,
            sent_ns: 1_700_000_001_234_567_890,
            degraded: true,
            stalled: false,
            base_connected: true,
            mode: OiMode::Safe,
            voltage_v: 15.5,
            charge_ah: 2.25,
            capacity_ah: 3.0,
            step_p99_us: 812.5,
            accepted: 1000,
            lost: 4,
            reason: 12,
            neighbours_heard: 1,
            neighbours_total: 2,
        }
    }

    // The bytes of `sample()`, written by hand from the layout; the tag computed independently
    // with Python: `hmac.new(bytes(range(32)), body, hashlib.sha256).digest()`.
    static GOLDEN_BODY: [u8; 88] = [
        b'S', b'P', b'F', b'C', 0x02, 0x04, // header, kind 4
        0x05, // flags: degraded | connected
        0x03, // mode: safe
        0x03, 0x00, 0x00, 0x00, // agent 3
        0x00, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // epoch
        0x07, 0, 0, 0, 0, 0, 0, 0, // sequence 7
        0xd2, 0x02, 0xc0, 0x7f, 0xfe, 0x9c, 0x97, 0x17, // sent
        0, 0, 0, 0, 0, 0, 0x2f, 0x40, // 15.5 V
        0, 0, 0, 0, 0, 0, 0x02, 0x40, // 2.25 Ah
        0, 0, 0, 0, 0, 0, 0x08, 0x40, // 3.0 Ah
        0, 0, 0, 0, 0, 0x64, 0x89, 0x40, // 812.5 µs
        0xe8, 0x03, 0, 0, 0, 0, 0, 0, // accepted 1000
        0x04, 0, 0, 0, 0, 0, 0, 0, // lost 4
        12, 1, 2, 0, // reason, heard, total, reserved
    ];
    static GOLDEN_TAG: [u8; 32] = [
        0x60, 0xd0, 0xd7, 0x92, 0x68, 0x19, 0xf5, 0xdd, 0xcf, 0x1d, 0xa6, 0x9b, 0xa8, 0x42, 0x40,
        0x4f, 0xc0, 0xa3, 0xb0, 0xf0, 0xc3, 0x90, 0x07, 0xe8, 0x29, 0x86, 0xf5, 0xeb, 0x99, 0x3a,
        0x14, 0x8d,
    ];

    #[test]
    fn emit_matches_the_golden_bytes_and_parse_reads_them_back() {
        let mut buf = [0xa5u8; LEN + 4];
        assert_eq!(sample().emit(&mut buf, &key()), Ok(LEN));
        assert_eq!(&buf[..88], &GOLDEN_BODY[..]);
        assert_eq!(&buf[88..LEN], &GOLDEN_TAG[..]);
        assert!(buf[LEN..].iter().all(|&b| b == 0xa5));
        assert_eq!(Repr::parse_bytes(&buf[..LEN], &key()), Ok(sample()));
        assert_eq!(
            sample().emit(&mut buf[..LEN - 1], &key()),
            Err(Error::BufferTooSmall {
                have: LEN - 1,
                need: LEN
            })
        );
    }

    #[test]
    fn wrong_key_or_any_altered_byte_is_bad_mac() {
        let mut good = [0u8; LEN];
        sample().emit(&mut good, &key()).unwrap();
        assert_eq!(
            Repr::parse_bytes(&good, &Key::new(&[0x55; 32])),
            Err(Error::BadMac)
        );
        for i in 6..LEN {
            let mut b = good;
            b[i] ^= 0x01;
            assert_eq!(
                Repr::parse_bytes(&b, &key()),
                Err(Error::BadMac),
                "byte {i}"
            );
        }
        // A state message is not a report, whatever its tag.
        let mut b = good;
        b[5] = crate::KIND_STATE;
        assert!(matches!(
            Repr::parse_bytes(&b, &key()),
            Err(Error::WrongKind { found: 1, .. })
        ));
        assert!(matches!(
            Repr::parse_bytes(&good[..LEN - 1], &key()),
            Err(Error::BadLength { .. })
        ));
    }

    #[test]
    fn undefined_flags_modes_and_reserved_bytes_are_refused_even_when_authentic() {
        let mut good = [0u8; LEN];
        sample().emit(&mut good, &key()).unwrap();
        let resealed = |i: usize, v: u8| {
            let mut b = good;
            b[i] = v;
            seal(&mut b, LEN, &key());
            Repr::parse_bytes(&b, &key())
        };
        assert_eq!(resealed(6, 0x08), Err(Error::UnknownFlags { found: 0x08 }));
        assert_eq!(resealed(7, 5), Err(Error::UnknownMode { found: 5 }));
        assert_eq!(resealed(87, 1), Err(Error::Reserved { found: 1 }));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = Repr::parse_bytes(&bytes, &key());
        }

        /// Any authentic report either re-emits to its own bytes or is refused by name (the
        /// inverse property the `peer_sealed` fuzz target checks for the state message).
        #[test]
        fn a_sealed_arbitrary_body_re_emits_to_its_bytes_or_is_refused(
            body in proptest::collection::vec(any::<u8>(), LEN - TAG_LEN - 6)
        ) {
            let mut b = [0u8; LEN];
            b[..6].copy_from_slice(b"SPFC\x02\x04");
            b[6..LEN - TAG_LEN].copy_from_slice(&body);
            seal(&mut b, LEN, &key());
            match Repr::parse_bytes(&b, &key()) {
                Ok(r) => {
                    let mut out = [0u8; LEN];
                    r.emit(&mut out, &key()).unwrap();
                    prop_assert_eq!(out, b);
                }
                Err(Error::UnknownFlags { found }) => prop_assert_eq!(found, b[6]),
                Err(Error::UnknownMode { found }) => prop_assert_eq!(found, b[7]),
                Err(Error::Reserved { found }) => prop_assert_eq!(found, b[87]),
                Err(e) => prop_assert!(false, "refused: {}", e),
            }
        }

        #[test]
        fn round_trip(agent in any::<u32>(), epoch in any::<u64>(), sequence in any::<u64>(),
                      flags in 0u8..8, mode in 0u8..5, v in any::<f64>(), c in any::<f64>(),
                      p99 in any::<f64>(), accepted in any::<u64>(), lost in any::<u64>(),
                      reason in any::<u8>(), heard in any::<u8>(), total in any::<u8>()) {
            let r = Repr {
                agent, epoch, sequence, sent_ns: sequence ^ epoch,
                degraded: flags & 1 != 0, stalled: flags & 2 != 0, base_connected: flags & 4 != 0,
                mode: mode_from_code(mode).unwrap(), voltage_v: v, charge_ah: c, capacity_ah: -c,
                step_p99_us: p99, accepted, lost, reason, neighbours_heard: heard,
                neighbours_total: total,
            };
            let mut buf = [0u8; LEN];
            r.emit(&mut buf, &key()).unwrap();
            let p = Repr::parse_bytes(&buf, &key()).unwrap();
            // Bit for bit, NaNs included.
            let bits = |r: &Repr| (r.voltage_v.to_bits(), r.charge_ah.to_bits(),
                                   r.capacity_ah.to_bits(), r.step_p99_us.to_bits());
            prop_assert_eq!(bits(&p), bits(&r));
            let nan_free = Repr { voltage_v: 0.0, charge_ah: 0.0, capacity_ah: 0.0, step_p99_us: 0.0, ..r };
            prop_assert_eq!(Repr { voltage_v: 0.0, charge_ah: 0.0, capacity_ah: 0.0, step_p99_us: 0.0, ..p }, nan_free);
        }
    }
}
