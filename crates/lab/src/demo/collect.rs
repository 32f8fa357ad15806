//! Reading a demo run back: the emulator's ground truth per robot, and each agent's
//! telemetry for saturation counts.

use crate::metrics::{Sample, Trace};
use crate::scenario::Scenario;
use spfc_core::mpc::MpcParams;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Truth rows per robot (1-based robot index → samples), decimated to `every` rows.
pub fn truth(file: &Path, robots: usize, every: usize) -> Vec<Vec<Sample>> {
    let mut out = vec![Vec::new(); robots];
    let mut seen = vec![0usize; robots];
    let text = std::fs::read_to_string(file).unwrap_or_default();
    for row in text.lines().skip(1).filter_map(lab_emu::truth::Row::parse) {
        let (t, r, x, y, th, v) = (row.t, row.robot, row.x, row.y, row.theta, row.v);
        if r == 0 || r > robots {
            continue;
        }
        seen[r - 1] += 1;
        if seen[r - 1].is_multiple_of(every.max(1)) {
            out[r - 1].push(Sample {
                t,
                x,
                y,
                theta: th,
                v,
            });
        }
    }
    out
}

/// The last `n` bytes of a file as text (progress reading without re-reading the whole log).
pub fn tail(file: &Path, n: u64) -> String {
    let Ok(mut f) = std::fs::File::open(file) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let _ = f.seek(SeekFrom::Start(len.saturating_sub(n)));
    let mut s = String::new();
    let _ = f.read_to_string(&mut s);
    s
}

/// Status column of the newest complete telemetry row.
pub fn last_status(telemetry: &Path) -> Option<String> {
    let t = tail(telemetry, 4096);
    let line = t.lines().rev().find(|l| l.split(',').count() >= 17)?;
    line.split(',').nth(15).map(str::to_string)
}

/// Data rows (header excluded) of a telemetry CSV; 0 when it is missing.
pub fn rows(telemetry: &Path) -> usize {
    std::fs::read_to_string(telemetry)
        .map(|t| t.lines().skip(1).filter(|l| !l.is_empty()).count())
        .unwrap_or(0)
}

/// (control steps, steps with any input at a bound) from an agent's telemetry.
pub fn saturation(telemetry: &Path, p: &MpcParams) -> (u64, u64) {
    let text = std::fs::read_to_string(telemetry).unwrap_or_default();
    let (mut n, mut sat) = (0, 0);
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 17 || !matches!(f[15], "tracking" | "fallback") {
            continue;
        }
        let (Ok(v), Ok(w)) = (f[7].parse::<f64>(), f[8].parse::<f64>()) else {
            continue;
        };
        n += 1;
        if at_bound(v, w, p) {
            sat += 1;
        }
    }
    (n, sat)
}

/// Whether a command (v m/s, w rad/s) is at one of the MPC's input bounds (a wheel's speed
/// limit included), to 0.1 mm/s.
pub fn at_bound(v: f64, w: f64, p: &MpcParams) -> bool {
    let eps = 1e-4;
    let wheel = (v.abs() + w.abs() * p.wheel_base / 2.0)
        >= p.wheel_speed_max.map_or(f64::INFINITY, |m| m - eps);
    v >= p.v_max - eps || v <= p.v_min + eps || w >= p.w_max - eps || w <= p.w_min + eps || wheel
}

/// Metrics traces for every formation member from a finished run in `out`.
pub fn traces(s: &Scenario, out: &Path, params: &MpcParams) -> Vec<Trace> {
    let n = s.formation.members().len();
    let truth = truth(&out.join("truth.csv"), n, 4);
    s.formation
        .members()
        .iter()
        .zip(truth)
        .map(|(m, samples)| {
            let (steps, saturated_steps) =
                saturation(&out.join(format!("agent{}/telemetry.csv", m.id)), params);
            Trace {
                id: m.id,
                ds: m.delta_s,
                ey_ref: m.ey_ref,
                samples,
                steps,
                saturated_steps,
            }
        })
        .collect()
}

/// Per-agent time series for the plots from each agent's telemetry (control rate; time on the
/// agent's own clock, shifted so the synchronised start is 0).
pub fn series(s: &Scenario, out: &Path) -> Vec<crate::plots::Series> {
    s.formation
        .members()
        .iter()
        .map(|m| {
            let text = std::fs::read_to_string(out.join(format!("agent{}/telemetry.csv", m.id)))
                .unwrap_or_default();
            let rows: Vec<Vec<&str>> = text
                .lines()
                .skip(1)
                .map(|l| l.split(',').collect())
                .filter(|f: &Vec<&str>| f.len() >= 17)
                .collect();
            let t0 = rows
                .iter()
                .find(|f| matches!(f[15], "tracking" | "fallback" | "aligning"))
                .and_then(|f| f[0].parse::<f64>().ok())
                .unwrap_or(0.0);
            let points = rows
                .iter()
                .filter(|f| f[15] != "waiting_for_start" && f[15] != "waiting_for_pose")
                .filter_map(|f| {
                    let p = |i: usize| f[i].parse::<f64>().ok().filter(|x| x.is_finite());
                    Some(crate::plots::Point {
                        t: p(0)? - t0,
                        ey: p(5)? - m.ey_ref,
                        epsi: p(6)?,
                        v: p(7)?,
                        w: p(8)?,
                        formation_error: p(12).unwrap_or(f64::NAN),
                    })
                })
                .collect();
            crate::plots::Series { id: m.id, points }
        })
        .collect()
}
