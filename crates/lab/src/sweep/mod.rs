//! `spfc sweep`: one scenario under one or two configurations over the same seeds (paired), on
//! the lockstep simulator, in parallel over the cores; a table per metric and a plot.
//!
//! - [`stats`]: median, worst, wins per side and the exact sign test.
//! - [`crate::plots::write_sweep`]: every seed's value of each metric, side by side.
//!
//! Each run is the same [`crate::sim::run`] `spfc sim` makes, in a thread of this process; a
//! run's result depends on its scenario and seed only, so the order the threads take them in
//! changes nothing but the wall time.

pub mod stats;

use crate::scenario::Scenario;
use crate::sim::{self, SimOptions, SimResult};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Most seeds a sweep runs (the sign test's exact sum stays in f64's range up to here).
pub const MAX_SEEDS: usize = 1000;

/// A metric of the table: its name, where it is in a metrics.json, its unit and the factor
/// from the stored unit to the shown one. Lower is better for each.
pub struct Metric {
    pub name: &'static str,
    pub path: &'static [&'static str],
    pub unit: &'static str,
    pub scale: f64,
}

/// The metrics a sweep compares: the thesis's table's, after forming, then incl. start-up.
pub const METRICS: [Metric; 9] = [
    Metric {
        name: "path error max, formed",
        path: &["worst_formed", "ey_max_m"],
        unit: "cm",
        scale: 100.0,
    },
    Metric {
        name: "path error rms, formed",
        path: &["worst_formed", "ey_rms_m"],
        unit: "cm",
        scale: 100.0,
    },
    Metric {
        name: "heading error max, formed",
        path: &["worst_formed", "epsi_max_deg"],
        unit: "°",
        scale: 1.0,
    },
    Metric {
        name: "formation error (plane) max, formed",
        path: &["worst_formed", "formation_plane_max_m"],
        unit: "cm",
        scale: 100.0,
    },
    Metric {
        name: "formation error (path) max, formed",
        path: &["worst_formed", "formation_path_max_m"],
        unit: "cm",
        scale: 100.0,
    },
    Metric {
        name: "path error max, incl. start-up",
        path: &["worst_all", "ey_max_m"],
        unit: "cm",
        scale: 100.0,
    },
    Metric {
        name: "time to finish",
        path: &["time_to_finish_s"],
        unit: "s",
        scale: 1.0,
    },
    Metric {
        name: "ṡ_ref chatter (rms change per period)",
        path: &["chatter", "sdot_ref_rms_mps"],
        unit: "mm/s",
        scale: 1000.0,
    },
    Metric {
        name: "v chatter (rms change per period)",
        path: &["chatter", "v_rms_mps"],
        unit: "mm/s",
        scale: 1000.0,
    },
];

impl Metric {
    /// This metric of a metrics.json in its shown unit; NaN when absent.
    pub fn of(&self, metrics: &serde_json::Value) -> f64 {
        self.path
            .iter()
            .fold(metrics, |v, k| &v[*k])
            .as_f64()
            .map_or(f64::NAN, |x| x * self.scale)
    }
}

/// One finished run of a sweep.
pub struct Done<'a> {
    /// 0 for A, 1 for B.
    pub side: usize,
    pub seed: u64,
    pub scenario: &'a Scenario,
    pub result: Result<SimResult, sim::SimError>,
}

/// Run every side on every seed with `jobs` threads, interleaved seed by seed so the pairs
/// finish together; `each` is called for each run as it finishes, in its worker thread (so
/// what it writes is written in parallel too), and what it returns is collected. Once `stop`
/// is set no run starts, and those under way finish: the result holds the finished runs.
pub fn run<T: Send>(
    sides: &[Scenario],
    seeds: &[u64],
    jobs: usize,
    stop: &AtomicBool,
    each: impl Fn(Done<'_>) -> T + Sync,
) -> Vec<T> {
    let work: Vec<(usize, u64)> = seeds
        .iter()
        .flat_map(|&seed| (0..sides.len()).map(move |side| (side, seed)))
        .collect();
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::with_capacity(work.len()));
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, work.len().max(1)) {
            s.spawn(|| {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let Some(&(side, seed)) = work.get(next.fetch_add(1, Ordering::Relaxed)) else {
                        return;
                    };
                    let sc = &sides[side];
                    let result = sim::run(sc, &SimOptions { seed });
                    let t = each(Done {
                        side,
                        seed,
                        scenario: sc,
                        result,
                    });
                    done.lock().unwrap_or_else(|e| e.into_inner()).push(t);
                }
            });
        }
    });
    done.into_inner().unwrap_or_else(|e| e.into_inner())
}

/// Parse `A-B` (inclusive) or a comma-separated list of seeds and ranges (`1-5,9`).
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim) {
        let bad = || format!("--seeds {text}: allowed A-B (e.g. 1-20) or a list (1,2,5-9)");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                );
                if b < a || b - a >= MAX_SEEDS as u64 {
                    return Err(bad());
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() || out.len() > MAX_SEEDS {
        return Err(format!(
            "--seeds {text}: 1 ..= {MAX_SEEDS} distinct seeds allowed"
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_as_ranges_and_lists() {
        assert_eq!(parse_seeds("1-4").unwrap(), [1, 2, 3, 4]);
        assert_eq!(parse_seeds("7, 1-2,2").unwrap(), [1, 2, 7]);
        for bad in ["", "4-1", "a-3", "1-2000", "x"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn runs_are_the_same_in_parallel_as_one_at_a_time_and_stop_starts_nothing() {
        let mut sc = Scenario::load(&crate::scenario::resolve("triangle")).unwrap();
        // A short run: 12 s of the path is enough to tell the seeds apart.
        sc.duration = 12.0;
        let sides = [sc.clone(), sc];
        let collect = |jobs| {
            let mut got = run(&sides, &[1, 2], jobs, &AtomicBool::new(false), |d| {
                let m = d.result.unwrap().metrics;
                (d.side, d.seed, m.worst_all.ey_max_m)
            });
            got.sort_by_key(|a| (a.0, a.1));
            (got.len(), got)
        };
        let (n1, one) = collect(1);
        let (n2, two) = collect(2);
        assert_eq!((n1, n2), (4, 4));
        assert_eq!(one, two, "a run depends on its scenario and seed only");
        // Both sides are the same configuration: the same seed gives the same run.
        assert_eq!(one[0].2, one[2].2);
        assert_ne!(one[0].2, one[1].2, "seeds 1 and 2 differ");
        let none: Vec<()> = run(&sides, &[1, 2], 2, &AtomicBool::new(true), |_| {
            panic!("nothing runs after stop")
        });
        assert!(none.is_empty());
    }
}
