//! spfc's own message schemas in an agent's recording (`run.mcap`), which the lab's
//! recording (`lab.mcap`) copies by topic.

use serde_json::{Value, json};

/// File name of an agent's recording in its log folder.
pub const FILE_NAME: &str = "run.mcap";

/// JSON Schemas of spfc's own messages, by schema name.
pub fn schema(name: &str) -> Option<Value> {
    let num = json!({"type": ["number", "null"]});
    let int = json!({"type": "integer"});
    let text = json!({"type": "string"});
    let obj =
        |title: &str, props: Value| json!({"title": title, "type": "object", "properties": props});
    Some(match name {
        "spfc.MocapBody" => obj(
            name,
            json!({"agent": int, "body_id": int, "frame": int, "x": num, "y": num,
                   "theta": num, "latency_ms": num}),
        ),
        "spfc.Telemetry" => obj(
            name,
            json!({"agent": int, "t": num, "x": num, "y": num, "theta": num, "s": num,
                   "e_y": num, "e_psi": num, "v": num, "w": num, "sdot_ref": num,
                   "neighbours": int, "degraded": {"type": "boolean"},
                   "formation_error": num, "solve_us": num, "pose_age_ms": num,
                   "status": text, "mpc_status": {"type": ["string", "null"]},
                   "sdot": num, "beta": num}),
        ),
        "spfc.Status" => obj(
            name,
            json!({"agent": int, "t": num, "from": {"type": ["string", "null"]}, "to": text,
                   "v": num, "w": num}),
        ),
        "spfc.Consensus" => obj(
            name,
            json!({"agent": int, "t": num, "neighbours": int,
                   "degraded": {"type": "boolean"}, "formation_error": num}),
        ),
        "spfc.LatencyInterval" => obj(
            name,
            json!({"agent": int, "stage": text, "length_s": num,
                   "count": int, "p50_us": num, "p99_us": num, "max_us": num}),
        ),
        _ => return None,
    })
}
