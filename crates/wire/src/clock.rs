//! The clock probe: a timestamped request and its answer, as NTP's on-wire exchange (RFC 5905
//! §8: origin t1, receive t2, transmit t3, and the requester's own arrival time t4), so that
//! `spfc doctor` can measure each neighbour's and the station's wall-clock offset against the
//! formation's `clock_tolerance`. An agent's consensus thread and the station answer it on
//! the socket they already listen on.
//!
//! Layout (little-endian; header and tag as in [`crate`], HMAC-SHA256 with the group key, so
//! only a holder of the formation's key gets an answer and a forged answer is refused):
//!
//! ```text
//!  0      4   5   6     7      8         12        20        28        36        44    76
//! +------+---+---+-----+------+---------+---------+---------+---------+---------+-----+
//! |"SPFC"| 2 | 5 |flags| rsvd | answerer| nonce   | t1      | t2      | t3      | tag |
//! |      |   |   | u8  |  0   |   u32   |  u64    | UNIX ns | UNIX ns | UNIX ns | 32  |
//! +------+---+---+-----+------+---------+---------+---------+---------+---------+-----+
//! ```
//!
//! - `flags`: 0x01 = answer; 0 = request. Other bits are refused.
//! - `answerer`: the answering agent's id, 0 for the station (and in a request).
//! - `nonce`: chosen by the requester, copied into the answer (pairs them up).
//! - `t1`: the requester's wall clock when it sent the request (copied into the answer).
//! - `t2`, `t3`: the answerer's wall clock when the request arrived and when the answer left
//!   (0 in a request).
//!
//! The answer is as long as the request, so answering amplifies nothing.

use crate::{Error, KIND_CLOCK, Key, TAG_LEN, check_frame, emit_header, le_u64, seal};

/// Length of every clock probe datagram (request and answer).
pub const LEN: usize = field::TAG.end;

mod field {
    use core::ops::Range;

    pub const FLAGS: usize = 6;
    pub const RESERVED: usize = 7;
    pub const ANSWERER: Range<usize> = 8..12;
    pub const NONCE: Range<usize> = 12..20;
    pub const T1: Range<usize> = 20..28;
    pub const T2: Range<usize> = 28..36;
    pub const T3: Range<usize> = 36..44;
    pub const TAG: Range<usize> = 44..44 + super::TAG_LEN;
}

const ANSWER: u8 = 0x01;

/// The meaning of one clock probe datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Repr {
    /// An answer (else a request).
    pub answer: bool,
    /// The answering agent's id; 0 for the station, and in a request.
    pub answerer: u32,
    pub nonce: u64,
    /// Requester's send time (UNIX ns, its wall clock).
    pub t1: u64,
    /// Answerer's receive and send times (UNIX ns, its wall clock); 0 in a request.
    pub t2: u64,
    pub t3: u64,
}

impl Repr {
    /// A request sent at `t1`.
    pub fn request(nonce: u64, t1: u64) -> Repr {
        Repr {
            answer: false,
            answerer: 0,
            nonce,
            t1,
            t2: 0,
            t3: 0,
        }
    }

    /// Authenticate a received datagram with `key` and extract its meaning. Never panics,
    /// never allocates.
    pub fn parse_bytes(b: &[u8], key: &Key) -> Result<Repr, Error> {
        check_frame(b, KIND_CLOCK, LEN, key)?;
        let flags = b[field::FLAGS];
        if flags & !ANSWER != 0 {
            return Err(Error::UnknownFlags { found: flags });
        }
        if b[field::RESERVED] != 0 {
            return Err(Error::Reserved {
                found: b[field::RESERVED],
            });
        }
        let mut id = [0; 4];
        id.copy_from_slice(&b[field::ANSWERER]);
        Ok(Repr {
            answer: flags & ANSWER != 0,
            answerer: u32::from_le_bytes(id),
            nonce: le_u64(&b[field::NONCE]),
            t1: le_u64(&b[field::T1]),
            t2: le_u64(&b[field::T2]),
            t3: le_u64(&b[field::T3]),
        })
    }

    /// Write the datagram, tag included, into the first [`LEN`] bytes of `buf`; returns [`LEN`].
    pub fn emit(&self, buf: &mut [u8], key: &Key) -> Result<usize, Error> {
        if buf.len() < LEN {
            return Err(Error::BufferTooSmall {
                have: buf.len(),
                need: LEN,
            });
        }
        let b = &mut buf[..LEN];
        emit_header(b, KIND_CLOCK);
        b[field::FLAGS] = if self.answer { ANSWER } else { 0 };
        b[field::RESERVED] = 0;
        b[field::ANSWERER].copy_from_slice(&self.answerer.to_le_bytes());
        b[field::NONCE].copy_from_slice(&self.nonce.to_le_bytes());
        b[field::T1].copy_from_slice(&self.t1.to_le_bytes());
        b[field::T2].copy_from_slice(&self.t2.to_le_bytes());
        b[field::T3].copy_from_slice(&self.t3.to_le_bytes());
        seal(b, LEN, key);
        Ok(LEN)
    }

    /// The answer to this request from `answerer`, which received it at `t2` and sends the
    /// answer at `t3`.
    pub fn answered(&self, answerer: u32, t2: u64, t3: u64) -> Repr {
        Repr {
            answer: true,
            answerer,
            t2,
            t3,
            ..*self
        }
    }

    /// Answer a request in place: `d` holds a received datagram; if it is an authentic
    /// request, it is rewritten as the answer (same length) and `true` returned. `t3` is read
    /// just before sealing. Never allocates; anything else in `d` is left as it was.
    pub fn answer_in_place(
        d: &mut [u8],
        key: &Key,
        answerer: u32,
        t2: u64,
        t3: impl FnOnce() -> u64,
    ) -> bool {
        match Repr::parse_bytes(d, key) {
            Ok(r) if !r.answer => r.answered(answerer, t2, t3()).emit(d, key).is_ok(),
            _ => false,
        }
    }
}

/// Offset and round trip of one exchange (RFC 5905 §8): the answerer's clock minus ours,
/// `((t2 − t1) + (t3 − t4)) / 2`, and the time on the network, `(t4 − t1) − (t3 − t2)`;
/// seconds. `t4` is the requester's wall clock when the answer arrived.
pub fn offset_and_delay(r: &Repr, t4: u64) -> (f64, f64) {
    let d = |a: u64, b: u64| (a as i128 - b as i128) as f64 / 1e9;
    let offset = (d(r.t2, r.t1) + d(r.t3, t4)) / 2.0;
    let delay = d(t4, r.t1) - d(r.t3, r.t2);
    (offset, delay)
}

const _: () = assert!(LEN == 44 + TAG_LEN);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::golden_key as key;

    fn sample() -> Repr {
        Repr {
            answer: true,
            answerer: 2,
            nonce: 0x0102_0304_0506_0708,
            t1: 1_700_000_000_000_000_000,
            t2: 1_700_000_000_000_500_000,
            t3: 1_700_000_000_000_600_000,
        }
    }

    // The bytes of `sample()`, written by hand from the layout; the tag computed independently
    // with Python: `hmac.new(bytes(range(32)), body, hashlib.sha256).digest()`.
    static GOLDEN_BODY: [u8; 44] = [
        b'S', b'P', b'F', b'C', 0x02, 0x05, // header, kind 5
        0x01, 0x00, // flags: answer; reserved
        0x02, 0x00, 0x00, 0x00, // answerer 2
        0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // nonce
        0x00, 0x00, 0x2a, 0x36, 0xfe, 0x9c, 0x97, 0x17, // t1 = 1.7e18 ns
        0x20, 0xa1, 0x31, 0x36, 0xfe, 0x9c, 0x97, 0x17, // t2 = t1 + 500 µs
        0xc0, 0x27, 0x33, 0x36, 0xfe, 0x9c, 0x97, 0x17, // t3 = t1 + 600 µs
    ];
    static GOLDEN_TAG: [u8; 32] = [
        0xe9, 0xe0, 0x89, 0x1d, 0xd9, 0xc6, 0x41, 0x5a, 0xd5, 0x5f, 0xb9, 0x4e, 0xa6, 0xf7, 0xe4,
        0x73, 0x9a, 0xde, 0xd1, 0x27, 0x20, 0xc0, 0x82, 0xec, 0xe3, 0x06, 0x1e, 0x53, 0x73, 0x42,
        0xae, 0xea,
    ];

    #[test]
    fn golden_bytes_parse_and_emit() {
        let mut buf = [0xa5u8; LEN + 4];
        assert_eq!(sample().emit(&mut buf, &key()), Ok(LEN));
        assert_eq!(&buf[..44], &GOLDEN_BODY[..]);
        assert_eq!(
            &buf[44..LEN],
            &GOLDEN_TAG[..],
            "tag: {:02x?}",
            &buf[44..LEN]
        );
        assert_eq!(&buf[LEN..], &[0xa5; 4], "wrote past the datagram");
        assert_eq!(Repr::parse_bytes(&buf[..LEN], &key()), Ok(sample()));
    }

    #[test]
    fn a_request_is_answered_in_place_and_an_answer_or_forgery_is_not() {
        let mut d = [0u8; LEN];
        Repr::request(9, 100).emit(&mut d, &key()).unwrap();
        assert!(Repr::answer_in_place(&mut d, &key(), 3, 150, || 160));
        let a = Repr::parse_bytes(&d, &key()).unwrap();
        assert_eq!(
            a,
            Repr {
                answer: true,
                answerer: 3,
                nonce: 9,
                t1: 100,
                t2: 150,
                t3: 160
            }
        );
        // An answer is never answered again (no ping-pong between two answerers).
        let before = d;
        assert!(!Repr::answer_in_place(&mut d, &key(), 3, 1, || 2));
        assert_eq!(d, before);
        // A request under another key gets nothing.
        let mut f = [0u8; LEN];
        Repr::request(9, 100)
            .emit(&mut f, &Key::new(&[9; 32]))
            .unwrap();
        let before = f;
        assert!(!Repr::answer_in_place(&mut f, &key(), 3, 1, || 2));
        assert_eq!(f, before);
        // One flipped bit anywhere is refused.
        for i in 0..LEN {
            let mut g = before;
            g[i] ^= 0x10;
            assert!(
                Repr::parse_bytes(&g, &Key::new(&[9; 32])).is_err(),
                "byte {i}"
            );
        }
    }

    #[test]
    fn offset_and_delay_follow_rfc5905() {
        // The answerer's clock 2 ms ahead, 1 ms each way on the network, 0.1 ms to answer:
        // t1 = 0, t2 = 1 + 2 = 3 ms, t3 = 3.1 ms, t4 = 3.1 − 2 + 1 = 2.1 ms.
        let ms = 1_000_000u64;
        let base = 1_700_000_000 * 1_000_000_000u64;
        let r = Repr {
            answer: true,
            answerer: 1,
            nonce: 0,
            t1: base,
            t2: base + 3 * ms,
            t3: base + 31 * ms / 10,
        };
        let (offset, delay) = offset_and_delay(&r, base + 21 * ms / 10);
        assert!((offset - 0.002).abs() < 1e-9, "{offset}");
        assert!((delay - 0.002).abs() < 1e-9, "{delay}");
        // Behind, not ahead: the sign flips.
        let r = Repr {
            t2: base - ms,
            t3: base - ms + ms / 10,
            ..r
        };
        let (offset, _) = offset_and_delay(&r, base + 21 * ms / 10);
        assert!(offset < 0.0, "{offset}");
    }

    #[test]
    fn short_unknown_flags_and_reserved_bytes_are_refused() {
        let mut d = [0u8; LEN];
        sample().emit(&mut d, &key()).unwrap();
        assert!(matches!(
            Repr::parse_bytes(&d[..LEN - 1], &key()),
            Err(Error::BadLength { .. })
        ));
        let mut e = d;
        e[6] = 0x03;
        let (body, _) = e.split_at(LEN - TAG_LEN);
        let tag = key().tag(body);
        e[LEN - TAG_LEN..].copy_from_slice(&tag);
        assert_eq!(
            Repr::parse_bytes(&e, &key()),
            Err(Error::UnknownFlags { found: 0x03 })
        );
        let mut e = d;
        e[7] = 1;
        let (body, _) = e.split_at(LEN - TAG_LEN);
        let tag = key().tag(body);
        e[LEN - TAG_LEN..].copy_from_slice(&tag);
        assert_eq!(
            Repr::parse_bytes(&e, &key()),
            Err(Error::Reserved { found: 1 })
        );
    }
}
