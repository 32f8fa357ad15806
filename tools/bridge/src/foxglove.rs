//! Foxglove live: Foxglove's WebSocket protocol (subprotocol `foxglove.websocket.v1`,
//! github.com/foxglove/ws-protocol `docs/spec.md`), so Foxglove or Lichtblick opens
//! `ws://HOST:PORT` and sees the formation as it drives, on the channels and schemas of the
//! MCAP recordings (JSON encoding, `jsonschema` schemas): `/tf` (`foxglove.FrameTransform`,
//! `world` → `agentK`), `/agentK/pose` (`foxglove.PoseInFrame`) and `/lab/scene`
//! (`foxglove.SceneUpdate`: the current plan's path).
//!
//! On connect the server sends `serverInfo` and `advertise` (text); a client's `subscribe`
//! and `unsubscribe` (text) choose channels; each message goes out as a binary frame:
//! opcode `0x01`, `u32` LE subscription id, `u64` LE receive time (ns), the JSON payload.
//! One thread accepts, one thread per client; a slow client loses messages (its queue is
//! bounded), it never holds the publisher back.

use spfc_core::formation::Formation;
use spfc_logs::recording::WORLD;
use spfc_logs::recording::foxglove::{self as fx, FrameTransform, PoseInFrame, SceneUpdate, Time};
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
        Hub {
            channels,
            agents,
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
                    "schema": fx::schema(c.schema_name).map(|s| s.to_string()).unwrap_or_default(),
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
