//! The executive on the emulated lab: end-to-end latency (datagram received → command bytes
//! written), control-loop jitter next to `cyclictest` run at the same time on the same machine,
//! CPU % and RSS of the `spfc run` process.
//!
//! Run: `cargo bench --bench executive [-- --load N] [--repeat K] [--priority P|none]
//! [--cpu auto|N|none[,…]] [--pin] [--no-quiet]`
//! (SPFC_BENCH_SECS per phase, default 30; needs `cyclictest` from Debian's rt-tests for the
//! comparison column). `--load N` runs a second phase with N CPU hogs at normal priority and
//! prints it beside the quiet one; cyclictest runs at the control loop's SCHED_FIFO priority in
//! each phase. `--cpu auto,none` measures each setting in turn within every repeat, so the
//! side-by-side table compares them under the same conditions; `--no-quiet` runs the loaded
//! phase only (a soak: `SPFC_BENCH_SECS=600 … --load 2 --no-quiet --cpu auto`). The table's
//! max columns are the stalls: a real-time thread that stopped for a period shows there.
//! SPFC_BENCH_READ_TIMEOUT_MS sets the agent's `robot.read_timeout_ms`.

use latency_hist::log::{Log, Window, merge_stages};
use latency_hist::report::Summary;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SPFC: &str = env!("CARGO_BIN_EXE_spfc");

use spfc_test_support::free_port;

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

/// cyclictest's latency histogram (µs → count) for one thread at `interval_us`, at SCHED_FIFO
/// `prio` (none: normal priority), on CPU `cpu` if given.
fn cyclictest(
    interval_us: u64,
    loops: u64,
    prio: Option<u8>,
    cpu: Option<usize>,
) -> Option<Vec<(u64, u64)>> {
    let mut cmd = Command::new("cyclictest");
    cmd.args([
        "-q",
        "-m",
        "-i",
        &interval_us.to_string(),
        "-l",
        &loops.to_string(),
        "-h",
        "20000",
    ]);
    if let Some(p) = prio {
        cmd.args(["-p", &p.to_string()]);
    }
    if let Some(c) = cpu {
        cmd.args(["-a", &c.to_string()]);
    }
    let out = cmd.output().ok()?;
    if !out.status.success() {
        return None;
    }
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

/// Command line: `--load N` (CPU hogs in a second phase), `--repeat K` (quiet + loaded
/// phases K times, medians printed), `--priority P|none` (the agent's `[threads] priority`),
/// `--cpu auto|N|none` (its `[threads] cpu`; cyclictest runs on that CPU too),
/// `--pin` (the emulator on CPU 0; the hogs free), `--no-quiet` (the loaded phase only).
#[derive(Debug, Clone)]
struct Opts {
    secs: f64,
    load: usize,
    repeat: usize,
    priority: Option<String>,
    /// The agent's `[threads] cpu` as written (`None`: the default, "none").
    cpu: Option<String>,
    /// Every `--cpu` setting to measure, in turn (`[None]` without the flag).
    cpus: Vec<Option<String>>,
    pin: bool,
    no_quiet: bool,
    /// The emulator drops no frames and never loses tracking (`--mocap-drop 0 --mocap-lost 0`).
    no_drops: bool,
}

fn opts() -> Opts {
    let mut o = Opts {
        secs: std::env::var("SPFC_BENCH_SECS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(30.0),
        load: 0,
        repeat: 1,
        priority: None,
        cpu: None,
        cpus: vec![None],
        pin: false,
        no_quiet: false,
        no_drops: false,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut num = |what: &str| -> usize {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{what} needs a number"))
        };
        match a.as_str() {
            "--load" => o.load = num("--load"),
            "--repeat" => o.repeat = num("--repeat").max(1),
            "--priority" => o.priority = it.next().cloned(),
            "--cpu" => {
                let list = it
                    .next()
                    .expect("--cpu needs auto, N or none (comma-separated)");
                o.cpus = list.split(',').map(|c| Some(c.to_string())).collect();
            }
            "--pin" => o.pin = true,
            "--no-quiet" => o.no_quiet = true,
            "--no-drops" => o.no_drops = true,
            _ => {} // cargo bench passes --bench
        }
    }
    o
}

/// N busy processes at normal priority, the issue's `yes > /dev/null`; killed on drop.
struct Hogs(Vec<std::process::Child>);

impl Hogs {
    fn start(n: usize) -> Hogs {
        Hogs(
            (0..n)
                .map(|_| {
                    Command::new("yes")
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("yes")
                })
                .collect(),
        )
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What one phase measured: steady-state stages, cyclictest beside it, the agent's real time.
struct Phase {
    load: usize,
    steady: Vec<(String, hdrhistogram::Histogram<u64>)>,
    whole: Vec<(String, hdrhistogram::Histogram<u64>)>,
    cyclictest: Option<Vec<(u64, u64)>>,
    cyclictest_prio: Option<u8>,
    /// The CPU cyclictest was pinned to (the agent's real-time CPU), if any.
    cyclictest_cpu: Option<usize>,
    cpu_pct: f64,
    rss: (u64, u64),
    realtime: String,
}

impl Phase {
    /// Steps whose awaited frame never came (pose age above one 120 Hz frame period): the
    /// emulator's scripted drops and tracking losses (0.1 % and 0.2 % of frames by default),
    /// not scheduling.
    fn missed_frames(&self) -> Option<f64> {
        self.steady
            .iter()
            .find(|(t, _)| t == spfc_logs::stages::POSE_AGE)
            .map(|(_, h)| h.count_between(8_333_000, u64::MAX) as f64)
    }

    fn max(&self, tag: &str) -> Option<f64> {
        self.steady
            .iter()
            .find(|(t, _)| t == tag)
            .map(|(_, h)| h.max() as f64 / 1e3)
    }

    fn p(&self, tag: &str, q: f64) -> Option<f64> {
        self.steady
            .iter()
            .find(|(t, _)| t == tag)
            .map(|(_, h)| h.value_at_quantile(q) as f64 / 1e3)
    }
}

/// The CPU the agent's real-time threads run on (as `spfc_hal::rt::Affinity` resolves the
/// agent file's `[threads] cpu`), so cyclictest measures that CPU; `None` = free.
fn agent_cpu(o: &Opts, fifo: Option<u8>) -> Option<usize> {
    match o.cpu.as_deref() {
        Some("auto") => fifo.and_then(|_| spfc_hal::rt::auto_cpu()),
        None | Some("none") => None,
        Some(c) => c.parse().ok(),
    }
}

/// The control thread's SCHED_FIFO priority for the agent file's `[threads] priority`.
fn control_priority(p: &Option<String>) -> Option<u8> {
    let top: u8 = match p.as_deref() {
        None => spfc_hal::rt::DEFAULT_PRIORITY,
        Some("none") => return None,
        Some(n) => n.parse().ok()?,
    };
    Some(spfc_hal::rt::Role::Control.priority(top))
}

fn run_phase(o: &Opts, load: usize) -> Phase {
    let secs = o.secs;
    let dir = std::env::temp_dir().join(format!("spfc-bench-{}-{load}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (cp, dp) = (free_port(), free_port());
    let mut emu = Command::new(if o.pin { "taskset" } else { SPFC });
    if o.pin {
        emu.args(["-c", "0", SPFC]);
    }
    let mut emu = emu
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
        .args(if o.no_drops {
            &["--mocap-drop", "0", "--mocap-lost", "0"][..]
        } else {
            &[]
        })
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
    let mut threads = String::new();
    if let Some(p) = &o.priority {
        let v = if p == "none" {
            "\"none\"".into()
        } else {
            p.clone()
        };
        threads.push_str(&format!("priority = {v}\n"));
    }
    if let Some(c) = &o.cpu {
        let v = if c.parse::<usize>().is_ok() {
            c.clone()
        } else {
            format!("{c:?}")
        };
        threads.push_str(&format!("cpu = {v}\n"));
    }
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nid = 1\n[robot]\nport = \"{}/create1\"\n{read_timeout}[mocap]\nserver = \"127.0.0.1:{cp}\"\ndata_port = {dp}\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [{len}, 0.0, 0.0]\nradius = 0.5\n[threads]\n{threads}[log]\ndir = \"{}/logs\"\nsummary_period = 3600\n",
            dir.display(),
            dir.display()
        ),
    )
    .unwrap();
    let hogs = Hogs::start(load);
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
    // cyclictest in parallel at the control loop's own period (100 ms) and priority, same
    // duration; if SCHED_FIFO is refused it is asked again at normal priority.
    let ct_prio = control_priority(&o.priority);
    let pin = agent_cpu(o, ct_prio);
    let ct = std::thread::spawn(move || {
        let loops = secs as u64 * 10;
        match cyclictest(100_000, loops, ct_prio, pin) {
            Some(r) if !r.is_empty() => (Some(r), ct_prio),
            _ if ct_prio.is_some() => (cyclictest(100_000, loops, None, None), None),
            r => (r, None),
        }
    });
    std::thread::sleep(Duration::from_secs(2));
    let realtime = summary_threads(pid);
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
    let (cyclictest, cyclictest_prio) = ct.join().unwrap_or((None, None));
    drop(hogs);
    let _ = emu.kill();
    let _ = emu.wait();
    let log = Log::read(&dir.join("logs/latency.hlog")).expect("latency log");
    let steady = merge_stages(
        [&log],
        Window {
            from_s: Some(3.0),
            to_s: None,
        },
    );
    let whole = merge_stages([&log], Window::default());
    let _ = std::fs::remove_dir_all(&dir);
    Phase {
        load,
        steady,
        whole,
        cyclictest,
        cyclictest_prio,
        cyclictest_cpu: pin.filter(|_| cyclictest_prio.is_some()),
        cpu_pct,
        rss: (rss_first, rss_max),
        realtime,
    }
}

/// `spfc-serial FIFO 80, ...` for the agent's threads, from the kernel (2 s into the run).
fn summary_threads(pid: u32) -> String {
    spfc_hal::rt::thread_scheds(pid)
        .iter()
        .filter(|t| t.name.starts_with("spfc-") && t.name != "spfc-log" && t.name != "spfc-latency")
        .map(|t| match t.fifo {
            Some(p) => format!("{} FIFO {p} on CPU {}", t.name, t.cpus),
            None => format!("{} normal", t.name),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_phase(o: &Opts, ph: &Phase) {
    println!(
        "== {} ({} CPU hogs `yes > /dev/null` at normal priority){}; agent threads: {}",
        if ph.load == 0 { "quiet" } else { "loaded" },
        ph.load,
        if o.pin { ", lab-emu on CPU 0" } else { "" },
        ph.realtime
    );
    print_stages(
        "whole run (start-up included: serial open, phase lock converging)",
        &ph.whole,
    );
    print_stages("steady state (intervals from 3 s on)", &ph.steady);
    match &ph.cyclictest {
        Some(rows) if !rows.is_empty() => println!(
            "{:<20} {:>7} {:>10} {:>10} {:>10} {:>10}   (same run, -i 100000 -m, {}{})",
            "cyclictest",
            rows.iter().map(|r| r.1).sum::<u64>(),
            quantile_us(rows, 0.5),
            quantile_us(rows, 0.99),
            quantile_us(rows, 0.999),
            rows.last().unwrap().0,
            ph.cyclictest_prio
                .map_or("normal priority".into(), |p| format!(
                    "SCHED_FIFO {p}, the control loop's"
                )),
            ph.cyclictest_cpu
                .map_or(String::new(), |c| format!(", on its CPU {c}"))
        ),
        _ => println!("cyclictest: not available (apt-get install rt-tests)"),
    }
    println!(
        "spfc run CPU: {:.2} % of one core; RSS {} kB at start, max {} kB",
        ph.cpu_pct, ph.rss.0, ph.rss.1
    );
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

fn main() {
    let base = opts();
    let mut loads = Vec::new();
    if !base.no_quiet {
        loads.push(0);
    }
    if base.load > 0 {
        loads.push(base.load);
    }
    // One column per (cpu setting, load), every setting measured in each repeat.
    let mut runs: Vec<Vec<(String, Phase)>> = Vec::new();
    for r in 0..base.repeat {
        let mut phases = Vec::new();
        for cpu in &base.cpus {
            let o = Opts {
                cpu: cpu.clone(),
                ..base.clone()
            };
            for &load in &loads {
                let ph = run_phase(&o, load);
                println!(
                    "spfc run on the emulated lab, {:.0} s, 10 Hz control, 120 Hz mocap, cpu = {} (repeat {}/{})",
                    o.secs,
                    cpu.as_deref().unwrap_or("default"),
                    r + 1,
                    o.repeat
                );
                print_phase(&o, &ph);
                phases.push((cpu.clone().unwrap_or("default".into()), ph));
            }
        }
        runs.push(phases);
    }
    // Side by side: every setting and load, medians over the repeats (steady state, µs).
    println!(
        "\n== side by side, steady state, median of {} repeat(s), µs{}",
        base.repeat,
        if base.no_drops {
            " (emulator drops no frames)"
        } else {
            ""
        }
    );
    let heads = [
        "cpu",
        "phase",
        "e2e p50",
        "e2e p99",
        "e2e max",
        "pose age p99",
        "jitter p99",
        "jitter max",
        "cyclictest p99",
        "step p99",
        "missed frames",
    ];
    println!("| {} |", heads.join(" | "));
    println!("|{}", "---|".repeat(heads.len()));
    for c in 0..runs[0].len() {
        let col = |f: &dyn Fn(&Phase) -> Option<f64>| {
            median(runs.iter().filter_map(|r| f(&r[c].1)).collect())
                .map_or("-".into(), |v| format!("{v:.0}"))
        };
        let ct = |ph: &Phase| {
            ph.cyclictest
                .as_ref()
                .filter(|r| !r.is_empty())
                .map(|r| quantile_us(r, 0.99) as f64)
        };
        let (cpu, first) = &runs[0][c];
        let cells = [
            cpu.clone(),
            if first.load == 0 {
                "quiet".to_string()
            } else {
                format!("{} hogs", first.load)
            },
            col(&|p| p.p(spfc_logs::stages::E2E, 0.5)),
            col(&|p| p.p(spfc_logs::stages::E2E, 0.99)),
            col(&|p| p.max(spfc_logs::stages::E2E)),
            col(&|p| p.p(spfc_logs::stages::POSE_AGE, 0.99)),
            col(&|p| p.p(spfc_logs::stages::JITTER, 0.99)),
            col(&|p| p.max(spfc_logs::stages::JITTER)),
            col(&ct),
            col(&|p| p.p(spfc_logs::stages::CONTROL_STEP, 0.99)),
            col(&|p| p.missed_frames()),
        ];
        println!("| {} |", cells.join(" | "));
    }
}
