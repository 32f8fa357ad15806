//! Both formation datagrams with a *valid* MAC or signature over fuzzed contents, so the
//! parsers are exercised past the tag check (flags, floats, segment values, the path hash).
//!
//! Input: byte 0 bit 0 = kind (state / path); for a path, bit 1 = write the correct path hash
//! over the fuzzed start and segments (else the fuzzed hash stays); the rest is the datagram
//! body before the tag. The target puts magic, version and kind in place, fixes the path
//! length to its segment count, and appends HMAC-SHA256 with the fixed key (state) or the
//! Ed25519 signature with the fixed station key (path).
//! Invariants: an accepted datagram re-emits to the same bytes; a state message is refused only
//! for unknown flag bits or a non-zero reserved byte; a path is refused only for a non-finite value or a wrong hash.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_fuzz::{key, station};
use spfc_hal::peer::{
    self, Error, KIND_PATH, KIND_STATE, MAGIC, SIG_LEN, TAG_LEN, VERSION, message, path_msg,
};

fn header(buf: &mut [u8], kind: u8) {
    buf[..4].copy_from_slice(&MAGIC);
    buf[4] = VERSION;
    buf[5] = kind;
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, body)) = data.split_first() else {
        return;
    };
    let key = key();
    if sel & 1 == 0 {
        let mut buf = [0u8; message::LEN];
        let end = message::LEN - TAG_LEN;
        let n = body.len().min(end - 6);
        buf[6..6 + n].copy_from_slice(&body[..n]);
        header(&mut buf, KIND_STATE);
        let tag = key.tag(&buf[..end]);
        buf[end..].copy_from_slice(&tag);
        match message::Repr::parse_bytes(&buf, &key) {
            Ok(r) => {
                let mut out = [0u8; message::LEN];
                assert_eq!(r.emit(&mut out, &key), Ok(message::LEN));
                assert_eq!(out, buf, "sealed state re-emits to its bytes");
            }
            Err(Error::UnknownFlags { found }) => assert_eq!(found, buf[6]),
            Err(Error::Reserved { found }) => assert_eq!(found, buf[7]),
            Err(e) => panic!("sealed state refused: {e}"),
        }
    } else {
        let mut buf = [0u8; path_msg::MAX_LEN];
        let room = path_msg::MAX_LEN - SIG_LEN - 6;
        let n = body.len().min(room);
        buf[6..6 + n].copy_from_slice(&body[..n]);
        // A count the length can hold; bytes past the input stay zero.
        let count =
            usize::from(u16::from_le_bytes([buf[6], buf[7]])) % (path_msg::MAX_SEGMENTS + 1);
        buf[6..8].copy_from_slice(&(count as u16).to_le_bytes());
        let len = path_msg::len_for(count);
        header(&mut buf, KIND_PATH);
        if sel & 2 != 0 {
            let h = path_msg::HEADER_LEN;
            let start = [f64_at(&buf, 32), f64_at(&buf, 40), f64_at(&buf, 48)];
            let segs: Vec<(f64, f64)> = (0..count)
                .map(|i| (f64_at(&buf, h + 16 * i), f64_at(&buf, h + 16 * i + 8)))
                .collect();
            let hash = peer::path_hash(start, segs.iter().copied());
            buf[16..24].copy_from_slice(&hash.to_le_bytes());
        }
        let end = len - SIG_LEN;
        let st = station();
        let sig = st.sign(&buf[..end]);
        buf[end..len].copy_from_slice(&sig);
        let datagram = &buf[..len];
        let key = st.public();
        match path_msg::Repr::parse_bytes(datagram, &key) {
            Ok(r) => {
                assert_eq!((r.pieces().len(), r.len()), (count, len));
                let mut out = [0u8; path_msg::MAX_LEN];
                let m = r.emit(&mut out, &st).expect("accepted path re-emits");
                assert_eq!(&out[..m], datagram, "sealed path re-emits to its bytes");
                let again = path_msg::Repr::parse_bytes(&out[..m], &key).unwrap();
                assert_eq!(again.hash(), r.hash());
            }
            Err(Error::NonFinite { .. })
            | Err(Error::BadSegmentLength { .. })
            | Err(Error::BadSegmentCurvature { .. }) => {}
            Err(Error::HashMismatch { .. }) if sel & 2 == 0 => {}
            Err(e) => panic!("sealed path refused: {e}"),
        }
    }
});
