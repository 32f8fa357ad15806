//! The station's web side: one embedded page, `GET /api/state`, a WebSocket of the same state
//! at [`PUSH_HZ`], and the token-guarded control calls. tiny_http serves (a small, synchronous
//! server: no async runtime to build on a 2-core lab PC); tungstenite speaks WebSocket on the
//! connection tiny_http hands over after the upgrade.

use super::control;
use super::live::Live;
use crate::operator::Station;
use spfc_core::formation::Formation;
use spfc_wire::command::Command;
use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tiny_http::{Header, Method, Request, Response};

/// WebSocket updates per second.
pub const PUSH_HZ: f64 = 20.0;
/// Largest request body read (a goal is ~50 bytes).
const MAX_BODY: u64 = 4096;

const PAGE: &str = include_str!("page.html");

pub struct Shared {
    pub formation: Arc<Formation>,
    pub station: Arc<Station>,
    pub live: Arc<Mutex<Live>>,
    pub token: String,
    pub stop: Arc<AtomicBool>,
}

/// Serve until `stop`.
pub fn serve(server: tiny_http::Server, sh: Arc<Shared>) {
    while !sh.stop.load(Ordering::Relaxed) {
        match server.recv_timeout(Duration::from_millis(200)) {
            Ok(Some(req)) => handle(req, &sh),
            Ok(None) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

fn header(k: &str, v: &str) -> Header {
    Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("static header")
}

fn json(code: u16, v: &serde_json::Value) -> Response<std::io::Cursor<Vec<u8>>> {
    Response::from_string(v.to_string())
        .with_status_code(code)
        .with_header(header("Content-Type", "application/json"))
        .with_header(header("Cache-Control", "no-store"))
}

fn err(code: u16, msg: &str) -> Response<std::io::Cursor<Vec<u8>>> {
    json(code, &serde_json::json!({ "error": msg }))
}

fn get_header<'a>(req: &'a Request, name: &'static str) -> Option<&'a str> {
    req.headers()
        .iter()
        .find(|h| h.field.equiv(name))
        .map(|h| h.value.as_str())
}

/// 401 without a bearer token, 403 with a wrong one.
fn authorised(req: &Request, token: &str) -> Result<(), u16> {
    let Some(v) = get_header(req, "Authorization") else {
        return Err(401);
    };
    let Some(given) = v.strip_prefix("Bearer ") else {
        return Err(401);
    };
    // Same time whatever the first wrong byte.
    let same = given.len() == token.len()
        && given
            .bytes()
            .zip(token.bytes())
            .fold(0u8, |a, (x, y)| a | (x ^ y))
            == 0;
    if same { Ok(()) } else { Err(403) }
}

fn handle(mut req: Request, sh: &Arc<Shared>) {
    let path = req.url().split('?').next().unwrap_or("").to_string();
    let method = req.method().clone();
    if method == Method::Get && path == "/ws" {
        return websocket(req, sh.clone());
    }
    let resp = match (&method, path.as_str()) {
        (Method::Get, "/") => Response::from_string(PAGE)
            .with_header(header("Content-Type", "text/html; charset=utf-8"))
            .with_header(header("Cache-Control", "no-store")),
        (Method::Get, "/api/state") => {
            let v = sh.live.lock().map(|l| l.to_json(Instant::now()));
            match v {
                Ok(v) => json(200, &v),
                Err(_) => err(500, "state poisoned"),
            }
        }
        (
            Method::Post,
            p @ ("/api/goal" | "/api/go" | "/api/stop" | "/api/resume" | "/api/mission"),
        ) => match authorised(&req, &sh.token) {
            Err(401) => err(
                401,
                "control needs Authorization: Bearer TOKEN (printed by the station at start)",
            ),
            Err(_) => err(403, "wrong operator token"),
            Ok(()) => {
                let mut body = String::new();
                let _ = req.as_reader().take(MAX_BODY).read_to_string(&mut body);
                control_call(p, &body, sh)
            }
        },
        _ => err(
            404,
            "no such page; the station serves /, /ws and /api/{state,goal,go,stop,resume,mission}",
        ),
    };
    let _ = req.respond(resp);
}

fn control_call(path: &str, body: &str, sh: &Shared) -> Response<std::io::Cursor<Vec<u8>>> {
    match path {
        "/api/goal" => {
            let v: serde_json::Value = match serde_json::from_str(body) {
                Ok(v) => v,
                Err(e) => {
                    return err(
                        400,
                        &format!("body: {e}; expected {{\"x\":..,\"y\":..,\"theta_deg\":..}}"),
                    );
                }
            };
            let num = |k: &str| v.get(k).and_then(serde_json::Value::as_f64);
            let (Some(x), Some(y), Some(th)) = (num("x"), num("y"), num("theta_deg")) else {
                return err(400, "expected numbers x, y (m) and theta_deg");
            };
            match control::set_goal(&sh.formation, &sh.live, [x, y, th.to_radians()]) {
                Ok(p) => json(
                    200,
                    &serde_json::json!({"word": p.word, "length": p.path.length(), "warning": p.warning}),
                ),
                Err(e) => err(409, &e),
            }
        }
        "/api/mission" => {
            let m = serde_json::from_str(body)
                .map_err(|e| e.to_string())
                .and_then(|v| super::mission::Mission::parse(&v));
            match (m, sh.live.lock()) {
                (Ok(m), Ok(mut l)) => {
                    let n = m.goals.len();
                    l.mission = (n > 0).then_some(m);
                    json(200, &serde_json::json!({"goals": n}))
                }
                (Err(e), _) => err(400, &e),
                (_, Err(_)) => err(500, "state poisoned"),
            }
        }
        "/api/go" => match control::go(&sh.formation, &sh.station, &sh.live) {
            Ok(n) => {
                let id = sh.live.lock().map(|l| l.short_id(n)).unwrap_or_default();
                json(
                    200,
                    &serde_json::json!({"plan": n, "plan_id": id, "start_in_s": control::START_IN_S}),
                )
            }
            Err(e) => err(409, &e),
        },
        _ => {
            let cmd = if path == "/api/stop" {
                Command::StopAll
            } else {
                Command::Resume
            };
            control::command(
                sh.formation.clone(),
                sh.station.clone(),
                sh.live.clone(),
                cmd,
            );
            json(
                200,
                &serde_json::json!({"sent": path.trim_start_matches("/api/")}),
            )
        }
    }
}

/// Upgrade to a WebSocket and push the state at [`PUSH_HZ`] until the browser goes away.
fn websocket(req: Request, sh: Arc<Shared>) {
    let Some(key) = get_header(&req, "Sec-WebSocket-Key").map(str::to_string) else {
        let _ = req.respond(err(400, "a WebSocket upgrade needs Sec-WebSocket-Key"));
        return;
    };
    // RFC 6455 §4.2.2: the accept value is base64(SHA-1(key + GUID)), which tungstenite derives.
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let resp = Response::empty(101)
        .with_header(header("Upgrade", "websocket"))
        .with_header(header("Connection", "Upgrade"))
        .with_header(header("Sec-WebSocket-Accept", &accept));
    let stream = req.upgrade("websocket", resp);
    std::thread::spawn(move || {
        let mut ws = tungstenite::WebSocket::from_raw_socket(
            stream,
            tungstenite::protocol::Role::Server,
            None,
        );
        let period = Duration::from_secs_f64(1.0 / PUSH_HZ);
        // Sleep only (spin 0): a page update is no deadline worth a core.
        let mut timer = spfc_hal::rt::Periodic::new(period, Duration::ZERO, Instant::now());
        while !sh.stop.load(Ordering::Relaxed) {
            timer.wait();
            let Ok(text) = sh
                .live
                .lock()
                .map(|l| l.to_json(Instant::now()).to_string())
            else {
                break;
            };
            // A browser that closed its tab fails the write: the thread ends.
            if ws.send(tungstenite::Message::text(text)).is_err() {
                break;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    #[test]
    fn control_needs_the_bearer_token() {
        let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
        let addr = server.server_addr().to_ip().unwrap();
        let ask = move |auth: Option<&'static str>| {
            use std::io::{Read, Write};
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            let h = auth.map_or(String::new(), |a| format!("Authorization: {a}\r\n"));
            write!(s, "POST /api/go HTTP/1.1\r\nHost: x\r\n{h}Content-Length: 0\r\nConnection: close\r\n\r\n").unwrap();
            let _ = s.read(&mut [0u8; 1]);
        };
        for (auth, want) in [
            (None, Err(401)),
            (Some("Basic abc"), Err(401)),
            (Some("Bearer abd"), Err(403)),
            (Some("Bearer ab"), Err(403)),
            (Some("Bearer abc"), Ok(())),
        ] {
            let t = std::thread::spawn(move || ask(auth));
            let req = server.recv().unwrap();
            assert_eq!(super::authorised(&req, "abc"), want, "{auth:?}");
            drop(req);
            t.join().unwrap();
        }
    }
}
