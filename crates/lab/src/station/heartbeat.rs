//! The station's heartbeat (formation `station_heartbeat`): a signed [`Command::Heartbeat`]
//! to every agent four times per limit (at most every 0.5 s), so that one or two lost
//! datagrams never hold a formation, and a station that is gone (crashed, unplugged, its
//! Wi-Fi down) holds every robot that drives within the limit.

use super::live::Live;
use crate::operator::Station;
use spfc_core::formation::Formation;
use spfc_wire::command::{self, Command};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How often the station sends its heartbeat for a limit of `limit_s` (s).
pub fn interval(limit_s: f64) -> Duration {
    Duration::from_secs_f64((limit_s / 4.0).clamp(0.05, 0.5))
}

/// Send heartbeats until `stop`; the count goes to the page.
pub fn run(
    f: Arc<Formation>,
    st: Arc<Station>,
    live: Arc<Mutex<Live>>,
    stop: Arc<AtomicBool>,
    sock: UdpSocket,
) {
    let Some(limit) = f.station_heartbeat else {
        return;
    };
    let to: Vec<SocketAddr> = f.members().iter().map(|m| m.address).collect();
    let mut timer = spfc_hal::rt::Periodic::new(interval(limit), Duration::ZERO, Instant::now());
    let mut buf = [0u8; command::LEN];
    let mut count = 0u64;
    while !stop.load(Ordering::Relaxed) {
        timer.wait();
        count += 1;
        let beat = command::Repr {
            command: Command::Heartbeat,
            number: count,
            issued_unix_ns: spfc_hal::clock::unix_ns(),
        };
        if beat.emit(&mut buf, &st.key).is_err() {
            continue;
        }
        for a in &to {
            // A lost heartbeat is what the four per limit are for.
            let _ = sock.send_to(&buf, a);
        }
        if let Ok(mut l) = live.lock() {
            l.heartbeats = count;
        }
    }
}
