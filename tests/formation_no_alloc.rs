//! The formation layer's per-period work never allocates: a counting global allocator watches
//! a simulated 10 s of the triangle's agent 2 — accepting its neighbours' messages (and
//! rejecting replays and forgeries), dropping a silent neighbour, the consensus reference speed,
//! the speed cap and the path hash.

use spfc_core::formation::{
    CapLimits, ConsensusSettings, NeighbourTable, SpeedCap, path_hash, reference_speed,
};
use spfc_core::path::{Path, Pose2};
use spfc_test_support::{Counting, count_on, counts};
use spfc_wire::Key;
use spfc_wire::message::{Repr, Status};

#[global_allocator]
static A: Counting = Counting::new();

/// Allocations this thread made while counting.
fn allocs() -> usize {
    counts().ours as usize
}

#[test]
fn consensus_period_does_not_allocate() {
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/triangle/formation.toml");
    let f = spfc_config::read_formation(&file).unwrap();
    let path = Path::from_pieces(Pose2::default(), &[(3.0, 0.0), (1.5, 1.0), (3.0, 0.0)]).unwrap();
    let hash = path_hash(&path);
    let mut table = NeighbourTable::new(&f, 2, hash).unwrap();
    let cap = SpeedCap::for_formation(&f, CapLimits::default());
    let settings = ConsensusSettings::new(&f, 0.002);
    let key = Key::new(&[5; 32]);
    let mut buf = [0u8; spfc_wire::message::LEN];

    count_on(true);
    let before = allocs();
    let mut sum = 0.0;
    for k in 0..100u64 {
        let now = k as f64 * 0.1;
        for id in [1u32, 3] {
            // Agent 3 is silent from 4 s to 6 s.
            if id == 3 && (40..60).contains(&k) {
                continue;
            }
            let m = Repr {
                agent: id,
                epoch: 1,
                sequence: k + 1,
                sent_ns: k * 100_000_000,
                path_hash: hash,
                s: 0.2 * now + if id == 1 { 0.6 } else { 0.0 },
                sdot: 0.2,
                ey: 0.0,
                status: Status::RUNNING,
            };
            m.emit(&mut buf, &key).unwrap();
            let back = Repr::parse_bytes(&buf, &key).unwrap();
            let unix = k * 100_000_000 + 2_000_000;
            table.accept(&back, now + 0.002, unix).unwrap();
            let _ = table.accept(&back, now + 0.002, unix); // replay
            if Repr::parse_bytes(&buf, &Key::new(&[6; 32])).is_err() {
                table.count_bad_mac();
            }
        }
        let live = table.update(now);
        let s = 0.2 * now;
        let r = reference_speed(&settings, -0.6, s, now, table.active());
        sum += r.sdot_ref.min(cap.cap(&path, -0.6, s)) + live.active as f64;
        sum += (path_hash(&path) & 1) as f64;
    }
    let after = allocs();
    count_on(false);
    let c = table.counters();
    assert_eq!(after - before, 0, "allocations in the consensus period");
    assert!(sum > 0.0);
    assert_eq!((c.accepted, c.replay, c.bad_mac), (180, 180, 180));
    assert_eq!((c.timeouts, c.rejoins), (1, 1));
}

#[test]
fn answering_a_clock_probe_does_not_allocate() {
    // What the consensus thread does with a clock probe: authenticate, stamp, re-seal in place.
    use spfc_wire::clock;
    let key = Key::new(&[5; 32]);
    let mut d = [0u8; clock::LEN];
    count_on(true);
    let before = allocs();
    let mut answered = 0;
    for k in 0..100u64 {
        clock::Repr::request(k, k * 1000)
            .emit(&mut d, &key)
            .unwrap();
        if clock::Repr::answer_in_place(&mut d, &key, 2, k * 1000 + 5, || k * 1000 + 6) {
            answered += 1;
        }
        // A forged one is refused, also without allocating.
        let _ = clock::Repr::answer_in_place(&mut d, &Key::new(&[6; 32]), 2, 0, || 0);
    }
    let after = allocs();
    count_on(false);
    assert_eq!(answered, 100);
    assert_eq!(after - before, 0, "allocated answering clock probes");
}
