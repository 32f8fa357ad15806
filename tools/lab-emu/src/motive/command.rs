//! The command port: answers what NatNet clients ask (natnet.md §3, §4, §9).

use super::{CLOCK_HZ, Shared};
use spfc_hal::natnet::command::{EchoResponse, Response, parse_echo_request, parse_request};
use spfc_hal::natnet::modeldef::emit_rigid_bodies;
use spfc_hal::natnet::sender::{SenderRepr, ServerFields, ServerInfoRepr};
use spfc_hal::natnet::{MessageId, Packet};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn sender(shared: &Shared) -> SenderRepr<'static> {
    let v = shared.args.version;
    // Motive 3.x speaks NatNet 4.x, Motive 2.x NatNet 3.x (natnet.md §12 and the captures).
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

/// Build the reply to one datagram into `out`; `None` when no reply is due.
fn reply(
    shared: &Shared,
    packet: Packet<&[u8]>,
    from: SocketAddr,
    out: &mut [u8],
) -> Option<usize> {
    let args = &shared.args;
    let touch = |remove: bool| {
        let mut c = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
        c.retain(|(a, _)| *a != from);
        if !remove {
            c.push((from, Instant::now()));
        }
    };
    match packet.message() {
        MessageId::Connect | MessageId::Discovery => {
            if packet.message() == MessageId::Connect {
                touch(false);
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
            touch(true);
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
            b"Bitstream" => {
                let text = format!(
                    "Bitstream,{}.{}.0.0",
                    args.version.major, args.version.minor
                );
                Response::Text(text.as_bytes()).emit(out).ok()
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
