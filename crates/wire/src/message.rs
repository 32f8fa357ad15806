//! The consensus state message: one agent's progress along the shared path, sent to every
//! neighbour after each control step.
//!
//! Layout (little-endian; header and tag as in [`super`]):
//!
//! ```text
//!  0      4   5   6     7    8        12       20         28         36          44   52   60   68    100
//! +------+---+---+-----+----+--------+--------+----------+----------+-----------+----+----+----+-----+
//! |"SPFC"| 2 | 1 |flags|rsvd|agent id| epoch  | sequence | sent     | path hash | s  | ṡ  |e_y | tag |
//! |      |   |   | u8  | 0  |  u32   |  u64   |   u64    | UNIX ns  |    u64    |f64 |f64 |f64 | 32  |
//! +------+---+---+-----+----+--------+--------+----------+----------+-----------+----+----+----+-----+
//! ```
//!
//! Freshness: `epoch` is the sender's boot instant (UNIX ns when its process
//! started), `sequence` counts its messages from 1 within that epoch, and `sent` is its wall
//! clock (UNIX ns, CLOCK_REALTIME kept in step by chrony) when the message left. A receiver
//! takes a message only if `sent` is within its replay window of its own wall clock and
//! (epoch, sequence) is newer than the last it took from that sender
//! (`spfc::formation::neighbours`). `s` is the
//! sender's arc length along the path (m), `ṡ` its path speed (m/s), `e_y` its lateral offset
//! (m). The floats are carried bit for bit: a NaN parses as a NaN, so the receiver's neighbour
//! table can count it as its own rejection reason.

use super::{Error, KIND_STATE, Key, TAG_LEN, check_frame, emit_header, le_f64, le_u64, seal};

/// Length of every consensus state datagram.
pub const LEN: usize = field::TAG.end;

mod field {
    use core::ops::Range;

    pub const FLAGS: usize = 6;
    pub const RESERVED: usize = 7;
    pub const AGENT: Range<usize> = 8..12;
    pub const EPOCH: Range<usize> = 12..20;
    pub const SEQUENCE: Range<usize> = 20..28;
    pub const SENT_NS: Range<usize> = 28..36;
    pub const PATH_HASH: Range<usize> = 36..44;
    pub const S: Range<usize> = 44..52;
    pub const SDOT: Range<usize> = 52..60;
    pub const EY: Range<usize> = 60..68;
    pub const TAG: Range<usize> = 68..68 + super::TAG_LEN;
}

/// What an agent is doing, as bits: any combination is representable, though an agent
/// normally reports one of ready / running / stopped, plus fault when something is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status(u8);

impl Status {
    /// Path present, pose fixed, waiting for the start.
    pub const READY: Status = Status(0x01);
    /// Driving the path.
    pub const RUNNING: Status = Status(0x02);
    /// Stopped (end of path, shutdown, or paused base).
    pub const STOPPED: Status = Status(0x04);
    /// A fault the agent cannot clear by itself (solver stop, lost base, stale pose).
    pub const FAULT: Status = Status(0x08);
    /// Holding on the operator's signed stop-all (its acknowledgement), until a signed resume
    /// or a new plan.
    pub const OPERATOR_STOP: Status = Status(0x10);
    /// Bits 5–7 are not a flag but the *formed depth* d (0..=7, forming before the
    /// start), read with [`Status::formed_depth`]: 0 while the agent is not in its slot, else
    /// 1 + the smallest depth its neighbours reported, capped at 7. d ≥ m means every agent
    /// within m − 1 hops is in its slot, so an agent starts once d exceeds its eccentricity in
    /// the formation graph. Agents that predate the field reject messages with these bits set:
    /// update all agents together.
    pub const FORMED_DEPTH_MAX: u8 = 7;
    const DEPTH_SHIFT: u8 = 5;

    pub const fn empty() -> Status {
        Status(0)
    }

    /// The formed depth (bits 5–7), see [`Status::FORMED_DEPTH_MAX`].
    pub const fn formed_depth(self) -> u8 {
        self.0 >> Self::DEPTH_SHIFT
    }

    /// These flags with formed depth `d` (capped at [`Status::FORMED_DEPTH_MAX`]).
    pub const fn with_formed_depth(self, d: u8) -> Status {
        let d = if d > Self::FORMED_DEPTH_MAX {
            Self::FORMED_DEPTH_MAX
        } else {
            d
        };
        Status((self.0 & ((1 << Self::DEPTH_SHIFT) - 1)) | (d << Self::DEPTH_SHIFT))
    }

    /// The bits, for the wire.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Flags from wire bits. Every bit is defined since the formed depth took bits 5–7, so this
    /// is always `Some`; the `Option` stays for the day a flag byte has undefined bits again.
    pub const fn from_bits(bits: u8) -> Option<Status> {
        Some(Status(bits))
    }

    pub const fn contains(self, other: Status) -> bool {
        self.0 & other.0 == other.0
    }

    pub const fn union(self, other: Status) -> Status {
        Status(self.0 | other.0)
    }
}

impl core::ops::BitOr for Status {
    type Output = Status;
    fn bitor(self, rhs: Status) -> Status {
        self.union(rhs)
    }
}

/// A zero-copy view over the bytes of one state message.
#[derive(Debug, Clone)]
pub struct Message<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Message<T> {
    /// Wrap bytes without checking them; accessors may panic if the buffer is shorter than
    /// [`LEN`]. Use [`Message::new_checked`] for anything from outside.
    pub const fn new_unchecked(buffer: T) -> Message<T> {
        Message { buffer }
    }

    /// Wrap bytes, checking once that they are exactly [`LEN`] long, so no accessor can panic.
    /// Says nothing about magic, version or tag: that is [`Repr::parse`]'s job.
    pub fn new_checked(buffer: T) -> Result<Message<T>, Error> {
        let len = buffer.as_ref().len();
        if len != LEN {
            return Err(Error::BadLength { len, expected: LEN });
        }
        Ok(Message { buffer })
    }

    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    pub fn flags(&self) -> u8 {
        self.b()[field::FLAGS]
    }

    pub fn agent(&self) -> u32 {
        let mut a = [0; 4];
        a.copy_from_slice(&self.b()[field::AGENT]);
        u32::from_le_bytes(a)
    }

    pub fn epoch(&self) -> u64 {
        le_u64(&self.b()[field::EPOCH])
    }

    pub fn sequence(&self) -> u64 {
        le_u64(&self.b()[field::SEQUENCE])
    }

    pub fn sent_ns(&self) -> u64 {
        le_u64(&self.b()[field::SENT_NS])
    }

    pub fn path_hash(&self) -> u64 {
        le_u64(&self.b()[field::PATH_HASH])
    }

    pub fn s(&self) -> f64 {
        le_f64(&self.b()[field::S])
    }

    pub fn sdot(&self) -> f64 {
        le_f64(&self.b()[field::SDOT])
    }

    pub fn ey(&self) -> f64 {
        le_f64(&self.b()[field::EY])
    }

    pub fn tag(&self) -> &[u8] {
        &self.b()[field::TAG]
    }
}

/// The meaning of one state message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Repr {
    /// Sender's agent id.
    pub agent: u32,
    /// Sender's boot instant (UNIX ns): a restarted sender has a newer epoch.
    pub epoch: u64,
    /// Sender's message counter within its epoch; strictly increasing.
    pub sequence: u64,
    /// Send time, UNIX ns on the sender's wall clock.
    pub sent_ns: u64,
    /// [`super::path_hash`] of the path the sender drives.
    pub path_hash: u64,
    /// Arc length along the path (m).
    pub s: f64,
    /// Path speed ṡ (m/s).
    pub sdot: f64,
    /// Lateral offset e_y (m, + left of the path direction).
    pub ey: f64,
    pub status: Status,
}

impl Repr {
    /// Authenticate a checked view with `key` and extract its meaning. Never panics, never
    /// allocates. Floats are returned as sent, non-finite ones included.
    pub fn parse<T: AsRef<[u8]>>(msg: &Message<T>, key: &Key) -> Result<Repr, Error> {
        check_frame(msg.b(), KIND_STATE, LEN, key)?;
        let status =
            Status::from_bits(msg.flags()).ok_or(Error::UnknownFlags { found: msg.flags() })?;
        // Version 1 defines the byte as 0; refusing anything else keeps parse and emit inverse
        // (found by the `peer_sealed` fuzz target: an authentic message with reserved 1 was
        // accepted and re-emitted as a different datagram).
        let reserved = msg.b()[field::RESERVED];
        if reserved != 0 {
            return Err(Error::Reserved { found: reserved });
        }
        Ok(Repr {
            agent: msg.agent(),
            epoch: msg.epoch(),
            sequence: msg.sequence(),
            sent_ns: msg.sent_ns(),
            path_hash: msg.path_hash(),
            s: msg.s(),
            sdot: msg.sdot(),
            ey: msg.ey(),
            status,
        })
    }

    /// Parse a received datagram in one call: length check, then [`Repr::parse`].
    pub fn parse_bytes(bytes: &[u8], key: &Key) -> Result<Repr, Error> {
        Repr::parse(&Message::new_checked(bytes)?, key)
    }

    /// Write the message, tag included, into the first [`LEN`] bytes of `buf` and return
    /// [`LEN`]. Bytes after it are not touched.
    pub fn emit(&self, buf: &mut [u8], key: &Key) -> Result<usize, Error> {
        if buf.len() < LEN {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: LEN,
            });
        }
        let b = &mut buf[..LEN];
        emit_header(b, KIND_STATE);
        b[field::FLAGS] = self.status.bits();
        b[field::RESERVED] = 0;
        b[field::AGENT].copy_from_slice(&self.agent.to_le_bytes());
        b[field::EPOCH].copy_from_slice(&self.epoch.to_le_bytes());
        b[field::SEQUENCE].copy_from_slice(&self.sequence.to_le_bytes());
        b[field::SENT_NS].copy_from_slice(&self.sent_ns.to_le_bytes());
        b[field::PATH_HASH].copy_from_slice(&self.path_hash.to_le_bytes());
        b[field::S].copy_from_slice(&self.s.to_le_bytes());
        b[field::SDOT].copy_from_slice(&self.sdot.to_le_bytes());
        b[field::EY].copy_from_slice(&self.ey.to_le_bytes());
        seal(b, LEN, key);
        Ok(LEN)
    }
}

const _: () = assert!(LEN == 68 + TAG_LEN);

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    use crate::tests::golden_key;

    // Agent 2, epoch 1.7e18 ns (0x1797_9cfe_362a_0000), sequence 0x0102030405060708, sent at
    // 1 700 000 001 234 567 890 ns (0x1797_9cfe_7fc0_02d2), path hash 0x1122334455667788,
    // s = 1.5, ṡ = 0.2, e_y = −0.25, status running + operator stop (0x12).
    // Body written by hand from the layout; the tag computed independently with Python:
    // `hmac.new(bytes(range(32)), body, hashlib.sha256).digest()`.
    static GOLDEN: [u8; LEN] = [
        b'S', b'P', b'F', b'C', // magic
        0x02, // version
        0x01, // kind: state
        0x12, // flags: running | operator stop
        0x00, // reserved
        0x02, 0x00, 0x00, 0x00, // agent 2
        0x00, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // epoch
        0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // sequence
        0xd2, 0x02, 0xc0, 0x7f, 0xfe, 0x9c, 0x97, 0x17, // sent (UNIX ns)
        0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, // path hash
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf8, 0x3f, // s = 1.5
        0x9a, 0x99, 0x99, 0x99, 0x99, 0x99, 0xc9, 0x3f, // ṡ = 0.2
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xd0, 0xbf, // e_y = −0.25
        0x5d, 0xd1, 0xae, 0xa1, 0xb4, 0x76, 0x79, 0x63, 0xc3, 0xf7, 0xed, 0xef, 0xf6, 0x34, 0x8e,
        0xbf, // tag
        0x14, 0x82, 0xc8, 0xd3, 0x0f, 0x31, 0x89, 0x26, 0x94, 0x1c, 0x2f, 0xd3, 0xaf, 0xf5, 0x6c,
        0xbe, // tag (cont.)
    ];

    fn golden_repr() -> Repr {
        Repr {
            agent: 2,
            epoch: 1_700_000_000_000_000_000,
            sequence: 0x0102_0304_0506_0708,
            sent_ns: 1_700_000_001_234_567_890,
            path_hash: 0x1122_3344_5566_7788,
            s: 1.5,
            sdot: 0.2,
            ey: -0.25,
            status: Status::RUNNING | Status::OPERATOR_STOP,
        }
    }

    #[test]
    fn parse_golden_reads_every_field() {
        let m = Message::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(m.flags(), 0x12);
        assert_eq!(m.agent(), 2);
        assert_eq!(m.epoch(), 1_700_000_000_000_000_000);
        assert_eq!(m.sequence(), 0x0102_0304_0506_0708);
        assert_eq!(m.sent_ns(), 1_700_000_001_234_567_890);
        assert_eq!(m.path_hash(), 0x1122_3344_5566_7788);
        assert_eq!((m.s(), m.sdot(), m.ey()), (1.5, 0.2, -0.25));
        assert_eq!(m.tag(), &GOLDEN[68..]);
        assert_eq!(Repr::parse(&m, &golden_key()).unwrap(), golden_repr());
    }

    #[test]
    fn emit_into_poisoned_buffer_matches_golden_bytes() {
        let mut buf = [0xa5u8; LEN + 8];
        assert_eq!(golden_repr().emit(&mut buf, &golden_key()), Ok(LEN));
        assert_eq!(&buf[..LEN], &GOLDEN[..]);
        assert!(buf[LEN..].iter().all(|&b| b == 0xa5));
        assert_eq!(
            golden_repr().emit(&mut buf[..LEN - 1], &golden_key()),
            Err(Error::BufferTooSmall {
                have: LEN - 1,
                need: LEN
            })
        );
    }

    #[test]
    fn wrong_key_or_any_altered_byte_is_bad_mac() {
        let other = Key::new(&[0x55; 32]);
        assert_eq!(Repr::parse_bytes(&GOLDEN, &other), Err(Error::BadMac));
        // Every body byte after the header, and every tag byte, is covered by the tag.
        for i in 6..LEN {
            let mut b = GOLDEN;
            b[i] ^= 0x01;
            assert_eq!(
                Repr::parse_bytes(&b, &golden_key()),
                Err(Error::BadMac),
                "byte {i}"
            );
        }
    }

    #[test]
    fn framing_errors_are_named_before_the_tag_is_checked() {
        let k = golden_key();
        assert_eq!(
            Repr::parse_bytes(&GOLDEN[..LEN - 1], &k),
            Err(Error::BadLength {
                len: LEN - 1,
                expected: LEN
            })
        );
        let mut b = GOLDEN;
        b[0] = b'X';
        assert!(matches!(
            Repr::parse_bytes(&b, &k),
            Err(Error::BadMagic { .. })
        ));
        // A version 1 datagram (no epoch) is refused by its version byte.
        let mut b = GOLDEN;
        b[4] = 1;
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::UnsupportedVersion { found: 1 })
        );
        let mut b = GOLDEN;
        b[5] = 2;
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::WrongKind {
                found: 2,
                expected: 1
            })
        );
    }

    #[test]
    fn nan_is_carried_for_the_receiver_to_judge() {
        let r = Repr {
            s: f64::NAN,
            ..golden_repr()
        };
        let mut buf = [0u8; LEN];
        r.emit(&mut buf, &golden_key()).unwrap();
        let p = Repr::parse_bytes(&buf, &golden_key()).unwrap();
        assert!(p.s.is_nan());
    }

    #[test]
    fn status_bits_combine() {
        let s = Status::RUNNING | Status::FAULT;
        assert_eq!(s.bits(), 0x0a);
        assert!(s.contains(Status::FAULT) && !s.contains(Status::READY));
        assert_eq!(Status::from_bits(0x1f).map(Status::bits), Some(0x1f));
        // The formed depth rides in bits 5–7 beside the flags.
        let d = (Status::READY | Status::OPERATOR_STOP).with_formed_depth(5);
        assert_eq!((d.bits(), d.formed_depth()), (0xb1, 5));
        assert!(d.contains(Status::READY | Status::OPERATOR_STOP));
        assert_eq!(d.with_formed_depth(9).formed_depth(), 7);
        assert_eq!(
            d.with_formed_depth(0),
            Status::READY | Status::OPERATOR_STOP
        );
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = Repr::parse_bytes(&bytes, &golden_key());
        }

        #[test]
        fn random_body_and_tag_behind_a_valid_header_is_bad_mac(
            rest in proptest::collection::vec(any::<u8>(), LEN - 6)
        ) {
            let mut b = [0u8; LEN];
            b[..6].copy_from_slice(b"SPFC\x02\x01");
            b[6..].copy_from_slice(&rest);
            // A random tag matches with probability 2^-256.
            prop_assert_eq!(Repr::parse_bytes(&b, &golden_key()), Err(Error::BadMac));
        }

        #[test]
        fn round_trip(agent in any::<u32>(), epoch in any::<u64>(), sequence in any::<u64>(),
                      sent_ns in any::<u64>(), path_hash in any::<u64>(), s in any::<f64>(),
                      sdot in any::<f64>(), ey in any::<f64>(), bits in any::<u8>()) {
            let r = Repr { agent, epoch, sequence, sent_ns, path_hash, s, sdot, ey,
                           status: Status::from_bits(bits).unwrap() };
            let mut buf = [0u8; LEN];
            r.emit(&mut buf, &golden_key()).unwrap();
            let p = Repr::parse_bytes(&buf, &golden_key()).unwrap();
            prop_assert_eq!((p.agent, p.epoch, p.sequence, p.sent_ns, p.path_hash, p.status),
                            (agent, epoch, sequence, sent_ns, path_hash, r.status));
            // Bit for bit, NaNs included.
            prop_assert_eq!((p.s.to_bits(), p.sdot.to_bits(), p.ey.to_bits()),
                            (s.to_bits(), sdot.to_bits(), ey.to_bits()));
        }
    }
}
