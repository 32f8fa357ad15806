//! `spfc station`: the operator's side of the lab in a browser. It reads the NatNet
//! stream itself, hears the agents' state messages at the formation's `station` address, and
//! serves a live floor map with goal, Go, Stop all and Resume. The web stack lives here, on the
//! lab PC, never in the robot's executive (`spfc run` does not link any of it in its loop).

pub mod bodies;
pub mod control;
pub mod heard;
pub mod http;
pub mod listen;
pub mod live;
pub mod mission;
pub mod placement;
pub mod report;

use crate::operator::Station;
use spfc_core::formation::Formation;
use spfc_hal::natnet::{ClientSettings, Transport};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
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
        None => spfc_wire::to_hex32(&crate::operator::random_key()?)[..32].to_string(),
    };
    let live = Arc::new(Mutex::new(live::Live::new(&o.formation)));
    let stop = Arc::new(AtomicBool::new(false));
    let key = o.formation.key.clone();
    let operator = o.formation.operator.clone();
    let members = o.formation.members().to_vec();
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
        Box::new(move || listen::mocap(o.mocap, members, l, s)),
    )?);
    let (l, s) = (live.clone(), stop.clone());
    threads.push(spawn(
        "station-states",
        Box::new(move || listen::states(sock, key, operator, l, s)),
    )?);
    let (f, st, l, s) = (
        sh.formation.clone(),
        sh.station.clone(),
        live.clone(),
        stop.clone(),
    );
    threads.push(spawn(
        "station-mission",
        Box::new(move || mission::run(f, st, l, s)),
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

/// The mocap settings of a station: every body (the client's body filter is not used).
/// `iface` 0.0.0.0 is the address of the route to `server`; [`Transport::AsServer`] takes the
/// stream Motive announces.
pub fn mocap_settings(
    server: SocketAddrV4,
    iface: Ipv4Addr,
    transport: Transport,
) -> ClientSettings {
    ClientSettings {
        server,
        iface,
        transport,
        connect_timeout: std::time::Duration::from_secs(2),
        ..ClientSettings::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;
    use spfc_wire::message::{Repr, Status};
    use std::time::{Duration, Instant};

    fn status_of(r: &Running, id: usize) -> serde_json::Value {
        r.live.lock().unwrap().to_json(Instant::now())["agents"][id].clone()
    }

    #[test]
    fn the_station_hears_an_agent_that_dies_and_comes_back_and_needs_an_address() {
        let text = include_str!("../../../../config/triangle/formation.toml");
        let key = Key::new(&[5; 32]);
        let no_addr = Formation::parse("t.toml", text, key.clone()).unwrap();
        let st = || Station::new(spfc_config::keys::test_station(), "/nonexistent".into());
        let opts = |f: Formation| Options {
            formation: f,
            station: st(),
            // Nobody streams there: the mocap thread keeps retrying, the rest works.
            mocap: ClientSettings {
                connect_timeout: Duration::from_millis(200),
                transport: spfc_hal::natnet::Transport::Unicast,
                server: "127.0.0.1:9".parse().unwrap(),
                ..ClientSettings::default()
            },
            http: "127.0.0.1:0".parse().unwrap(),
            token: Some("t".into()),
        };
        let e = start(opts(no_addr)).err().unwrap();
        assert!(e.contains("station = \"IP:PORT\""), "{e}");
        let port = UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let text = text.replacen(
            "\nkey_file",
            &format!("\nstation = \"127.0.0.1:{port}\"\nkey_file"),
            1,
        );
        let f = Formation::parse("t.toml", &text, key.clone()).unwrap();
        let r = start(opts(f)).unwrap();
        assert!(r.url.starts_with("http://127.0.0.1:"), "{}", r.url);
        let agent = UdpSocket::bind("127.0.0.1:0").unwrap();
        let send = |epoch: u64, seq: u64, k: &Key| {
            let m = Repr {
                agent: 2,
                epoch,
                sequence: seq,
                sent_ns: spfc_hal::clock::unix_ns(),
                path_hash: 0,
                s: 0.5,
                sdot: 0.2,
                ey: 0.25,
                status: Status::RUNNING,
            };
            let mut b = [0u8; spfc_wire::message::LEN];
            m.emit(&mut b, k).unwrap();
            agent.send_to(&b, ("127.0.0.1", port)).unwrap();
        };
        let wait = |what: &str, ok: &dyn Fn(&serde_json::Value) -> bool| {
            let t0 = Instant::now();
            while !ok(&status_of(&r, 1)) {
                assert!(
                    t0.elapsed() < Duration::from_secs(3),
                    "{what}: {}",
                    status_of(&r, 1)
                );
                std::thread::sleep(Duration::from_millis(20));
            }
        };
        for seq in 1..=5 {
            send(100, seq, &key);
        }
        // A forgery (wrong key) is not heard.
        send(100, 6, &Key::new(&[6; 32]));
        wait("running", &|a| a["status"] == "running" && a["heard"] == 5);
        // Its status report over the same socket; a forged one (wrong key) is not heard.
        let report = |seq: u64, volts: f64, k: &Key| {
            let r = spfc_wire::report::Repr {
                agent: 2,
                epoch: 100,
                sequence: seq,
                sent_ns: 0,
                degraded: true,
                stalled: false,
                base_connected: true,
                mode: spfc_wire::report::OiMode::Full,
                voltage_v: volts,
                charge_ah: 1.0,
                capacity_ah: 2.0,
                step_p99_us: 900.0,
                accepted: 10,
                lost: 0,
                reason: 1,
                neighbours_heard: 1,
                neighbours_total: 2,
            };
            let mut b = [0u8; spfc_wire::report::LEN];
            r.emit(&mut b, k).unwrap();
            agent.send_to(&b, ("127.0.0.1", port)).unwrap();
        };
        report(1, 15.2, &key);
        report(2, 9.0, &Key::new(&[6; 32]));
        wait("reported", &|a| {
            a["status"] == "degraded" && a["battery_v"] == 15.2 && a["oi_mode"] == "full"
        });
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(status_of(&r, 1)["battery_v"], 15.2, "the forgery was taken");
        // The agent dies: silent after SILENT_AFTER_S.
        wait("silent", &|a| a["status"] == "silent");
        // It comes back with a new epoch, numbering from 1.
        send(200, 1, &key);
        wait("back", &|a| {
            a["status"] == "running" && a["heard"] == 6 && a["lost"] == 0
        });
        r.shutdown();
    }
}
