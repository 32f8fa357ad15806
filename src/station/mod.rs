//! `spfc station` (issue 18): the operator's side of the lab in a browser. It reads the NatNet
//! stream itself, hears the agents' state messages at the formation's `station` address, and
//! serves a live floor map with goal, Go, Stop all and Resume. The web stack lives here, on the
//! lab PC, never in the robot's executive (`spfc run` does not link any of it in its loop).

pub mod control;
pub mod http;
pub mod listen;
pub mod live;

use crate::cli::operator::Station;
use crate::formation::Formation;
use spfc_hal::natnet::ClientSettings;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// What `start` needs.
pub struct Options {
    pub formation: Formation,
    pub station: Station,
    pub mocap: ClientSettings,
    /// The HTTP listen address (default loopback).
    pub http: SocketAddr,
    /// The operator token; `None`: a fresh random one.
    pub token: Option<String>,
}

/// A running station.
pub struct Running {
    pub url: String,
    pub token: String,
    pub live: Arc<Mutex<live::Live>>,
    pub stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Running {
    /// Stop every thread (the WebSocket threads end at their next push).
    pub fn shutdown(self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

/// Bind the sockets (errors name the address) and start the listeners and the server.
pub fn start(o: Options) -> Result<Running, String> {
    let Some(state_addr) = o.formation.station else {
        return Err(format!(
            "{}: no station address: add station = \"IP:PORT\" (where the agents send their \
             state for the station)",
            o.formation.file
        ));
    };
    let sock = UdpSocket::bind(state_addr)
        .map_err(|e| format!("station address {state_addr} (formation `station`): {e}"))?;
    let server = tiny_http::Server::http(o.http).map_err(|e| format!("--http {}: {e}", o.http))?;
    let http_addr = server
        .server_addr()
        .to_ip()
        .ok_or("the HTTP server has no IP address")?;
    let token = match o.token {
        Some(t) => t,
        None => spfc_hal::peer::to_hex32(&crate::cli::operator::random_key()?)[..32].to_string(),
    };
    let live = Arc::new(Mutex::new(live::Live::new(&o.formation)));
    let stop = Arc::new(AtomicBool::new(false));
    let key = o.formation.key.clone();
    let sh = Arc::new(http::Shared {
        formation: Arc::new(o.formation),
        station: Arc::new(o.station),
        live: live.clone(),
        token: token.clone(),
        stop: stop.clone(),
    });
    let mut threads = Vec::new();
    let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
        std::thread::Builder::new()
            .name(name.into())
            .spawn(f)
            .map_err(|e| format!("thread {name}: {e}"))
    };
    let (l, s) = (live.clone(), stop.clone());
    threads.push(spawn(
        "station-mocap",
        Box::new(move || listen::mocap(o.mocap, l, s)),
    )?);
    let (l, s) = (live.clone(), stop.clone());
    threads.push(spawn(
        "station-states",
        Box::new(move || listen::states(sock, key, l, s)),
    )?);
    threads.push(spawn(
        "station-http",
        Box::new(move || http::serve(server, sh)),
    )?);
    Ok(Running {
        url: format!("http://{http_addr}/"),
        token,
        live,
        stop,
        threads,
    })
}
