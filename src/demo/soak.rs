//! What a long run must show: each process's memory and open descriptors sampled every 10 s
//! (`soak.csv`), and each agent's end-to-end latency percentiles per minute from its own
//! `latency.hlog`, so growth or drift over time is visible in `metrics.json`.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

/// Samples are taken this often.
pub const EVERY: Duration = Duration::from_secs(10);

/// Resident memory (kB) and open descriptors of a live process, from /proc.
pub fn sample(pid: u32) -> Option<(u64, usize)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count();
    Some((rss, fds))
}

/// One sample: time (s since the emulator started), RSS (kB), open descriptors.
type Sample = (f64, u64, usize);

/// Appends one row per process every [`EVERY`] to `soak.csv`.
pub struct Monitor {
    file: std::fs::File,
    t0: Instant,
    last: Option<Instant>,
    /// Per process: (name, rows of (t s, rss kB, fds)).
    rows: Vec<(String, Vec<Sample>)>,
}

impl Monitor {
    pub fn create(out: &Path, t0: Instant) -> std::io::Result<Monitor> {
        let mut file = std::fs::File::create(out.join("soak.csv"))?;
        writeln!(file, "t_s,process,rss_kb,fds")?;
        Ok(Monitor {
            file,
            t0,
            last: None,
            rows: Vec::new(),
        })
    }

    /// Sample every named pid if the period has passed.
    pub fn tick(&mut self, procs: &[(String, u32)]) {
        if self.last.is_some_and(|l| l.elapsed() < EVERY) {
            return;
        }
        self.last = Some(Instant::now());
        let t = self.t0.elapsed().as_secs_f64();
        for (name, pid) in procs {
            let Some((rss, fds)) = sample(*pid) else {
                continue;
            };
            let _ = writeln!(self.file, "{t:.1},{name},{rss},{fds}");
            match self.rows.iter_mut().find(|(n, _)| n == name) {
                Some((_, r)) => r.push((t, rss, fds)),
                None => self.rows.push((name.clone(), vec![(t, rss, fds)])),
            }
        }
    }

    /// Per process: the first sample at least `warm_s` in, the largest and the last.
    pub fn report(&self, warm_s: f64) -> serde_json::Value {
        let procs: Vec<serde_json::Value> = self
            .rows
            .iter()
            .filter_map(|(name, r)| {
                let steady: Vec<_> = r.iter().filter(|(t, ..)| *t >= warm_s).collect();
                let first = steady.first()?;
                let last = steady.last()?;
                Some(serde_json::json!({
                    "process": name,
                    "samples": steady.len(),
                    "rss_kb": {"first": first.1, "max": steady.iter().map(|s| s.1).max(), "last": last.1},
                    "fds": {"first": first.2, "max": steady.iter().map(|s| s.2).max(), "last": last.2},
                }))
            })
            .collect();
        serde_json::json!(procs)
    }
}

/// An agent's end-to-end latency (datagram → serial write) per minute: p50, p99, max in µs.
pub fn latency_by_minute(hlog: &Path) -> serde_json::Value {
    let Ok(log) = latency_hist::log::Log::read(hlog) else {
        return serde_json::Value::Null;
    };
    let minutes = (log.span_s() / 60.0).ceil() as usize;
    let rows: Vec<serde_json::Value> = (0..minutes)
        .filter_map(|m| {
            let w = latency_hist::log::Window {
                from_s: Some(m as f64 * 60.0),
                to_s: Some((m + 1) as f64 * 60.0),
            };
            let (_, h) = latency_hist::log::merge_stages([&log], w)
                .into_iter()
                .find(|(t, _)| t == "e2e")?;
            let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
            Some(serde_json::json!({
                "minute": m,
                "n": h.len(),
                "p50_us": us(0.5),
                "p99_us": us(0.99),
                "max_us": h.max() as f64 / 1e3,
            }))
        })
        .collect();
    serde_json::json!(rows)
}
