//! The NatNet command channel: NAT_SERVERINFO, NAT_CONNECT / NAT_DISCOVERY, requests,
//! responses and echoes, each through its parser, whatever the message id says (the parsers
//! must refuse a wrong id themselves). A parsed value re-emits to bytes that parse back to the
//! same value; echoes re-emit to the very same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_hal::natnet::command::{self, EchoResponse, Response};
use spfc_hal::natnet::sender::{ConnectRepr, ServerInfoRepr};
use spfc_hal::natnet::{MessageId, Packet};

fuzz_target!(|data: &[u8]| {
    let Ok(packet) = Packet::new_checked(data) else {
        return;
    };
    let declared = &data[..4 + packet.payload_len()];
    let mut buf = vec![0u8; 70_000];

    if let Ok(info) = ServerInfoRepr::parse(packet) {
        let _ = info.sender.natnet();
        let n = info.emit(&mut buf).expect("server info re-emits");
        let again = ServerInfoRepr::parse(Packet::new_checked(&buf[..n]).unwrap());
        assert_eq!(again, Ok(info), "server info round-trips");
    }
    if let Ok(c) = ConnectRepr::parse(packet) {
        let id = packet.message();
        let n = c.emit(id, &mut buf).expect("connect re-emits");
        let again = ConnectRepr::parse(Packet::new_checked(&buf[..n]).unwrap())
            .expect("re-emitted connect parses");
        assert_eq!(again, c, "connect round-trips");
    }
    if let Ok(text) = command::parse_request(packet) {
        assert!(!text.contains(&0));
    }
    if let Ok(r) = Response::parse(packet) {
        let _ = (r.as_f32(), r.as_i32());
        let n = r.emit(&mut buf).expect("response re-emits");
        let again = Response::parse(Packet::new_checked(&buf[..n]).unwrap());
        // A 3-byte text comes back as a 4-byte payload, which the protocol reads as a value.
        if !matches!(r, Response::Text(t) if t.len() == 3) {
            assert_eq!(again, Ok(r), "response round-trips");
        }
    }
    if let Ok(stamp) = command::parse_echo_request(packet) {
        let n = command::emit_echo_request(stamp, &mut buf).unwrap();
        assert_eq!(&buf[..n], declared, "echo request round-trips");
    }
    if let Ok(e) = EchoResponse::parse(packet) {
        let n = e.emit(&mut buf).unwrap();
        assert_eq!(&buf[..n], declared, "echo response round-trips");
    }
    let _ = u16::from(MessageId::from(u16::from(packet.message())));
});
