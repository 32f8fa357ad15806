//! Cost of authenticating formation datagrams: emit (encode + HMAC-SHA256 tag) and parse
//! (framing + tag verification + fields) of the 100-byte consensus state message, the same
//! message signed per agent with Ed25519 instead (the alternative, measured for comparison),
//! and the Ed25519-signed plan with 3 and with the maximum 64 segments. The control loop emits
//! one state message per period; the receive thread parses one per neighbour per period.
//! Run with `cargo bench -p spfc-hal --bench peer_message`.
//! Figures: per-message time over 200 batches of 2 000 — median and p99; the last lines give
//! the CPU share at 12 agents × 10 Hz, all-to-all (10 emits + 110 verifies per agent per
//! second) for each choice.

use spfc_hal::peer::message::{self, Status};
use spfc_hal::peer::{Key, StationKey, path_msg};
use std::hint::black_box;
use std::time::Instant;

/// Median ns per call.
fn bench(name: &str, bytes: usize, mut f: impl FnMut() -> usize) -> f64 {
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
    ns[BATCHES / 2]
}

fn main() {
    let key = Key::new(&[0x5a; 32]);
    let state = message::Repr {
        agent: 2,
        epoch: 9,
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
    let hmac_emit = bench("state emit (HMAC)", message::LEN, || {
        black_box(&state).emit(&mut sbuf, &key).unwrap()
    });
    let mut golden = [0u8; message::LEN];
    state.emit(&mut golden, &key).unwrap();
    let hmac_parse = bench("state parse + verify (HMAC)", message::LEN, || {
        message::Repr::parse_bytes(black_box(&golden), &key)
            .unwrap()
            .agent as usize
    });
    // The alternative: each agent signs its state with a key of its own. Same 68-byte body,
    // a 64-byte Ed25519 signature instead of the 32-byte tag (132 bytes).
    let agent_key = StationKey::from_seed(&[0x77; 32]);
    let agent_pub = agent_key.public();
    let body_len = message::LEN - spfc_hal::peer::TAG_LEN;
    let mut signed = [0u8; 132];
    signed[..body_len].copy_from_slice(&golden[..body_len]);
    let sig = agent_key.sign(&signed[..body_len]);
    signed[body_len..].copy_from_slice(&sig);
    let ed_emit = bench("state emit (Ed25519 per agent)", 132, || {
        let sig = agent_key.sign(black_box(&signed[..body_len]));
        signed[body_len..].copy_from_slice(&sig);
        signed.len()
    });
    let ed_parse = bench("state verify (Ed25519 per agent)", 132, || {
        usize::from(
            agent_pub
                .verify(black_box(&signed[..body_len]), &signed[body_len..])
                .is_ok(),
        )
    });
    let station = StationKey::from_seed(&[0x5b; 32]);
    let op = station.public();
    for n in [3, path_msg::MAX_SEGMENTS] {
        let segs: Vec<(f64, f64)> = (0..n).map(|i| (0.5 + i as f64, 0.0)).collect();
        let p = path_msg::Repr::new(1, 2, [0.0; 3], &segs).unwrap();
        let mut buf = [0u8; path_msg::MAX_LEN];
        let len = p.emit(&mut buf, &station).unwrap();
        let mut out = [0u8; path_msg::MAX_LEN];
        bench(&format!("plan emit + sign ({n} segments)"), len, || {
            black_box(&p).emit(&mut out, &station).unwrap()
        });
        bench(&format!("plan parse + verify ({n} segments)"), len, || {
            path_msg::Repr::parse_bytes(black_box(&buf[..len]), &op)
                .unwrap()
                .pieces()
                .len()
        });
    }
    // 12 agents at 10 Hz, each hearing all 11 others: per agent per second 10 emits and 110
    // verifies.
    let per_agent = |emit: f64, parse: f64| (10.0 * emit + 110.0 * parse) / 1e3;
    let (h, e) = (
        per_agent(hmac_emit, hmac_parse),
        per_agent(ed_emit, ed_parse),
    );
    println!(
        "12 agents x 10 Hz, all-to-all, per agent: HMAC {h:.1} µs/s ({:.4} % of a core), \
         Ed25519 {e:.1} µs/s ({:.3} % of a core), ratio {:.0}x; per message verify \
         {:.2} µs vs {:.2} µs",
        h / 1e4,
        e / 1e4,
        e / h,
        hmac_parse / 1e3,
        ed_parse / 1e3
    );
}
