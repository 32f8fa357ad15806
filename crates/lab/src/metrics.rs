//! Formation metrics from ground-truth traces (docs/concepts/method.md §8): path error, heading error,
//! formation error along the path and in the plane, saturation, time to finish, and for the
//! failure scenario how the others wait and how fast the held agent rejoins. Pure: traces in,
//! numbers out; the simulator and the demo both call it.

use serde::Serialize;
use spfc_core::path::{Path, Pose2};
use spfc_core::spatial::{Tracker, TrackerSettings, point_at};

/// One ground-truth sample of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Actual linear speed (m/s).
    pub v: f64,
}

/// One robot's run: its slot and its truth samples (time ascending).
#[derive(Debug, Clone)]
pub struct Trace {
    pub id: u32,
    /// Slot along the path relative to agent 1 (m, ≤ 0).
    pub ds: f64,
    pub ey_ref: f64,
    pub samples: Vec<Sample>,
    /// Control steps, and those with any input at a bound.
    pub steps: u64,
    pub saturated_steps: u64,
}

/// The agent-3-held-still experiment's window.
#[derive(Debug, Clone, Copy)]
pub struct Hold {
    pub agent: u32,
    pub from_s: f64,
    pub to_s: f64,
}

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Errors {
    pub ey_max_m: f64,
    pub ey_rms_m: f64,
    pub epsi_max_deg: f64,
    pub formation_path_max_m: f64,
    pub formation_plane_max_m: f64,
}

impl Errors {
    fn worst(&mut self, o: &Errors) {
        self.ey_max_m = self.ey_max_m.max(o.ey_max_m);
        self.ey_rms_m = self.ey_rms_m.max(o.ey_rms_m);
        self.epsi_max_deg = self.epsi_max_deg.max(o.epsi_max_deg);
        self.formation_path_max_m = self.formation_path_max_m.max(o.formation_path_max_m);
        self.formation_plane_max_m = self.formation_plane_max_m.max(o.formation_plane_max_m);
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AgentMetrics {
    pub id: u32,
    #[serde(flatten)]
    pub formed: Errors,
    pub all: Errors,
    pub saturated_fraction: f64,
    /// First time the robot was within 2 cm of its stopping point (the path end plus its slot
    /// offset Δs ≤ 0), if it got there.
    pub finished_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct FailureMetrics {
    /// Fastest any other robot moved from 2 s after the hold began until its end (m/s).
    pub hold_max_speed_mps: f64,
    /// Time from the release until the held robot is within 2 cm of its slot and stays there
    /// for 2 s (s).
    pub rejoin_s: Option<f64>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Metrics {
    pub scenario: String,
    pub agents: usize,
    pub formed_after_s: f64,
    pub duration_s: f64,
    pub worst_formed: Errors,
    pub worst_all: Errors,
    pub saturated_fraction: f64,
    pub time_to_finish_s: Option<f64>,
    pub per_agent: Vec<AgentMetrics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<FailureMetrics>,
    /// How much the commands chatter, from the control steps (the simulator fills it; a run
    /// made from traces alone has none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chatter: Option<Chatter>,
}

/// Chatter: the RMS of the change from one control period to the next of the ṡ_ref the MPC
/// tracked on its first step, and of the commanded v, per agent over its consecutive MPC steps
/// after the start; the worst agent's.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Chatter {
    pub sdot_ref_rms_mps: f64,
    pub v_rms_mps: f64,
}

/// One agent's chatter, accumulated step by step.
#[derive(Debug, Clone, Copy, Default)]
pub struct ChatterSum {
    prev: Option<(f64, f64)>,
    sq: (f64, f64),
    n: usize,
}

impl ChatterSum {
    /// One control step: `Some((ṡ_ref, v))` when the MPC ran, `None` breaks the chain.
    pub fn step(&mut self, x: Option<(f64, f64)>) {
        let x = x.filter(|(r, v)| r.is_finite() && v.is_finite());
        if let (Some(p), Some(x)) = (self.prev, x) {
            self.sq.0 += (x.0 - p.0).powi(2);
            self.sq.1 += (x.1 - p.1).powi(2);
            self.n += 1;
        }
        self.prev = x;
    }

    /// (RMS Δṡ_ref, RMS Δv), 0 with fewer than two consecutive steps.
    pub fn rms(&self) -> (f64, f64) {
        if self.n == 0 {
            return (0.0, 0.0);
        }
        let n = self.n as f64;
        ((self.sq.0 / n).sqrt(), (self.sq.1 / n).sqrt())
    }

    /// The worst agent's chatter.
    pub fn worst<'a>(sums: impl IntoIterator<Item = &'a ChatterSum>) -> Chatter {
        sums.into_iter().fold(Chatter::default(), |c, s| {
            let (r, v) = s.rms();
            Chatter {
                sdot_ref_rms_mps: c.sdot_ref_rms_mps.max(r),
                v_rms_mps: c.v_rms_mps.max(v),
            }
        })
    }
}

/// Spatial state of one sample: (t, s, e_y, e_ψ, x, y, v).
type Sp = (f64, f64, f64, f64, f64, f64, f64);

fn spatial(path: &Path, tr: &Trace) -> Vec<Sp> {
    let mut t = Tracker::new(TrackerSettings::default());
    tr.samples
        .iter()
        .filter_map(|s| {
            let sp = t.update(path, Pose2::new(s.x, s.y, s.theta))?;
            Some((s.t, sp.s, sp.ey, sp.epsi, s.x, s.y, s.v))
        })
        .collect()
}

/// Linear interpolation of the leader's s at time t (clamped to its first/last sample).
fn s_at(lead: &[Sp], t: f64) -> Option<f64> {
    let i = lead.partition_point(|p| p.0 < t);
    match (i.checked_sub(1).and_then(|j| lead.get(j)), lead.get(i)) {
        (Some(a), Some(b)) if b.0 > a.0 => Some(a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)),
        (_, Some(b)) => Some(b.1),
        (Some(a), None) => Some(a.1),
        _ => None,
    }
}

/// Plane slot error of a robot at `p` whose slot is `ds`, `ey_ref` behind a leader at `s1`.
fn plane_error(path: &Path, s1: f64, ds: f64, ey_ref: f64, x: f64, y: f64) -> f64 {
    let (sx, sy) = point_at(path, s1 + ds, ey_ref);
    (x - sx).hypot(y - sy)
}

/// Compute the metrics. `start_s` is when the formation started moving; "formed" means from
/// `start_s + formed_after_s` on. Errors are measured while the robot is on the path
/// (0 ≤ s ≤ length) and, for formation errors, while the leader is too.
///
/// Long on purpose: one pass over the traces computes every figure of the thesis's tables side
/// by side, with the same windows; the figures' definitions read together.
pub fn compute(
    scenario: &str,
    path: &Path,
    traces: &[Trace],
    start_s: f64,
    formed_after_s: f64,
    hold: Option<Hold>,
) -> Metrics {
    let sp: Vec<Vec<Sp>> = traces.iter().map(|t| spatial(path, t)).collect();
    let lead_idx = traces.iter().position(|t| t.ds == 0.0).unwrap_or(0);
    let lead = &sp[lead_idx];
    let lead_end = lead
        .iter()
        .find(|p| p.1 >= path.length() - 0.02)
        .map(|p| p.0);
    let formed_from = start_s + formed_after_s;
    let mut per_agent = Vec::new();
    let (mut worst_formed, mut worst_all) = (Errors::default(), Errors::default());
    let (mut steps, mut sat) = (0u64, 0u64);
    for (tr, s) in traces.iter().zip(&sp) {
        let mut e = [Errors::default(), Errors::default()];
        let mut sq = [(0.0, 0usize), (0.0, 0usize)];
        for p in s
            .iter()
            .filter(|p| p.0 >= start_s && p.1 >= 0.0 && p.1 <= path.length())
        {
            let ey = (p.2 - tr.ey_ref).abs();
            let epsi = p.3.abs().to_degrees();
            // Formation errors only while the leader is still on the path.
            let form = match s_at(lead, p.0) {
                Some(s1) if lead_end.is_none_or(|te| p.0 < te) && s1 + tr.ds >= 0.0 => Some((
                    ((p.1 - s1) - tr.ds).abs(),
                    plane_error(path, s1, tr.ds, tr.ey_ref, p.4, p.5),
                )),
                _ => None,
            };
            for (k, applies) in [(0, p.0 >= formed_from), (1, true)] {
                if !applies {
                    continue;
                }
                e[k].ey_max_m = e[k].ey_max_m.max(ey);
                e[k].epsi_max_deg = e[k].epsi_max_deg.max(epsi);
                sq[k].0 += ey * ey;
                sq[k].1 += 1;
                if let Some((fp, fpl)) = form {
                    e[k].formation_path_max_m = e[k].formation_path_max_m.max(fp);
                    e[k].formation_plane_max_m = e[k].formation_plane_max_m.max(fpl);
                }
            }
        }
        for k in 0..2 {
            e[k].ey_rms_m = if sq[k].1 > 0 {
                (sq[k].0 / sq[k].1 as f64).sqrt()
            } else {
                0.0
            };
        }
        worst_formed.worst(&e[0]);
        worst_all.worst(&e[1]);
        steps += tr.steps;
        sat += tr.saturated_steps;
        per_agent.push(AgentMetrics {
            id: tr.id,
            formed: e[0],
            all: e[1],
            saturated_fraction: if tr.steps > 0 {
                tr.saturated_steps as f64 / tr.steps as f64
            } else {
                0.0
            },
            // Within 2 cm of where this robot stops: the path end, less its slot offset.
            finished_s: s
                .iter()
                .find(|p| p.1 >= path.length() + tr.ds.min(0.0) - 0.02)
                .map(|p| p.0 - start_s),
        });
    }
    let failure = hold.map(|h| {
        let mut vmax: f64 = 0.0;
        for (tr, s) in traces.iter().zip(&sp) {
            if tr.id == h.agent {
                continue;
            }
            for p in s.iter().filter(|p| p.0 >= h.from_s + 2.0 && p.0 <= h.to_s) {
                vmax = vmax.max(p.6.abs());
            }
        }
        let rejoin = traces.iter().position(|t| t.id == h.agent).and_then(|i| {
            let tr = &traces[i];
            let s = &sp[i];
            // The first time after the release that the robot is within 2 cm of its slot and
            // stays there for 2 s (or until the leader finishes).
            let mut inside_since: Option<f64> = None;
            let mut rejoined = None;
            for p in s.iter().filter(|p| p.0 >= h.to_s) {
                let Some(s1) = s_at(lead, p.0) else { continue };
                if lead_end.is_some_and(|te| p.0 >= te) {
                    rejoined = inside_since.map(|t| t - h.to_s);
                    break;
                }
                if plane_error(path, s1, tr.ds, tr.ey_ref, p.4, p.5) <= 0.02 {
                    let since = *inside_since.get_or_insert(p.0);
                    if p.0 - since >= 2.0 {
                        rejoined = Some(since - h.to_s);
                        break;
                    }
                } else {
                    inside_since = None;
                }
            }
            rejoined
        });
        FailureMetrics {
            hold_max_speed_mps: vmax,
            rejoin_s: rejoin,
        }
    });
    let t_end = traces
        .iter()
        .filter_map(|t| t.samples.last().map(|s| s.t))
        .fold(start_s, f64::max);
    let finish = per_agent
        .iter()
        .map(|a| a.finished_s)
        .collect::<Option<Vec<f64>>>()
        .map(|v| v.into_iter().fold(0.0, f64::max));
    Metrics {
        scenario: scenario.into(),
        agents: traces.len(),
        formed_after_s,
        duration_s: t_end - start_s,
        worst_formed,
        worst_all,
        saturated_fraction: if steps > 0 {
            sat as f64 / steps as f64
        } else {
            0.0
        },
        time_to_finish_s: finish,
        per_agent,
        failure,
        chatter: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> Path {
        Path::from_pieces(Pose2::default(), &[(10.0, 0.0)]).unwrap()
    }

    /// A robot moving along y = lane at 0.2 m/s starting at x0, sampled at 10 Hz for 20 s.
    fn trace(id: u32, ds: f64, ey_ref: f64, x0: f64, lane: f64) -> Trace {
        let samples = (0..200)
            .map(|k| {
                let t = k as f64 * 0.1;
                Sample {
                    t,
                    x: x0 + 0.2 * t,
                    y: lane,
                    theta: 0.0,
                    v: 0.2,
                }
            })
            .collect();
        Trace {
            id,
            ds,
            ey_ref,
            samples,
            steps: 200,
            saturated_steps: 10,
        }
    }

    #[test]
    fn perfect_formation_has_zero_error_and_offsets_show_exactly() {
        let path = straight();
        // Agent 2 is 3 cm too far left and 5 cm too far behind its slot (−0.6 m, +0.25 m).
        let traces = [
            trace(1, 0.0, 0.0, 1.0, 0.0),
            trace(2, -0.6, 0.25, 1.0 - 0.65, 0.28),
        ];
        let m = compute("t", &path, &traces, 0.0, 5.0, None);
        assert!(m.per_agent[0].formed.ey_max_m < 1e-12);
        let a2 = &m.per_agent[1];
        assert!((a2.formed.ey_max_m - 0.03).abs() < 1e-9, "{a2:?}");
        assert!((a2.formed.ey_rms_m - 0.03).abs() < 1e-9);
        assert!((a2.formed.formation_path_max_m - 0.05).abs() < 1e-9);
        // Plane: hypot(0.05, 0.03).
        assert!((a2.formed.formation_plane_max_m - 0.05f64.hypot(0.03)).abs() < 1e-9);
        assert!((m.saturated_fraction - 0.05).abs() < 1e-12);
        assert_eq!(m.worst_formed, a2.formed);
    }

    #[test]
    fn chatter_is_the_rms_of_consecutive_changes_and_gaps_break_the_chain() {
        // Agent A: ṡ_ref 0.2, 0.21, 0.19 and v 0.2, 0.2, 0.23: Δ = (0.01, −0.02), (0, 0.03).
        let mut a = ChatterSum::default();
        for x in [(0.2, 0.2), (0.21, 0.2), (0.19, 0.23)] {
            a.step(Some(x));
        }
        let (r, v) = a.rms();
        assert!((r - (0.0005f64 / 2.0).sqrt()).abs() < 1e-12, "{r}");
        assert!((v - (0.0009f64 / 2.0).sqrt()).abs() < 1e-12, "{v}");
        // Agent B: a step without the MPC between two equal ones: no change counted.
        let mut b = ChatterSum::default();
        b.step(Some((0.2, 0.2)));
        b.step(None);
        b.step(Some((0.5, 0.5)));
        b.step(Some((0.5, 0.5)));
        assert_eq!(b.rms(), (0.0, 0.0));
        let w = ChatterSum::worst([&a, &b]);
        assert_eq!((w.sdot_ref_rms_mps, w.v_rms_mps), a.rms());
    }

    #[test]
    fn hold_window_measures_others_speed_and_rejoin() {
        let path = straight();
        let lead = trace(1, 0.0, 0.0, 1.0, 0.0);
        // Agent 3: 10 cm behind its slot until t = 12 s, then exactly in it.
        let mut held = trace(3, -0.6, 0.0, 0.4 - 0.1, 0.0);
        for s in &mut held.samples {
            if s.t >= 12.0 {
                s.x += 0.1;
            }
        }
        let m = compute(
            "failure",
            &path,
            &[lead, held],
            0.0,
            5.0,
            Some(Hold {
                agent: 3,
                from_s: 5.0,
                to_s: 10.0,
            }),
        );
        let f = m.failure.unwrap();
        assert!((f.hold_max_speed_mps - 0.2).abs() < 1e-12);
        // Outside until t = 11.9 s, inside from 12.0 s on: 2.0 s after the release at 10 s.
        let r = f.rejoin_s.unwrap();
        assert!((r - 2.0).abs() < 1e-9, "{r}");
    }
}
