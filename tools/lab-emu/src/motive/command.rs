//! The command port: answers what NatNet clients ask (as PacketClient.cpp and NatNetClient.py do).

use super::{CLOCK_HZ, Shared, Subscriber};
use spfc_hal::natnet::command::{
    EchoResponse, Response, emit_bare_text_response, parse_echo_request, parse_request,
};
use spfc_hal::natnet::modeldef::emit_rigid_bodies;
use spfc_hal::natnet::sender::{SenderRepr, ServerFields, ServerInfoRepr};
use spfc_hal::natnet::{MessageId, Packet, Version};
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn sender(shared: &Shared) -> SenderRepr<'static> {
    let v = shared.args.version;
    // Motive 3.x speaks NatNet 4.x, Motive 2.x NatNet 3.x (the captures).
    let app = if v.major >= 4 {
        [3, 1, 0, 0]
    } else {
        [2, 3, 0, 0]
    };
    SenderRepr {
        name: b"Motive",
        app_version: app,
        natnet_version: v.to_bytes(),
    }
}

fn subscriber(shared: &Shared, addr: SocketAddr, now: Instant) -> Subscriber {
    Subscriber {
        addr,
        seen: now,
        version: shared.args.version,
        changed: false,
    }
}

/// The bitstream `from` receives: its own choice in unicast, else the server's.
fn current_version(shared: &Shared, from: SocketAddr) -> Version {
    let c = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
    c.iter()
        .find(|s| s.addr == from)
        .map_or(shared.args.version, |s| s.version)
}

/// NAT_RESPONSE to `"Bitstream"`: `Bitstream,M.m.0.0` without a NUL, the form natnetsdk's
/// NatNetClient.py parses (see `emit_bare_text_response`).
fn bitstream_reply(v: Version, out: &mut [u8]) -> Option<usize> {
    let mut text = [0u8; 32];
    let mut w = &mut text[..];
    write!(w, "Bitstream,{}.{}.0.0", v.major, v.minor).ok()?;
    let n = 32 - w.len();
    emit_bare_text_response(&text[..n], out).ok()
}

/// `"Bitstream,M.m[.b.r]"`: switch what `from` receives (unicast only, as both
/// OptiTrack samples allow it). Returns the NAT_RESPONSE code: 0 when switched, -1 when refused
/// (multicast, a client that never connected, or a version outside 2.6 … the server's own).
fn switch_version(shared: &Shared, from: SocketAddr, arg: &[u8]) -> i32 {
    let Some(v) = std::str::from_utf8(arg)
        .ok()
        .and_then(|a| a.parse::<Version>().ok())
    else {
        return -1;
    };
    if shared.args.unicast && v.at_least(2, 6) && v <= shared.args.version {
        let mut c = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = c.iter_mut().find(|s| s.addr == from) {
            s.changed |= s.version != v;
            s.version = v;
            return 0;
        }
    }
    -1
}

/// Build the reply to one datagram into `out`; `None` when no reply is due.
fn reply(
    shared: &Shared,
    packet: Packet<&[u8]>,
    from: SocketAddr,
    out: &mut [u8],
) -> Option<usize> {
    let args = &shared.args;
    let touch = |connect: bool| {
        let mut c = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
        let now = Instant::now();
        match c.iter_mut().find(|s| s.addr == from) {
            // A new NAT_CONNECT starts over at the server's version, as a new client would.
            Some(s) if connect => *s = subscriber(shared, from, now),
            Some(s) => s.seen = now,
            None => c.push(subscriber(shared, from, now)),
        }
    };
    let forget = || {
        let mut c = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
        c.retain(|s| s.addr != from);
    };
    match packet.message() {
        MessageId::Connect | MessageId::Discovery => {
            if packet.message() == MessageId::Connect {
                touch(true);
            }
            let info = ServerInfoRepr {
                sender: sender(shared),
                server: args.version.at_least(3, 0).then_some(ServerFields {
                    clock_frequency: CLOCK_HZ,
                    data_port: args.data_port,
                    multicast: !args.unicast,
                    multicast_group: args.group,
                }),
            };
            info.emit(out).ok()
        }
        MessageId::KeepAlive => {
            touch(false);
            None
        }
        MessageId::Disconnect => {
            forget();
            None
        }
        MessageId::RequestModelDef => {
            let bodies: Vec<(&str, i32)> = shared
                .world
                .robots
                .iter()
                .map(|r| (r.name.as_str(), r.id))
                .collect();
            emit_rigid_bodies(args.version, &bodies, out).ok()
        }
        MessageId::EchoRequest => {
            let stamp = parse_echo_request(packet).ok()?;
            EchoResponse {
                request_stamp: stamp,
                server_ticks: shared.ticks(Instant::now()),
            }
            .emit(out)
            .ok()
        }
        MessageId::Request => match parse_request(packet).ok()? {
            b"FrameRate" => Response::Value((args.rate_hz as f32).to_le_bytes())
                .emit(out)
                .ok(),
            b"Bitstream" => bitstream_reply(current_version(shared, from), out),
            r if r.starts_with(b"Bitstream,") => {
                let code = switch_version(shared, from, &r[b"Bitstream,".len()..]);
                Response::Value(code.to_le_bytes()).emit(out).ok()
            }
            _ => sender(shared)
                .emit_as(MessageId::UnrecognizedRequest, out)
                .ok(),
        },
        _ => None,
    }
}

pub(crate) fn run(sock: UdpSocket, shared: &Shared, stop: &AtomicBool) {
    if let Err(e) = sock.set_read_timeout(Some(Duration::from_millis(50))) {
        eprintln!("lab-emu: motive: command socket: {e}");
        return;
    }
    let mut buf = vec![0u8; 1 << 16];
    let mut out = vec![0u8; 1 << 16];
    while !stop.load(Ordering::Relaxed) {
        let (n, from) = match sock.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            // ICMP port-unreachable from a client that went away shows up here on Linux.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => {
                eprintln!("lab-emu: motive: command socket: {e}");
                return;
            }
        };
        // Only this host or the emulated lab's private network, by design.
        let near = match from.ip() {
            std::net::IpAddr::V4(a) => super::lab_address(a),
            std::net::IpAddr::V6(a) => a.is_loopback(),
        };
        if !near {
            continue;
        }
        let Ok(packet) = Packet::new_checked(&buf[..n]) else {
            continue;
        };
        if let Some(len) = reply(shared, packet, from, &mut out) {
            let _ = sock.send_to(&out[..len], from);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;
    use spfc_hal::natnet::command::emit_request;
    use std::sync::{Arc, Mutex};

    fn shared(version: Version, unicast: bool) -> Shared {
        Shared {
            args: super::super::Args {
                version,
                unicast,
                ..Default::default()
            },
            world: Arc::new(World::new(&[(0.0, 0.0, 0.0)])),
            epoch: Instant::now(),
            clients: Mutex::new(Vec::new()),
        }
    }

    fn ask(shared: &Shared, from: SocketAddr, datagram: &[u8]) -> Vec<u8> {
        let mut out = [0xAAu8; 1024];
        let p = Packet::new_checked(datagram).unwrap();
        let n = reply(shared, p, from, &mut out).unwrap_or(0);
        out[..n].to_vec()
    }

    fn request(command: &str) -> Vec<u8> {
        let mut b = [0u8; 64];
        let n = emit_request(command, &mut b).unwrap();
        b[..n].to_vec()
    }

    fn connect() -> Vec<u8> {
        // NAT_CONNECT with an empty payload: enough for the emulator.
        vec![0, 0, 0, 0]
    }

    #[test]
    fn bitstream_reply_is_the_text_without_a_nul() {
        let s = shared(Version::V4_1, false);
        let from: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let r = ask(&s, from, &request("Bitstream"));
        // id 3 (NAT_RESPONSE), nDataBytes 17 = len("Bitstream,4.1.0.0"), no NUL after it.
        let mut golden = vec![3, 0, 17, 0];
        golden.extend_from_slice(b"Bitstream,4.1.0.0");
        assert_eq!(r, golden);
        let p = Packet::new_checked(&r[..]).unwrap();
        assert_eq!(
            Response::parse(p).unwrap(),
            Response::Text(b"Bitstream,4.1.0.0")
        );
    }

    #[test]
    fn a_unicast_client_switches_its_own_bitstream() {
        let s = shared(Version::V4_1, true);
        let (a, b): (SocketAddr, SocketAddr) = (
            "127.0.0.1:5000".parse().unwrap(),
            "127.0.0.1:5001".parse().unwrap(),
        );
        // Before NAT_CONNECT there is no subscriber to switch: -1.
        assert_eq!(
            ask(&s, a, &request("Bitstream,3.1")),
            [3, 0, 4, 0, 0xFF, 0xFF, 0xFF, 0xFF]
        );
        ask(&s, a, &connect());
        ask(&s, b, &connect());
        assert_eq!(
            ask(&s, a, &request("Bitstream,3.1")),
            [3, 0, 4, 0, 0, 0, 0, 0]
        );
        assert_eq!(
            &ask(&s, a, &request("Bitstream"))[4..],
            b"Bitstream,3.1.0.0"
        );
        assert_eq!(
            &ask(&s, b, &request("Bitstream"))[4..],
            b"Bitstream,4.1.0.0"
        );
        let c = s.clients.lock().unwrap();
        assert_eq!(
            c.iter().map(|s| (s.version, s.changed)).collect::<Vec<_>>(),
            [(Version::V3_1, true), (Version::V4_1, false)]
        );
        drop(c);
        // Above the server's own version, or garbage: refused, nothing changes.
        for bad in ["Bitstream,4.2", "Bitstream,2.5", "Bitstream,x"] {
            assert_eq!(&ask(&s, a, &request(bad))[4..], [0xFF; 4], "{bad}");
        }
        assert_eq!(
            &ask(&s, a, &request("Bitstream"))[4..],
            b"Bitstream,3.1.0.0"
        );
        // A new NAT_CONNECT starts over at the server's version.
        ask(&s, a, &connect());
        assert_eq!(
            &ask(&s, a, &request("Bitstream"))[4..],
            b"Bitstream,4.1.0.0"
        );
    }

    #[test]
    fn multicast_refuses_a_bitstream_switch() {
        let s = shared(Version::V4_1, false);
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        ask(&s, a, &connect());
        assert_eq!(&ask(&s, a, &request("Bitstream,3.1"))[4..], [0xFF; 4]);
        assert_eq!(
            &ask(&s, a, &request("Bitstream"))[4..],
            b"Bitstream,4.1.0.0"
        );
    }
}
