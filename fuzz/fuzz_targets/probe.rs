//! The latency probe (`spfc_hal::probe`): `Repr::parse` on any datagram and the echo side's
//! `make_reply_in_place`. Invariants: an accepted packet re-emits to the same header (the
//! reserved field is written as 0, padding as zeros); a reply differs from its request only in
//! the kind byte.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_hal::probe::{HEADER_LEN, Kind, Packet, Repr, make_reply_in_place};

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = Packet::new_checked(data) {
        let _ = (
            p.magic(),
            p.version(),
            p.kind_byte(),
            p.reserved(),
            p.sequence(),
            p.sent_ns(),
        );
        assert_eq!(p.len(), data.len());
        if let Ok(r) = Repr::parse(&p) {
            assert_eq!(r.len, data.len());
            let mut buf = vec![0u8; r.len];
            assert_eq!(r.emit(&mut buf), Ok(r.len));
            assert_eq!(&buf[..6], &data[..6], "magic, version, kind");
            assert_eq!(&buf[8..HEADER_LEN], &data[8..HEADER_LEN], "sequence, sent");
            assert!(buf[HEADER_LEN..].iter().all(|&b| b == 0));
        }
    }
    let mut copy = data.to_vec();
    match make_reply_in_place(&mut copy) {
        Ok(r) => {
            assert_eq!(r.kind, Kind::Reply);
            assert_eq!(copy.len(), data.len());
            let diff: Vec<usize> = (0..data.len()).filter(|&i| copy[i] != data[i]).collect();
            assert_eq!(diff, vec![5], "only the kind byte changes");
        }
        Err(_) => assert_eq!(copy, data, "a refused datagram is left alone"),
    }
});
