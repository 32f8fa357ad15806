//! Cost of authenticating formation datagrams: emit (encode + HMAC-SHA256 tag) and parse
//! (framing + tag verification + fields) of the 92-byte consensus state message and of a path
//! message with 3 and with the maximum 64 segments. The control loop emits one state message per
//! neighbour per period; the receive thread parses one per neighbour per period.
//! Run with `cargo bench -p spfc-hal --bench peer_message`.
//! Figures: per-message time over 200 batches of 2 000 — median and p99.

use spfc_hal::peer::message::{self, Status};
use spfc_hal::peer::{Key, path_msg};
use std::hint::black_box;
use std::time::Instant;

fn bench(name: &str, bytes: usize, mut f: impl FnMut() -> usize) {
    const BATCH: usize = 2_000;
    const BATCHES: usize = 200;
    for _ in 0..BATCH * 5 {
        black_box(f());
    }
    let mut ns: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..BATCH {
                black_box(f());
            }
            t.elapsed().as_nanos() as f64 / BATCH as f64
        })
        .collect();
    ns.sort_by(f64::total_cmp);
    println!(
        "{name:<34} {bytes:>5} B  median {:8.1} ns  p99 {:8.1} ns",
        ns[BATCHES / 2],
        ns[BATCHES * 99 / 100]
    );
}

fn main() {
    let key = Key::new(&[0x5a; 32]);
    let state = message::Repr {
        agent: 2,
        sequence: 1,
        sent_ns: 2,
        path_hash: 3,
        s: 1.0,
        sdot: 0.2,
        ey: 0.25,
        status: Status::RUNNING,
    };
    let mut sbuf = [0u8; message::LEN];
    println!("peer_message: HMAC-SHA256 (RustCrypto hmac 0.13 + sha2 0.11), release build");
    bench("state emit", message::LEN, || {
        black_box(&state).emit(&mut sbuf, &key).unwrap()
    });
    let mut golden = [0u8; message::LEN];
    state.emit(&mut golden, &key).unwrap();
    bench("state parse + verify", message::LEN, || {
        message::Repr::parse_bytes(black_box(&golden), &key)
            .unwrap()
            .agent as usize
    });
    for n in [3, path_msg::MAX_SEGMENTS] {
        let segs: Vec<(f64, f64)> = (0..n).map(|i| (0.5 + i as f64, 0.0)).collect();
        let p = path_msg::Repr::new(1, 2, [0.0; 3], &segs).unwrap();
        let mut buf = [0u8; path_msg::MAX_LEN];
        let len = p.emit(&mut buf, &key).unwrap();
        let mut out = [0u8; path_msg::MAX_LEN];
        bench(&format!("path emit ({n} segments)"), len, || {
            black_box(&p).emit(&mut out, &key).unwrap()
        });
        bench(&format!("path parse + verify ({n} segments)"), len, || {
            path_msg::Repr::parse_bytes(black_box(&buf[..len]), &key)
                .unwrap()
                .pieces()
                .len()
        });
    }
}
