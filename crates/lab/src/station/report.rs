//! The agents' status reports at the station ([`spfc_wire::report`]): battery, OI mode,
//! control-step p99, neighbours heard, consensus loss, degraded and stalled — the table's
//! columns the consensus state message does not carry.

use super::live::{AgentView, Live, SILENT_AFTER_S};
use spfc_core::control::Reason;
use spfc_wire::report::{OiMode, Repr};
use std::time::Instant;

impl Live {
    /// An authentic status report; older or repeated ones (same epoch) are not news.
    pub fn report(&mut self, r: Repr, at: Instant) {
        if let Some(a) = self.agent_mut(r.agent) {
            if let Some((old, _)) = &a.report
                && old.epoch == r.epoch
                && r.sequence <= old.sequence
            {
                return;
            }
            a.report = Some((r, at));
        }
    }
}

/// A fresh report (heard within [`SILENT_AFTER_S`]) of `a`.
fn fresh(a: &AgentView, now: Instant) -> Option<Repr> {
    a.report
        .filter(|(_, t)| now.duration_since(*t).as_secs_f64() <= SILENT_AFTER_S)
        .map(|(r, _)| r)
}

/// The status shown: the state message's word, made `stalled` or `degraded` by a fresh
/// report. Faults and the operator's stop rank first; a stall before a missing neighbour (the
/// robot is held, the operator must look). An agent that reports but sends no state (a
/// restarted one without a path yet) is alive: `waiting`, not `silent`.
pub fn refine(word: &'static str, a: &AgentView, now: Instant) -> &'static str {
    let Some(r) = fresh(a, now) else {
        return word;
    };
    match word {
        "silent" | "unknown" => "waiting",
        "faulted" | "stopped" => word,
        _ if r.stalled => "stalled",
        _ if r.degraded => "degraded",
        _ => word,
    }
}

fn mode_name(m: OiMode) -> &'static str {
    match m {
        OiMode::Unknown => "unknown",
        OiMode::Off => "off",
        OiMode::Passive => "passive",
        OiMode::Safe => "safe",
        OiMode::Full => "full",
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The report's columns of one agent in `/api/state` (nulls before its first report).
pub fn columns(a: &AgentView, now: Instant) -> serde_json::Value {
    let Some((r, at)) = a.report else {
        return serde_json::json!({
            "battery_v": null, "charge_ah": null, "battery_pct": null, "oi_mode": null,
            "step_p99_us": null, "neighbours_heard": null, "neighbours_total": null,
            "consensus_accepted": null, "consensus_lost": null, "consensus_loss": null,
            "degraded": null, "stalled": null, "reason": null, "report_age": null,
        });
    };
    let pct = (r.capacity_ah > 0.0)
        .then(|| 100.0 * r.charge_ah / r.capacity_ah)
        .and_then(finite);
    let total = r.accepted + r.lost;
    serde_json::json!({
        "battery_v": finite(r.voltage_v), "charge_ah": finite(r.charge_ah), "battery_pct": pct,
        "oi_mode": mode_name(r.mode), "step_p99_us": finite(r.step_p99_us),
        "neighbours_heard": r.neighbours_heard, "neighbours_total": r.neighbours_total,
        "consensus_accepted": r.accepted, "consensus_lost": r.lost,
        "consensus_loss": if total > 0 { r.lost as f64 / total as f64 } else { 0.0 },
        "degraded": r.degraded, "stalled": r.stalled,
        "reason": Reason::from_code(r.reason).map_or_else(
            || if r.reason == 0 { "none".to_string() } else { format!("code {}", r.reason) },
            |x| x.as_str().to_string()),
        "report_age": now.duration_since(at).as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_core::formation::Formation;
    use spfc_wire::Key;
    use spfc_wire::message::{self, Status};

    fn rep(agent: u32, epoch: u64, sequence: u64) -> Repr {
        Repr {
            agent,
            epoch,
            sequence,
            sent_ns: 0,
            degraded: false,
            stalled: false,
            base_connected: true,
            mode: OiMode::Safe,
            voltage_v: 15.0,
            charge_ah: 1.5,
            capacity_ah: 3.0,
            step_p99_us: f64::NAN,
            accepted: 95,
            lost: 5,
            reason: 1,
            neighbours_heard: 2,
            neighbours_total: 2,
        }
    }

    #[test]
    fn reports_fill_the_columns_and_refine_the_status() {
        let text = include_str!("../../../../config/triangle/formation.toml");
        let f = Formation::parse("t.toml", text, Key::new(&[1; 32])).unwrap();
        let mut l = Live::new(&f);
        let t = Instant::now();
        let state = message::Repr {
            agent: 2,
            epoch: 1,
            sequence: 1,
            sent_ns: 0,
            path_hash: 0,
            s: 0.0,
            sdot: 0.0,
            ey: 0.0,
            status: Status::RUNNING,
        };
        l.state(state, t);
        let j = |l: &Live| l.to_json(t)["agents"][1].clone();
        assert_eq!(j(&l)["status"], "running");
        assert!(j(&l)["battery_v"].is_null());
        // Agent 3 only reports (no path yet): alive, waiting.
        assert_eq!(l.to_json(t)["agents"][2]["status"], "unknown");
        l.report(rep(3, 1, 1), t);
        assert_eq!(l.to_json(t)["agents"][2]["status"], "waiting");
        l.report(rep(2, 7, 2), t);
        let a = j(&l);
        assert_eq!(
            (&a["battery_v"], &a["battery_pct"], &a["oi_mode"]),
            (&15.0.into(), &50.0.into(), &"safe".into())
        );
        assert!(a["step_p99_us"].is_null(), "NaN is not a figure");
        assert_eq!(a["consensus_loss"], 0.05);
        assert_eq!(a["reason"], "tracking");
        // An older report of the same epoch is not news; a degraded one is.
        l.report(
            Repr {
                degraded: true,
                ..rep(2, 7, 1)
            },
            t,
        );
        assert_eq!(j(&l)["status"], "running");
        l.report(
            Repr {
                degraded: true,
                neighbours_heard: 1,
                ..rep(2, 7, 3)
            },
            t,
        );
        assert_eq!(
            (&j(&l)["status"], &j(&l)["neighbours_heard"]),
            (&"degraded".into(), &1.into())
        );
        // Stalled ranks above degraded; the operator's stop above both.
        l.report(
            Repr {
                degraded: true,
                stalled: true,
                reason: 11,
                ..rep(2, 7, 4)
            },
            t,
        );
        assert_eq!(j(&l)["status"], "stalled");
        assert_eq!(j(&l)["reason"], "stalled");
        l.state(
            message::Repr {
                sequence: 2,
                status: Status::OPERATOR_STOP | Status::STOPPED,
                ..state
            },
            t,
        );
        assert_eq!(j(&l)["status"], "stopped");
        // A stale report refines nothing.
        let later = t + std::time::Duration::from_secs_f64(SILENT_AFTER_S + 0.5);
        let a = &l.agents[1];
        assert_eq!(refine("running", a, later), "running");
        assert_eq!(refine("running", a, t), "stalled");
    }
}
