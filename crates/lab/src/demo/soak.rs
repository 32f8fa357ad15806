//! What a long run must show: each process's memory, open descriptors and UDP socket queues
//! sampled every 10 s (`soak.csv`), and each agent's end-to-end latency percentiles per
//! minute from its own `latency.hlog`, so growth or drift over time is visible in
//! `metrics.json`. (The in-process hand-offs are bounded rings and channels that count what
//! they drop; the kernel's socket queues are the ones that could grow unseen.)

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

/// Samples are taken this often.
pub const EVERY: Duration = Duration::from_secs(10);

/// One process at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcSample {
    pub rss_kb: u64,
    /// The anonymous part of RSS (heap, stacks): what a leak would grow, unlike file pages.
    pub rss_anon_kb: u64,
    pub fds: usize,
    /// Bytes waiting in the receive queues of its UDP sockets.
    pub udp_rx_queue: u64,
    /// Datagrams its UDP sockets dropped (receive buffer full), since they were opened.
    pub udp_drops: u64,
}

/// Sample a live process from /proc: VmRSS, its descriptors, and its UDP sockets (matched by
/// inode in /proc/PID/net/udp, which shows the process's own network namespace).
pub fn sample(pid: u32) -> Option<ProcSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb = |key: &str| -> Option<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))?
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()
    };
    let (rss_kb, rss_anon_kb) = (kb("VmRSS:")?, kb("RssAnon:").unwrap_or(0));
    let mut inodes = Vec::new();
    let mut fds = 0;
    for e in std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.flatten() {
        fds += 1;
        if let Ok(t) = std::fs::read_link(e.path())
            && let Some(i) = t.to_str().and_then(|t| t.strip_prefix("socket:["))
        {
            inodes.push(i.trim_end_matches(']').to_string());
        }
    }
    let (mut udp_rx_queue, mut udp_drops) = (0, 0);
    let udp = std::fs::read_to_string(format!("/proc/{pid}/net/udp")).unwrap_or_default();
    for line in udp.lines().skip(1) {
        // sl local rem st tx_queue:rx_queue tr tm->when retrnsmt uid timeout inode ref ptr drops
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() >= 13 && inodes.iter().any(|i| i == f[9]) {
            let rx = f[4].split(':').nth(1).unwrap_or("0");
            udp_rx_queue += u64::from_str_radix(rx, 16).unwrap_or(0);
            udp_drops += f[12].parse::<u64>().unwrap_or(0);
        }
    }
    Some(ProcSample {
        rss_kb,
        rss_anon_kb,
        fds,
        udp_rx_queue,
        udp_drops,
    })
}

/// One sample and its time (s since the emulator started).
type Sample = (f64, ProcSample);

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
        writeln!(
            file,
            "t_s,process,rss_kb,rss_anon_kb,fds,udp_rx_queue_bytes,udp_drops"
        )?;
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
            let Some(p) = sample(*pid) else {
                continue;
            };
            let _ = writeln!(
                self.file,
                "{t:.1},{name},{},{},{},{},{}",
                p.rss_kb, p.rss_anon_kb, p.fds, p.udp_rx_queue, p.udp_drops
            );
            match self.rows.iter_mut().find(|(n, _)| n == name) {
                Some((_, r)) => r.push((t, p)),
                None => self.rows.push((name.clone(), vec![(t, p)])),
            }
        }
    }

    /// Per process: the first sample at least `warm_s` in, the largest and the last.
    pub fn report(&self, warm_s: f64) -> serde_json::Value {
        let procs: Vec<serde_json::Value> = self
            .rows
            .iter()
            .filter_map(|(name, r)| {
                let steady: Vec<&ProcSample> = r
                    .iter()
                    .filter(|(t, _)| *t >= warm_s)
                    .map(|(_, p)| p)
                    .collect();
                let (first, last) = (steady.first()?, steady.last()?);
                let span = |f: fn(&ProcSample) -> u64| {
                    let max = steady.iter().map(|p| f(p)).max();
                    serde_json::json!({"first": f(first), "max": max, "last": f(last)})
                };
                Some(serde_json::json!({
                    "process": name,
                    "samples": steady.len(),
                    "rss_kb": span(|p| p.rss_kb),
                    "rss_anon_kb": span(|p| p.rss_anon_kb),
                    "fds": span(|p| p.fds as u64),
                    "udp_rx_queue_bytes": span(|p| p.udp_rx_queue),
                    "udp_drops": span(|p| p.udp_drops),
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

#[cfg(test)]
mod tests {
    #[test]
    fn samples_this_process_and_its_udp_socket() {
        let me = std::process::id();
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = s.local_addr().unwrap();
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(&[7u8; 100], to).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let after = super::sample(me).unwrap();
        assert!(after.rss_kb > 0 && after.rss_anon_kb > 0 && after.rss_anon_kb <= after.rss_kb);
        assert!(after.fds >= 2, "{after:?}");
        // One unread datagram waits in the queue (its size plus kernel overhead).
        assert!(after.udp_rx_queue >= 100, "{after:?}");
    }
}
