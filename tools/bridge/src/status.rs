//! `/formation/status`: one `diagnostic_msgs/DiagnosticStatus` per agent, from the station's
//! view of it (the same words and numbers as the station's page).

use crate::cdr::Status;
use serde_json::Value;

/// The diagnostic level of a station status word: OK 0, WARN 1, ERROR 2, STALE 3.
pub fn level(word: &str) -> u8 {
    match word {
        "running" | "parked" | "ready" => 0,
        "faulted" => 2,
        "silent" | "unknown" => 3,
        // stopped, waiting, degraded, …
        _ => 1,
    }
}

fn text(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{f:.4}"),
            _ => n.to_string(),
        },
        v => v.to_string(),
    }
}

/// The agents of the station's JSON view (`Live::to_json`), one status each.
pub fn agents(j: &Value) -> Vec<Status> {
    const KEYS: [&str; 13] = [
        "x",
        "y",
        "theta",
        "s",
        "sdot",
        "e_y",
        "heard",
        "lost",
        "pose_age",
        "message_age",
        "on_plan",
        "stop_ack",
        "battery_v",
    ];
    j["agents"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|a| {
                    let word = a["status"].as_str().unwrap_or("unknown");
                    Status {
                        level: level(word),
                        name: format!("formation: robot{}", a["id"]),
                        message: word.to_string(),
                        hardware_id: format!("robot{}", a["id"]),
                        values: KEYS
                            .iter()
                            .filter(|k| a.get(**k).is_some_and(|v| !v.is_null()))
                            .map(|k| (k.to_string(), text(&a[*k])))
                            .collect(),
                    }
                })
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_agent_is_one_status_with_its_word_and_numbers() {
        let j = serde_json::json!({"agents": [
            {"id": 1, "status": "running", "x": 1.25, "s": null, "heard": 3},
            {"id": 2, "status": "silent"},
            {"id": 3, "status": "faulted"},
        ]});
        let s = agents(&j);
        assert_eq!(s.len(), 3);
        assert_eq!((s[0].level, s[0].message.as_str()), (0, "running"));
        assert_eq!(s[0].name, "formation: robot1");
        assert_eq!(
            s[0].values,
            [("x".into(), "1.2500".into()), ("heard".into(), "3".into())]
        );
        assert_eq!((s[1].level, s[2].level), (3, 2));
        assert_eq!(level("stopped"), 1);
    }
}
