//! A smoke soak of the pinned chain: `spfc run` with `[threads] cpu = "auto"` (serial, mocap,
//! control and consensus on one CPU under SCHED_FIFO) on the emulated lab with two CPU hogs,
//! and a watcher that samples the kernel's view of the real-time threads every 5 ms. A
//! hand-off that spun on a preempted peer would show as a thread burning its CPU for a whole
//! window, and as a gap in the control loop's telemetry. Root only (SCHED_FIFO and pinning).
//! The 10-minute version is the bench: `SPFC_BENCH_SECS=600 cargo bench --bench executive --
//! --load 2 --no-quiet --cpu auto`.

mod common;

use common::*;
use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [8.0, 0.0, 0.0]\nradius = 0.5\n";
const RT_THREADS: [&str; 3] = ["spfc-serial", "spfc-mocap", "spfc-control"];
/// A thread that burned this share of a window's wall time was spinning (they use ~1 %).
const SPIN_SHARE: f64 = 0.8;
const WINDOW: Duration = Duration::from_millis(300);

/// (comm, utime + stime in clock ticks) of every thread of `pid`.
fn task_times(pid: u32) -> Vec<(String, u64)> {
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    dir.filter_map(|e| {
        let stat = std::fs::read_to_string(e.ok()?.path().join("stat")).ok()?;
        let (open, close) = (stat.find('(')?, stat.rfind(')')?);
        let comm = stat[open + 1..close].to_string();
        let f: Vec<&str> = stat[close + 2..].split(' ').collect();
        let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
        Some((comm, ticks))
    })
    .collect()
}

#[test]
fn the_pinned_chain_under_two_hogs_never_spins_and_never_stalls() {
    if !is_root() {
        eprintln!("SKIPPED: not root (SCHED_FIFO and pinning)");
        return;
    }
    let lab = Lab::start("rt-soak", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[threads]\ncpu = \"auto\"\n");
    let err = lab.dir.join("stderr.txt");
    let hogs: Vec<_> = (0..2)
        .map(|_| {
            Reaped(
                Command::new("yes")
                    .stdout(Stdio::null())
                    .spawn()
                    .expect("yes"),
            )
        })
        .collect();
    let mut child = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap(), "--duration", "15"])
        .stderr(std::fs::File::create(&err).unwrap())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let done = AtomicBool::new(false);
    let tick = Duration::from_secs(1) / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as u32;
    let worst = std::thread::scope(|s| {
        let watcher = s.spawn(|| {
            // Per thread, its samples within the last window; the worst share seen.
            let mut seen: HashMap<String, Vec<(Instant, u64)>> = HashMap::new();
            let mut worst: (f64, String) = (0.0, String::new());
            while !done.load(Ordering::Relaxed) {
                let now = Instant::now();
                for (comm, ticks) in task_times(pid) {
                    if !RT_THREADS.contains(&comm.as_str()) {
                        continue;
                    }
                    let v = seen.entry(comm.clone()).or_default();
                    v.push((now, ticks));
                    v.retain(|(t, _)| now - *t <= WINDOW);
                    let (t0, k0) = v[0];
                    let wall = now - t0;
                    if wall >= WINDOW * 9 / 10 {
                        let share = (ticks - k0) as f64 * tick.as_secs_f64() / wall.as_secs_f64();
                        if share > worst.0 {
                            worst = (share, comm.clone());
                        }
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            worst
        });
        let st = wait_bounded(&mut child, Duration::from_secs(40), "spfc run");
        done.store(true, Ordering::Relaxed);
        let w = watcher.join().unwrap();
        assert!(
            st.success(),
            "{st:?}: {}",
            std::fs::read_to_string(&err).unwrap()
        );
        w
    });
    drop(hogs);
    let rows = telemetry(&lab.dir.join("logs1/telemetry.csv"));
    let t: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.get("t")?.parse().ok())
        .collect();
    let steady: Vec<f64> = t.iter().copied().filter(|&x| x >= 2.0).collect();
    let gap = steady.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    eprintln!(
        "pinned soak, 2 hogs, 15 s: {} control steps, longest gap {:.1} ms, busiest real-time \
         thread {} at {:.0} % of a {} ms window",
        t.len(),
        gap * 1e3,
        worst.1,
        worst.0 * 100.0,
        WINDOW.as_millis()
    );
    assert!(t.len() > 120, "{} steps", t.len());
    assert!(
        worst.0 < SPIN_SHARE,
        "{} burned {:.0} % of a {} ms window: a spin",
        worst.1,
        worst.0 * 100.0,
        WINDOW.as_millis()
    );
    assert!(
        gap < 0.15,
        "the control loop stalled: {:.1} ms between two steps (period 100 ms)",
        gap * 1e3
    );
}
