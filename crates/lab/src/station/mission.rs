//! Missions: a list of goals the station drives one after another (or round and round). Each
//! goal is planned and sent as Go would be, once every agent stands parked at the end of the
//! plan before it; a goal Go refuses (a lane that cannot be driven, a robot out of reach) ends the mission
//! with the reason. A stop-all holds the mission where it is (the robots do not park), Resume
//! goes on; a new mission or `{"goals": []}` replaces it.

use super::control;
use super::live::Live;
use crate::operator::Station;
use spfc_core::formation::Formation;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Most goals in one mission.
pub const MAX_GOALS: usize = 50;

/// Where one goal of a mission stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalState {
    Pending,
    /// Sent as this plan number.
    Driving(u64),
    Done,
}

/// The mission the station runs.
#[derive(Debug, Clone)]
pub struct Mission {
    /// (x, y, heading rad) of each goal, in order.
    pub goals: Vec<[f64; 3]>,
    /// Start again from the first goal after the last.
    pub repeat: bool,
    pub state: Vec<GoalState>,
    /// Laps finished (with `repeat`).
    pub laps: u32,
    /// Why it ended early (Go refused), if it did.
    pub failed: Option<String>,
}

impl Mission {
    /// A mission from `/api/mission`'s body: `{"goals": [{"x","y","theta_deg"}, …], "loop": bool}`.
    pub fn parse(v: &serde_json::Value) -> Result<Mission, String> {
        let goals = v.get("goals").and_then(serde_json::Value::as_array).ok_or(
            "expected {\"goals\": [{\"x\":..,\"y\":..,\"theta_deg\":..}, …], \"loop\": false}",
        )?;
        if goals.len() > MAX_GOALS {
            return Err(format!("{} goals: at most {MAX_GOALS}", goals.len()));
        }
        let goals = goals
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let num = |k: &str| g.get(k).and_then(serde_json::Value::as_f64);
                match (num("x"), num("y"), num("theta_deg")) {
                    (Some(x), Some(y), Some(t))
                        if x.is_finite() && y.is_finite() && t.is_finite() =>
                    {
                        Ok([x, y, t.to_radians()])
                    }
                    _ => Err(format!(
                        "goal {}: expected finite numbers x, y (m) and theta_deg",
                        i + 1
                    )),
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        let repeat = v
            .get("loop")
            .and_then(serde_json::Value::as_bool)
            .unwrap_or(false);
        Ok(Mission {
            state: vec![GoalState::Pending; goals.len()],
            goals,
            repeat,
            laps: 0,
            failed: None,
        })
    }

    /// The goal to send next, if the one before is done (`parked`: every agent stands at the
    /// end of the plan last sent, or no goal of this mission has been sent yet).
    pub fn next(&mut self, parked: bool) -> Option<usize> {
        if self.failed.is_some() {
            return None;
        }
        if let Some(i) = self
            .state
            .iter()
            .position(|s| matches!(s, GoalState::Driving(_)))
        {
            if !parked {
                return None;
            }
            self.state[i] = GoalState::Done;
        }
        if let Some(i) = self.state.iter().position(|s| *s == GoalState::Pending) {
            return Some(i);
        }
        if self.repeat && !self.goals.is_empty() {
            self.laps += 1;
            self.state.fill(GoalState::Pending);
            return Some(0);
        }
        None
    }

    pub fn to_json(&self, live: &Live) -> serde_json::Value {
        let goals: Vec<serde_json::Value> = self
            .goals
            .iter()
            .zip(&self.state)
            .map(|(g, s)| {
                let (state, plan) = match s {
                    GoalState::Pending => ("pending", None),
                    GoalState::Driving(n) => ("driving", Some(live.short_id(*n))),
                    GoalState::Done => ("done", None),
                };
                serde_json::json!({"x": g[0], "y": g[1], "theta_deg": g[2].to_degrees(),
                                   "state": state, "plan_id": plan})
            })
            .collect();
        let done = self.state.iter().filter(|s| **s == GoalState::Done).count();
        serde_json::json!({
            "goals": goals, "loop": self.repeat, "laps": self.laps, "done": done,
            "finished": self.failed.is_none() && !self.repeat && done == self.goals.len(),
            "failed": self.failed,
        })
    }
}

/// How long (s) every robot must have stood parked before the next goal goes: the wheels
/// brake for a while after the agents say end of path, and an agent that has not yet heard
/// every neighbour stop would refuse the plan (the formation is running).
pub const PARKED_S: f64 = 1.0;
/// A goal whose plan no agent drives this long (s) after it was sent is sent again, at most
/// [`ATTEMPTS`] times in all.
pub const TAKEN_S: f64 = 3.0;
pub const ATTEMPTS: u32 = 3;

/// Every agent reports parked and drives the plan last sent; any agent drives it.
fn parked_and_taken(live: &Live) -> (bool, bool) {
    let j = live.to_json(Instant::now());
    let Some(a) = j["agents"].as_array() else {
        return (false, false);
    };
    (
        a.iter()
            .all(|a| a["status"] == "parked" && a["on_plan"] != false),
        a.iter().any(|a| a["on_plan"] == true),
    )
}

/// Run the mission in `live` until `stop`: 5 checks a second.
pub fn run(f: Arc<Formation>, st: Arc<Station>, live: Arc<Mutex<Live>>, stop: Arc<AtomicBool>) {
    let mut parked_since: Option<Instant> = None;
    // The goal last sent: (index, when, attempts).
    let mut sent: Option<(usize, Instant, u32)> = None;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(200));
        let next = {
            let Ok(mut l) = live.lock() else { return };
            let (parked, taken) = parked_and_taken(&l);
            let now = Instant::now();
            parked_since = if parked {
                parked_since.or(Some(now))
            } else {
                None
            };
            let settled = parked_since.is_some_and(|t| (now - t).as_secs_f64() >= PARKED_S);
            let Some(m) = l.mission.as_mut() else {
                sent = None;
                continue;
            };
            match sent {
                Some((i, at, n))
                    if matches!(m.state.get(i), Some(GoalState::Driving(_)))
                        && !taken
                        && (now - at).as_secs_f64() > TAKEN_S =>
                {
                    if n >= ATTEMPTS {
                        m.failed = Some(format!(
                            "goal {}: no agent took its plan in {ATTEMPTS} attempts (see the agents' logs)",
                            i + 1
                        ));
                        None
                    } else {
                        m.state[i] = GoalState::Pending;
                        Some((i, m.goals[i], n + 1))
                    }
                }
                _ => m.next(settled).map(|i| (i, m.goals[i], 1)),
            }
        };
        let Some((i, goal, attempt)) = next else {
            continue;
        };
        let r = control::set_goal(&f, &live, goal).and_then(|_| control::go(&f, &st, &live));
        if let Ok(mut l) = live.lock()
            && let Some(m) = l.mission.as_mut()
            && i < m.state.len()
        {
            match r {
                Ok(n) => {
                    m.state[i] = GoalState::Driving(n);
                    sent = Some((i, Instant::now(), attempt));
                }
                Err(e) => m.failed = Some(format!("goal {}: {e}", i + 1)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_run_in_order_each_after_the_one_before_parks_and_a_loop_starts_again() {
        let body = serde_json::json!({"goals": [
            {"x": 1.0, "y": 0.0, "theta_deg": 0.0},
            {"x": 2.0, "y": 1.0, "theta_deg": 90.0}], "loop": true});
        let mut m = Mission::parse(&body).unwrap();
        assert_eq!(m.goals[1][2], 90f64.to_radians());
        assert_eq!(
            m.next(false),
            Some(0),
            "nothing sent yet: the first goal at once"
        );
        m.state[0] = GoalState::Driving(7);
        assert_eq!(m.next(false), None, "driving");
        assert_eq!(m.next(true), Some(1));
        assert_eq!(m.state[0], GoalState::Done);
        m.state[1] = GoalState::Driving(8);
        assert_eq!(m.next(true), Some(0), "the loop starts again");
        assert_eq!((m.laps, m.state[1]), (1, GoalState::Pending));
        // Without the loop it ends; a failure ends it too.
        let mut m =
            Mission::parse(&serde_json::json!({"goals": [{"x": 1, "y": 0, "theta_deg": 0}]}))
                .unwrap();
        m.state[0] = GoalState::Driving(9);
        assert_eq!(m.next(true), None);
        assert_eq!(m.state[0], GoalState::Done);
        let mut m =
            Mission::parse(&serde_json::json!({"goals": [{"x": 1, "y": 0, "theta_deg": 0}]}))
                .unwrap();
        m.failed = Some("refused".into());
        assert_eq!(m.next(true), None);
        for bad in [
            serde_json::json!({}),
            serde_json::json!({"goals": [{"x": 1, "y": 0}]}),
            serde_json::json!({"goals": [{"x": "1", "y": 0, "theta_deg": 0}]}),
        ] {
            assert!(Mission::parse(&bad).is_err(), "{bad}");
        }
    }
}
