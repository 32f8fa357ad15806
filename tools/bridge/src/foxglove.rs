//! Foxglove live: Foxglove's WebSocket protocol (subprotocol `foxglove.websocket.v1`,
//! github.com/foxglove/ws-protocol `docs/spec.md`), so Foxglove or Lichtblick opens
//! `ws://HOST:PORT` and sees the formation as it drives, on the channels and schemas of the
//! MCAP recordings (JSON encoding, `jsonschema` schemas): `/tf` (`foxglove.FrameTransform`,
//! `world` → `agentK`), `/agentK/pose` (`foxglove.PoseInFrame`), `/lab/scene`
//! (`foxglove.SceneUpdate`: the current plan's path), and per agent `/agentK/telemetry`,
//! `/agentK/status` and `/agentK/consensus` (spfc's schemas) with what the bridge hears of it
//! ([`series`]).
//!
//! On connect the server sends `serverInfo` and `advertise` (text); a client's `subscribe`
//! and `unsubscribe` (text) choose channels; each message goes out as a binary frame:
//! opcode `0x01`, `u32` LE subscription id, `u64` LE receive time (ns), the JSON payload.
//! One thread accepts, one thread per client; a slow client loses messages (its queue is
//! bounded), it never holds the publisher back.

use serde_json::{Value, json};
use spfc_core::formation::Formation;
use spfc_logs::recording::WORLD;
use spfc_logs::recording::foxglove::{self as fx, FrameTransform, PoseInFrame, SceneUpdate, Time};
use spfc_logs::recording::spfc_schemas;
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;
use tungstenite::Message;
use tungstenite::handshake::server::{Request, Response};

pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages queued per client before the newest are dropped.
const QUEUE: usize = 256;

/// One advertised channel.
#[derive(Debug, Clone)]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub schema_name: &'static str,
}

struct Client {
    /// channel id → subscription id.
    subs: BTreeMap<u32, u32>,
    tx: mpsc::SyncSender<Vec<u8>>,
}

/// Where the publishing threads hand messages to the clients.
pub struct Hub {
    channels: Vec<Channel>,
    /// agent id → (its `/tf` child frame, its `/agentK/pose` channel id).
    agents: BTreeMap<u32, (String, u32)>,
    /// agent id → its telemetry, status and consensus channel ids.
    series: BTreeMap<u32, [u32; 3]>,
    clients: Mutex<Vec<Arc<Mutex<Client>>>>,
}

const TF: u32 = 1;
const SCENE: u32 = 2;

impl Hub {
    fn new(f: &Formation) -> Hub {
        let mut channels = vec![
            Channel {
                id: TF,
                topic: "/tf".into(),
                schema_name: "foxglove.FrameTransform",
            },
            Channel {
                id: SCENE,
                topic: "/lab/scene".into(),
                schema_name: "foxglove.SceneUpdate",
            },
        ];
        let mut agents = BTreeMap::new();
        for (i, m) in f.members().iter().enumerate() {
            let id = 10 + i as u32;
            channels.push(Channel {
                id,
                topic: format!("/agent{}/pose", m.id),
                schema_name: "foxglove.PoseInFrame",
            });
            agents.insert(m.id, (format!("agent{}", m.id), id));
        }
        let mut series = BTreeMap::new();
        for (i, m) in f.members().iter().enumerate() {
            let ids = [100, 200, 300].map(|base| base + i as u32);
            for (id, (name, schema)) in ids.iter().zip([
                ("telemetry", "spfc.Telemetry"),
                ("status", "spfc.Status"),
                ("consensus", "spfc.Consensus"),
            ]) {
                channels.push(Channel {
                    id: *id,
                    topic: format!("/agent{}/{name}", m.id),
                    schema_name: schema,
                });
            }
            series.insert(m.id, ids);
        }
        Hub {
            channels,
            agents,
            series,
            clients: Mutex::new(Vec::new()),
        }
    }

    /// `advertise`'s channel list.
    fn advertise(&self) -> String {
        let ch: Vec<serde_json::Value> = self
            .channels
            .iter()
            .map(|c| {
                serde_json::json!({
                    "id": c.id, "topic": c.topic, "encoding": "json",
                    "schemaName": c.schema_name,
                    "schema": fx::schema(c.schema_name)
                        .or_else(|| spfc_schemas::schema(c.schema_name))
                        .map(|s| s.to_string())
                        .unwrap_or_default(),
                    "schemaEncoding": "jsonschema",
                })
            })
            .collect();
        serde_json::json!({"op": "advertise", "channels": ch}).to_string()
    }

    fn send(&self, channel: u32, ns: u64, payload: &[u8]) {
        let Ok(clients) = self.clients.lock() else {
            return;
        };
        for c in clients.iter() {
            let Ok(c) = c.lock() else { continue };
            if let Some(sub) = c.subs.get(&channel) {
                let mut b = Vec::with_capacity(13 + payload.len());
                b.push(0x01);
                b.extend_from_slice(&sub.to_le_bytes());
                b.extend_from_slice(&ns.to_le_bytes());
                b.extend_from_slice(payload);
                // Full: this client is behind; it loses this message.
                let _ = c.tx.try_send(b);
            }
        }
    }

    /// A mocap pose of agent `id` (m, m, rad), received at `ns` (UNIX ns).
    pub fn pose(&self, id: u32, ns: u64, p: [f64; 3]) {
        let Some((frame, ch)) = self.agents.get(&id) else {
            return;
        };
        let t = Time::from_ns(ns);
        let pose = fx::Pose::floor(p[0], p[1], p[2], 0.0);
        let tf = FrameTransform {
            timestamp: t,
            parent_frame_id: WORLD,
            child_frame_id: frame,
            translation: pose.position,
            rotation: pose.orientation,
        };
        if let Ok(b) = serde_json::to_vec(&tf) {
            self.send(TF, ns, &b);
        }
        let pf = PoseInFrame {
            timestamp: t,
            frame_id: WORLD,
            pose,
        };
        if let Ok(b) = serde_json::to_vec(&pf) {
            self.send(*ch, ns, &b);
        }
    }

    /// The station's view, twice a second: the plan's path on `/lab/scene`.
    pub fn status(&self, ns: u64, path: Option<&spfc_core::path::Path>) {
        let Some(path) = path else { return };
        let scene = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![fx::path_entity(path, Time::from_ns(ns), "plan")],
        };
        if let Ok(b) = serde_json::to_vec(&scene) {
            self.send(SCENE, ns, &b);
        }
    }
}

impl Hub {
    /// The agents' live series, from the station's view (`Live::to_json`'s `agents`), received
    /// at `ns`; `seen` keeps what status and consensus last said, so those go out on change,
    /// and again when `repeat` (for a client that connected since).
    pub fn agents_live(&self, ns: u64, agents: &[Value], seen: &mut Seen, repeat: bool) {
        for a in agents {
            let Some(ids) = a["id"]
                .as_u64()
                .and_then(|id| self.series.get(&(id as u32)))
            else {
                continue;
            };
            for (kind, msg) in series(a, seen, repeat) {
                if let Ok(b) = serde_json::to_vec(&msg) {
                    self.send(ids[kind as usize], ns, &b);
                }
            }
        }
    }
}

/// What `/agentK/status` and `/agentK/consensus` last said, per agent.
#[derive(Debug, Default)]
pub struct Seen {
    status: BTreeMap<u64, (String, Value)>,
    consensus: BTreeMap<u64, ((u64, bool), Value)>,
}

/// Which of an agent's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Series {
    Telemetry = 0,
    Status = 1,
    Consensus = 2,
}

/// One agent's messages on the recordings' schemas, from what the bridge hears of it: its
/// state message (s, ṡ, e_y, status), its report (neighbours heard, degraded) and its mocap
/// pose. What only the agent knows (its clock `t`, e_ψ, the commanded v and ω, ṡ_ref, solve
/// times) is left out, not guessed: the schemas require no field. Status and consensus come on
/// change, and their last message again when `repeat`.
pub fn series(a: &Value, seen: &mut Seen, repeat: bool) -> Vec<(Series, Value)> {
    let mut out = Vec::new();
    let Some(id) = a["id"].as_u64() else {
        return out;
    };
    if a["s"].is_number() {
        let mut t = serde_json::Map::new();
        t.insert("agent".into(), json!(id));
        for (from, to) in [
            ("x", "x"),
            ("y", "y"),
            ("theta", "theta"),
            ("s", "s"),
            ("e_y", "e_y"),
            ("sdot", "sdot"),
            ("status", "status"),
            ("neighbours_heard", "neighbours"),
            ("degraded", "degraded"),
        ] {
            if !a[from].is_null() {
                t.insert(to.into(), a[from].clone());
            }
        }
        out.push((Series::Telemetry, Value::Object(t)));
    }
    if let Some(word) = a["status"].as_str() {
        let last = seen.status.get(&id);
        if last.map(|(w, _)| w.as_str()) != Some(word) {
            let msg = json!({"agent": id, "from": last.map(|(w, _)| w.clone()), "to": word});
            seen.status.insert(id, (word.to_string(), msg.clone()));
            out.push((Series::Status, msg));
        } else if let (true, Some((_, msg))) = (repeat, last) {
            out.push((Series::Status, msg.clone()));
        }
    }
    if let (Some(n), Some(d)) = (a["neighbours_heard"].as_u64(), a["degraded"].as_bool()) {
        let last = seen.consensus.get(&id);
        if last.map(|(k, _)| *k) != Some((n, d)) {
            let msg = json!({"agent": id, "neighbours": n, "degraded": d});
            seen.consensus.insert(id, ((n, d), msg.clone()));
            out.push((Series::Consensus, msg));
        } else if let (true, Some((_, msg))) = (repeat, last) {
            out.push((Series::Consensus, msg.clone()));
        }
    }
    out
}

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    pub hub: Arc<Hub>,
}

impl Server {
    pub fn start(addr: SocketAddr, f: &Formation, stop: Arc<AtomicBool>) -> Result<Server, String> {
        let l = TcpListener::bind(addr).map_err(|e| format!("--foxglove {addr}: {e}"))?;
        let addr = l
            .local_addr()
            .map_err(|e| format!("--foxglove {addr}: {e}"))?;
        l.set_nonblocking(true)
            .map_err(|e| format!("--foxglove {addr}: {e}"))?;
        let hub = Arc::new(Hub::new(f));
        let h = hub.clone();
        std::thread::Builder::new()
            .name("bridge-foxglove".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    match l.accept() {
                        Ok((s, _)) => {
                            let (h, st) = (h.clone(), stop.clone());
                            let _ = std::thread::Builder::new()
                                .name("bridge-foxglove-client".into())
                                .spawn(move || serve(s, h, st));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(50)),
                    }
                }
            })
            .map_err(|e| format!("thread bridge-foxglove: {e}"))?;
        Ok(Server { addr, hub })
    }
}

/// The handshake: accept only a client that offers `foxglove.websocket.v1`, and say so.
#[allow(clippy::result_large_err)]
fn choose(
    req: &Request,
    mut resp: Response,
) -> Result<Response, tungstenite::handshake::server::ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if !offered {
        let mut r = tungstenite::handshake::server::ErrorResponse::new(Some(format!(
            "offer the WebSocket subprotocol {SUBPROTOCOL}"
        )));
        *r.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
        return Err(r);
    }
    resp.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
    );
    Ok(resp)
}

/// Apply a client's text message (subscribe / unsubscribe); others are ignored.
fn on_text(text: &str, hub: &Hub, c: &Mutex<Client>) {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return;
    };
    let Ok(mut c) = c.lock() else { return };
    match v["op"].as_str() {
        Some("subscribe") => {
            for s in v["subscriptions"].as_array().into_iter().flatten() {
                if let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64())
                    && hub.channels.iter().any(|c| c.id as u64 == ch)
                {
                    c.subs.insert(ch as u32, id as u32);
                }
            }
        }
        Some("unsubscribe") => {
            for id in v["subscriptionIds"].as_array().into_iter().flatten() {
                if let Some(id) = id.as_u64() {
                    c.subs.retain(|_, s| *s as u64 != id);
                }
            }
        }
        _ => {}
    }
}

fn serve(s: TcpStream, hub: Arc<Hub>, stop: Arc<AtomicBool>) {
    let _ = s.set_nonblocking(false);
    let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
    let Ok(mut ws) = tungstenite::accept_hdr(s, choose) else {
        return;
    };
    let _ = ws
        .get_ref()
        .set_read_timeout(Some(Duration::from_millis(20)));
    let info = serde_json::json!({
        "op": "serverInfo", "name": "spfc-bridge", "capabilities": [],
        "supportedEncodings": [], "metadata": {},
        "sessionId": spfc_hal::clock::unix_ns().to_string(),
    });
    if ws.send(Message::text(info.to_string())).is_err()
        || ws.send(Message::text(hub.advertise())).is_err()
    {
        return;
    }
    let (tx, rx) = mpsc::sync_channel(QUEUE);
    let me = Arc::new(Mutex::new(Client {
        subs: BTreeMap::new(),
        tx,
    }));
    if let Ok(mut c) = hub.clients.lock() {
        c.push(me.clone());
    }
    while !stop.load(Ordering::Relaxed) {
        match ws.read() {
            Ok(Message::Text(t)) => on_text(t.as_str(), &hub, &me),
            Ok(Message::Close(_)) => break,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
        let mut failed = false;
        while let Ok(b) = rx.try_recv() {
            if ws.write(Message::binary(b)).is_err() {
                failed = true;
                break;
            }
        }
        if failed || ws.flush().is_err() {
            break;
        }
    }
    if let Ok(mut c) = hub.clients.lock() {
        c.retain(|c| !Arc::ptr_eq(c, &me));
    }
    let _ = ws.close(None);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agents_series_has_what_the_bridge_heard_and_status_and_consensus_on_change() {
        let mut seen = Seen::default();
        let heard = json!({"id": 2, "x": 1.0, "y": 0.5, "theta": 0.1, "s": 3.2, "sdot": 0.2,
            "e_y": -0.01, "status": "running", "neighbours_heard": 2, "degraded": false});
        let got = series(&heard, &mut seen, false);
        let kinds: Vec<Series> = got.iter().map(|(k, _)| *k).collect();
        assert_eq!(
            kinds,
            [Series::Telemetry, Series::Status, Series::Consensus]
        );
        assert_eq!(
            got[0].1,
            json!({"agent": 2, "x": 1.0, "y": 0.5, "theta": 0.1, "s": 3.2, "e_y": -0.01,
                   "sdot": 0.2, "status": "running", "neighbours": 2, "degraded": false})
        );
        assert_eq!(got[1].1, json!({"agent": 2, "from": null, "to": "running"}));
        // Nothing changed: telemetry only; on a repeat, the last status and consensus again.
        assert_eq!(series(&heard, &mut seen, false).len(), 1);
        let again = series(&heard, &mut seen, true);
        assert_eq!(
            (again[1].1.clone(), again[2].1.clone()),
            (got[1].1.clone(), got[2].1.clone())
        );
        // Degraded and held: both said, status from its last word.
        let mut held = heard.clone();
        held["status"] = json!("held");
        held["degraded"] = json!(true);
        let got = series(&held, &mut seen, false);
        assert_eq!(
            got[1].1,
            json!({"agent": 2, "from": "running", "to": "held"})
        );
        assert_eq!(
            got[2].1,
            json!({"agent": 2, "neighbours": 2, "degraded": true})
        );
        // No state message yet, no report: no telemetry, nothing guessed.
        let silent = json!({"id": 3, "x": null, "s": null, "status": "unknown",
                            "neighbours_heard": null, "degraded": null});
        let got = series(&silent, &mut seen, true);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].0, Series::Status);
    }

    #[test]
    fn every_live_channel_has_the_recordings_schema() {
        let f = spfc_core::formation::Formation::parse(
            "f.toml",
            include_str!("../../../config/triangle/formation.toml"),
            spfc_wire::Key::new(&[1; 32]),
        )
        .unwrap();
        let hub = Hub::new(&f);
        let adv: Value = serde_json::from_str(&hub.advertise()).unwrap();
        let ch = adv["channels"].as_array().unwrap();
        assert_eq!(ch.len(), 2 + 3 * 4);
        for c in ch {
            let name = c["schemaName"].as_str().unwrap();
            let want = fx::schema(name).or_else(|| spfc_schemas::schema(name));
            assert_eq!(
                c["schema"].as_str().unwrap(),
                want.unwrap().to_string(),
                "{}",
                c["topic"]
            );
        }
        assert!(ch.iter().any(|c| c["topic"] == "/agent3/telemetry"));
    }
}
