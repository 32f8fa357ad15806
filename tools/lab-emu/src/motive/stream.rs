//! NAT_FRAMEOFDATA at a fixed rate: absolute deadlines on the monotonic clock, missed slots
//! skipped (not burst) and counted, frames sent from the data port to the multicast group on
//! the loopback interface or to each unicast client.

use super::realism::Realism;
use super::{CLOCK_HZ, Shared};
use crate::world::Truth;
use socket2::{Domain, Protocol, Socket, Type};
use spfc_hal::natnet::frame::{FrameRepr, HiResStamps};
use spfc_hal::natnet::{RigidBody, Version};
use spfc_hal::rt::Periodic;
use std::io;
use std::net::{SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Frame params bit 3: "bitstream version changed" (NatNetTypes.h), on the
/// first frame a client receives after a `"Bitstream,M.m"` switch; PacketClient 4.1 skips
/// frames until it sees it.
const PARAMS_BITSTREAM_CHANGED: i16 = 0x08;

/// Unicast clients silent for longer than this are dropped (the SDK keeps alive every ≤ 2 s).
const CLIENT_TIMEOUT: Duration = Duration::from_secs(10);

/// The data socket: bound to the data port (frames come *from* it); for
/// multicast, sending on the bound interface with loop-back on. On loopback the TTL is 0, so
/// nothing leaves the host; on a lab network (`spfc demo --netns`) it is 1: one subnet.
pub(crate) fn data_socket(args: &super::Args) -> io::Result<UdpSocket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    // A client on the same host binds the group:port with SO_REUSEADDR; so do we.
    s.set_reuse_address(true)?;
    s.bind(&SocketAddr::V4(SocketAddrV4::new(args.bind, args.data_port)).into())?;
    if !args.unicast {
        s.set_multicast_if_v4(&args.bind)?;
        s.set_multicast_loop_v4(true)?;
        s.set_multicast_ttl_v4(u32::from(!args.bind.is_loopback()))?;
    }
    let _ = s.set_send_buffer_size(1 << 20);
    Ok(s.into())
}

/// The truth at `ago` seconds before now, from the body velocity (Truth holds the current pose).
fn back_propagate(t: Truth, ago: f64) -> Truth {
    let theta = t.theta - t.w * ago;
    Truth {
        x: t.x - t.v * t.theta.cos() * ago,
        y: t.y - t.v * t.theta.sin() * ago,
        theta,
        ..t
    }
}

pub(crate) fn run(sock: UdpSocket, shared: &Shared, stop: &AtomicBool) {
    let args = &shared.args;
    let world = &shared.world;
    let mut realism = Realism::new(args, world);
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let latency = Duration::from_secs_f64(args.latency_ms / 1000.0);
    let latency_ticks = (args.latency_ms / 1000.0 * CLOCK_HZ as f64) as u64;
    let group = SocketAddr::V4(SocketAddrV4::new(args.group, args.data_port));
    let mut buf = vec![0u8; 1 << 16];
    let mut bodies: Vec<RigidBody> = Vec::with_capacity(world.robots.len());
    let mut targets: Vec<(Version, bool, SocketAddr)> = Vec::new();
    // Sleep only: the kernel's tens of µs of overshoot are well inside Motive's own jitter.
    let mut timer = Periodic::new(period, Duration::ZERO, Instant::now());
    let mut slot = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // Skipped slots keep their frame numbers unused, as Motive's dropped frames do.
        slot += timer.wait().skipped;
        let now = Instant::now();
        let now_s = now.saturating_duration_since(world.epoch).as_secs_f64();
        // Hides are scripted faults: they run on the fault clock, at mid-exposure.
        // (−∞ before an announced start; the first frames' exposure is taken as 0).
        let fault_s = match world.fault_t() {
            t if t.is_finite() => (t - latency.as_secs_f64()).max(0.0),
            t => t,
        };
        bodies.clear();
        let age = latency.as_secs_f64() + realism.latency_error();
        for i in 0..world.robots.len() {
            let t = back_propagate(world.truth(i), age);
            let id = realism.mistakes.id[i];
            bodies.push(realism.observe(args, i, id, t, fault_s));
        }
        let transmit = shared.ticks(now);
        let frame = FrameRepr {
            // Motive numbers frames from its start; slot 0 is frame 1.
            frame_number: (slot + 1).min(i32::MAX as u64) as i32,
            rigid_bodies: &bodies,
            software_latency: args.latency_ms as f32,
            timecode: 0,
            timecode_subframe: 0,
            timestamp: slot as f64 / args.rate_hz,
            stamps: HiResStamps {
                camera_mid_exposure: transmit.saturating_sub(latency_ticks),
                // The real capture spends ≈ 84 % of the latency before the data reaches the host.
                camera_data_received: transmit.saturating_sub(latency_ticks / 6),
                transmit,
            },
            precision_timestamp: Some((now_s as u32, (now_s.fract() * u32::MAX as f64) as u32)),
            params: 0,
        };
        slot += 1;
        if realism.drop_frame() {
            continue;
        }
        if args.unicast {
            targets.clear();
            let mut clients = shared.clients.lock().unwrap_or_else(|e| e.into_inner());
            clients.retain(|s| now.saturating_duration_since(s.seen) < CLIENT_TIMEOUT);
            for s in clients.iter_mut() {
                targets.push((s.version, std::mem::take(&mut s.changed), s.addr));
            }
            drop(clients);
            // One encoding per (version, changed flag), not one per client.
            targets.sort_unstable_by_key(|&(v, changed, _)| (v, changed));
            let mut encoded: Option<((Version, bool), usize)> = None;
            for &(v, changed, addr) in &targets {
                let n = match encoded {
                    Some((key, n)) if key == (v, changed) => n,
                    _ => {
                        let f = FrameRepr {
                            params: if changed { PARAMS_BITSTREAM_CHANGED } else { 0 },
                            ..frame
                        };
                        match f.emit(v, &mut buf) {
                            Ok(n) => {
                                encoded = Some(((v, changed), n));
                                n
                            }
                            Err(e) => {
                                eprintln!("lab-emu: motive: cannot emit a frame: {e}");
                                return;
                            }
                        }
                    }
                };
                let _ = sock.send_to(&buf[..n], addr);
            }
        } else {
            let n = match frame.emit(args.version, &mut buf) {
                Ok(n) => n,
                Err(e) => {
                    eprintln!("lab-emu: motive: cannot emit a frame: {e}");
                    return;
                }
            };
            if let Err(e) = sock.send_to(&buf[..n], group) {
                eprintln!("lab-emu: motive: multicast send failed: {e}");
                return;
            }
        }
    }
    let skipped = timer.overruns();
    if skipped > 0 {
        eprintln!("lab-emu: motive: {skipped} frame slots skipped (late)");
    }
}
