//! Agent-to-agent and operator-to-agent datagrams of a formation.
//!
//! This is spfc's own format (no public protocol defines it). Five kinds share one header;
//! the trailer says who may have sent the datagram:
//!
//! - [`message`]: an agent's consensus state (progress s, ṡ, e_y, status), sent to every
//!   neighbour after each control step. Trailer: HMAC-SHA256 with the formation's **group
//!   key**, which every agent holds.
//! - [`path_msg`]: the operator's plan (start pose, segments, hash, common start instant).
//!   Trailer: Ed25519 signature with the **station key**, which only the operator's station
//!   holds; agents hold its public half ([`sign`]).
//! - [`command`]: the operator's stop-all and resume. Trailer: Ed25519 signature, as a plan.
//! - [`report`]: an agent's status for the lab station (battery, OI mode, step p99, neighbours
//!   heard, loss), sent to the station only. Trailer: HMAC-SHA256 with the group key.
//! - [`clock`]: a timestamped clock probe and its answer (NTP's t1, t2, t3), from `spfc
//!   doctor` to an agent or the station. Trailer: HMAC-SHA256 with the group key.
//!
//! ```text
//!  0        4    5    6 ...                                   len−32/64     len
//! +--------+----+----+------------ - - - ------------------+----------------+
//! | magic  |ver |kind| kind-specific body (little-endian)  | HMAC-SHA256 32 |
//! | "SPFC" | 2  |1..5|                                     | or Ed25519 64  |
//! +--------+----+----+------------ - - - ------------------+----------------+
//! ```
//!
//! Version 2 added the sender's boot epoch and wall-clock send time to the state
//! message, the plan number to the path message, the command kind, and the signatures;
//! version 1 datagrams are refused as [`Error::UnsupportedVersion`].
//!
//! All multi-byte fields are little-endian (every machine we run on is, so encoding is a copy).
//! The tag is HMAC-SHA256 (RFC 2104 over FIPS 180-4 SHA-256, computed by RustCrypto's `hmac`
//! and `sha2`) over every byte before it, header included, so the kind and version are
//! authenticated too. It is kept at its full 32 bytes: a consensus datagram is 100 bytes, far
//! below one Ethernet frame, so the 16 bytes a truncated tag would save buy nothing. The
//! signature is Ed25519 (RFC 8032, computed by `ed25519-dalek`, verified strictly) over every
//! byte before it, header included.
//!
//! Parsing checks length, magic, version and kind, then the tag or signature, and only then
//! looks at the body: an unauthenticated datagram is [`Error::BadMac`] or
//! [`Error::BadSignature`] whatever it claims to be. Nothing here panics on any input or
//! allocates.

pub mod clock;
pub mod command;
pub mod message;
pub mod path_msg;
pub mod report;
pub mod sign;

pub use sign::{OperatorKey, SIG_LEN, StationKey};

use hmac::{Hmac, KeyInit, Mac};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// The four bytes every formation datagram starts with.
pub const MAGIC: [u8; 4] = *b"SPFC";
/// The only format version this code speaks.
pub const VERSION: u8 = 2;
/// Length of the authentication tag at the end of every datagram.
pub const TAG_LEN: usize = 32;
/// Kind byte of a consensus state message.
pub const KIND_STATE: u8 = 1;
/// Kind byte of a path message.
pub const KIND_PATH: u8 = 2;
/// Kind byte of an operator command (stop-all, resume).
pub const KIND_COMMAND: u8 = 3;
/// Kind byte of an agent status report (for the lab station only).
pub const KIND_REPORT: u8 = 4;
/// Kind byte of a clock probe (request or answer).
pub const KIND_CLOCK: u8 = 5;
/// Length of a formation key in bytes.
pub const KEY_LEN: usize = 32;

mod field {
    use core::ops::Range;

    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: usize = 4;
    pub const KIND: usize = 5;
}

/// Why bytes are not a formation datagram this code can use.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum Error {
    #[error("formation datagram of {len} bytes, expected {expected}")]
    BadLength { len: usize, expected: usize },
    #[error("not a formation datagram: magic {found:02x?}, expected {MAGIC:02x?} (\"SPFC\")")]
    BadMagic { found: [u8; 4] },
    #[error("formation datagram version {found}, this build speaks version {VERSION}")]
    UnsupportedVersion { found: u8 },
    #[error("formation datagram kind {found}, expected {expected}")]
    WrongKind { found: u8, expected: u8 },
    #[error("authentication tag does not match (wrong formation key or altered datagram)")]
    BadMac,
    #[error("operator signature does not verify (not signed by this formation's station key)")]
    BadSignature,
    #[error("operator command {found} is not defined (1 stop-all, 2 resume)")]
    UnknownCommand { found: u8 },
    #[error("status flags {found:#04x} carry bits this version does not define")]
    UnknownFlags { found: u8 },
    #[error("OI mode code {found} is not defined (0 unknown, 1 off, 2 passive, 3 safe, 4 full)")]
    UnknownMode { found: u8 },
    #[error("reserved byte is {found:#04x}, this version requires 0")]
    Reserved { found: u8 },
    #[error("path message with {count} segments, at most {max} allowed")]
    TooManySegments { count: usize, max: usize },
    #[error("path message: {what} is not finite")]
    NonFinite { what: &'static str },
    #[error("path message segment {index}: length {length} is not a finite number ≥ 0")]
    BadSegmentLength { index: usize, length: f64 },
    #[error("path message segment {index}: curvature is not finite")]
    BadSegmentCurvature { index: usize },
    #[error("path message hash {claimed:#018x} does not match its segments ({computed:#018x})")]
    HashMismatch { claimed: u64, computed: u64 },
    #[error("buffer of {have} bytes cannot hold a {need}-byte datagram")]
    BufferTooSmall { have: usize, need: usize },
}

/// Why a formation key file's text is not a key.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    #[error("a key is {expected} hex digits (32 bytes), found {found}")]
    BadLength { found: usize, expected: usize },
    #[error("a key is hex digits only; found {found:?} at position {at}")]
    NotHex { found: char, at: usize },
}

/// A per-formation secret: 32 bytes, shared by the planner and every agent.
///
/// Holds the HMAC state already keyed, so each datagram costs only its own hashing. `Debug`
/// never shows the key.
#[derive(Clone)]
pub struct Key {
    mac: Hmac<Sha256>,
}

impl core::fmt::Debug for Key {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Key(<secret>)")
    }
}

impl Key {
    pub fn new(bytes: &[u8; KEY_LEN]) -> Key {
        Key {
            // HMAC accepts keys of any length; 32 bytes cannot fail.
            mac: Hmac::<Sha256>::new_from_slice(bytes).expect("HMAC takes any key length"),
        }
    }

    /// Parse the text of a key file: 64 hex digits, surrounding whitespace ignored.
    pub fn from_hex(text: &str) -> Result<Key, KeyError> {
        parse_hex32(text).map(|b| Key::new(&b))
    }

    /// HMAC-SHA256 of `data`.
    pub fn tag(&self, data: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = self.mac.clone();
        mac.update(data);
        mac.finalize().into_bytes().into()
    }

    /// Constant-time check that `tag` is the HMAC of `data`.
    pub fn verify(&self, data: &[u8], tag: &[u8]) -> Result<(), Error> {
        let mut mac = self.mac.clone();
        mac.update(data);
        mac.verify_slice(tag).map_err(|_| Error::BadMac)
    }
}

/// The 32 bytes written as 64 hex digits in a key file, surrounding whitespace ignored (group
/// keys, station keys and their public halves all use this form).
pub fn parse_hex32(text: &str) -> Result<[u8; KEY_LEN], KeyError> {
    let t = text.trim();
    let digits = t.chars().count();
    if digits != 2 * KEY_LEN {
        return Err(KeyError::BadLength {
            found: digits,
            expected: 2 * KEY_LEN,
        });
    }
    let mut bytes = [0u8; KEY_LEN];
    for (at, c) in t.chars().enumerate() {
        let nibble = c.to_digit(16).ok_or(KeyError::NotHex { found: c, at })? as u8;
        bytes[at / 2] |= if at % 2 == 0 { nibble << 4 } else { nibble };
    }
    Ok(bytes)
}

/// `bytes` as 64 lower-case hex digits, the form [`parse_hex32`] reads.
pub fn to_hex32(bytes: &[u8; KEY_LEN]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Check the framing of a datagram of `kind` that must be exactly `expected` bytes long, then
/// its tag. Returns nothing but errors; on `Ok` every body byte is authentic.
fn check_frame(bytes: &[u8], kind: u8, expected: usize, key: &Key) -> Result<(), Error> {
    if bytes.len() != expected {
        return Err(Error::BadLength {
            len: bytes.len(),
            expected,
        });
    }
    check_header(bytes, kind)?;
    let (body, tag) = bytes.split_at(expected - TAG_LEN);
    key.verify(body, tag)
}

/// Magic, version and kind of a buffer already known to hold at least the header.
pub(crate) fn check_header(bytes: &[u8], kind: u8) -> Result<(), Error> {
    let mut found = [0; 4];
    found.copy_from_slice(&bytes[field::MAGIC]);
    if found != MAGIC {
        return Err(Error::BadMagic { found });
    }
    if bytes[field::VERSION] != VERSION {
        return Err(Error::UnsupportedVersion {
            found: bytes[field::VERSION],
        });
    }
    if bytes[field::KIND] != kind {
        return Err(Error::WrongKind {
            found: bytes[field::KIND],
            expected: kind,
        });
    }
    Ok(())
}

/// Write the header of a datagram of `kind` into `buf` (at least 6 bytes).
fn emit_header(buf: &mut [u8], kind: u8) {
    buf[field::MAGIC].copy_from_slice(&MAGIC);
    buf[field::VERSION] = VERSION;
    buf[field::KIND] = kind;
}

/// Append the tag over `buf[..len - TAG_LEN]` into `buf[len - TAG_LEN..len]`.
fn seal(buf: &mut [u8], len: usize, key: &Key) {
    let (body, rest) = buf[..len].split_at_mut(len - TAG_LEN);
    rest.copy_from_slice(&key.tag(body));
}

pub(crate) fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(b);
    u64::from_le_bytes(a)
}

fn le_f64(b: &[u8]) -> f64 {
    f64::from_bits(le_u64(b))
}

/// The stable 64-bit identity of a path: the first 8 bytes (read little-endian) of SHA-256 over
/// its canonical encoding
///
/// ```text
/// "spfc-path-v1" | start x, y, θ (f64 LE) | count (u32 LE) | per segment: length, κ (f64 LE)
/// ```
///
/// A negative zero is encoded as +0, so `-0.0` and `0.0` name the same path. Any change to the
/// start pose or to a segment changes the hash; agents that disagree on it drive different
/// paths and ignore each other's consensus messages.
pub fn path_hash<I>(start: [f64; 3], segments: I) -> u64
where
    I: IntoIterator<Item = (f64, f64)>,
    I::IntoIter: Clone,
{
    fn canon(x: f64) -> [u8; 8] {
        // -0.0 + 0.0 = +0.0; every other value, NaN included, is unchanged.
        (x + 0.0).to_le_bytes()
    }
    let segments = segments.into_iter();
    // Counted in a first pass over a copy of the iterator, so nothing is collected.
    let count = segments.clone().count() as u32;
    let mut h = Sha256::new();
    h.update(b"spfc-path-v1");
    for x in start {
        h.update(canon(x));
    }
    h.update(count.to_le_bytes());
    for (length, kappa) in segments {
        h.update(canon(length));
        h.update(canon(kappa));
    }
    le_u64(&h.finalize()[..8])
}

#[cfg(test)]
mod tests {
    use super::*;

    // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?". Our keys are
    // always 32 bytes, so this goes through the HMAC directly to pin the primitive.
    #[test]
    fn hmac_sha256_matches_rfc4231_case_2() {
        let mut mac = Hmac::<Sha256>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        let want: [u8; 32] = [
            0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95,
            0x75, 0xc7, 0x5a, 0x00, 0x3f, 0x08, 0x9d, 0x27, 0x39, 0x83, 0x9d, 0xec, 0x58, 0xb9,
            0x64, 0xec, 0x38, 0x43,
        ];
        assert_eq!(<[u8; 32]>::from(mac.finalize().into_bytes()), want);
    }

    #[test]
    fn key_from_hex_reads_64_digits_and_refuses_anything_else() {
        let text = "000102030405060708090a0b0c0d0e0f101112131415161718191A1B1C1D1E1F\n";
        let k = Key::from_hex(text).unwrap();
        let mut bytes = [0u8; 32];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = i as u8;
        }
        assert_eq!(k.tag(b"x"), Key::new(&bytes).tag(b"x"));
        assert_eq!(
            Key::from_hex("abcd").unwrap_err(),
            KeyError::BadLength {
                found: 4,
                expected: 64
            }
        );
        let bad = text.trim().replacen('0', "g", 1);
        assert_eq!(
            Key::from_hex(&bad).unwrap_err(),
            KeyError::NotHex { found: 'g', at: 0 }
        );
        // A multi-byte character counts as one digit and is refused, not sliced.
        let uni = format!("é{}", &text.trim()[1..]);
        assert!(matches!(
            Key::from_hex(&uni),
            Err(KeyError::NotHex { found: 'é', .. })
        ));
        assert_eq!(format!("{k:?}"), "Key(<secret>)");
    }

    #[test]
    fn verify_refuses_any_flipped_bit() {
        let k = Key::new(&[7; 32]);
        let tag = k.tag(b"hello");
        assert_eq!(k.verify(b"hello", &tag), Ok(()));
        assert_eq!(k.verify(b"hellp", &tag), Err(Error::BadMac));
        let mut t2 = tag;
        t2[31] ^= 1;
        assert_eq!(k.verify(b"hello", &t2), Err(Error::BadMac));
        assert_eq!(
            Key::new(&[8; 32]).verify(b"hello", &tag),
            Err(Error::BadMac)
        );
    }

    #[test]
    fn path_hash_is_stable_and_sensitive() {
        let a = path_hash([0.0, 0.0, 0.0], [(1.0, 0.0), (0.5, 2.0)]);
        // Same segments, negative zeros: same path.
        assert_eq!(a, path_hash([-0.0, 0.0, -0.0], [(1.0, -0.0), (0.5, 2.0)]));
        assert_ne!(a, path_hash([0.0, 0.0, 0.0], [(1.0, 0.0), (0.5, -2.0)]));
        assert_ne!(a, path_hash([0.0, 0.0, 1e-12], [(1.0, 0.0), (0.5, 2.0)]));
        assert_ne!(a, path_hash([0.0, 0.0, 0.0], [(1.0, 0.0)]));
        // Pinned: computed independently with Python's hashlib, see path_msg's golden test.
        assert_eq!(a, GOLDEN_HASH);
    }

    /// path_hash([0,0,0], [(1,0),(0.5,2)]), from Python's hashlib:
    /// `sha256(b'spfc-path-v1' + pack('<dddI', 0, 0, 0, 2) + pack('<dddd', 1, 0, .5, 2))`,
    /// first 8 bytes of the digest read little-endian.
    pub(crate) const GOLDEN_HASH: u64 = 0xbef0_1c2c_9a38_1505;

    /// The group key of the golden datagrams: bytes 0x00, 0x01, …, 0x1f.
    pub(crate) fn golden_key() -> Key {
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = i as u8;
        }
        Key::new(&k)
    }
}
