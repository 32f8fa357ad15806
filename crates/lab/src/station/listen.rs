//! The station's two ears: the NatNet stream (every rigid body's floor pose, through the hal
//! client) and the agents' state messages (sent to the formation's `station` address).

use super::bodies;
use super::live::Live;
use spfc_core::formation::Member;
use spfc_hal::natnet::{self, ClientSettings};
use spfc_wire::{self as peer, Key, OperatorKey, message, report};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Read frames until `stop`; reconnect (every second) when the server goes away.
pub fn mocap(
    settings: ClientSettings,
    members: Vec<Member>,
    live: Arc<Mutex<Live>>,
    stop: Arc<AtomicBool>,
) {
    mocap_with(settings, members, live, stop, |_, _| {});
}

/// [`mocap`], and `frame` called with each frame's (arrival, (agent, floor pose) of every
/// tracked member) after `live` has it (the ROS 2 bridge publishes from here).
pub fn mocap_with(
    settings: ClientSettings,
    members: Vec<Member>,
    live: Arc<Mutex<Live>>,
    stop: Arc<AtomicBool>,
    mut frame: impl FnMut(Instant, &[(u32, [f64; 3])]),
) {
    while !stop.load(Ordering::Relaxed) {
        let mut client = match natnet::Client::connect(settings) {
            Ok(c) => c,
            Err(e) => {
                set_mocap(&live, format!("not connected: {e}"));
                std::thread::sleep(Duration::from_secs(1));
                continue;
            }
        };
        // Rigid body → agent, names looked up in this server's model list. The names are
        // shown on the page; a server that does not answer is an error only when a member
        // is named by its rigid body's name.
        let names = match client.rigid_body_names(Duration::from_secs(2)) {
            Ok(n) => Ok(n),
            Err(e) if bodies::needs_names(&members) => Err(format!("model definitions: {e}")),
            Err(_) => Ok(Vec::new()),
        };
        let map = match names.and_then(|n| bodies::resolve(&members, &n).map(|m| (m, n))) {
            Ok((m, n)) => {
                if let Ok(mut l) = live.lock() {
                    l.bodies(&m, &n);
                }
                m
            }
            Err(e) => {
                set_mocap(&live, e);
                std::thread::sleep(Duration::from_secs(1));
                continue;
            }
        };
        let s = client.settings();
        set_mocap(
            &live,
            format!("connected to {}: {} on {}", s.server, s.transport, s.iface),
        );
        while !stop.load(Ordering::Relaxed) {
            let r = client.next_frame(Duration::from_millis(500), |r| {
                let mut poses = Vec::new();
                for b in r.frame.rigid_bodies() {
                    if !b.tracking_valid() || b.id < 0 {
                        continue;
                    }
                    let p = b.position.map(f64::from);
                    let q = b.orientation.map(f64::from);
                    let f = settings.up_axis.to_floor(p, q);
                    if f.x.is_finite()
                        && f.y.is_finite()
                        && f.theta.is_finite()
                        && let Some(agent) = bodies::agent_of(&map, b.id)
                    {
                        poses.push((agent, [f.x, f.y, f.theta]));
                    }
                }
                (r.received, poses)
            });
            let (at, poses) = match r {
                Ok(r) => r,
                Err(natnet::ClientError::Timeout) => continue,
                Err(e) => {
                    set_mocap(&live, format!("lost: {e}"));
                    break;
                }
            };
            if let Ok(mut l) = live.lock() {
                for (id, p) in &poses {
                    l.pose(*id, *p, at);
                }
            }
            frame(at, &poses);
        }
    }
}

fn set_mocap(live: &Mutex<Live>, s: String) {
    if let Ok(mut l) = live.lock() {
        l.mocap = s;
    }
}

/// Take the agents' authentic state messages and status reports, and signed plans sent by
/// others, from `sock` until `stop`; answer clock probes ([`spfc_wire::clock`]).
pub fn states(
    sock: UdpSocket,
    key: Key,
    operator: OperatorKey,
    live: Arc<Mutex<Live>>,
    stop: Arc<AtomicBool>,
) {
    let _ = sock.set_read_timeout(Some(Duration::from_millis(200)));
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = sock.recv_from(&mut buf) else {
            continue;
        };
        let t2 = spfc_hal::clock::unix_ns();
        if buf[..n].get(5) == Some(&peer::KIND_CLOCK) {
            // `spfc doctor`'s clock probe: answered in place as the station (id 0).
            if peer::clock::Repr::answer_in_place(
                &mut buf[..n],
                &key,
                0,
                t2,
                spfc_hal::clock::unix_ns,
            ) {
                let _ = sock.send_to(&buf[..n], from);
            }
            continue;
        }
        // Forged or foreign datagrams fail the tag and are dropped.
        let b = &buf[..n];
        if b.get(5) == Some(&peer::KIND_PATH) {
            // A signed plan from `spfc plan --send`, to draw.
            if let Some(m) = super::heard::verify(b, &operator)
                && let Ok(mut l) = live.lock()
            {
                l.heard_plan(&m);
            }
        } else if b.get(5) == Some(&peer::KIND_REPORT) {
            if let Ok(r) = report::Repr::parse_bytes(b, &key)
                && let Ok(mut l) = live.lock()
            {
                l.report(r, Instant::now());
            }
        } else if let Ok(m) = message::Repr::parse_bytes(b, &key)
            && let Ok(mut l) = live.lock()
        {
            l.state(m, Instant::now());
        }
    }
}
