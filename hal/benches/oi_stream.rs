//! Stream decoder throughput: bytes per second decoded on one core, against the goal of
//! 100× the 115200-baud line rate (11 520 B/s → 1.152 MB/s). Prints median and p99 over
//! repeated runs of a fixed 4 MiB input. Run: `cargo bench -p spfc-hal --bench oi_stream`.

use spfc_hal::oi::driver::stream_ids;
use spfc_hal::oi::model::Model;
use spfc_hal::oi::packet;
use spfc_hal::oi::stream::{FrameWriter, StreamDecoder};
use std::hint::black_box;
use std::time::Instant;

/// The driver's Create 2 stream (47-byte frames) with 5 % of the bytes garbage in between,
/// plus an occasional corrupt frame, as a realistic worst case for resynchronisation.
fn input(len: usize) -> (Vec<u8>, u64) {
    let ids = stream_ids(Model::Create2);
    let mut out = Vec::with_capacity(len + 512);
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    let mut rnd = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut frames = 0;
    while out.len() < len {
        let mut buf = [0u8; 258];
        let mut w = FrameWriter::new(&mut buf).unwrap();
        for &i in ids {
            let n = packet::single_size(i, Model::Create2).unwrap();
            let d = rnd().to_be_bytes();
            w.push(i, &d[..n]).unwrap();
        }
        let n = w.finish();
        if rnd() % 100 == 0 {
            buf[10] ^= 0x40; // corrupt
        } else {
            frames += 1;
        }
        out.extend_from_slice(&buf[..n]);
        for _ in 0..(rnd() % 5) {
            out.push(rnd() as u8);
        }
    }
    (out, frames)
}

fn main() {
    let (data, frames) = input(4 << 20);
    for expecting in [true, false] {
        run(&data, frames, expecting);
    }
}

fn run(data: &[u8], frames: u64, expecting: bool) {
    let chunk = 64; // a typical serial read size
    let runs = 30;
    let mut rates = Vec::with_capacity(runs);
    let mut good = 0;
    for _ in 0..runs {
        let mut d = if expecting {
            StreamDecoder::expecting(Model::Create2, stream_ids(Model::Create2)).unwrap()
        } else {
            StreamDecoder::new(Model::Create2)
        };
        let mut n = 0u64;
        let t = Instant::now();
        for c in data.chunks(chunk) {
            d.push(black_box(c), |f| n += f.payload_len() as u64 & 1 | 1);
        }
        let s = t.elapsed().as_secs_f64();
        rates.push(data.len() as f64 / s);
        good = d.counters().good;
        black_box(n);
    }
    assert!(good >= frames, "decoder lost frames: {good} of {frames}");
    rates.sort_by(f64::total_cmp);
    let median = rates[runs / 2];
    // p99 of the per-run rate, slowest side (the 1 % worst run).
    let p99_slow = rates[(runs as f64 * 0.01).floor() as usize];
    let line = 115_200.0 / 10.0;
    let kind = if expecting {
        "expected id list"
    } else {
        "any known packets"
    };
    println!(
        "oi_stream ({kind}): {} bytes, {} frames/run, {}-byte reads, {runs} runs",
        data.len(),
        good,
        chunk
    );
    println!(
        "oi_stream ({kind}): median {:.1} MB/s, p99 (slowest 1 %) {:.1} MB/s = {:.0}x / {:.0}x the 115200-baud line rate (goal 100x)",
        median / 1e6,
        p99_slow / 1e6,
        median / line,
        p99_slow / line
    );
}
