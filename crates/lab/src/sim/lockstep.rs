//! The lockstep loop on a virtual clock: 1 ms ticks; at each tick, in this order, the mocap
//! frame (if one is due at the mocap rate) is exposed, consensus messages due are delivered,
//! agents whose control deadline it is (on their own clocks: [`super::realism`]) step, and
//! every 5 ms the commands that have reached the wheels take effect and the robots advance
//! one 200 Hz physics tick. Nothing reads the wall clock except the solve-time
//! measurement, so the metrics depend only on the scenario and the seed.

use super::agent::Agent;
use super::network::Network;
use crate::scenario::Scenario;
use spfc_core::control::Reason;

/// Physics tick in clock ticks (ms).
const PHYSICS_MS: u64 = 5;
/// Ground-truth sampling for the metrics (ms): 50 Hz.
const TRUTH_MS: u64 = 20;
/// Run on this long after every agent reached the end of the path (ms).
const TAIL_MS: u64 = 1000;

/// What the loop measured besides the agents' own records.
pub struct LoopEnd {
    /// When the first agent started (s), if any did.
    pub start_s: Option<f64>,
    pub end_s: f64,
}

fn fault_active(sc: &Scenario, id: u32, kind: &str, start: Option<f64>, now: f64) -> bool {
    let Some(t0) = start else { return false };
    sc.faults
        .iter()
        .any(|f| f.agent == id && f.kind == kind && now >= t0 + f.from && now < t0 + f.to)
}

pub fn run(sc: &Scenario, agents: &mut [Agent], net: &mut Network) -> LoopEnd {
    let duration_ms = (sc.duration * 1000.0).round() as u64;
    let frame_s = 1.0 / sc.realism.mocap_rate.clamp(1.0, 1000.0);
    let mut next_frame = 0u64;
    let mut start_s: Option<f64> = None;
    let mut all_ended_at: Option<u64> = None;
    let mut t_ms = 0u64;
    let mut outbox = Vec::new();
    while t_ms <= duration_ms {
        let now = t_ms as f64 / 1000.0;
        if t_ms.is_multiple_of(TRUTH_MS) {
            for a in agents.iter_mut() {
                a.record_truth(now);
            }
        }
        // Mocap exposure (frames at k / rate, on the 1 ms clock).
        if now + 1e-9 >= next_frame as f64 * frame_s {
            next_frame += 1;
            for a in agents.iter_mut() {
                let hidden = fault_active(sc, a.id, "hide", start_s, now);
                if let Some(o) = a.robot.observe(now, hidden) {
                    let o = a.lab.arrive(o);
                    a.frame(o);
                }
            }
        }
        net.deliver(t_ms, |to, m| {
            if let Some(a) = agents.get_mut(to) {
                a.inbox.push((m, a.lab.local(now)));
            }
        });
        for (i, a) in agents.iter_mut().enumerate() {
            if !a.lab.due(t_ms) {
                continue;
            }
            a.receive_frames(now);
            let base_ready = !["wheeldrop", "bump", "cliff"]
                .iter()
                .any(|k| fault_active(sc, a.id, k, start_s, now))
                && !fault_active(sc, a.id, "unplug", start_s, now);
            if let Some(m) = a.step(a.lab.local(now), base_ready) {
                outbox.push((i, m));
            }
            if a.started && start_s.is_none() {
                start_s = Some(now);
            }
        }
        for (i, m) in outbox.drain(..) {
            let to = agents[i].neighbours.clone();
            net.send(t_ms, &to, m);
        }
        if t_ms.is_multiple_of(PHYSICS_MS) {
            for a in agents.iter_mut() {
                let blocked = fault_active(sc, a.id, "hold", start_s, now);
                a.lab.apply(now, &mut a.robot);
                a.robot.tick(blocked);
            }
        }
        if all_ended_at.is_none()
            && agents
                .iter()
                .all(|a| a.last_reason == Some(Reason::EndOfPath))
        {
            all_ended_at = Some(t_ms);
        }
        if all_ended_at.is_some_and(|e| t_ms >= e + TAIL_MS) {
            break;
        }
        t_ms += 1;
    }
    LoopEnd {
        start_s,
        end_s: t_ms.min(duration_ms) as f64 / 1000.0,
    }
}
