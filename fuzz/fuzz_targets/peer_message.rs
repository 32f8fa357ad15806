//! The consensus state message (`peer::message::Repr::parse_bytes`) on raw datagrams with the
//! fixed key: almost everything is refused before or at the MAC check, which is the point
//! (no panic, no allocation, no accepted forgery). Anything accepted re-emits to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_fuzz::key;
use spfc_hal::peer::message::{LEN, Message, Repr};

fuzz_target!(|data: &[u8]| {
    let key = key();
    if let Ok(m) = Message::new_checked(data) {
        let _ = (
            m.flags(),
            m.agent(),
            m.sequence(),
            m.sent_ns(),
            m.path_hash(),
        );
        let _ = (m.s(), m.sdot(), m.ey(), m.tag().len());
    }
    if let Ok(r) = Repr::parse_bytes(data, &key) {
        let mut buf = [0u8; LEN];
        assert_eq!(r.emit(&mut buf, &key), Ok(LEN));
        assert_eq!(&buf[..], data, "accepted message re-emits to its bytes");
    }
});
