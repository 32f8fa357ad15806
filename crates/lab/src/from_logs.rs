//! Metrics from the agents' own logs, for runs without a ground truth (a real lab): each
//! agent's `telemetry.csv` poses (the mocap pose each control step used) stand in for the
//! truth, put on one clock by the Unix time its `run.mcap` says the agent's clock started at,
//! split per plan (one synchronised start = one run), and judged by the same
//! [`metrics::compute`] the demo and the simulator use.
//!
//! What the logs do not hold comes from the scenario given: the path each plan drove, the
//! formation's slots, the MPC limits (saturation counts) and `formed_after`.

use crate::metrics::{self, Hold, Metrics, Sample, Trace};
use crate::plots::{Point, Series};
use crate::scenario::Scenario;
use spfc_core::control::Reason;
use spfc_core::telemetry::Row;
use std::path::{Path, PathBuf};

/// One agent's log folder, read.
pub struct AgentLog {
    pub id: u32,
    pub dir: PathBuf,
    /// Unix time (ns) of the agent's t = 0 (`run.mcap`'s `spfc.run` metadata).
    pub started_unix_ns: u64,
    pub rows: Vec<Row>,
}

/// The `spfc.run` metadata of `run.mcap`: (agent id, started_unix_ns).
fn run_metadata(file: &Path) -> Result<(u32, u64), String> {
    let bytes = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let reader = mcap::read::LinearReader::new_with_options(
        &bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| format!("{}: {e}", file.display()))?;
    for rec in reader {
        // The reader repeats its error for ever: a damaged or torn recording ends the search
        // (what came before the damage was read).
        let m = match rec {
            Ok(mcap::records::Record::Metadata(m)) => m,
            Ok(_) => continue,
            Err(_) => break,
        };
        if m.name == "spfc.run" {
            let get = |k: &str| m.metadata.get(k).and_then(|v| v.parse::<u64>().ok());
            if let (Some(agent), Some(start)) = (get("agent"), get("started_unix_ns")) {
                return Ok((agent as u32, start));
            }
        }
    }
    Err(format!(
        "{}: no spfc.run metadata (agent, started_unix_ns)",
        file.display()
    ))
}

impl AgentLog {
    /// Read `dir/telemetry.csv` and `dir/run.mcap`.
    pub fn read(dir: &Path) -> Result<AgentLog, String> {
        let (id, started_unix_ns) = run_metadata(&dir.join("run.mcap"))?;
        let file = dir.join("telemetry.csv");
        let text =
            std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        let mut rows = Vec::new();
        for (i, line) in text.lines().enumerate().skip(1) {
            if line.is_empty() {
                continue;
            }
            // The last line of a log cut short (power lost) may be half written.
            match Row::parse(line) {
                Ok(r) => rows.push(r),
                Err(e) if i + 1 < text.lines().count() => {
                    return Err(format!("{}:{}: {e}", file.display(), i + 1));
                }
                Err(_) => {}
            }
        }
        Ok(AgentLog {
            id,
            dir: dir.to_path_buf(),
            started_unix_ns,
            rows,
        })
    }

    /// The Unix time (ns) of row `r`.
    fn unix_ns(&self, r: &Row) -> f64 {
        self.started_unix_ns as f64 + r.t * 1e9
    }

    /// The Unix times (ns) at which this agent began driving a plan: a step that drives after
    /// one that waited for the start (or formed into its slot, or had no pose or base yet).
    pub fn starts(&self) -> Vec<f64> {
        let waiting = |r: &Row| {
            matches!(
                r.reason,
                Reason::WaitingForStart
                    | Reason::Forming
                    | Reason::WaitingForPose
                    | Reason::BasePaused
                    | Reason::EndOfPath
            )
        };
        let driving = |r: &Row| matches!(r.reason, Reason::Tracking | Reason::Aligning);
        self.rows
            .windows(2)
            .filter(|w| waiting(&w[0]) && driving(&w[1]))
            .map(|w| self.unix_ns(&w[1]))
            .collect()
    }
}

/// The agent log folders among `dirs`: each folder holding `telemetry.csv` and `run.mcap`, or
/// the `agent*/` folders inside one that does not (a demo's output, or a lab's logs gathered as
/// `LAB/agentN/`).
pub fn agent_dirs(dirs: &[PathBuf]) -> Vec<PathBuf> {
    let is_log = |d: &Path| d.join("telemetry.csv").is_file() && d.join("run.mcap").is_file();
    let mut out = Vec::new();
    for d in dirs {
        if is_log(d) {
            out.push(d.clone());
            continue;
        }
        let mut inner: Vec<PathBuf> = std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("agent"))
                    && is_log(p)
            })
            .collect();
        inner.sort();
        out.extend(inner);
    }
    out
}

/// One run of the logs: one plan, from its synchronised start to the next one.
pub struct LogRun {
    /// The start (Unix ns): the earliest agent's.
    pub start_unix_ns: f64,
    pub metrics: Metrics,
    /// Each agent's poses and control steps in the run, on a clock whose 0 is its start (for
    /// the plots).
    pub traces: Vec<Trace>,
    pub series: Vec<Series>,
}

/// Split `logs` per plan and compute each run's metrics against `sc`'s path and formation.
/// A run's k-th start is each agent's k-th start; the run lasts until the next start (or the
/// logs' end). Agents not in the formation are an error naming them.
pub fn runs(sc: &Scenario, logs: &[AgentLog]) -> Result<Vec<LogRun>, String> {
    for l in logs {
        if sc.formation.member(l.id).is_none() {
            return Err(format!(
                "{}: agent {} is not in formation {:?}",
                l.dir.display(),
                l.id,
                sc.formation.name
            ));
        }
    }
    let starts: Vec<Vec<f64>> = logs.iter().map(AgentLog::starts).collect();
    let n = starts.iter().map(Vec::len).min().unwrap_or(0);
    if n == 0 {
        return Err(
            "no synchronised start in the logs (no agent went from waiting to driving)".into(),
        );
    }
    let params = crate::sim::agent_config(sc, logs[0].id)
        .map_err(|e| e.to_string())?
        .mpc_params();
    // Fault times count from the start, which is each run's t = 0.
    let hold = sc.faults.iter().find(|f| f.kind == "hold").map(|f| Hold {
        agent: f.agent,
        from_s: f.from,
        to_s: f.to,
    });
    let mut out = Vec::new();
    for k in 0..n {
        let start = starts.iter().map(|s| s[k]).fold(f64::INFINITY, f64::min);
        let end = starts
            .iter()
            .filter_map(|s| s.get(k + 1))
            .fold(f64::INFINITY, |a, b| a.min(*b));
        let traces: Vec<Trace> = logs
            .iter()
            .map(|l| trace(sc, l, &params, start, end))
            .collect();
        let metrics = metrics::compute(&sc.name, &sc.path, &traces, 0.0, sc.formed_after, hold);
        let series = logs.iter().map(|l| steps(sc, l, start, end)).collect();
        out.push(LogRun {
            start_unix_ns: start,
            metrics,
            traces,
            series,
        });
    }
    Ok(out)
}

/// Agent `l`'s control steps from `from` up to `to` (Unix ns) while it drove or formed, as the
/// plots take them.
fn steps(sc: &Scenario, l: &AgentLog, from: f64, to: f64) -> Series {
    let ey_ref = sc.formation.member(l.id).map_or(0.0, |m| m.ey_ref);
    Series {
        id: l.id,
        points: l
            .rows
            .iter()
            .filter(|r| {
                let t = l.unix_ns(r);
                t >= from - BEFORE_NS
                    && t < to
                    && !matches!(r.reason, Reason::WaitingForStart | Reason::WaitingForPose)
                    && r.ey.is_finite()
            })
            .map(|r| Point {
                t: (l.unix_ns(r) - from) / 1e9,
                ey: r.ey - ey_ref,
                epsi: r.epsi,
                v: r.v,
                w: r.w,
                formation_error: r.formation_error,
            })
            .collect(),
    }
}

/// How long before a start a run's poses begin (ns): the forming phase since the plan arrived.
const BEFORE_NS: f64 = 30e9;

/// Agent `l`'s poses from `from` up to `to` (Unix ns), on a clock whose 0 is `from`, with the
/// speed between successive poses; its control steps and those with an input at a bound.
fn trace(sc: &Scenario, l: &AgentLog, p: &spfc_core::mpc::MpcParams, from: f64, to: f64) -> Trace {
    let m = sc.formation.member(l.id);
    let rows: Vec<&Row> = l
        .rows
        .iter()
        .filter(|r| {
            let t = l.unix_ns(r);
            t >= from - BEFORE_NS && t < to && r.x.is_finite() && r.y.is_finite()
        })
        .collect();
    let mut samples: Vec<Sample> = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let v = match i.checked_sub(1).map(|j| rows[j]) {
            Some(q) if r.t > q.t => (r.x - q.x).hypot(r.y - q.y) / (r.t - q.t),
            _ => 0.0,
        };
        samples.push(Sample {
            t: (l.unix_ns(r) - from) / 1e9,
            x: r.x,
            y: r.y,
            theta: r.theta,
            v,
        });
    }
    let steps: Vec<&&Row> = rows
        .iter()
        .filter(|r| l.unix_ns(r) >= from && matches!(r.reason, Reason::Tracking | Reason::Fallback))
        .collect();
    let saturated = steps
        .iter()
        .filter(|r| crate::demo::collect::at_bound(r.v, r.w, p))
        .count();
    Trace {
        id: l.id,
        ds: m.map_or(0.0, |m| m.delta_s),
        ey_ref: m.map_or(0.0, |m| m.ey_ref),
        samples,
        steps: steps.len() as u64,
        saturated_steps: saturated as u64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A damaged recording (bytes from outside the process) is an error, not a hang.
    #[test]
    fn a_damaged_recording_is_refused_promptly() {
        let dir = std::env::temp_dir().join(format!("spfc-damaged-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("run.mcap");
        let mut junk = b"\x89MCAP0\r\n".to_vec();
        junk.extend((0..200u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
        for bytes in [junk.clone(), junk[..8].to_vec(), b"not an mcap".to_vec()] {
            std::fs::write(&f, &bytes).unwrap();
            // On a thread of its own, so a reader that loops fails the test instead of hanging it.
            let (tx, rx) = std::sync::mpsc::channel();
            let g = f.clone();
            std::thread::spawn(move || tx.send(run_metadata(&g).is_err()));
            let refused = rx.recv_timeout(std::time::Duration::from_secs(5));
            assert_eq!(
                refused,
                Ok(true),
                "{} bytes: refused within 5 s",
                bytes.len()
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn row(t: f64, x: f64, reason: Reason) -> Row {
        Row {
            t,
            x,
            y: 0.0,
            theta: 0.0,
            s: x,
            ey: 0.0,
            epsi: 0.0,
            v: 0.2,
            w: 0.0,
            sdot_ref: 0.2,
            neighbours: 2,
            degraded: false,
            formation_error: 0.0,
            solve_us: 10.0,
            pose_age_ms: 1.0,
            reason,
            mpc: None,
            sdot: 0.2,
            beta: 0.0,
        }
    }

    #[test]
    fn each_go_after_a_wait_is_a_start_on_the_unix_clock() {
        use Reason::*;
        let reasons = [
            WaitingForPose,
            WaitingForStart,
            Forming,
            Tracking,
            Tracking,
            Fallback,
            Tracking,
            EndOfPath,
            EndOfPath,
            WaitingForStart,
            Aligning,
            Tracking,
            Isolated,
            Tracking,
        ];
        let log = AgentLog {
            id: 1,
            dir: PathBuf::new(),
            started_unix_ns: 1_000_000_000_000,
            rows: reasons
                .iter()
                .enumerate()
                .map(|(i, r)| row(i as f64 * 0.1, 0.0, *r))
                .collect(),
        };
        // Row 3 (t = 0.3 s) after forming, row 10 (t = 1.0 s) after the second wait; a
        // fallback or an isolated step in between is no new plan.
        let starts = log.starts();
        assert_eq!(starts.len(), 2, "{starts:?}");
        assert!((starts[0] - (1e12 + 0.3e9)).abs() < 1.0);
        assert!((starts[1] - (1e12 + 1.0e9)).abs() < 1.0);
    }

    #[test]
    fn a_run_takes_the_poses_from_its_start_to_the_next_with_their_speed() {
        let sc = Scenario::load(&crate::scenario::resolve("triangle")).unwrap();
        let log = AgentLog {
            id: 2,
            dir: PathBuf::new(),
            started_unix_ns: 0,
            // 0.02 m per 0.1 s: 0.2 m/s.
            rows: (0..50)
                .map(|i| row(i as f64 * 0.1, i as f64 * 0.02, Reason::Tracking))
                .collect(),
        };
        let p = crate::sim::agent_config(&sc, 2).unwrap().mpc_params();
        let tr = trace(&sc, &log, &p, 1.0e9, 3.0e9);
        // Rows from 30 s before the start up to the next start: t = 0.0 … 2.9 s, on a clock
        // whose 0 is the start.
        assert_eq!(tr.samples.len(), 30);
        assert!((tr.samples[0].t + 1.0).abs() < 1e-9);
        assert!((tr.samples[29].t - 1.9).abs() < 1e-9);
        assert!(tr.samples[1..].iter().all(|s| (s.v - 0.2).abs() < 1e-9));
        // Agent 2's slot in the triangle.
        assert_eq!((tr.ds, tr.ey_ref), (-0.6, 0.25));
        // Steps from the start on: t = 1.0 … 2.9 s.
        assert_eq!(tr.steps, 20);
    }
}
