//! Decoding untrusted NatNet bytes never allocates: a counting global allocator watches
//! `Packet::new_checked` + `Frame::parse` + iterating every section, and `ModelDef::parse` +
//! name look-ups, over the real captures and 20 000 deterministic mutations of them.

use spfc_hal::natnet::modeldef::ModelDef;
use spfc_hal::natnet::{Frame, Packet, Version};
use spfc_test_support::{Counting, count_on, counts};

#[global_allocator]
static A: Counting = Counting::new();

/// Allocations this thread made while counting.
fn allocs() -> usize {
    counts().ours as usize
}

fn capture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/data/natnet/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// Everything a consumer may do with a decoded frame or model definition; returns a checksum
/// so nothing is optimised away.
fn decode(bytes: &[u8], v: Version) -> usize {
    let Ok(p) = Packet::new_checked(bytes) else {
        return 0;
    };
    let mut sum = 0;
    if let Ok(f) = Frame::parse(p, v) {
        sum += f.rigid_bodies().map(|b| b.id as u8 as usize).sum::<usize>();
        sum += f.labeled_markers().count() + f.legacy_markers().count();
        for s in f.marker_sets() {
            sum += s.name.len() + s.markers.count();
        }
        for s in f.skeletons() {
            sum += s.bones.count();
        }
    }
    if let Ok(m) = ModelDef::parse(p, v) {
        sum += m.descriptions().count();
        sum += m.rigid_body_id("RaceQuad").unwrap_or(0) as u8 as usize;
    }
    sum
}

#[test]
fn decoding_never_allocates() {
    let files = [
        ("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin", Version::V3_0),
        (
            "natnet3.0_frameofdata_motive2.1_occluded.bin",
            Version::V3_0,
        ),
        (
            "natnet2.10_frameofdata_motive1.10_1rb_1skel.bin",
            Version::V2_10,
        ),
        ("natnet3.0_modeldef_motive2.1_racequad.bin", Version::V3_0),
        ("natnet3.0_modeldef_motive2.1.1_skeleton.bin", Version::V3_0),
        (
            "natnet2.10_modeldef_motive1.10_skeleton.bin",
            Version::V2_10,
        ),
    ];
    let inputs: Vec<(Vec<u8>, Version)> = files.iter().map(|(f, v)| (capture(f), *v)).collect();
    let mut work = vec![0u8; 4096];
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let versions = [
        Version::V2_5,
        Version::V2_10,
        Version::V3_0,
        Version::V4_0,
        Version::V4_1,
    ];
    // The counter works: one Vec is one allocation.
    count_on(true);
    let probe = allocs();
    std::hint::black_box(vec![1u8; 3]);
    assert_eq!(allocs() - probe, 1);
    let before = allocs();
    let mut checksum = 0usize;
    for (bytes, v) in &inputs {
        checksum = checksum.wrapping_add(decode(bytes, *v));
    }
    assert!(checksum > 0, "the real captures decode");
    for i in 0..20_000 {
        let (bytes, v) = &inputs[i % inputs.len()];
        let n = bytes.len();
        work[..n].copy_from_slice(bytes);
        for _ in 0..1 + next() % 4 {
            let at = (next() as usize) % n;
            work[at] = next() as u8;
        }
        let len = if next() % 4 == 0 {
            (next() as usize) % (n + 1)
        } else {
            n
        };
        let v = if next() % 3 == 0 {
            versions[(next() as usize) % versions.len()]
        } else {
            *v
        };
        checksum = checksum.wrapping_add(decode(&work[..len], v));
    }
    let after = allocs();
    count_on(false);
    assert_eq!(
        after - before,
        0,
        "allocations while decoding (checksum {checksum})"
    );
}
