//! What the station knows about the lab: each robot's latest mocap pose and state message,
//! the goal and the planned path. One value behind a mutex, written by the listener threads
//! and read (as JSON) by the page's WebSocket and `GET /api/state`.

use spfc_core::formation::Formation;
use spfc_core::path::Path;
use spfc_wire::message::{self, Status};
use std::collections::VecDeque;
use std::time::Instant;

/// Trace points kept per robot (at most one per 5 cm: ~25 m of floor).
const TRACE_LEN: usize = 500;

/// One robot as the station sees it.
#[derive(Debug, Clone)]
pub struct AgentView {
    pub id: u32,
    pub delta_s: f64,
    pub ey_ref: f64,
    /// Latest floor pose from the mocap stream (m, m, rad) and when it arrived.
    pub pose: Option<([f64; 3], Instant)>,
    /// Latest authentic state message and when it arrived.
    pub state: Option<(message::Repr, Instant)>,
    /// Latest authentic status report (battery, mode, p99, …) and when it arrived.
    pub report: Option<(spfc_wire::report::Repr, Instant)>,
    /// Messages taken, and sequence numbers skipped (lost) within one epoch.
    pub heard: u64,
    pub lost: u64,
    pub trace: VecDeque<[f64; 2]>,
    /// When its first state message acknowledging the last stop-all (`OPERATOR_STOP`) came.
    pub stop_ack_at: Option<Instant>,
    /// Its rigid body as the formation names it, then as Motive's model list does once the
    /// stream is connected ([`Live::bodies`]): `"#3"` or `"create3 (#12)"`.
    pub body: String,
}

/// The goal the operator set and the path to it.
#[derive(Debug, Clone)]
pub struct Plan {
    pub goal: [f64; 3],
    pub path: Path,
    pub word: String,
    /// Why a lane is not drivable on this path (None: every lane is).
    pub warning: Option<String>,
    /// The plan number once Go sent it.
    pub sent: Option<u64>,
}

#[derive(Debug)]
pub struct Live {
    pub agents: Vec<AgentView>,
    pub plan: Option<Plan>,
    /// The last signed plan heard from elsewhere (`spfc plan --send`).
    pub heard: Option<super::heard::HeardPlan>,
    /// Last operator command: (name, number); 0 before it has been sent.
    pub last_command: Option<(String, u64)>,
    /// When the operator asked for the last stop-all (cleared by a resume or a Go).
    pub stop_asked: Option<Instant>,
    /// The floor area of the formation file (`floor`: x_min, y_min, x_max, y_max, m).
    pub floor: Option<[f64; 4]>,
    /// The mission the station runs ([`super::mission`]), if any.
    pub mission: Option<super::mission::Mission>,
    /// Operator numbers (plans and commands) in the order first seen: the page shows a number
    /// as its place here (`#3`), not as its 19 digits.
    pub numbers: Vec<u64>,
    pub mocap: String,
    /// The formation's `station_heartbeat` (s) and the heartbeats sent so far.
    pub heartbeat: Option<f64>,
    pub heartbeats: u64,
    pub t0: Instant,
}

/// A state message older than this (s) makes the agent "silent" on the page: six of its
/// 10 Hz messages missing, just after its neighbours count it lost (the default
/// `neighbour_timeout`, 0.5 s), so the operator sees a dead agent within a second.
pub const SILENT_AFTER_S: f64 = 0.6;

impl Live {
    pub fn new(f: &Formation) -> Live {
        Live {
            agents: f
                .members()
                .iter()
                .map(|m| AgentView {
                    id: m.id,
                    delta_s: m.delta_s,
                    ey_ref: m.ey_ref,
                    pose: None,
                    state: None,
                    report: None,
                    heard: 0,
                    lost: 0,
                    trace: VecDeque::with_capacity(TRACE_LEN),
                    stop_ack_at: None,
                    body: match &m.rigid_body {
                        None => format!("#{}", m.id),
                        Some(spfc_core::formation::BodyRef::Id(b)) => format!("#{b}"),
                        Some(spfc_core::formation::BodyRef::Name(n)) => n.clone(),
                    },
                })
                .collect(),
            plan: None,
            heard: None,
            last_command: None,
            stop_asked: None,
            mission: None,
            floor: f.floor,
            numbers: Vec::new(),
            mocap: "connecting".into(),
            heartbeat: f.station_heartbeat,
            heartbeats: 0,
            t0: Instant::now(),
        }
    }

    /// The rigid bodies the stream resolved: `map` (body id, agent id), `names` (body id,
    /// Motive's name) when the model list was asked for.
    pub fn bodies(&mut self, map: &[(i32, u32)], names: &[(i32, String)]) {
        for (body, agent) in map {
            let name = names.iter().find(|(b, _)| b == body).map(|(_, n)| n);
            if let Some(a) = self.agent_mut(*agent) {
                a.body = match name {
                    Some(n) => format!("{n} (#{body})"),
                    None => format!("#{body}"),
                };
            }
        }
    }

    pub fn agent_mut(&mut self, id: u32) -> Option<&mut AgentView> {
        self.agents.iter_mut().find(|a| a.id == id)
    }

    /// A mocap pose of agent `id`'s rigid body ([`super::bodies`]).
    pub fn pose(&mut self, id: u32, p: [f64; 3], at: Instant) {
        if let Some(a) = self.agent_mut(id) {
            a.pose = Some((p, at));
            let far = a
                .trace
                .back()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= 0.05);
            if far {
                if a.trace.len() == TRACE_LEN {
                    a.trace.pop_front();
                }
                a.trace.push_back([p[0], p[1]]);
            }
        }
    }

    /// An authentic state message; a restarted agent (newer epoch) starts its count afresh.
    pub fn state(&mut self, m: message::Repr, at: Instant) {
        let asked = self.stop_asked;
        if let Some(a) = self.agent_mut(m.agent) {
            if let Some((old, _)) = &a.state {
                if old.epoch == m.epoch && m.sequence <= old.sequence {
                    return;
                }
                if old.epoch == m.epoch {
                    a.lost += m.sequence - old.sequence - 1;
                }
            }
            a.heard += 1;
            a.state = Some((m, at));
            if asked.is_some_and(|t| at >= t)
                && a.stop_ack_at.is_none()
                && m.status.contains(Status::OPERATOR_STOP)
            {
                a.stop_ack_at = Some(at);
            }
        }
    }

    /// The operator asked for a stop-all now: acknowledgements count afresh.
    pub fn stop_asked(&mut self, at: Instant) {
        self.stop_asked = Some(at);
        for a in &mut self.agents {
            a.stop_ack_at = None;
        }
    }

    /// A resume or a new plan: the stop-all is over.
    pub fn stop_over(&mut self) {
        self.stop_asked = None;
        for a in &mut self.agents {
            a.stop_ack_at = None;
        }
    }

    /// Note an operator number (a plan or a command), so [`Live::short_id`] knows it.
    pub fn note_number(&mut self, n: u64) {
        if n != 0 && !self.numbers.contains(&n) {
            self.numbers.push(n);
        }
    }

    /// The short id the page shows for operator number `n`: `#k`, its place among the numbers
    /// this station has seen; the last four digits for one it has not.
    pub fn short_id(&self, n: u64) -> String {
        match self.numbers.iter().position(|k| *k == n) {
            Some(i) => format!("#{}", i + 1),
            None => format!("…{:04}", n % 10_000),
        }
    }

    /// The front agent (Δs = 0, else the largest Δs) and its mocap pose.
    pub fn front(&self) -> Option<(u32, [f64; 3])> {
        let a = self
            .agents
            .iter()
            .max_by(|a, b| a.delta_s.total_cmp(&b.delta_s))?;
        Some((a.id, a.pose?.0))
    }

    /// What the page renders, also `GET /api/state`.
    pub fn to_json(&self, now: Instant) -> serde_json::Value {
        let plan_hash = self.current_plan_hash();
        let agents: Vec<serde_json::Value> = self
            .agents
            .iter()
            .map(|a| {
                let pose_age = a.pose.map(|(_, t)| now.duration_since(t).as_secs_f64());
                let msg_age = a.state.map(|(_, t)| now.duration_since(t).as_secs_f64());
                let (x, y, th) = a.pose.map_or((None, None, None), |(p, _)| {
                    (Some(p[0]), Some(p[1]), Some(p[2]))
                });
                let st = a.state.map(|(m, _)| m);
                let word = status_name(st.map(|m| m.status), msg_age);
                let mut j = serde_json::json!({
                    "id": a.id, "x": x, "y": y, "theta": th,
                    "status": super::report::refine(word, a, now),
                    "stop_ack": st.is_some_and(|m| m.status.contains(Status::OPERATOR_STOP)),
                    // From the operator's stop-all to this agent's first acknowledgement (ms).
                    "stop_ack_ms": self.stop_asked.zip(a.stop_ack_at)
                        .map(|(t, at)| at.duration_since(t).as_secs_f64() * 1e3),
                    "s": st.map(|m| m.s), "sdot": st.map(|m| m.sdot), "e_y": st.map(|m| m.ey),
                    "pose_age": pose_age, "message_age": msg_age,
                    "heard": a.heard, "lost": a.lost,
                    // Driving the path Go sent (true), another one (false), or not known.
                    "on_plan": plan_hash.zip(st).map(|(h, m)| m.path_hash == h),
                    "loss": if a.heard + a.lost > 0 { a.lost as f64 / (a.heard + a.lost) as f64 } else { 0.0 },
                    "delta_s": a.delta_s, "ey_ref": a.ey_ref, "body": a.body,
                    "trace": a.trace.iter().collect::<Vec<_>>(),
                });
                if let (Some(j), serde_json::Value::Object(r)) =
                    (j.as_object_mut(), super::report::columns(a, now))
                {
                    j.extend(r);
                }
                j
            })
            .collect();
        let path = self.plan.as_ref().map(|p| {
            let pts: Vec<[f64; 2]> = p
                .path
                .sample(0.05)
                .into_iter()
                .map(|(_, q, _)| [q.x, q.y])
                .collect();
            let len = p.path.length();
            // Each agent's slot at the end: Δs behind the goal, e_y,ref to the side.
            let slots: Vec<serde_json::Value> = self
                .agents
                .iter()
                .map(|a| {
                    let q = p.path.pose((len + a.delta_s).max(0.0));
                    let (sn, cs) = q.theta.sin_cos();
                    serde_json::json!({"id": a.id, "x": q.x - sn * a.ey_ref, "y": q.y + cs * a.ey_ref})
                })
                .collect();
            // Before Go: each robot against its start slot, and why Go would be refused.
            let placement = p
                .sent
                .is_none()
                .then(|| super::placement::placements(self, &p.path));
            serde_json::json!({
                "goal": {"x": p.goal[0], "y": p.goal[1], "theta_deg": p.goal[2].to_degrees()},
                "word": p.word, "length": len, "points": pts, "slots": slots,
                "warning": p.warning, "sent": p.sent,
                "sent_id": p.sent.map(|n| self.short_id(n)),
                "placement": placement.as_deref().map(super::placement::to_json),
                "refused": placement.as_deref().and_then(super::placement::refusal),
            })
        });
        serde_json::json!({
            "t": now.duration_since(self.t0).as_secs_f64(),
            "agents": agents,
            "path": path,
            "heard_path": self.heard_json(),
            "floor": self.floor,
            "mission": self.mission.as_ref().map(|m| m.to_json(self)),
            "mocap": self.mocap,
            "heartbeat": self.heartbeat.map(|limit| serde_json::json!({
                "limit_s": limit,
                "every_s": super::heartbeat::interval(limit).as_secs_f64(),
                "sent": self.heartbeats,
            })),
            "last_command": self.last_command.as_ref().map(|(n, k)| serde_json::json!({
                "command": n, "number": k, "id": self.short_id(*k),
                // A stop-all some agent has not acknowledged yet.
                "pending": n == "stop-all" && self.stop_asked.is_some()
                    && self.agents.iter().any(|a| a.stop_ack_at.is_none()),
            })),
        })
    }
}

/// The page's status words: from the agent's flags, or "silent" when it has not been heard
/// for [`SILENT_AFTER_S`], "unknown" before its first message.
pub fn status_name(s: Option<Status>, age: Option<f64>) -> &'static str {
    let (Some(s), Some(age)) = (s, age) else {
        return "unknown";
    };
    if age > SILENT_AFTER_S {
        "silent"
    } else if s.contains(Status::FAULT) {
        "faulted"
    } else if s.contains(Status::OPERATOR_STOP) {
        "stopped"
    } else if s.contains(Status::RUNNING) {
        "running"
    } else if s.contains(Status::STOPPED) {
        // End of path, or a base paused: standing still, not faulted.
        "parked"
    } else if s.contains(Status::READY) {
        "ready"
    } else {
        "waiting"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;

    fn msg(agent: u32, epoch: u64, sequence: u64, status: Status) -> message::Repr {
        message::Repr {
            agent,
            epoch,
            sequence,
            sent_ns: 0,
            path_hash: 0,
            s: 1.0,
            sdot: 0.2,
            ey: 0.01,
            status,
        }
    }

    #[test]
    fn losses_count_within_an_epoch_and_a_restarted_agent_starts_afresh() {
        let text = include_str!("../../../../config/triangle/formation.toml");
        let f = Formation::parse("t.toml", text, Key::new(&[1; 32])).unwrap();
        let mut l = Live::new(&f);
        let t = Instant::now();
        l.state(msg(2, 10, 1, Status::RUNNING), t);
        l.state(msg(2, 10, 5, Status::RUNNING), t);
        // An old or repeated message is not news.
        l.state(msg(2, 10, 4, Status::FAULT), t);
        let a = &l.agents[1];
        assert_eq!((a.heard, a.lost), (2, 3));
        assert_eq!(a.state.unwrap().0.status, Status::RUNNING);
        // The agent died and came back: a newer epoch, numbering from 1 again.
        l.state(msg(2, 20, 1, Status::READY), t);
        let a = &l.agents[1];
        assert_eq!((a.heard, a.lost, a.state.unwrap().0.epoch), (3, 3, 20));
        // Unknown agents are ignored; the JSON holds every member, heard or not.
        l.state(msg(9, 1, 1, Status::RUNNING), t);
        let j = l.to_json(t);
        let ids: Vec<u64> = j["agents"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["id"].as_u64().unwrap())
            .collect();
        assert_eq!(ids, [1, 2, 3]);
        assert_eq!(j["agents"][0]["status"], "unknown");
        assert_eq!(j["agents"][1]["status"], "ready");
    }

    #[test]
    fn status_names_follow_the_flags_and_silence() {
        let s = |st: Status, age: f64| status_name(Some(st), Some(age));
        assert_eq!(s(Status::RUNNING.union(Status::READY), 0.1), "running");
        assert_eq!(s(Status::STOPPED.union(Status::READY), 0.1), "parked");
        assert_eq!(s(Status::STOPPED.union(Status::FAULT), 0.1), "faulted");
        assert_eq!(
            s(Status::OPERATOR_STOP.union(Status::STOPPED), 0.1),
            "stopped"
        );
        assert_eq!(s(Status::READY, 0.1), "ready");
        assert_eq!(s(Status::empty(), 0.1), "waiting");
        assert_eq!(s(Status::RUNNING, SILENT_AFTER_S + 0.1), "silent");
        assert_eq!(status_name(None, None), "unknown");
    }
}
