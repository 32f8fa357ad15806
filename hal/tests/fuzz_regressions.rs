//! Inputs the fuzz targets in `fuzz/` found, kept as ordinary tests (see `docs/fuzz.md`).
//! Each names the target and the crash file it came from.

use spfc_hal::peer::{self, KEY_LEN, Key, TAG_LEN, message};

/// The key the fuzz targets use (`spfc_fuzz::KEY_BYTES`).
const FUZZ_KEY: [u8; KEY_LEN] = *b"spfc-fuzz-formation-key-32-bytes";

/// `peer_sealed`, crash-32a8e39a0bda3439da85323f38869100bc7cd44f: byte 0 selects the state
/// message, the rest is the body after the 6-byte header. Flags 0, reserved byte **1**.
const RESERVED_ONE: [u8; 29] = [
    0x00, 0x00, 0x01, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
];

/// Build the datagram exactly as the target does: header, body (zero-padded), valid tag.
fn sealed_state(input: &[u8], key: &Key) -> [u8; message::LEN] {
    let mut buf = [0u8; message::LEN];
    let body = &input[1..];
    let end = message::LEN - TAG_LEN;
    buf[6..6 + body.len()].copy_from_slice(body);
    buf[..4].copy_from_slice(&peer::MAGIC);
    buf[4] = peer::VERSION;
    buf[5] = peer::KIND_STATE;
    let tag = key.tag(&buf[..end]);
    buf[end..].copy_from_slice(&tag);
    buf
}

#[test]
fn authentic_state_with_nonzero_reserved_byte_is_refused() {
    let key = Key::new(&FUZZ_KEY);
    let datagram = sealed_state(&RESERVED_ONE, &key);
    assert_eq!(datagram[7], 0x01, "the reserved byte of the crash input");
    // Before the fix this parsed, and re-emitting it gave a different datagram (reserved 0).
    assert_eq!(
        message::Repr::parse_bytes(&datagram, &key),
        Err(peer::Error::Reserved { found: 0x01 })
    );
    // The same datagram with the byte at 0 is accepted and round-trips byte for byte.
    let mut zero = RESERVED_ONE;
    zero[2] = 0;
    let datagram = sealed_state(&zero, &key);
    let repr = message::Repr::parse_bytes(&datagram, &key).expect("reserved 0 is valid");
    let mut out = [0u8; message::LEN];
    assert_eq!(repr.emit(&mut out, &key), Ok(message::LEN));
    assert_eq!(out, datagram);
}
