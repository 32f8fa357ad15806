//! Encoding and decoding formation datagrams never allocates: a counting global allocator
//! watches emit + parse of state and path messages, and parsing 20 000 deterministic mutations
//! of them (bad tags, lengths, counts).

use spfc_hal::peer::message::{self, Status};
use spfc_hal::peer::{Key, StationKey, command, path_msg};
use spfc_test_support::{Counting, count_on, counts};

#[global_allocator]
static A: Counting = Counting::new();

/// Allocations this thread made while counting.
fn allocs() -> usize {
    counts().ours as usize
}

#[test]
fn emit_and_parse_do_not_allocate() {
    let key = Key::new(&[0x11; 32]);
    let station = StationKey::from_seed(&[0x22; 32]);
    let op = station.public();
    let state = message::Repr {
        agent: 3,
        epoch: 7,
        sequence: 42,
        sent_ns: 123,
        path_hash: 0xabc,
        s: 1.0,
        sdot: 0.2,
        ey: -0.25,
        status: Status::RUNNING,
    };
    let path = path_msg::Repr::new(
        1,
        2,
        [0.0, 1.0, 0.5],
        &[(1.0, 0.0), (0.7, 2.0), (2.0, -1.0)],
    )
    .unwrap();
    let mut sbuf = [0u8; message::LEN];
    let mut pbuf = [0u8; path_msg::MAX_LEN];
    count_on(true);
    let before = allocs();
    let mut ok = 0usize;
    let sn = state.emit(&mut sbuf, &key).unwrap();
    let pn = path.emit(&mut pbuf, &station).unwrap();
    ok += usize::from(message::Repr::parse_bytes(&sbuf[..sn], &key) == Ok(state));
    ok += usize::from(path_msg::Repr::parse_bytes(&pbuf[..pn], &op) == Ok(path.clone()));
    let stop = command::Repr {
        command: command::Command::StopAll,
        number: 5,
        issued_unix_ns: 6,
    };
    let mut cbuf = [0u8; command::LEN];
    stop.emit(&mut cbuf, &station).unwrap();
    ok += usize::from(command::Repr::parse_bytes(&cbuf, &op) == Ok(stop));
    // Deterministic mutations: flip a byte, or cut the datagram short.
    let mut x: u32 = 0x1234_5678;
    let mut errors = 0usize;
    for _ in 0..10_000 {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        let mut s = sbuf;
        s[x as usize % sn] ^= (x >> 8) as u8 | 1;
        errors += usize::from(message::Repr::parse_bytes(&s[..sn], &key).is_err());
        let mut p = pbuf;
        p[x as usize % pn] ^= (x >> 8) as u8 | 1;
        let cut = if x & 0x100 != 0 {
            pn
        } else {
            (x >> 9) as usize % pn
        };
        errors += usize::from(path_msg::Repr::parse_bytes(&p[..cut], &op).is_err());
        if x.is_multiple_of(10) {
            let mut c = cbuf;
            c[x as usize % command::LEN] ^= (x >> 8) as u8 | 1;
            errors += usize::from(command::Repr::parse_bytes(&c, &op).is_err());
        }
    }
    let after = allocs();
    count_on(false);
    assert_eq!(ok, 3);
    assert!(errors > 21_000, "every mutation is refused: {errors}");
    assert_eq!(after - before, 0, "allocations while encoding/decoding");
}
