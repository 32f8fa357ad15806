//! The operator's plan (`peer::path_msg::Repr::parse_bytes`) on raw datagrams with the fixed
//! station key. Anything accepted re-emits to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_fuzz::{operator, station};
use spfc_hal::peer::path_msg::{MAX_LEN, Packet, Repr};

fuzz_target!(|data: &[u8]| {
    let key = operator();
    if let Ok(p) = Packet::new_checked(data) {
        let _ = (
            p.count(),
            p.plan(),
            p.path_hash(),
            p.start_unix_ns(),
            p.start(),
        );
        for i in 0..=p.count() {
            assert_eq!(p.segment(i).is_some(), i < p.count());
        }
        assert_eq!(p.len(), data.len());
    }
    if let Ok(r) = Repr::parse_bytes(data, &key) {
        let mut buf = [0u8; MAX_LEN];
        let n = r.emit(&mut buf, &station()).expect("accepted path re-emits");
        assert_eq!(&buf[..n], data, "accepted path re-emits to its bytes");
    }
});
