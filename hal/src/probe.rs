//! Round-trip latency probe packets: the echo request and its reply.
//!
//! This is spfc's own format (no public protocol defines it): `latency-hist ping` sends requests,
//! `latency-hist echo` (and later the executive's consensus socket) turns each valid request into
//! a reply *in place* and sends it back to the source address. The sender's timestamp travels
//! out and back untouched, so the sender measures the round trip on its own monotonic clock and
//! no clocks need to be synchronised.
//!
//! Layout (all integers big-endian, network order):
//!
//! ```text
//!  0       4   5    6        8                16               24
//! +--------+---+----+--------+----------------+----------------+------------ - -
//! | magic  |ver|kind|reserved|    sequence    |  sent (ns)     | padding (zeros)
//! | "SPFP" | 1 |1/2 |   0    |     u64        |     u64        | up to the size
//! +--------+---+----+--------+----------------+----------------+------------ - -
//! ```
//!
//! `kind` is 1 for a request and 2 for a reply. `sent` is nanoseconds on the *sender's*
//! monotonic clock; the echo side never interprets it. The padding lets a probe measure the link
//! at the size of real traffic; its content is ignored on parse and written as zeros on emit.

use thiserror::Error;

/// The four bytes every probe packet starts with.
pub const MAGIC: [u8; 4] = *b"SPFP";
/// The only format version this code speaks.
pub const VERSION: u8 = 1;
/// Bytes before the padding; also the smallest valid packet.
pub const HEADER_LEN: usize = field::PADDING;
/// The largest UDP payload over IPv4 (65 535 − 20 IP − 8 UDP); the largest probe we emit.
pub const MAX_LEN: usize = 65_507;

mod field {
    use core::ops::Range;

    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: usize = 4;
    pub const KIND: usize = 5;
    pub const RESERVED: Range<usize> = 6..8;
    pub const SEQUENCE: Range<usize> = 8..16;
    pub const SENT_NS: Range<usize> = 16..24;
    pub const PADDING: usize = 24;
}

/// Why bytes are not a probe packet this code can use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Error {
    #[error("probe packet too short: {len} bytes, the header alone is {HEADER_LEN}")]
    Truncated { len: usize },
    #[error("not a probe packet: magic {found:02x?}, expected {MAGIC:02x?} (\"SPFP\")")]
    BadMagic { found: [u8; 4] },
    #[error("probe packet version {found}, this build speaks version {VERSION}")]
    UnsupportedVersion { found: u8 },
    #[error("probe packet kind {found}, expected 1 (request) or 2 (reply)")]
    UnknownKind { found: u8 },
    #[error("probe packet length {len} outside {HEADER_LEN}..={MAX_LEN}")]
    BadLength { len: usize },
    #[error("buffer of {have} bytes cannot hold a {need}-byte probe packet")]
    BufferTooSmall { have: usize, need: usize },
}

/// Request or reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Request,
    Reply,
}

impl Kind {
    fn to_byte(self) -> u8 {
        match self {
            Kind::Request => 1,
            Kind::Reply => 2,
        }
    }

    fn from_byte(b: u8) -> Result<Kind, Error> {
        match b {
            1 => Ok(Kind::Request),
            2 => Ok(Kind::Reply),
            found => Err(Error::UnknownKind { found }),
        }
    }
}

/// A zero-copy view over the bytes of one probe packet.
#[derive(Debug, Clone)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap bytes without checking them; accessors may panic if the buffer is shorter than
    /// [`HEADER_LEN`]. Use [`Packet::new_checked`] for anything from outside.
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wrap bytes, checking once that the header fits, so no accessor can panic afterwards.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Ensure the buffer holds at least the header.
    pub fn check_len(&self) -> Result<(), Error> {
        let len = self.buffer.as_ref().len();
        if len < HEADER_LEN {
            Err(Error::Truncated { len })
        } else {
            Ok(())
        }
    }

    pub fn into_inner(self) -> T {
        self.buffer
    }

    pub fn magic(&self) -> [u8; 4] {
        let mut m = [0; 4];
        m.copy_from_slice(&self.buffer.as_ref()[field::MAGIC]);
        m
    }

    pub fn version(&self) -> u8 {
        self.buffer.as_ref()[field::VERSION]
    }

    pub fn kind_byte(&self) -> u8 {
        self.buffer.as_ref()[field::KIND]
    }

    pub fn reserved(&self) -> u16 {
        let b = &self.buffer.as_ref()[field::RESERVED];
        u16::from_be_bytes([b[0], b[1]])
    }

    pub fn sequence(&self) -> u64 {
        be_u64(&self.buffer.as_ref()[field::SEQUENCE])
    }

    pub fn sent_ns(&self) -> u64 {
        be_u64(&self.buffer.as_ref()[field::SENT_NS])
    }

    /// Total length, header and padding.
    pub fn len(&self) -> usize {
        self.buffer.as_ref().len()
    }

    /// Always false for a checked packet (the header is never empty); here for clippy's sake.
    pub fn is_empty(&self) -> bool {
        self.buffer.as_ref().is_empty()
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    pub fn set_magic(&mut self) {
        self.buffer.as_mut()[field::MAGIC].copy_from_slice(&MAGIC);
    }

    pub fn set_version(&mut self, v: u8) {
        self.buffer.as_mut()[field::VERSION] = v;
    }

    pub fn set_kind(&mut self, kind: Kind) {
        self.buffer.as_mut()[field::KIND] = kind.to_byte();
    }

    pub fn set_reserved(&mut self, v: u16) {
        self.buffer.as_mut()[field::RESERVED].copy_from_slice(&v.to_be_bytes());
    }

    pub fn set_sequence(&mut self, v: u64) {
        self.buffer.as_mut()[field::SEQUENCE].copy_from_slice(&v.to_be_bytes());
    }

    pub fn set_sent_ns(&mut self, v: u64) {
        self.buffer.as_mut()[field::SENT_NS].copy_from_slice(&v.to_be_bytes());
    }

    pub fn padding_mut(&mut self) -> &mut [u8] {
        &mut self.buffer.as_mut()[field::PADDING..]
    }
}

fn be_u64(b: &[u8]) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(b);
    u64::from_be_bytes(a)
}

/// The meaning of one probe packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Repr {
    pub kind: Kind,
    /// The sender's sequence number, counting from 0.
    pub sequence: u64,
    /// Send time in nanoseconds on the sender's monotonic clock.
    pub sent_ns: u64,
    /// Total packet length in bytes, header included (`HEADER_LEN..=MAX_LEN`).
    pub len: usize,
}

impl Repr {
    /// Validate a checked view and extract its meaning. Never panics, never allocates.
    pub fn parse<T: AsRef<[u8]>>(packet: &Packet<T>) -> Result<Repr, Error> {
        packet.check_len()?;
        let found = packet.magic();
        if found != MAGIC {
            return Err(Error::BadMagic { found });
        }
        if packet.version() != VERSION {
            return Err(Error::UnsupportedVersion {
                found: packet.version(),
            });
        }
        let kind = Kind::from_byte(packet.kind_byte())?;
        if packet.len() > MAX_LEN {
            return Err(Error::BadLength { len: packet.len() });
        }
        Ok(Repr {
            kind,
            sequence: packet.sequence(),
            sent_ns: packet.sent_ns(),
            len: packet.len(),
        })
    }

    /// Write the packet into the first `self.len` bytes of `buf` (padding as zeros) and return
    /// that length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, Error> {
        if !(HEADER_LEN..=MAX_LEN).contains(&self.len) {
            return Err(Error::BadLength { len: self.len });
        }
        if buf.len() < self.len {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: self.len,
            });
        }
        let mut packet = Packet::new_unchecked(&mut buf[..self.len]);
        packet.set_magic();
        packet.set_version(VERSION);
        packet.set_kind(self.kind);
        packet.set_reserved(0);
        packet.set_sequence(self.sequence);
        packet.set_sent_ns(self.sent_ns);
        packet.padding_mut().fill(0);
        Ok(self.len)
    }
}

/// Turn a received request into its reply in place: the answer the echo side sends back to the
/// datagram's source. Only the kind byte changes, so sequence, timestamp and size return as they
/// came. Anything that is not a valid request (including a reply, so two echoes never bounce a
/// packet between them forever) is an error and must not be answered.
pub fn make_reply_in_place(datagram: &mut [u8]) -> Result<Repr, Error> {
    let repr = Repr::parse(&Packet::new_checked(&*datagram)?)?;
    if repr.kind != Kind::Request {
        return Err(Error::UnknownKind {
            found: Kind::Reply.to_byte(),
        });
    }
    Packet::new_unchecked(datagram).set_kind(Kind::Reply);
    Ok(Repr {
        kind: Kind::Reply,
        ..repr
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // A 32-byte request, sequence 0x0102030405060708, sent at 1 234 567 890 123 ns
    // (= 0x0000_011F_71FB_04CB), with 8 bytes of padding. Written out by hand from the layout.
    static REQUEST_BYTES: [u8; 32] = [
        b'S', b'P', b'F', b'P', // magic
        0x01, // version
        0x01, // kind: request
        0x00, 0x00, // reserved
        0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, // sequence
        0x00, 0x00, 0x01, 0x1f, 0x71, 0xfb, 0x04, 0xcb, // sent_ns
        0, 0, 0, 0, 0, 0, 0, 0, // padding
    ];

    fn request_repr() -> Repr {
        Repr {
            kind: Kind::Request,
            sequence: 0x0102_0304_0506_0708,
            sent_ns: 1_234_567_890_123,
            len: 32,
        }
    }

    #[test]
    fn parse_golden_request_reads_every_field() {
        let packet = Packet::new_checked(&REQUEST_BYTES[..]).unwrap();
        assert_eq!(packet.magic(), *b"SPFP");
        assert_eq!(packet.version(), 1);
        assert_eq!(packet.kind_byte(), 1);
        assert_eq!(packet.reserved(), 0);
        assert_eq!(packet.sequence(), 0x0102_0304_0506_0708);
        assert_eq!(packet.sent_ns(), 1_234_567_890_123);
        assert_eq!(packet.len(), 32);
        assert_eq!(Repr::parse(&packet).unwrap(), request_repr());
    }

    #[test]
    fn emit_into_poisoned_buffer_matches_golden_bytes() {
        let mut buf = [0xa5u8; 40];
        let n = request_repr().emit(&mut buf).unwrap();
        assert_eq!(n, 32);
        assert_eq!(&buf[..32], &REQUEST_BYTES[..]);
        // Bytes past the packet are not touched.
        assert!(buf[32..].iter().all(|&b| b == 0xa5));
    }

    #[test]
    fn reply_in_place_flips_only_the_kind_byte() {
        let mut buf = REQUEST_BYTES;
        let reply = make_reply_in_place(&mut buf).unwrap();
        assert_eq!(
            reply,
            Repr {
                kind: Kind::Reply,
                ..request_repr()
            }
        );
        let mut expected = REQUEST_BYTES;
        expected[5] = 0x02;
        assert_eq!(buf, expected);
        // A reply is never answered again.
        assert!(make_reply_in_place(&mut buf).is_err());
    }

    #[test]
    fn short_packet_is_truncated_not_a_panic() {
        for len in 0..HEADER_LEN {
            assert_eq!(
                Packet::new_checked(&REQUEST_BYTES[..len]).unwrap_err(),
                Error::Truncated { len }
            );
            let mut buf = REQUEST_BYTES;
            assert!(make_reply_in_place(&mut buf[..len]).is_err());
        }
    }

    #[test]
    fn foreign_bytes_are_rejected_by_field() {
        let mut bad = REQUEST_BYTES;
        bad[0] = b'X';
        let err = Repr::parse(&Packet::new_checked(&bad[..]).unwrap()).unwrap_err();
        assert!(matches!(err, Error::BadMagic { .. }));

        let mut bad = REQUEST_BYTES;
        bad[4] = 2;
        let err = Repr::parse(&Packet::new_checked(&bad[..]).unwrap()).unwrap_err();
        assert_eq!(err, Error::UnsupportedVersion { found: 2 });

        let mut bad = REQUEST_BYTES;
        bad[5] = 7;
        let err = Repr::parse(&Packet::new_checked(&bad[..]).unwrap()).unwrap_err();
        assert_eq!(err, Error::UnknownKind { found: 7 });
    }

    #[test]
    fn emit_refuses_bad_lengths_and_small_buffers() {
        let mut buf = [0u8; 64];
        let short = Repr {
            len: HEADER_LEN - 1,
            ..request_repr()
        };
        assert_eq!(
            short.emit(&mut buf),
            Err(Error::BadLength {
                len: HEADER_LEN - 1
            })
        );
        let big = Repr {
            len: 65,
            ..request_repr()
        };
        assert_eq!(
            big.emit(&mut buf),
            Err(Error::BufferTooSmall { have: 64, need: 65 })
        );
    }

    #[test]
    fn minimal_packet_round_trips() {
        let repr = Repr {
            kind: Kind::Reply,
            sequence: u64::MAX,
            sent_ns: 0,
            len: HEADER_LEN,
        };
        let mut buf = [0xffu8; HEADER_LEN];
        repr.emit(&mut buf).unwrap();
        assert_eq!(
            Repr::parse(&Packet::new_checked(&buf[..]).unwrap()),
            Ok(repr)
        );
    }
}
