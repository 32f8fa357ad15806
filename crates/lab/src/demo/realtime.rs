//! What real time the demo's processes ran with, as the kernel reports it (the emulator's
//! threads and each agent's), beside each agent's steady-state latency: a demo on a busy
//! machine says whether it measured the agent or the scheduler.

use latency_hist::log::{Log, Window, merge_stages};
use spfc_hal::rt::{ThreadSched, thread_scheds};
use spfc_logs::stages as tags;
use std::path::Path;

/// The emulator's and the agents' thread scheduling, read from /proc while they run.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub lab_emu: Vec<ThreadSched>,
    /// (agent id, its threads).
    pub agents: Vec<(u32, Vec<ThreadSched>)>,
}

impl Snapshot {
    pub fn take(emu_pid: u32, agents: &[(u32, u32)]) -> Snapshot {
        Snapshot {
            lab_emu: thread_scheds(emu_pid),
            agents: agents
                .iter()
                .map(|&(id, pid)| (id, thread_scheds(pid)))
                .collect(),
        }
    }
}

fn threads_json(t: &[ThreadSched]) -> serde_json::Value {
    serde_json::json!(
        t.iter()
            .map(|t| serde_json::json!({"thread": t.name, "fifo": t.fifo, "cpus": t.cpus}))
            .collect::<Vec<_>>()
    )
}

/// One line per process: `name: thread p [on CPU c], ...` (normal-priority threads counted).
/// A thread's CPUs are named where they differ from a normal-priority thread's (pinned).
fn line(name: &str, t: &[ThreadSched]) -> String {
    let free = t.iter().find(|t| t.fifo.is_none()).map(|t| t.cpus.as_str());
    let fifo: Vec<String> = t
        .iter()
        .filter_map(|t| {
            let on = if free.is_some_and(|f| f != t.cpus) {
                format!(" on CPU {}", t.cpus)
            } else {
                String::new()
            };
            t.fifo.map(|p| format!("{} {p}{on}", t.name))
        })
        .collect();
    let normal = t.iter().filter(|t| t.fifo.is_none()).count();
    if fifo.is_empty() {
        format!("{name}: no SCHED_FIFO thread ({normal} normal)")
    } else {
        format!("{name}: SCHED_FIFO {} (+{normal} normal)", fifo.join(", "))
    }
}

/// p99 in µs of `tag` in an agent's latency log, intervals from `from_s` (agent time) on.
fn p99_us(log: &Log, tag: &str, from_s: f64) -> Option<f64> {
    let w = Window {
        from_s: Some(from_s),
        to_s: None,
    };
    merge_stages([log], w)
        .into_iter()
        .find(|(t, _)| t == tag)
        .filter(|(_, h)| !h.is_empty())
        .map(|(_, h)| h.value_at_quantile(0.99) as f64 / 1e3)
}

/// metrics.json's `"realtime"` and the lines the demo prints: per agent its scheduling and
/// e2e, pose age and jitter p99 from `steady_from_s` (its own clock) on.
pub fn report(snap: &Snapshot, out: &Path, steady_from_s: f64) -> (serde_json::Value, String) {
    let mut text = format!(
        "real time ({}):\n  {}\n",
        "kernel's view during the run",
        line("lab-emu", &snap.lab_emu)
    );
    let agents: Vec<serde_json::Value> = snap
        .agents
        .iter()
        .map(|(id, threads)| {
            let log = Log::read(&out.join(format!("agent{id}/{}", tags::LOG_FILE_NAME))).ok();
            let p = |tag| log.as_ref().and_then(|l| p99_us(l, tag, steady_from_s));
            let (e2e, age, jitter) = (p(tags::E2E), p(tags::POSE_AGE), p(tags::JITTER));
            let us = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.0} µs"));
            // The steps that waited for a frame that did not come (the pose-age tail).
            let missed = std::fs::read_to_string(out.join(format!("agent{id}/summary.json")))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["frames_missed"].as_u64());
            text.push_str(&format!(
                "  {}; steady p99: e2e {}, pose age {}, jitter {}; frames missed {}\n",
                line(&format!("agent{id}"), threads),
                us(e2e),
                us(age),
                us(jitter),
                missed.map_or("-".into(), |m| m.to_string())
            ));
            serde_json::json!({
                "id": id,
                "threads": threads_json(threads),
                "steady_from_s": steady_from_s,
                "e2e_p99_us": e2e,
                "pose_age_p99_us": age,
                "jitter_p99_us": jitter,
                "frames_missed": missed,
            })
        })
        .collect();
    (
        serde_json::json!({"lab_emu": threads_json(&snap.lab_emu), "agents": agents}),
        text,
    )
}
