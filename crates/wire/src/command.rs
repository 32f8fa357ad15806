//! The operator's commands to the whole formation: stop-all and resume, signed with the
//! station key (the start is not a command of its own: it is the plan's signed start instant).
//!
//! Layout (little-endian; header as in [`super`], trailer an Ed25519 signature):
//!
//! ```text
//!  0      4   5   6     7    8          16            24        88
//! +------+---+---+-----+----+----------+-------------+---------+
//! |"SPFC"| 2 | 3 | cmd |rsvd| number   | issued      | sig     |
//! |      |   |   | u8  | 0  |   u64    | UNIX ns u64 | 64      |
//! +------+---+---+-----+----+----------+-------------+---------+
//! ```
//!
//! - `cmd`: 1 stop-all, 2 resume, 3 heartbeat ([`Command`]).
//! - `number`: the operator's command number, one counter shared with the plans
//!   ([`super::path_msg`]); the station repeats one stop (same number, same bytes) for about a
//!   second against loss, and an agent acts on a number once. A heartbeat's number is the
//!   station's count of heartbeats since it started: it is outside the command sequence (an
//!   agent judges a heartbeat by its `issued` instant alone, newer than the last one taken).
//! - `issued`: the station's wall clock when it signed; agents refuse a command issued outside
//!   their command window (`spfc::formation::operator`).

use super::sign::{SIG_LEN, check_signed, seal_signed};
use super::{Error, KIND_COMMAND, OperatorKey, StationKey, emit_header, le_u64};

/// Length of every command datagram.
pub const LEN: usize = field::SIG.end;

mod field {
    use core::ops::Range;

    pub const COMMAND: usize = 6;
    pub const RESERVED: usize = 7;
    pub const NUMBER: Range<usize> = 8..16;
    pub const ISSUED: Range<usize> = 16..24;
    pub const SIG: Range<usize> = 24..24 + super::SIG_LEN;
}

/// What the operator orders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Every agent stops at once and holds until a resume or a new plan.
    StopAll,
    /// Agents stopped by a stop-all drive on along their plan.
    Resume,
    /// The station is there (formation `station_heartbeat`): agents that drive hold when it
    /// has been silent too long.
    Heartbeat,
}

impl Command {
    pub const fn code(self) -> u8 {
        match self {
            Command::StopAll => 1,
            Command::Resume => 2,
            Command::Heartbeat => 3,
        }
    }

    pub const fn from_code(c: u8) -> Option<Command> {
        match c {
            1 => Some(Command::StopAll),
            2 => Some(Command::Resume),
            3 => Some(Command::Heartbeat),
            _ => None,
        }
    }
}

/// A zero-copy view over the bytes of one command datagram.
#[derive(Debug, Clone)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap bytes, checking once that they are exactly [`LEN`] long, so no accessor can panic.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, Error> {
        let len = buffer.as_ref().len();
        if len != LEN {
            return Err(Error::BadLength { len, expected: LEN });
        }
        Ok(Packet { buffer })
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    pub fn command(&self) -> u8 {
        self.b()[field::COMMAND]
    }

    pub fn number(&self) -> u64 {
        le_u64(&self.b()[field::NUMBER])
    }

    pub fn issued_unix_ns(&self) -> u64 {
        le_u64(&self.b()[field::ISSUED])
    }

    pub fn signature(&self) -> &[u8] {
        &self.b()[field::SIG]
    }
}

/// The meaning of one command datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Repr {
    pub command: Command,
    /// The operator's command number.
    pub number: u64,
    /// When the station signed it, UNIX ns.
    pub issued_unix_ns: u64,
}

impl Repr {
    /// Verify a checked view with the operator's public `key` and extract its meaning.
    /// Never panics, never allocates.
    pub fn parse<T: AsRef<[u8]>>(p: &Packet<T>, key: &OperatorKey) -> Result<Repr, Error> {
        check_signed(p.b(), KIND_COMMAND, LEN, key)?;
        let command =
            Command::from_code(p.command()).ok_or(Error::UnknownCommand { found: p.command() })?;
        let reserved = p.b()[field::RESERVED];
        if reserved != 0 {
            return Err(Error::Reserved { found: reserved });
        }
        Ok(Repr {
            command,
            number: p.number(),
            issued_unix_ns: p.issued_unix_ns(),
        })
    }

    /// Parse a received datagram in one call: header and length, then [`Repr::parse`].
    pub fn parse_bytes(bytes: &[u8], key: &OperatorKey) -> Result<Repr, Error> {
        if bytes.len() >= 6 {
            super::check_header(bytes, KIND_COMMAND)?;
        }
        Repr::parse(&Packet::new_checked(bytes)?, key)
    }

    /// Write the datagram, signature included, into the first [`LEN`] bytes of `buf`.
    pub fn emit(&self, buf: &mut [u8], key: &StationKey) -> Result<usize, Error> {
        if buf.len() < LEN {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: LEN,
            });
        }
        let b = &mut buf[..LEN];
        emit_header(b, KIND_COMMAND);
        b[field::COMMAND] = self.command.code();
        b[field::RESERVED] = 0;
        b[field::NUMBER].copy_from_slice(&self.number.to_le_bytes());
        b[field::ISSUED].copy_from_slice(&self.issued_unix_ns.to_le_bytes());
        seal_signed(b, LEN, key);
        Ok(LEN)
    }
}

const _: () = assert!(LEN == 24 + SIG_LEN);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Key, TAG_LEN};
    use proptest::prelude::*;

    use crate::sign::golden_station as station;

    // Stop-all number 0x1797_9cfe_362a_0009, issued at 1 700 000 000.5 s (0x1797_9cfe_53f7_6500
    // ns). Body by hand from the layout; the signature from Python's `cryptography`:
    // `Ed25519PrivateKey.from_private_bytes(bytes(range(32))).sign(body)`.
    static GOLDEN: [u8; LEN] = [
        b'S', b'P', b'F', b'C', // magic
        0x02, // version
        0x03, // kind: command
        0x01, // stop-all
        0x00, // reserved
        0x09, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // number
        0x00, 0x65, 0xf7, 0x53, 0xfe, 0x9c, 0x97, 0x17, // issued
        0x25, 0xa2, 0xd8, 0xa1, 0x89, 0xaa, 0xe1, 0x41, 0x7f, 0x57, 0x68, 0xbc, 0x31, 0xf0, 0x90,
        0x55, // signature
        0x25, 0xf6, 0xf1, 0x1f, 0x8b, 0xf5, 0x4e, 0x9d, 0x64, 0x53, 0xbb, 0xe2, 0xea, 0xba, 0x8d,
        0xf6, // signature (cont.)
        0x84, 0xb7, 0xec, 0x6b, 0x76, 0xe9, 0xbd, 0x58, 0x5f, 0xa8, 0xe5, 0xc4, 0x9a, 0x0f, 0xef,
        0x02, // signature (cont.)
        0x2d, 0x19, 0x01, 0xa7, 0x38, 0xbd, 0xba, 0xd8, 0xdd, 0xf5, 0xfc, 0xca, 0x54, 0x10, 0x67,
        0x00, // signature (cont.)
    ];

    fn golden_repr() -> Repr {
        Repr {
            command: Command::StopAll,
            number: 0x1797_9cfe_362a_0009,
            issued_unix_ns: 1_700_000_000_500_000_000,
        }
    }

    #[test]
    fn parse_golden_reads_every_field() {
        let p = Packet::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(p.command(), 1);
        assert_eq!(p.number(), 0x1797_9cfe_362a_0009);
        assert_eq!(p.issued_unix_ns(), 1_700_000_000_500_000_000);
        assert_eq!(p.signature(), &GOLDEN[24..]);
        assert_eq!(Repr::parse(&p, &station().public()), Ok(golden_repr()));
    }

    #[test]
    fn a_heartbeat_has_golden_bytes_too() {
        // Heartbeat 7, issued at 1 700 000 000.5 s; signature from Python's `cryptography`, as
        // above, over the 24 bytes before it.
        let sig: [u8; 64] = [
            0x1e, 0x23, 0x47, 0x67, 0x9a, 0xc7, 0xcf, 0x6f, 0x97, 0xf1, 0x6f, 0x2e, 0xba, 0x5e,
            0xf7, 0xda, 0xee, 0x76, 0xec, 0xdb, 0xed, 0x14, 0x3d, 0xde, 0xfd, 0x25, 0x34, 0x90,
            0xa6, 0x47, 0x42, 0xbd, 0x75, 0x4e, 0x0e, 0x32, 0x90, 0x13, 0x63, 0x82, 0x42, 0x30,
            0x07, 0xfa, 0x46, 0xbd, 0xb1, 0x93, 0xa0, 0xaf, 0x56, 0x8f, 0xf7, 0x34, 0xf0, 0x16,
            0xc7, 0xa9, 0x54, 0xeb, 0xb4, 0x6a, 0x1d, 0x06,
        ];
        let repr = Repr {
            command: Command::Heartbeat,
            number: 7,
            issued_unix_ns: 1_700_000_000_500_000_000,
        };
        let mut buf = [0xa5u8; LEN];
        assert_eq!(repr.emit(&mut buf, &station()), Ok(LEN));
        assert_eq!(&buf[..8], &[b'S', b'P', b'F', b'C', 2, 3, 3, 0]);
        assert_eq!(&buf[8..16], &7u64.to_le_bytes());
        assert_eq!(&buf[16..24], &GOLDEN[16..24]);
        assert_eq!(&buf[24..], &sig[..]);
        assert_eq!(Repr::parse_bytes(&buf, &station().public()), Ok(repr));
    }

    #[test]
    fn emit_into_poisoned_buffer_matches_golden_bytes() {
        let mut buf = [0xa5u8; LEN + 3];
        assert_eq!(golden_repr().emit(&mut buf, &station()), Ok(LEN));
        assert_eq!(&buf[..LEN], &GOLDEN[..]);
        assert!(buf[LEN..].iter().all(|&b| b == 0xa5));
        assert_eq!(
            golden_repr().emit(&mut buf[..LEN - 1], &station()),
            Err(Error::BufferTooSmall {
                have: LEN - 1,
                need: LEN
            })
        );
    }

    #[test]
    fn any_altered_byte_or_other_key_is_bad_signature() {
        let k = station().public();
        for i in 6..LEN {
            let mut b = GOLDEN;
            b[i] ^= 0x01;
            assert_eq!(
                Repr::parse_bytes(&b, &k),
                Err(Error::BadSignature),
                "byte {i}"
            );
        }
        let other = StationKey::from_seed(&[3; 32]).public();
        assert_eq!(Repr::parse_bytes(&GOLDEN, &other), Err(Error::BadSignature));
    }

    /// Every way a group-key holder can make a stop or resume (HMAC where the signature goes,
    /// an Ed25519 key seeded with the group key, the golden signature on another body) fails.
    #[test]
    fn commands_forged_with_the_group_key_are_refused() {
        let group = [0x42u8; 32];
        let k = station().public();
        for command in [Command::StopAll, Command::Resume] {
            let r = Repr {
                command,
                number: u64::MAX,
                issued_unix_ns: 1,
            };
            let mut b = [0u8; LEN];
            r.emit(&mut b, &StationKey::from_seed(&group)).unwrap();
            assert_eq!(Repr::parse_bytes(&b, &k), Err(Error::BadSignature));
            let tag = Key::new(&group).tag(&b[..LEN - SIG_LEN]);
            b[LEN - SIG_LEN..LEN - SIG_LEN + TAG_LEN].copy_from_slice(&tag);
            b[LEN - TAG_LEN..].copy_from_slice(&tag);
            assert_eq!(Repr::parse_bytes(&b, &k), Err(Error::BadSignature));
            b[24..].copy_from_slice(&GOLDEN[24..]);
            assert_eq!(Repr::parse_bytes(&b, &k), Err(Error::BadSignature));
        }
    }

    #[test]
    fn undefined_command_and_reserved_are_refused_even_when_signed() {
        let k = station();
        let mut b = GOLDEN;
        b[6] = 9;
        seal_signed(&mut b, LEN, &k);
        assert_eq!(
            Repr::parse_bytes(&b, &k.public()),
            Err(Error::UnknownCommand { found: 9 })
        );
        let mut b = GOLDEN;
        b[7] = 1;
        seal_signed(&mut b, LEN, &k);
        assert_eq!(
            Repr::parse_bytes(&b, &k.public()),
            Err(Error::Reserved { found: 1 })
        );
        assert_eq!(
            Repr::parse_bytes(&GOLDEN[..LEN - 1], &k.public()),
            Err(Error::BadLength {
                len: LEN - 1,
                expected: LEN
            })
        );
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = Repr::parse_bytes(&bytes, &station().public());
        }
    }
}
