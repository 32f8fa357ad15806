//! The planner's path message: the path every agent of a formation drives, its hash, and the
//! common start instant.
//!
//! Layout (little-endian; header and tag as in [`super`]):
//!
//! ```text
//!  0      4   5   6      8          16          24             32   40   48   56
//! +------+---+---+------+----------+-----------+--------------+----+----+----+---- - - ----+-----+
//! |"SPFC"| 1 | 2 |count | sequence | path hash | start (UNIX  | x  | y  | θ  | count ×      | tag |
//! |      |   |   | u16  |   u64    |    u64    |  time, ns)   |f64 |f64 |f64 | (length, κ)  | 32  |
//! +------+---+---+------+----------+-----------+--------------+----+----+----+---- - - ----+-----+
//! ```
//!
//! - `count` segments of 16 bytes each (length in m ≥ 0, signed curvature κ in 1/m, as
//!   `spfc::path::Path::from_pieces` takes them), at most [`MAX_SEGMENTS`], so the largest
//!   datagram (1 112 bytes) fits one unfragmented UDP datagram on a 1 500-byte MTU.
//! - `start` is the common start instant in nanoseconds of **UNIX time** (CLOCK_REALTIME since
//!   1970-01-01 UTC). The agents are different machines whose monotonic clocks share no epoch,
//!   so only the wall clock (kept in step by NTP/chrony) gives them a common instant; each agent
//!   converts it to its own monotonic clock once, on receipt.
//! - `sequence` is the planner's counter; sending UNIX ns at send time makes it increase across
//!   planner restarts, so receivers can refuse a replayed older path.
//! - `path hash` must equal [`super::path_hash`] of the start pose and segments; a mismatch is
//!   [`Error::HashMismatch`] (the planner and the agents disagree on the encoding).

use super::{
    Error, KIND_PATH, Key, TAG_LEN, check_frame, check_header, emit_header, le_f64, le_u64,
    path_hash, seal,
};

/// Most segments one path message carries.
pub const MAX_SEGMENTS: usize = 64;
/// Bytes before the first segment.
pub const HEADER_LEN: usize = field::SEGMENTS;
/// Bytes per segment.
pub const SEGMENT_LEN: usize = 16;
/// The smallest valid datagram (no segments).
pub const MIN_LEN: usize = HEADER_LEN + TAG_LEN;
/// The largest valid datagram.
pub const MAX_LEN: usize = len_for(MAX_SEGMENTS);
// It fits one unfragmented datagram on a 1 500-byte MTU (minus IPv4 and UDP headers).
const _: () = assert!(MAX_LEN <= 1500 - 20 - 8);

/// Total datagram length for `count` segments.
pub const fn len_for(count: usize) -> usize {
    HEADER_LEN + count * SEGMENT_LEN + TAG_LEN
}

mod field {
    use core::ops::Range;

    pub const COUNT: Range<usize> = 6..8;
    pub const SEQUENCE: Range<usize> = 8..16;
    pub const PATH_HASH: Range<usize> = 16..24;
    pub const START_NS: Range<usize> = 24..32;
    pub const X: Range<usize> = 32..40;
    pub const Y: Range<usize> = 40..48;
    pub const THETA: Range<usize> = 48..56;
    pub const SEGMENTS: usize = 56;
}

/// A zero-copy view over the bytes of one path message.
#[derive(Debug, Clone)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap bytes without checking them; accessors may panic. Use [`Packet::new_checked`].
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wrap bytes, checking once that the header fits, the segment count is within
    /// [`MAX_SEGMENTS`] and the length is exactly what the count says, so no accessor can
    /// panic afterwards.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, Error> {
        let len = buffer.as_ref().len();
        if len < MIN_LEN {
            return Err(Error::BadLength {
                len,
                expected: MIN_LEN,
            });
        }
        let p = Packet { buffer };
        let count = p.count();
        if count > MAX_SEGMENTS {
            return Err(Error::TooManySegments {
                count,
                max: MAX_SEGMENTS,
            });
        }
        if len != len_for(count) {
            return Err(Error::BadLength {
                len,
                expected: len_for(count),
            });
        }
        Ok(p)
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    pub fn count(&self) -> usize {
        let c = &self.b()[field::COUNT];
        u16::from_le_bytes([c[0], c[1]]) as usize
    }

    pub fn sequence(&self) -> u64 {
        le_u64(&self.b()[field::SEQUENCE])
    }

    pub fn path_hash(&self) -> u64 {
        le_u64(&self.b()[field::PATH_HASH])
    }

    pub fn start_unix_ns(&self) -> u64 {
        le_u64(&self.b()[field::START_NS])
    }

    /// Start pose [x m, y m, θ rad].
    pub fn start(&self) -> [f64; 3] {
        [
            le_f64(&self.b()[field::X]),
            le_f64(&self.b()[field::Y]),
            le_f64(&self.b()[field::THETA]),
        ]
    }

    /// Segment `i` as (length m, κ 1/m); `None` past the count.
    pub fn segment(&self, i: usize) -> Option<(f64, f64)> {
        if i >= self.count() {
            return None;
        }
        let at = field::SEGMENTS + i * SEGMENT_LEN;
        Some((
            le_f64(&self.b()[at..at + 8]),
            le_f64(&self.b()[at + 8..at + 16]),
        ))
    }

    pub fn len(&self) -> usize {
        self.b().len()
    }

    /// Always false for a checked packet; here for clippy's sake.
    pub fn is_empty(&self) -> bool {
        self.b().is_empty()
    }
}

/// The meaning of one path message. Fixed size (about 1 KiB), so parsing never allocates.
#[derive(Debug, Clone)]
pub struct Repr {
    /// The planner's message counter.
    pub sequence: u64,
    /// Common start instant, nanoseconds of UNIX time.
    pub start_unix_ns: u64,
    /// Start pose [x m, y m, θ rad].
    pub start: [f64; 3],
    pieces: [(f64, f64); MAX_SEGMENTS],
    count: usize,
}

impl PartialEq for Repr {
    fn eq(&self, o: &Repr) -> bool {
        self.sequence == o.sequence
            && self.start_unix_ns == o.start_unix_ns
            && self.start == o.start
            && self.pieces() == o.pieces()
    }
}

impl Repr {
    /// A path message from its parts; refuses more than [`MAX_SEGMENTS`] segments and
    /// non-finite or negative values, exactly as [`Repr::parse`] would.
    pub fn new(
        sequence: u64,
        start_unix_ns: u64,
        start: [f64; 3],
        segments: &[(f64, f64)],
    ) -> Result<Repr, Error> {
        if segments.len() > MAX_SEGMENTS {
            return Err(Error::TooManySegments {
                count: segments.len(),
                max: MAX_SEGMENTS,
            });
        }
        let mut pieces = [(0.0, 0.0); MAX_SEGMENTS];
        pieces[..segments.len()].copy_from_slice(segments);
        let r = Repr {
            sequence,
            start_unix_ns,
            start,
            pieces,
            count: segments.len(),
        };
        r.check_values()?;
        Ok(r)
    }

    /// The segments as (length m, κ 1/m).
    pub fn pieces(&self) -> &[(f64, f64)] {
        &self.pieces[..self.count]
    }

    /// [`path_hash`] of this path.
    pub fn hash(&self) -> u64 {
        path_hash(self.start, self.pieces().iter().copied())
    }

    /// Datagram length of this message.
    pub fn len(&self) -> usize {
        len_for(self.count)
    }

    /// Never true for a valid message (the header is never empty); here for clippy's sake.
    pub fn is_empty(&self) -> bool {
        false
    }

    fn check_values(&self) -> Result<(), Error> {
        for (what, v) in [
            ("start x", self.start[0]),
            ("start y", self.start[1]),
            ("start heading", self.start[2]),
        ] {
            if !v.is_finite() {
                return Err(Error::NonFinite { what });
            }
        }
        for (index, &(length, kappa)) in self.pieces().iter().enumerate() {
            if !(length.is_finite() && length >= 0.0) {
                return Err(Error::BadSegmentLength { index, length });
            }
            if !kappa.is_finite() {
                return Err(Error::BadSegmentCurvature { index });
            }
        }
        Ok(())
    }

    /// Authenticate a checked view with `key` and extract its meaning, checking every value
    /// and the hash. Never panics, never allocates.
    pub fn parse<T: AsRef<[u8]>>(p: &Packet<T>, key: &Key) -> Result<Repr, Error> {
        check_frame(p.b(), KIND_PATH, len_for(p.count()), key)?;
        let mut pieces = [(0.0, 0.0); MAX_SEGMENTS];
        let count = p.count();
        for (i, piece) in pieces.iter_mut().enumerate().take(count) {
            // In range: new_checked tied the length to the count.
            *piece = p.segment(i).unwrap_or((f64::NAN, f64::NAN));
        }
        let r = Repr {
            sequence: p.sequence(),
            start_unix_ns: p.start_unix_ns(),
            start: p.start(),
            pieces,
            count,
        };
        r.check_values()?;
        let computed = r.hash();
        if computed != p.path_hash() {
            return Err(Error::HashMismatch {
                claimed: p.path_hash(),
                computed,
            });
        }
        Ok(r)
    }

    /// Parse a received datagram in one call: framing checks, then [`Repr::parse`].
    pub fn parse_bytes(bytes: &[u8], key: &Key) -> Result<Repr, Error> {
        // Refuse a foreign datagram by its header before complaining about its length.
        if bytes.len() >= 6 {
            check_header(bytes, KIND_PATH)?;
        }
        Repr::parse(&Packet::new_checked(bytes)?, key)
    }

    /// Write the message, hash and tag included, into the first [`Repr::len`] bytes of `buf`
    /// and return that length. Bytes after it are not touched.
    pub fn emit(&self, buf: &mut [u8], key: &Key) -> Result<usize, Error> {
        let len = self.len();
        if buf.len() < len {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: len,
            });
        }
        let b = &mut buf[..len];
        emit_header(b, KIND_PATH);
        b[field::COUNT].copy_from_slice(&(self.count as u16).to_le_bytes());
        b[field::SEQUENCE].copy_from_slice(&self.sequence.to_le_bytes());
        b[field::PATH_HASH].copy_from_slice(&self.hash().to_le_bytes());
        b[field::START_NS].copy_from_slice(&self.start_unix_ns.to_le_bytes());
        b[field::X].copy_from_slice(&self.start[0].to_le_bytes());
        b[field::Y].copy_from_slice(&self.start[1].to_le_bytes());
        b[field::THETA].copy_from_slice(&self.start[2].to_le_bytes());
        for (i, &(length, kappa)) in self.pieces().iter().enumerate() {
            let at = field::SEGMENTS + i * SEGMENT_LEN;
            b[at..at + 8].copy_from_slice(&length.to_le_bytes());
            b[at + 8..at + 16].copy_from_slice(&kappa.to_le_bytes());
        }
        seal(b, len, key);
        Ok(len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peer::tests::GOLDEN_HASH;
    use proptest::prelude::*;

    fn golden_key() -> Key {
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = i as u8;
        }
        Key::new(&k)
    }

    // Sequence 7, start at UNIX 1 700 000 000 s (1.7e18 ns = 0x1797_9cfe_362a_0000), start pose (0, 0, 0), segments (1 m, κ 0) and
    // (0.5 m, κ 2); the hash is peer::tests::GOLDEN_HASH.
    // Body by hand from the layout; the tag from Python:
    // `hmac.new(bytes(range(32)), body, hashlib.sha256).digest()`.
    static GOLDEN: [u8; len_for(2)] = [
        b'S', b'P', b'F', b'C', // magic
        0x01, // version
        0x02, // kind: path
        0x02, 0x00, // count 2
        0x07, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // sequence 7
        0x05, 0x15, 0x38, 0x9a, 0x2c, 0x1c, 0xf0, 0xbe, // path hash
        0x00, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // start: 1.7e18 ns UNIX time
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // x = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // y = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // θ = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f, // segment 0: length 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // segment 0: κ 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, // segment 1: length 0.5
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, // segment 1: κ 2
        0xaa, 0x1f, 0xf6, 0xe9, 0x04, 0x0a, 0x3f, 0x05, 0x9c, 0xd3, 0xe6, 0x9f, 0x72, 0xfc, 0xd1,
        0xdb, // tag
        0xc5, 0x6c, 0xfc, 0x3b, 0xdd, 0x49, 0xc2, 0x8d, 0x4c, 0xff, 0xbd, 0xd5, 0x54, 0x5f, 0x88,
        0x33, // tag (cont.)
    ];

    fn golden_repr() -> Repr {
        Repr::new(
            7,
            1_700_000_000_000_000_000,
            [0.0, 0.0, 0.0],
            &[(1.0, 0.0), (0.5, 2.0)],
        )
        .unwrap()
    }

    #[test]
    fn parse_golden_reads_every_field() {
        let p = Packet::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(p.count(), 2);
        assert_eq!(p.sequence(), 7);
        assert_eq!(p.path_hash(), GOLDEN_HASH);
        assert_eq!(p.start_unix_ns(), 1_700_000_000_000_000_000);
        assert_eq!(p.start(), [0.0, 0.0, 0.0]);
        assert_eq!(p.segment(0), Some((1.0, 0.0)));
        assert_eq!(p.segment(1), Some((0.5, 2.0)));
        assert_eq!(p.segment(2), None);
        let r = Repr::parse(&p, &golden_key()).unwrap();
        assert_eq!(r, golden_repr());
        assert_eq!(r.hash(), GOLDEN_HASH);
    }

    #[test]
    fn emit_into_poisoned_buffer_matches_golden_bytes() {
        let mut buf = [0xa5u8; len_for(2) + 5];
        assert_eq!(golden_repr().emit(&mut buf, &golden_key()), Ok(len_for(2)));
        assert_eq!(&buf[..len_for(2)], &GOLDEN[..]);
        assert!(buf[len_for(2)..].iter().all(|&b| b == 0xa5));
    }

    #[test]
    fn wrong_key_and_altered_bytes_are_bad_mac() {
        assert_eq!(
            Repr::parse_bytes(&GOLDEN, &Key::new(&[1; 32])),
            Err(Error::BadMac)
        );
        for i in 8..GOLDEN.len() {
            let mut b = GOLDEN;
            b[i] ^= 0x80;
            assert_eq!(
                Repr::parse_bytes(&b, &golden_key()),
                Err(Error::BadMac),
                "byte {i}"
            );
        }
    }

    #[test]
    fn authentic_but_inconsistent_messages_are_refused_by_name() {
        let k = golden_key();
        // A hash that does not match the segments, correctly sealed.
        let mut b = GOLDEN;
        b[16] ^= 1;
        let n = b.len();
        seal(&mut b, n, &k);
        assert!(matches!(
            Repr::parse_bytes(&b, &k),
            Err(Error::HashMismatch { .. })
        ));
        // A NaN curvature, correctly sealed.
        let mut b = GOLDEN;
        b[56 + 24..56 + 32].copy_from_slice(&f64::NAN.to_le_bytes());
        seal(&mut b, n, &k);
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::BadSegmentCurvature { index: 1 })
        );
        // A negative length, correctly sealed.
        let mut b = GOLDEN;
        b[56..64].copy_from_slice(&(-1.0f64).to_le_bytes());
        seal(&mut b, n, &k);
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::BadSegmentLength {
                index: 0,
                length: -1.0
            })
        );
    }

    #[test]
    fn counts_and_lengths_are_bounded() {
        let k = golden_key();
        let mut b = GOLDEN;
        b[6..8].copy_from_slice(&65u16.to_le_bytes());
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::TooManySegments { count: 65, max: 64 })
        );
        assert_eq!(
            Repr::parse_bytes(&GOLDEN[..GOLDEN.len() - 1], &k),
            Err(Error::BadLength {
                len: GOLDEN.len() - 1,
                expected: GOLDEN.len()
            })
        );
        assert!(matches!(
            Repr::parse_bytes(&GOLDEN[..10], &k),
            Err(Error::BadLength { .. })
        ));
        let state_kind = [b'S', b'P', b'F', b'C', 1, 1, 0, 0];
        assert_eq!(
            Repr::parse_bytes(&state_kind, &k),
            Err(Error::WrongKind {
                found: 1,
                expected: 2
            })
        );
        assert!(matches!(
            Repr::new(0, 0, [0.0; 3], &[(1.0, 0.0); 65]),
            Err(Error::TooManySegments { count: 65, .. })
        ));
        assert_eq!(
            Repr::new(0, 0, [0.0, f64::INFINITY, 0.0], &[]),
            Err(Error::NonFinite { what: "start y" })
        );
        let big = Repr::new(1, 2, [0.0; 3], &[(0.1, 0.5); MAX_SEGMENTS]).unwrap();
        let mut buf = [0u8; MAX_LEN];
        assert_eq!(big.emit(&mut buf, &k), Ok(MAX_LEN));
        assert_eq!(Repr::parse_bytes(&buf, &k), Ok(big));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1200)) {
            let _ = Repr::parse_bytes(&bytes, &golden_key());
        }

        #[test]
        fn arbitrary_count_behind_a_valid_header_never_panics(
            count in any::<u16>(), rest in proptest::collection::vec(any::<u8>(), 0..1200)
        ) {
            let mut b = vec![b'S', b'P', b'F', b'C', 1, 2];
            b.extend_from_slice(&count.to_le_bytes());
            b.extend_from_slice(&rest);
            prop_assert!(Repr::parse_bytes(&b, &golden_key()).is_err());
        }

        #[test]
        fn round_trip(seq in any::<u64>(), t in any::<u64>(),
                      x in -100.0..100.0f64, y in -100.0..100.0f64, th in -4.0..4.0f64,
                      segs in proptest::collection::vec((0.0..10.0f64, -5.0..5.0f64), 0..=MAX_SEGMENTS)) {
            let r = Repr::new(seq, t, [x, y, th], &segs).unwrap();
            let mut buf = [0u8; MAX_LEN];
            let n = r.emit(&mut buf, &golden_key()).unwrap();
            prop_assert_eq!(n, len_for(segs.len()));
            let p = Repr::parse_bytes(&buf[..n], &golden_key()).unwrap();
            prop_assert_eq!(p.hash(), r.hash());
            prop_assert_eq!(p, r);
        }
    }
}
