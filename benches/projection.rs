//! Tracking-mode projection cost on 20 m and 200 m paths, beside the thesis's method (arg-min
//! over every 1 mm sample of the path, every call). Run: `cargo bench --bench projection`.

use spfc_core::path::{Path, Pose2};
use spfc_core::spatial::{Tracker, TrackerSettings};
use std::hint::black_box;
use std::time::Instant;

/// A wiggly path of `n` repetitions of (1 m straight, left arc, 1 m straight, right arc).
fn wiggle(n: usize) -> Path {
    let mut pieces = Vec::new();
    for _ in 0..n {
        pieces.extend_from_slice(&[(1.0, 0.0), (0.5, 1.0), (1.0, 0.0), (0.5, -1.0)]);
    }
    Path::from_pieces(Pose2::default(), &pieces).unwrap()
}

/// Query poses: the path walked at 2 cm per call with a 5 cm offset, as a robot at 0.2 m/s
/// seen at 10 Hz.
fn queries(p: &Path) -> Vec<Pose2> {
    let n = (p.length() / 0.02) as usize;
    (0..n)
        .map(|k| {
            let q = p.pose(k as f64 * 0.02);
            Pose2::new(
                q.x - 0.05 * q.theta.sin(),
                q.y + 0.05 * q.theta.cos(),
                q.theta + 0.01,
            )
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// ns per call, median of `reps` passes over all queries.
fn bench_tracking(p: &Path, reps: usize) -> f64 {
    let qs = queries(p);
    let mut passes = Vec::new();
    for _ in 0..reps {
        let mut t = Tracker::new(TrackerSettings::default());
        let t0 = Instant::now();
        for q in &qs {
            black_box(t.update(p, black_box(*q)));
        }
        passes.push(t0.elapsed().as_nanos() as f64 / qs.len() as f64);
    }
    median(passes)
}

fn bench_grid(p: &Path, reps: usize) -> f64 {
    // The thesis's table: every 1 mm sample, searched in full on every call.
    let grid: Vec<(f64, f64)> = p
        .sample(0.001)
        .into_iter()
        .map(|(_, q, _)| (q.x, q.y))
        .collect();
    let qs: Vec<Pose2> = queries(p).into_iter().step_by(50).collect();
    let mut passes = Vec::new();
    for _ in 0..reps {
        let t0 = Instant::now();
        for q in &qs {
            let best = grid
                .iter()
                .enumerate()
                .map(|(i, g)| (i, (g.0 - q.x).powi(2) + (g.1 - q.y).powi(2)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            black_box(best);
        }
        passes.push(t0.elapsed().as_nanos() as f64 / qs.len() as f64);
    }
    median(passes)
}

fn main() {
    let p20 = wiggle(7); // 7 × 3 m = 21 m
    let p200 = wiggle(67);
    let t20 = bench_tracking(&p20, 31);
    let t200 = bench_tracking(&p200, 5);
    let g20 = bench_grid(&p20, 3);
    println!(
        "tracking projection, {:.1} m path : median {:.0} ns/call",
        p20.length(),
        t20
    );
    println!(
        "tracking projection, {:.1} m path: median {:.0} ns/call (ratio to 20 m: {:.2})",
        p200.length(),
        t200,
        t200 / t20
    );
    println!(
        "thesis 1 mm grid arg-min, {:.1} m path: median {:.0} ns/call ({:.0}× tracking)",
        p20.length(),
        g20,
        g20 / t20
    );
}
