//! Frames decoded per second for a 12-body NatNet 4.1 frame (goal ≥ 1 M/s on one core, i.e.
//! < 1 µs of the 8.3 ms frame period). Run with `cargo bench -p spfc-hal --bench natnet_frame`.
//!
//! Two frames: the emulator's (12 rigid bodies, other sections empty) and a lab-like one that
//! also carries 13 marker sets (12 × 4 markers + "all") and 48 labeled markers, which a 4.1
//! decoder skips by their byte counts. Each iteration does what the client does per datagram:
//! header check, full frame validation, find the configured body, map it to the floor frame.
//! Figures: per-frame time over 400 batches of 5 000 decodes — median and p99 — and frames/s.
//! The last line repeats the lab frame with the second parse the client made per datagram
//! in earlier versions, for the before/after figure in one run.

use spfc_hal::natnet::frame::{FrameRepr, HiResStamps};
use spfc_hal::natnet::{Frame, Packet, RigidBody, UpAxis, Version};
use std::hint::black_box;
use std::time::Instant;

fn bodies() -> Vec<RigidBody> {
    (0..12)
        .map(|i| RigidBody {
            id: i + 1,
            position: [0.3 * i as f32, 0.08, -0.2 * i as f32],
            orientation: [0.0, (0.1 * i as f32).sin(), 0.0, (0.1 * i as f32).cos()],
            mean_error: 0.0004,
            params: Some(1),
        })
        .collect()
}

fn emulator_frame() -> Vec<u8> {
    let b = bodies();
    let mut buf = vec![0u8; 4096];
    let n = FrameRepr {
        frame_number: 123_456,
        rigid_bodies: &b,
        software_latency: 0.0,
        timecode: 0,
        timecode_subframe: 0,
        timestamp: 1028.8,
        stamps: HiResStamps {
            camera_mid_exposure: 1,
            camera_data_received: 2,
            transmit: 3,
        },
        precision_timestamp: Some((1028, 0x8000_0000)),
        params: 0,
    }
    .emit(Version::V4_1, &mut buf)
    .unwrap();
    buf.truncate(n);
    buf
}

/// A 4.1 frame with marker sets and labeled markers, laid out per PacketClient.cpp 4.1.
fn lab_frame() -> Vec<u8> {
    let mut p: Vec<u8> = Vec::new();
    let i32s = |p: &mut Vec<u8>, v: i32| p.extend(v.to_le_bytes());
    let f32s = |p: &mut Vec<u8>, v: f32| p.extend(v.to_le_bytes());
    i32s(&mut p, 123_456);
    // Marker sets with a byte count.
    let mut ms = Vec::new();
    for set in 0..13 {
        let (name, n): (String, i32) = if set < 12 {
            (format!("create{}", set + 1), 4)
        } else {
            ("all".to_string(), 48)
        };
        ms.extend(name.as_bytes());
        ms.push(0);
        ms.extend(n.to_le_bytes());
        for k in 0..n * 3 {
            ms.extend((k as f32 * 0.01).to_le_bytes());
        }
    }
    i32s(&mut p, 13);
    i32s(&mut p, ms.len() as i32);
    p.extend(ms);
    i32s(&mut p, 0); // legacy markers
    i32s(&mut p, 0);
    i32s(&mut p, 12);
    i32s(&mut p, 12 * 38);
    for b in bodies() {
        i32s(&mut p, b.id);
        for c in b.position.iter().chain(&b.orientation) {
            f32s(&mut p, *c);
        }
        f32s(&mut p, b.mean_error);
        p.extend(1i16.to_le_bytes());
    }
    for _ in 0..2 {
        i32s(&mut p, 0); // skeletons, assets
        i32s(&mut p, 0);
    }
    i32s(&mut p, 48);
    i32s(&mut p, 48 * 26);
    for m in 0..48 {
        i32s(&mut p, ((m / 4 + 1) << 16) | (m % 4 + 1));
        for c in [0.1f32, 0.2, 0.3, 0.014] {
            f32s(&mut p, c);
        }
        p.extend(10i16.to_le_bytes());
        f32s(&mut p, 0.0002);
    }
    for _ in 0..2 {
        i32s(&mut p, 0); // force plates, devices
        i32s(&mut p, 0);
    }
    p.extend([0u8; 8]); // timecode, subframe
    p.extend(1028.8f64.to_le_bytes());
    for t in [1u64, 2, 3] {
        p.extend(t.to_le_bytes());
    }
    p.extend([0u8; 8]); // precision timestamp
    p.extend(0i16.to_le_bytes());
    i32s(&mut p, 0); // end-of-data tag
    let mut d = vec![7, 0];
    d.extend((p.len() as u16).to_le_bytes());
    d.extend(p);
    d
}

fn decode(datagram: &[u8], body: i32) -> f64 {
    let p = Packet::new_checked(datagram).expect("valid");
    let f = Frame::parse(p, Version::V4_1).expect("valid");
    let b = f.rigid_body(body).expect("present");
    let pose = UpAxis::Y.to_floor(b.position.map(f64::from), b.orientation.map(f64::from));
    pose.x + pose.y + pose.theta
}

/// What the client did per accepted datagram in earlier versions: one parse to classify it (its
/// frame number), then a second to hand the frame out.
fn decode_twice(datagram: &[u8], body: i32) -> f64 {
    let p = Packet::new_checked(datagram).expect("valid");
    let number = Frame::parse(p, Version::V4_1)
        .expect("valid")
        .frame_number();
    decode(datagram, body) + f64::from(number)
}

fn bench(name: &str, datagram: &[u8]) {
    bench_with(name, datagram, decode);
}

fn bench_with(name: &str, datagram: &[u8], decode: fn(&[u8], i32) -> f64) {
    const BATCH: usize = 5_000;
    const BATCHES: usize = 400;
    for _ in 0..BATCH * 20 {
        black_box(decode(black_box(datagram), black_box(7)));
    }
    let mut ns: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..BATCH {
                black_box(decode(black_box(datagram), black_box(7)));
            }
            t.elapsed().as_nanos() as f64 / BATCH as f64
        })
        .collect();
    ns.sort_by(f64::total_cmp);
    let median = ns[BATCHES / 2];
    let p99 = ns[BATCHES * 99 / 100];
    println!(
        "{name:<44} {:>5} B  median {median:7.1} ns/frame ({:5.2} M frames/s)  p99 {p99:7.1} ns ({:5.2} M/s)",
        datagram.len(),
        1e3 / median,
        1e3 / p99
    );
}

fn main() {
    println!("natnet_frame: NatNet 4.1, 12 rigid bodies, decode + find body 7 + floor pose");
    bench("emulator frame (bodies only)", &emulator_frame());
    bench("lab frame (+13 marker sets, 48 labeled)", &lab_frame());
    // The same lab frame, parsed twice per datagram as the client once did.
    bench_with(
        "lab frame, parsed twice (client before)",
        &lab_frame(),
        decode_twice,
    );
}
