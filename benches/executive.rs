//! The executive on the emulated lab: end-to-end latency (datagram received → command bytes
//! written), control-loop jitter next to `cyclictest` run at the same time on the same machine,
//! CPU % and RSS of the `spfc run` process.
//!
//! Run: `cargo bench --bench executive` (SPFC_BENCH_SECS, default 30; needs `cyclictest` from
//! Debian's rt-tests for the comparison column). SPFC_BENCH_READ_TIMEOUT_MS sets the agent's
//! `robot.read_timeout_ms` (default: the config default).

use latency_hist::log::{Log, Window, merge_stages};
use latency_hist::report::Summary;
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SPFC: &str = env!("CARGO_BIN_EXE_spfc");

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// (utime + stime in clock ticks, RSS in kB) of a process.
fn proc_stats(pid: u32) -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let cpu = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some((cpu, rss))
}

/// cyclictest's latency histogram (µs → count) for one thread at `interval_us`.
fn cyclictest(interval_us: u64, loops: u64) -> Option<Vec<(u64, u64)>> {
    let out = Command::new("cyclictest")
        .args([
            "-q",
            "-m",
            "-i",
            &interval_us.to_string(),
            "-l",
            &loops.to_string(),
            "-h",
            "20000",
        ])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<(u64, u64)> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .filter(|r| r.1 > 0)
        .collect();
    Some(rows)
}

fn quantile_us(rows: &[(u64, u64)], q: f64) -> u64 {
    let n: u64 = rows.iter().map(|r| r.1).sum();
    let mut acc = 0;
    for &(us, c) in rows {
        acc += c;
        if acc as f64 >= q * n as f64 {
            return us;
        }
    }
    rows.last().map_or(0, |r| r.0)
}

fn print_stages(title: &str, stages: &[(String, hdrhistogram::Histogram<u64>)]) {
    println!("-- {title}");
    println!(
        "{:<20} {:>7} {:>10} {:>10} {:>10} {:>10}",
        "stage", "n", "p50 µs", "p99 µs", "p99.9 µs", "max µs"
    );
    for (tag, h) in stages {
        let s = Summary::of(h);
        println!(
            "{tag:<20} {:>7} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
            s.count,
            s.p50 as f64 / 1e3,
            s.p99 as f64 / 1e3,
            s.p999 as f64 / 1e3,
            s.max as f64 / 1e3
        );
    }
}

fn main() {
    let secs: f64 = std::env::var("SPFC_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30.0);
    let dir = std::env::temp_dir().join(format!("spfc-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (cp, dp) = (free_port(), free_port());
    let mut emu = Command::new(SPFC)
        .args([
            "lab-emu",
            "--start=0,0,0",
            "--pty-dir",
            dir.to_str().unwrap(),
            "--mocap-command-port",
            &cp.to_string(),
        ])
        .args([
            "--mocap-data-port",
            &dp.to_string(),
            "--duration",
            &(secs + 20.0).to_string(),
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while std::fs::read_link(dir.join("create1")).is_err() && t0.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let cfg = dir.join("agent.toml");
    // A straight path long enough to drive for the whole run at 0.2 m/s.
    let len = 0.2 * secs + 2.0;
    let read_timeout = std::env::var("SPFC_BENCH_READ_TIMEOUT_MS")
        .map(|v| format!("read_timeout_ms = {v}\n"))
        .unwrap_or_default();
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nid = 1\n[robot]\nport = \"{}/create1\"\n{read_timeout}[mocap]\nserver = \"127.0.0.1:{cp}\"\ndata_port = {dp}\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [{len}, 0.0, 0.0]\nradius = 0.5\n[log]\ndir = \"{}/logs\"\nsummary_period = 3600\n",
            dir.display(),
            dir.display()
        ),
    )
    .unwrap();
    let mut run = Command::new(SPFC)
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            &secs.to_string(),
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = run.id();
    // cyclictest in parallel at the control loop's own period (100 ms), same duration.
    let ct = std::thread::spawn(move || cyclictest(100_000, secs as u64 * 10));
    std::thread::sleep(Duration::from_secs(2));
    let (cpu0, _) = proc_stats(pid).unwrap_or((0, 0));
    let tc0 = Instant::now();
    let mut rss_max = 0;
    let mut rss_first = 0;
    while run.try_wait().unwrap().is_none() {
        if let Some((_, rss)) = proc_stats(pid) {
            if rss_first == 0 {
                rss_first = rss;
            }
            rss_max = rss_max.max(rss);
        }
        std::thread::sleep(Duration::from_millis(200));
        if tc0.elapsed().as_secs_f64() > secs - 3.0 {
            break;
        }
    }
    let (cpu1, _) = proc_stats(pid).unwrap_or((cpu0, 0));
    let elapsed = tc0.elapsed().as_secs_f64();
    let ticks = 100.0; // USER_HZ on Linux
    let cpu_pct = (cpu1 - cpu0) as f64 / ticks / elapsed * 100.0;
    let _ = run.wait();
    let _ = emu.kill();
    let _ = emu.wait();
    let log = Log::read(&dir.join("logs/latency.hlog")).expect("latency log");
    println!("spfc run on the emulated lab, {secs:.0} s, 10 Hz control, 120 Hz mocap (one run)");
    for (title, window) in [
        (
            "whole run (start-up included: serial open, phase lock converging)",
            Window::default(),
        ),
        (
            "steady state (intervals from 3 s on)",
            Window {
                from_s: Some(3.0),
                to_s: None,
            },
        ),
    ] {
        print_stages(title, &merge_stages([&log], window));
    }
    match ct.join().ok().flatten() {
        Some(rows) if !rows.is_empty() => println!(
            "{:<20} {:>7} {:>10} {:>10} {:>10} {:>10}   (same run, -i 100000 -m, normal priority)",
            "cyclictest",
            rows.iter().map(|r| r.1).sum::<u64>(),
            quantile_us(&rows, 0.5),
            quantile_us(&rows, 0.99),
            quantile_us(&rows, 0.999),
            rows.last().unwrap().0
        ),
        _ => println!("cyclictest: not available (apt-get install rt-tests)"),
    }
    println!(
        "spfc run CPU: {cpu_pct:.2} % of one core; RSS {rss_first} kB at start, max {rss_max} kB"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
