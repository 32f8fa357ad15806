//! The operator's plan: the path every agent of a formation drives, its hash, and the common
//! start instant, signed with the station key.
//!
//! Layout (little-endian; header as in [`super`], trailer an Ed25519 signature):
//!
//! ```text
//!  0      4   5   6      8          16          24             32   40   48   56
//! +------+---+---+------+----------+-----------+--------------+----+----+----+---- - - ----+-------+
//! |"SPFC"| 2 | 2 |count | plan     | path hash | start (UNIX  | x  | y  | θ  | count ×      | sig   |
//! |      |   |   | u16  |   u64    |    u64    |  time, ns)   |f64 |f64 |f64 | (length, κ)  | 64    |
//! +------+---+---+------+----------+-----------+--------------+----+----+----+---- - - ----+-------+
//! ```
//!
//! - `count` segments of 16 bytes each (length in m ≥ 0, signed curvature κ in 1/m, as
//!   `spfc::path::Path::from_pieces` takes them), at most [`MAX_SEGMENTS`], so the largest
//!   datagram (1 144 bytes) fits one unfragmented UDP datagram on a 1 500-byte MTU.
//! - `start` is the common start instant in nanoseconds of **UNIX time** (CLOCK_REALTIME since
//!   1970-01-01 UTC). The agents are different machines whose monotonic clocks share no epoch,
//!   so only the wall clock (kept in step by NTP/chrony) gives them a common instant; each agent
//!   converts it to its own monotonic clock once, on receipt.
//! - `plan` is the operator's command number, shared with [`super::command`]: the station
//!   persists it and only ever increases it (max(last + 1, UNIX ns now)); an agent takes no
//!   number ≤ the last it took, across its own restarts too (`spfc::formation::operator`).
//! - `path hash` must equal [`super::path_hash`] of the start pose and segments; a mismatch is
//!   [`Error::HashMismatch`] (the planner and the agents disagree on the encoding).

use super::sign::{SIG_LEN, check_signed, seal_signed};
use super::{
    Error, KIND_PATH, OperatorKey, StationKey, check_header, emit_header, le_f64, le_u64, path_hash,
};

/// Most segments one path message carries.
pub const MAX_SEGMENTS: usize = 64;
/// Bytes before the first segment.
pub const HEADER_LEN: usize = field::SEGMENTS;
/// Bytes per segment.
pub const SEGMENT_LEN: usize = 16;
/// The smallest valid datagram (no segments).
pub const MIN_LEN: usize = HEADER_LEN + SIG_LEN;
/// The largest valid datagram.
pub const MAX_LEN: usize = len_for(MAX_SEGMENTS);
// It fits one unfragmented datagram on a 1 500-byte MTU (minus IPv4 and UDP headers).
const _: () = assert!(MAX_LEN <= 1500 - 20 - 8);

/// Total datagram length for `count` segments.
pub const fn len_for(count: usize) -> usize {
    HEADER_LEN + count * SEGMENT_LEN + SIG_LEN
}

mod field {
    use core::ops::Range;

    pub const COUNT: Range<usize> = 6..8;
    pub const PLAN: Range<usize> = 8..16;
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

    pub fn plan(&self) -> u64 {
        le_u64(&self.b()[field::PLAN])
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
    /// The operator's command number.
    pub plan: u64,
    /// Common start instant, nanoseconds of UNIX time.
    pub start_unix_ns: u64,
    /// Start pose [x m, y m, θ rad].
    pub start: [f64; 3],
    pieces: [(f64, f64); MAX_SEGMENTS],
    count: usize,
}

impl PartialEq for Repr {
    fn eq(&self, o: &Repr) -> bool {
        self.plan == o.plan
            && self.start_unix_ns == o.start_unix_ns
            && self.start == o.start
            && self.pieces() == o.pieces()
    }
}

impl Repr {
    /// A path message from its parts; refuses more than [`MAX_SEGMENTS`] segments and
    /// non-finite or negative values, exactly as [`Repr::parse`] would.
    pub fn new(
        plan: u64,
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
            plan,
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

    /// Verify a checked view's signature with the operator's public `key` and extract its
    /// meaning, checking every value and the hash. Never panics, never allocates.
    pub fn parse<T: AsRef<[u8]>>(p: &Packet<T>, key: &OperatorKey) -> Result<Repr, Error> {
        check_signed(p.b(), KIND_PATH, len_for(p.count()), key)?;
        let mut pieces = [(0.0, 0.0); MAX_SEGMENTS];
        let count = p.count();
        for (i, piece) in pieces.iter_mut().enumerate().take(count) {
            // In range: new_checked tied the length to the count.
            *piece = p.segment(i).unwrap_or((f64::NAN, f64::NAN));
        }
        let r = Repr {
            plan: p.plan(),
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
    pub fn parse_bytes(bytes: &[u8], key: &OperatorKey) -> Result<Repr, Error> {
        // Refuse a foreign datagram by its header before complaining about its length.
        if bytes.len() >= 6 {
            check_header(bytes, KIND_PATH)?;
        }
        Repr::parse(&Packet::new_checked(bytes)?, key)
    }

    /// Write the message, hash and signature included, into the first [`Repr::len`] bytes of
    /// `buf` and return that length. Bytes after it are not touched.
    pub fn emit(&self, buf: &mut [u8], key: &StationKey) -> Result<usize, Error> {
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
        b[field::PLAN].copy_from_slice(&self.plan.to_le_bytes());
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
        seal_signed(b, len, key);
        Ok(len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sign::SIG_LEN;
    use crate::tests::GOLDEN_HASH;
    use crate::{Key, TAG_LEN};
    use proptest::prelude::*;

    use crate::sign::golden_station as station;

    fn public() -> OperatorKey {
        station().public()
    }

    /// The public key of [`station`], from Python's `cryptography`:
    /// `Ed25519PrivateKey.from_private_bytes(bytes(range(32))).public_key()` (raw).
    const GOLDEN_PUBLIC: [u8; 32] = [
        0x03, 0xa1, 0x07, 0xbf, 0xf3, 0xce, 0x10, 0xbe, 0x1d, 0x70, 0xdd, 0x18, 0xe7, 0x4b, 0xc0,
        0x99, 0x67, 0xe4, 0xd6, 0x30, 0x9b, 0xa5, 0x0d, 0x5f, 0x1d, 0xdc, 0x86, 0x64, 0x12, 0x55,
        0x31, 0xb8,
    ];

    // Plan 7, start at UNIX 1 700 000 000 s (1.7e18 ns = 0x1797_9cfe_362a_0000), start pose
    // (0, 0, 0), segments (1 m, κ 0) and (0.5 m, κ 2); the hash is peer::tests::GOLDEN_HASH.
    // Body by hand from the layout; the signature from Python's `cryptography`:
    // `Ed25519PrivateKey.from_private_bytes(bytes(range(32))).sign(body)`.
    static GOLDEN: [u8; len_for(2)] = [
        b'S', b'P', b'F', b'C', // magic
        0x02, // version
        0x02, // kind: path
        0x02, 0x00, // count 2
        0x07, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // plan 7
        0x05, 0x15, 0x38, 0x9a, 0x2c, 0x1c, 0xf0, 0xbe, // path hash
        0x00, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // start: 1.7e18 ns UNIX time
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // x = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // y = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // θ = 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f, // segment 0: length 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // segment 0: κ 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, // segment 1: length 0.5
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, // segment 1: κ 2
        0xcf, 0xbe, 0x8b, 0x05, 0x8a, 0x84, 0xf2, 0xb2, 0xb6, 0xce, 0x13, 0x1c, 0x4d, 0x51, 0xff,
        0x23, // signature
        0xbc, 0x9d, 0x65, 0x2c, 0x2e, 0x84, 0xf5, 0x21, 0x00, 0x1c, 0x3b, 0x79, 0x60, 0x22, 0x5a,
        0x4a, // signature (cont.)
        0x27, 0x38, 0xd4, 0x18, 0xd8, 0xca, 0xb7, 0xe1, 0x2e, 0xeb, 0xc6, 0x4e, 0x7b, 0x46, 0xe5,
        0xc8, // signature (cont.)
        0x4c, 0xb8, 0x98, 0xea, 0x64, 0x6a, 0xe2, 0xd6, 0xe9, 0x5f, 0x33, 0xf4, 0x00, 0x68, 0x41,
        0x07, // signature (cont.)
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

    /// Re-sign an altered datagram with the golden station key.
    fn resign(b: &mut [u8]) {
        let n = b.len();
        seal_signed(b, n, &station());
    }

    #[test]
    fn parse_golden_reads_every_field() {
        assert_eq!(public().to_bytes(), GOLDEN_PUBLIC);
        let p = Packet::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(p.count(), 2);
        assert_eq!(p.plan(), 7);
        assert_eq!(p.path_hash(), GOLDEN_HASH);
        assert_eq!(p.start_unix_ns(), 1_700_000_000_000_000_000);
        assert_eq!(p.start(), [0.0, 0.0, 0.0]);
        assert_eq!(p.segment(0), Some((1.0, 0.0)));
        assert_eq!(p.segment(1), Some((0.5, 2.0)));
        assert_eq!(p.segment(2), None);
        let r = Repr::parse(&p, &public()).unwrap();
        assert_eq!(r, golden_repr());
        assert_eq!(r.hash(), GOLDEN_HASH);
    }

    #[test]
    fn emit_into_poisoned_buffer_matches_golden_bytes() {
        let mut buf = [0xa5u8; len_for(2) + 5];
        assert_eq!(golden_repr().emit(&mut buf, &station()), Ok(len_for(2)));
        assert_eq!(&buf[..len_for(2)], &GOLDEN[..]);
        assert!(buf[len_for(2)..].iter().all(|&b| b == 0xa5));
    }

    #[test]
    fn another_station_and_altered_bytes_are_bad_signature() {
        let other = StationKey::from_seed(&[1; 32]).public();
        assert_eq!(Repr::parse_bytes(&GOLDEN, &other), Err(Error::BadSignature));
        for i in 8..GOLDEN.len() {
            let mut b = GOLDEN;
            b[i] ^= 0x80;
            assert_eq!(
                Repr::parse_bytes(&b, &public()),
                Err(Error::BadSignature),
                "byte {i}"
            );
        }
    }

    /// What a netbook holding the group key can make: the same plan sealed with an HMAC of
    /// the group key where the signature goes, or signed with an Ed25519 key derived from the
    /// group key. Neither verifies.
    #[test]
    fn plans_forged_with_the_group_key_are_refused() {
        let group = [0u8; 32].map(|_| 0x42);
        let key = Key::new(&group);
        let mut b = GOLDEN;
        let n = b.len();
        let tag = key.tag(&b[..n - SIG_LEN]);
        b[n - SIG_LEN..n - SIG_LEN + TAG_LEN].copy_from_slice(&tag);
        b[n - SIG_LEN + TAG_LEN..].copy_from_slice(&tag);
        assert_eq!(Repr::parse_bytes(&b, &public()), Err(Error::BadSignature));
        let mut b = GOLDEN;
        seal_signed(&mut b, n, &StationKey::from_seed(&group));
        assert_eq!(Repr::parse_bytes(&b, &public()), Err(Error::BadSignature));
    }

    #[test]
    fn authentic_but_inconsistent_messages_are_refused_by_name() {
        let k = public();
        // A hash that does not match the segments, correctly signed.
        let mut b = GOLDEN;
        b[16] ^= 1;
        resign(&mut b);
        assert!(matches!(
            Repr::parse_bytes(&b, &k),
            Err(Error::HashMismatch { .. })
        ));
        // A NaN curvature, correctly signed.
        let mut b = GOLDEN;
        b[56 + 24..56 + 32].copy_from_slice(&f64::NAN.to_le_bytes());
        resign(&mut b);
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::BadSegmentCurvature { index: 1 })
        );
        // A negative length, correctly signed.
        let mut b = GOLDEN;
        b[56..64].copy_from_slice(&(-1.0f64).to_le_bytes());
        resign(&mut b);
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::BadSegmentLength {
                index: 0,
                length: -1.0
            })
        );
        // Version 1 (HMAC-sealed, unsigned) is refused by its version byte.
        let mut b = GOLDEN;
        b[4] = 1;
        assert_eq!(
            Repr::parse_bytes(&b, &k),
            Err(Error::UnsupportedVersion { found: 1 })
        );
    }

    #[test]
    fn counts_and_lengths_are_bounded() {
        let k = public();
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
        let state_kind = [b'S', b'P', b'F', b'C', 2, 1, 0, 0];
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
        assert_eq!(big.emit(&mut buf, &station()), Ok(MAX_LEN));
        assert_eq!(Repr::parse_bytes(&buf, &k), Ok(big));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1200)) {
            let _ = Repr::parse_bytes(&bytes, &public());
        }

        #[test]
        fn arbitrary_count_behind_a_valid_header_never_panics(
            count in any::<u16>(), rest in proptest::collection::vec(any::<u8>(), 0..1200)
        ) {
            let mut b = vec![b'S', b'P', b'F', b'C', 2, 2];
            b.extend_from_slice(&count.to_le_bytes());
            b.extend_from_slice(&rest);
            prop_assert!(Repr::parse_bytes(&b, &public()).is_err());
        }

        #[test]
        fn round_trip(plan in any::<u64>(), t in any::<u64>(),
                      x in -100.0..100.0f64, y in -100.0..100.0f64, th in -4.0..4.0f64,
                      segs in proptest::collection::vec((0.0..10.0f64, -5.0..5.0f64), 0..=MAX_SEGMENTS)) {
            let r = Repr::new(plan, t, [x, y, th], &segs).unwrap();
            let mut buf = [0u8; MAX_LEN];
            let n = r.emit(&mut buf, &station()).unwrap();
            prop_assert_eq!(n, len_for(segs.len()));
            let p = Repr::parse_bytes(&buf[..n], &public()).unwrap();
            prop_assert_eq!(p.hash(), r.hash());
            prop_assert_eq!(p, r);
        }
    }
}
