//! Percentiles, cyclictest-style bucket counts, and the text and JSON reports built from them.
//!
//! All values are nanoseconds in and out; the text report prints microseconds. A report covers
//! one or more *runs* (a run is one file, or several files pooled); two runs are shown side by
//! side with their difference, as `--compare` does.

use std::fmt::Write as _;

use hdrhistogram::Histogram;
use serde_json::{Value, json};

use crate::stages;

/// The percentiles every report shows, as (label, quantile).
pub const PERCENTILES: [(&str, f64); 4] =
    [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p99.9", 0.999)];

/// Default number of histogram rows in the text report (before the overflow row).
pub const DEFAULT_ROWS: usize = 20;

/// The quantile the automatic text-histogram rows reach; the tail above is the overflow row.
pub const AUTO_QUANTILE: f64 = 0.99;

/// How the text and JSON histograms are bucketed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rows {
    /// Buckets before the overflow row.
    pub rows: usize,
    /// Bucket width in ns; `None` picks a 1-2-5 width reaching [`AUTO_QUANTILE`].
    pub width_ns: Option<u64>,
}

impl Default for Rows {
    fn default() -> Self {
        Rows {
            rows: DEFAULT_ROWS,
            width_ns: None,
        }
    }
}

impl Rows {
    /// The (start, width) for one stage's histograms.
    pub fn layout(&self, hists: &[&Histogram<u64>]) -> (u64, u64) {
        match self.width_ns {
            Some(w) => {
                let w = w.max(1);
                let lo = hists
                    .iter()
                    .filter(|h| !h.is_empty())
                    .map(|h| h.min())
                    .min()
                    .unwrap_or(0);
                (lo / w * w, w)
            }
            None => layout(hists, self.rows, AUTO_QUANTILE),
        }
    }
}

/// One stage's distribution in numbers (nanoseconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub count: u64,
    pub min: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    pub mean: f64,
}

impl Summary {
    /// Percentiles are HdrHistogram's `value_at_quantile`: the smallest recorded value (to the
    /// histogram's resolution, reported as the top of its bin) at or below which the quantile
    /// of all samples lies.
    pub fn of(h: &Histogram<u64>) -> Summary {
        if h.is_empty() {
            return Summary {
                count: 0,
                min: 0,
                p50: 0,
                p90: 0,
                p99: 0,
                p999: 0,
                max: 0,
                mean: 0.0,
            };
        }
        Summary {
            count: h.len(),
            min: h.min(),
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean(),
        }
    }

    fn columns(&self) -> [u64; 7] {
        [
            self.count, self.min, self.p50, self.p90, self.p99, self.p999, self.max,
        ]
    }
}

/// Fixed-width buckets over `[start, start + width·counts.len())`, plus an overflow count for
/// everything at or above the end (like `cyclictest -h`, whose last line counts overflows).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Buckets {
    pub start_ns: u64,
    pub width_ns: u64,
    pub counts: Vec<u64>,
    pub overflow: u64,
}

impl Buckets {
    /// Count the samples of `h` into `rows` buckets of `width_ns` from `start_ns`. A histogram
    /// bin is placed by its lowest equivalent value, so edges are exact to the histogram's
    /// resolution (exact below 2 048 ns, 0.1 % above). Samples below `start_ns` go in bucket 0.
    pub fn count(h: &Histogram<u64>, start_ns: u64, width_ns: u64, rows: usize) -> Buckets {
        let width_ns = width_ns.max(1);
        let mut counts = vec![0u64; rows];
        let mut overflow = 0;
        for v in h.iter_recorded() {
            let low = h.lowest_equivalent(v.value_iterated_to());
            let idx = low.saturating_sub(start_ns) / width_ns;
            match usize::try_from(idx).ok().and_then(|i| counts.get_mut(i)) {
                Some(c) => *c += v.count_at_value(),
                None => overflow += v.count_at_value(),
            }
        }
        Buckets {
            start_ns,
            width_ns,
            counts,
            overflow,
        }
    }

    /// Lower edge of bucket `i`, ns.
    pub fn edge(&self, i: usize) -> u64 {
        self.start_ns
            .saturating_add(self.width_ns.saturating_mul(i as u64))
    }

    /// Where the overflow row begins, ns.
    pub fn end_ns(&self) -> u64 {
        self.edge(self.counts.len())
    }
}

/// A shared bucket layout for several histograms of one stage: `rows` buckets of a 1-2-5 width
/// (in ns) from a round start below the smallest minimum, wide enough that the largest p99.9
/// falls inside; the tail above lands in the overflow row.
pub fn layout(hists: &[&Histogram<u64>], rows: usize, quantile: f64) -> (u64, u64) {
    let rows = rows.max(1) as u64;
    let lo = hists
        .iter()
        .filter(|h| !h.is_empty())
        .map(|h| h.min())
        .min()
        .unwrap_or(0);
    let hi = hists
        .iter()
        .filter(|h| !h.is_empty())
        .map(|h| h.value_at_quantile(quantile))
        .max()
        .unwrap_or(0);
    // First guess from the spread, then widen until [start, start + rows·width) holds `hi`
    // (rounding the start down can push `hi` out by one bucket).
    let mut width = nice_ceil((hi - lo.min(hi)) / rows + 1);
    loop {
        let start = lo / width * width;
        if hi < start + rows * width {
            return (start, width);
        }
        width = nice_ceil(width + 1);
    }
}

/// The smallest 1, 2, 5 × 10^k that is ≥ `x` (and ≥ 1).
pub fn nice_ceil(x: u64) -> u64 {
    let mut decade = 1u64;
    loop {
        for m in [1, 2, 5] {
            let v = decade.saturating_mul(m);
            if v >= x || v == u64::MAX {
                return v;
            }
        }
        decade = decade.saturating_mul(10);
    }
}

/// One column of a report: a label and its stages' histograms.
#[derive(Debug, Clone)]
pub struct Run {
    pub label: String,
    pub stages: Vec<(String, Histogram<u64>)>,
}

impl Run {
    pub fn stage(&self, tag: &str) -> Option<&Histogram<u64>> {
        self.stages.iter().find(|(t, _)| t == tag).map(|(_, h)| h)
    }
}

/// Every tag present in any run, in report order.
pub fn all_tags(runs: &[Run]) -> Vec<String> {
    let mut tags: Vec<String> = Vec::new();
    for run in runs {
        for (t, _) in &run.stages {
            if !tags.contains(t) {
                tags.push(t.clone());
            }
        }
    }
    tags.sort_by(|a, b| {
        stages::order(a)
            .cmp(&stages::order(b))
            .then_with(|| a.cmp(b))
    });
    tags
}

/// Nanoseconds as microseconds with one decimal.
pub fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

fn signed_us(delta_ns: i128) -> String {
    format!("{:+.1}", delta_ns as f64 / 1000.0)
}

/// The text report: per stage a summary table (one row per run, plus B − A when comparing two)
/// and a histogram with one count column per run and an overflow row.
pub fn render_text(runs: &[Run], opts: Rows) -> String {
    let rows = opts.rows;
    let mut out = String::new();
    let empty = Histogram::<u64>::new(3).expect("valid sigfig");
    let label_w = runs
        .iter()
        .map(|r| r.label.chars().count())
        .max()
        .unwrap_or(0)
        .clamp(8, 40);
    for tag in all_tags(runs) {
        let title = match stages::describe(&tag) {
            Some(d) => format!("{tag}: {d}"),
            None => tag.clone(),
        };
        let _ = writeln!(out, "== {title}");
        let _ = write!(out, "{:<label_w$} {:>9}", "(µs)", "count");
        for name in ["min", "p50", "p90", "p99", "p99.9", "max", "mean"] {
            let _ = write!(out, " {name:>9}");
        }
        out.push('\n');
        let summaries: Vec<Summary> = runs
            .iter()
            .map(|r| Summary::of(r.stage(&tag).unwrap_or(&empty)))
            .collect();
        for (run, s) in runs.iter().zip(&summaries) {
            let label: String = run.label.chars().take(label_w).collect();
            let cols = s.columns();
            let _ = write!(out, "{label:<label_w$} {:>9}", cols[0]);
            for v in &cols[1..] {
                let _ = write!(out, " {:>9}", us(*v));
            }
            let _ = writeln!(out, " {:>9.1}", s.mean / 1000.0);
        }
        if let [a, b] = &summaries[..] {
            let ca = a.columns();
            let cb = b.columns();
            let _ = write!(
                out,
                "{:<label_w$} {:>+9}",
                "B − A",
                cb[0] as i128 - ca[0] as i128
            );
            for (x, y) in ca[1..].iter().zip(&cb[1..]) {
                let _ = write!(out, " {:>9}", signed_us(*y as i128 - *x as i128));
            }
            let _ = writeln!(out, " {:>+9.1}", (b.mean - a.mean) / 1000.0);
        }

        let hists: Vec<&Histogram<u64>> = runs
            .iter()
            .map(|r| r.stage(&tag).unwrap_or(&empty))
            .collect();
        let (start, width) = opts.layout(&hists);
        let buckets: Vec<Buckets> = hists
            .iter()
            .map(|h| Buckets::count(h, start, width, rows))
            .collect();
        let _ = writeln!(
            out,
            "  histogram: rows of {} µs from {} µs; count per run; bar: log10 of the first run's count",
            us(width),
            us(start)
        );
        let peak = buckets[0]
            .counts
            .iter()
            .chain([&buckets[0].overflow])
            .copied()
            .max()
            .unwrap_or(0);
        let bar = |c: u64| -> String {
            if c == 0 || peak == 0 {
                return String::new();
            }
            let frac = ((c as f64).log10() + 1.0) / ((peak as f64).log10() + 1.0);
            "#".repeat(((frac * 30.0).ceil() as usize).max(1))
        };
        for i in 0..rows {
            let _ = write!(out, "  {:>10}", us(buckets[0].edge(i)));
            for b in &buckets {
                let _ = write!(out, " {:>9}", b.counts[i]);
            }
            let _ = writeln!(out, " {}", bar(buckets[0].counts[i]));
        }
        let _ = write!(out, "  {:>10}", format!("≥{}", us(buckets[0].end_ns())));
        for b in &buckets {
            let _ = write!(out, " {:>9}", b.overflow);
        }
        let _ = writeln!(out, " {} (overflow)", bar(buckets[0].overflow));
        out.push('\n');
    }
    out
}

/// The machine-readable report: every figure in nanoseconds.
pub fn render_json(runs: &[Run], opts: Rows, window: &crate::log::Window) -> Value {
    let rows = opts.rows;
    let tags = all_tags(runs);
    let empty = Histogram::<u64>::new(3).expect("valid sigfig");
    let mut layouts = Vec::new();
    for tag in &tags {
        let hists: Vec<&Histogram<u64>> = runs
            .iter()
            .map(|r| r.stage(tag).unwrap_or(&empty))
            .collect();
        layouts.push(opts.layout(&hists));
    }
    let runs_json: Vec<Value> = runs
        .iter()
        .map(|run| {
            let stages_json: Vec<Value> = tags
                .iter()
                .zip(&layouts)
                .filter_map(|(tag, &(start, width))| {
                    let h = run.stage(tag)?;
                    let s = Summary::of(h);
                    let b = Buckets::count(h, start, width, rows);
                    Some(json!({
                        "tag": tag,
                        "count": s.count,
                        "min_ns": s.min,
                        "p50_ns": s.p50,
                        "p90_ns": s.p90,
                        "p99_ns": s.p99,
                        "p999_ns": s.p999,
                        "max_ns": s.max,
                        "mean_ns": s.mean,
                        "buckets": {
                            "start_ns": b.start_ns,
                            "width_ns": b.width_ns,
                            "counts": b.counts,
                            "overflow": b.overflow,
                        },
                    }))
                })
                .collect();
            json!({ "label": run.label, "stages": stages_json })
        })
        .collect();
    json!({
        "unit": "ns",
        "from_s": window.from_s,
        "to_s": window.to_s,
        "runs": runs_json,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1, 2, …, 1000 ns: below 2 048 every value has its own bin, so everything is exact.
    fn one_to_thousand() -> Histogram<u64> {
        let mut h = stages::new_histogram();
        for v in 1..=1000 {
            h.record(v).unwrap();
        }
        h
    }

    #[test]
    fn known_samples_give_exact_percentiles() {
        let s = Summary::of(&one_to_thousand());
        // The q-quantile of 1..=1000 is the ⌈1000·q⌉-th value, i.e. 1000·q.
        assert_eq!(
            s,
            Summary {
                count: 1000,
                min: 1,
                p50: 500,
                p90: 900,
                p99: 990,
                p999: 999,
                max: 1000,
                mean: 500.5,
            }
        );
    }

    #[test]
    fn known_samples_give_exact_bucket_counts() {
        let b = Buckets::count(&one_to_thousand(), 0, 100, 9);
        // [0,100) holds 1..=99; each later row holds 100 values; 900..=1000 overflow (101).
        assert_eq!(b.counts, [99, 100, 100, 100, 100, 100, 100, 100, 100]);
        assert_eq!(b.overflow, 101);
        assert_eq!(b.end_ns(), 900);
        let total: u64 = b.counts.iter().sum::<u64>() + b.overflow;
        assert_eq!(total, 1000);
    }

    #[test]
    fn explicit_row_width_is_used_as_given() {
        let h = one_to_thousand();
        let opts = Rows {
            rows: 5,
            width_ns: Some(250),
        };
        let (start, width) = opts.layout(&[&h]);
        assert_eq!((start, width), (0, 250));
        let b = Buckets::count(&h, start, width, 5);
        // 1..=249, 250..=499, 500..=749, 750..=999, then 1000 alone; nothing overflows.
        assert_eq!(b.counts, [249, 250, 250, 250, 1]);
        assert_eq!(b.overflow, 0);
    }

    #[test]
    fn microsecond_samples_land_in_their_buckets() {
        // 50 µs × 900, 120 µs × 99, 5 ms × 1: one bin each (resolution 0.1 %), far from edges.
        let mut h = stages::new_histogram();
        h.record_n(50_000, 900).unwrap();
        h.record_n(120_000, 99).unwrap();
        h.record(5_000_000).unwrap();
        let (start, width) = layout(&[&h], 20, 0.999);
        // 50 000 ns sits in a 32 ns bin [49 984, 50 015]; 120 000 in a 64 ns bin [120 000,
        // 120 063]. Spread ≈ 70 µs over 20 rows → 3.5 µs → nice 5 µs; the start rounds 49 984
        // down to 45 µs, so 50 µs is row 0 and 120 µs is row (120 − 45) / 5 = 15.
        assert_eq!(h.min(), 49_984);
        assert_eq!((start, width), (45_000, 5_000));
        let b = Buckets::count(&h, start, width, 20);
        assert_eq!(b.counts[0], 900);
        assert_eq!(b.counts[15], 99);
        assert_eq!(b.overflow, 1);
        let s = Summary::of(&h);
        assert_eq!(s.p50, h.highest_equivalent(50_000));
        assert_eq!(s.p999, h.highest_equivalent(120_000));
        assert_eq!(s.max, h.highest_equivalent(5_000_000));
    }

    #[test]
    fn nice_ceil_steps_one_two_five() {
        let got: Vec<u64> = [0, 1, 2, 3, 6, 11, 150, 2001].map(nice_ceil).to_vec();
        assert_eq!(got, [1, 1, 2, 5, 10, 20, 200, 5000]);
    }

    #[test]
    fn text_report_shows_every_row_and_the_overflow() {
        let runs = [Run {
            label: "a.hlog".into(),
            stages: vec![("rtt".into(), one_to_thousand())],
        }];
        let text = render_text(
            &runs,
            Rows {
                rows: 10,
                width_ns: None,
            },
        );
        assert!(text.contains("== rtt: probe round trip"), "{text}");
        // p99 = 990 ns = 1.0 µs in the table.
        let row = text.lines().find(|l| l.starts_with("a.hlog")).unwrap();
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(
            cols,
            [
                "a.hlog", "1000", "0.0", "0.5", "0.9", "1.0", "1.0", "1.0", "0.5"
            ]
        );
        // layout to p99 = 990: spread 989/10 → 100 ns rows from 0; 900..999 fill the last row;
        // 1000 overflows.
        let hist_rows: Vec<&str> = text
            .lines()
            .skip_while(|l| !l.contains("histogram:"))
            .skip(1)
            .take(11)
            .collect();
        assert_eq!(hist_rows.len(), 11);
        assert!(
            hist_rows[0].split_whitespace().nth(1) == Some("99"),
            "{text}"
        );
        assert!(hist_rows[10].contains("(overflow)"));
        assert_eq!(hist_rows[10].split_whitespace().nth(1), Some("1"));
    }

    #[test]
    fn compare_adds_a_difference_row() {
        let mut slow = stages::new_histogram();
        for v in 1..=1000 {
            slow.record(v + 100).unwrap();
        }
        let runs = [
            Run {
                label: "A".into(),
                stages: vec![("jitter".into(), one_to_thousand())],
            },
            Run {
                label: "B".into(),
                stages: vec![("jitter".into(), slow)],
            },
        ];
        let text = render_text(
            &runs,
            Rows {
                rows: 10,
                width_ns: None,
            },
        );
        let delta = text.lines().find(|l| l.starts_with("B − A")).unwrap();
        let cols: Vec<&str> = delta.split_whitespace().skip(3).collect();
        // Every percentile moved by exactly 100 ns = 0.1 µs; counts are equal.
        assert_eq!(
            cols,
            ["+0", "+0.1", "+0.1", "+0.1", "+0.1", "+0.1", "+0.1", "+0.1"]
        );
    }

    #[test]
    fn json_report_carries_exact_nanoseconds() {
        let runs = [Run {
            label: "a".into(),
            stages: vec![("e2e".into(), one_to_thousand())],
        }];
        let v = render_json(
            &runs,
            Rows {
                rows: 9,
                width_ns: None,
            },
            &crate::log::Window::default(),
        );
        let s = &v["runs"][0]["stages"][0];
        assert_eq!(s["tag"], "e2e");
        assert_eq!(s["count"], 1000);
        assert_eq!(s["p99_ns"], 990);
        assert_eq!(s["p999_ns"], 999);
        assert_eq!(s["buckets"]["counts"].as_array().unwrap().len(), 9);
    }
}
