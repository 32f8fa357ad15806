//! `spfc mocap`: the lab's "is tracking working?" tool. Connects to a NatNet server the way the
//! executive does (or replays saved packets) and prints every decoded frame.
//!
//! `--json` prints one object per frame:
//! `{"frame":N,"timestamp":T,"bodies":[{"id":I,"name":"..","x":..,"y":..,"z":..,"qx":..,"qy":..,
//! "qz":..,"qw":..,"yaw":..,"valid":true}]}` — positions and quaternions in Motive's axes, `yaw`
//! in radians about the configured up axis (`spfc_hal::natnet::axes`).

use pcap_file::DataLink;
use spfc_hal::capture;
use spfc_hal::natnet::client::{Client, ClientSettings, Transport, latency};
use spfc_hal::natnet::modeldef::ModelDef;
use spfc_hal::natnet::sender::ServerInfoRepr;
use spfc_hal::natnet::{
    DEFAULT_COMMAND_PORT, DEFAULT_DATA_PORT, Frame, MessageId, Packet, UpAxis, Version,
};
use std::collections::BTreeMap;
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Motive's (the NatNet server's) command address, ADDR or ADDR:PORT (port 1510 if
    /// omitted). Nothing else is needed: the stream is received as Motive announces it.
    #[arg(long, value_name = "IP[:PORT]", default_value = "127.0.0.1:1510", value_parser = parse_server)]
    pub server: SocketAddrV4,
    /// Join this multicast group instead of the one Motive announces.
    #[arg(long, value_name = "GROUP", conflicts_with = "unicast")]
    pub multicast: Option<Ipv4Addr>,
    /// Receive on this data port instead of the one Motive announces.
    #[arg(long, value_name = "PORT")]
    pub data_port: Option<u16>,
    /// This computer's address on Motive's network (bound, and the group joined on it).
    /// Default: the address of the route to --server (`ip route get MOTIVE_IP`).
    #[arg(long, value_name = "IP")]
    pub iface: Option<Ipv4Addr>,
    /// Receive frames by unicast (connect + keep-alive), whatever Motive announces.
    #[arg(long)]
    pub unicast: bool,
    /// Decode with this NatNet version (M.m) instead of asking the server.
    #[arg(long = "natnet-version")]
    pub natnet_version: Option<Version>,
    /// Motive's up axis: y (default) or z.
    #[arg(long, default_value = "y")]
    pub up: UpAxis,
    /// Print one JSON object per frame.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many frames.
    #[arg(long)]
    pub count: Option<u64>,
    /// Decode saved packets instead of a socket: a `.bin` (one datagram), `.pcapng` or `.pcap`.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Give up when no frame arrives for this long (s).
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
}

/// The transport the flags ask for: unicast, a given group (data port 1511 unless given), or
/// as Motive announces (with the data port replaced if given). Shared with `spfc station`.
pub fn transport(unicast: bool, group: Option<Ipv4Addr>, data_port: Option<u16>) -> Transport {
    match (unicast, group) {
        (true, _) => Transport::Unicast,
        (false, Some(group)) => Transport::Multicast {
            group,
            data_port: data_port.unwrap_or(DEFAULT_DATA_PORT),
        },
        (false, None) => Transport::AsServer { data_port },
    }
}

pub fn parse_server(s: &str) -> Result<SocketAddrV4, String> {
    if let Ok(a) = s.parse::<SocketAddrV4>() {
        return Ok(a);
    }
    s.parse::<Ipv4Addr>()
        .map(|ip| SocketAddrV4::new(ip, DEFAULT_COMMAND_PORT))
        .map_err(|_| format!("expected an IPv4 ADDR[:PORT], got {s:?}"))
}

/// One `--json` line; fields in the documented order.
#[derive(serde::Serialize)]
struct FrameJson<'a> {
    frame: i32,
    timestamp: Option<f64>,
    bodies: Vec<BodyJson<'a>>,
}

#[derive(serde::Serialize)]
struct BodyJson<'a> {
    id: i32,
    name: &'a str,
    x: f32,
    y: f32,
    z: f32,
    qx: f32,
    qy: f32,
    qz: f32,
    qw: f32,
    yaw: f64,
    valid: bool,
}

/// Prints frames and keeps the name table; shared by the live and the replay paths.
struct Printer {
    json: bool,
    up: UpAxis,
    names: BTreeMap<i32, String>,
    out: std::io::BufWriter<std::io::Stdout>,
}

impl Printer {
    fn frame(&mut self, f: &Frame<'_>, latency_s: f64) -> std::io::Result<()> {
        if self.json {
            let line = FrameJson {
                frame: f.frame_number(),
                timestamp: f.timestamp(),
                bodies: f
                    .rigid_bodies()
                    .map(|b| BodyJson {
                        id: b.id,
                        name: self.names.get(&b.id).map_or("", String::as_str),
                        x: b.position[0],
                        y: b.position[1],
                        z: b.position[2],
                        qx: b.orientation[0],
                        qy: b.orientation[1],
                        qz: b.orientation[2],
                        qw: b.orientation[3],
                        yaw: self.up.yaw(b.orientation.map(f64::from)),
                        valid: b.tracking_valid(),
                    })
                    .collect(),
            };
            serde_json::to_writer(&mut self.out, &line)?;
            writeln!(self.out)?;
        } else {
            writeln!(
                self.out,
                "frame {}  t={:.3}s  latency {:.2} ms  bodies {}",
                f.frame_number(),
                f.timestamp().unwrap_or(f64::NAN),
                latency_s * 1e3,
                f.rigid_bodies().len()
            )?;
            for b in f.rigid_bodies() {
                let p = b.position;
                writeln!(
                    self.out,
                    "  [{} {}] pos {:.4} {:.4} {:.4}  yaw {:7.2}°  err {:.2} mm  {}",
                    b.id,
                    self.names.get(&b.id).map_or("?", String::as_str),
                    p[0],
                    p[1],
                    p[2],
                    self.up.yaw(b.orientation.map(f64::from)).to_degrees(),
                    b.mean_error * 1e3,
                    if b.tracking_valid() {
                        "tracked"
                    } else {
                        "NOT TRACKED"
                    }
                )?;
            }
        }
        self.out.flush()
    }
}

pub fn run(args: Args) -> ExitCode {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return super::usage_error(format!(
            "--timeout {}: must be a positive number of seconds",
            args.timeout
        ));
    }
    let printer = Printer {
        json: args.json,
        up: args.up,
        names: BTreeMap::new(),
        out: std::io::BufWriter::new(std::io::stdout()),
    };
    match &args.replay {
        Some(path) => replay(&args, path, printer),
        None => live(&args, printer),
    }
}

fn live(args: &Args, mut printer: Printer) -> ExitCode {
    let settings = ClientSettings {
        server: args.server,
        iface: args.iface.unwrap_or(Ipv4Addr::UNSPECIFIED),
        transport: transport(args.unicast, args.multicast, args.data_port),
        version: args.natnet_version,
        up_axis: args.up,
        // A person at a terminal asking "is tracking working?" wants the answer in 2 s, not the
        // executive's patient 10 s.
        connect_timeout: std::time::Duration::from_secs(2),
        ..ClientSettings::default()
    };
    if let Err(e) = settings.validate() {
        return super::usage_error(e);
    }
    let mut client = match Client::connect(settings) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    match client.server_info() {
        Some(s) => eprintln!(
            "mocap: {} {}.{} at {}, NatNet {}{}",
            s.app_name,
            s.app_version[0],
            s.app_version[1],
            args.server,
            s.natnet_version,
            if args.natnet_version.is_some() {
                format!(" (decoding as {}, configured)", client.version())
            } else {
                String::new()
            }
        ),
        None => eprintln!(
            "mocap: decoding as NatNet {} (configured)",
            client.version()
        ),
    }
    let s = client.settings();
    eprintln!(
        "mocap: receiving {} on {}{}",
        s.transport,
        s.iface,
        match (
            args.unicast || args.multicast.is_some(),
            client.server_info()
        ) {
            (true, _) => " (as configured)",
            (false, Some(i)) if i.announced.is_some() => " (as Motive announces)",
            (false, _) => " (Motive announces nothing: NatNet's default)",
        }
    );
    match client.rigid_body_names(Duration::from_secs(1)) {
        Ok(names) => {
            eprintln!(
                "mocap: Motive defines {} rigid bod{}:{}",
                names.len(),
                if names.len() == 1 { "y" } else { "ies" },
                list(&names)
            );
            printer.names.extend(names);
        }
        Err(e) => eprintln!("mocap: no model definitions ({e}); names left empty"),
    }
    let timeout = Duration::from_secs_f64(args.timeout);
    let mut n = 0u64;
    // Every body seen: id → (frames streamed, frames tracked).
    let mut seen: BTreeMap<i32, (u64, u64)> = BTreeMap::new();
    while args.count.is_none_or(|c| n < c) {
        let printed = match client.next_frame(timeout, |r| {
            for b in r.frame.rigid_bodies() {
                let e = seen.entry(b.id).or_default();
                e.0 += 1;
                e.1 += u64::from(b.tracking_valid());
            }
            printer.frame(&r.frame, r.latency_s)
        }) {
            Ok(printed) => printed,
            Err(e) => {
                eprintln!("error: {e} ({n} frames decoded)");
                return ExitCode::from(1);
            }
        };
        if printed.is_err() {
            return ExitCode::SUCCESS; // stdout closed (e.g. piped into head)
        }
        n += 1;
    }
    let k = client.counters();
    eprintln!(
        "mocap: {} frames, {} malformed, {} out of order, {} other messages",
        k.frames, k.malformed, k.backwards, k.other_messages
    );
    eprintln!("mocap: rigid bodies seen: {}", seen.len());
    for (id, (streamed, tracked)) in &seen {
        eprintln!(
            "  id {id:>4}  {:<20} tracked in {tracked} of {streamed} frames",
            printer
                .names
                .get(id)
                .map_or("(not in the model list)".to_string(), |n| format!("{n:?}"))
        );
    }
    ExitCode::SUCCESS
}

/// ` 1 "create1", 2 "create2"` (or ` none`).
fn list(names: &[(i32, String)]) -> String {
    if names.is_empty() {
        return " none".into();
    }
    names
        .iter()
        .map(|(id, n)| format!(" {id} {n:?}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// One UDP datagram of a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Datagram {
    pub src: SocketAddrV4,
    pub dst: SocketAddrV4,
    pub payload: Vec<u8>,
}

/// The UDP datagrams of a saved file, in file order: a `.bin` is one datagram (addresses
/// unspecified); `.pcapng`/`.pcap` are read with `pcap-file` and their IPv4/UDP packets
/// unwrapped by [`spfc_hal::capture`] (Ethernet, raw IPv4, Linux cooked and BSD loopback link
/// types). IP fragments and non-UDP packets are skipped and counted in the second value.
pub fn read_datagrams(path: &Path) -> Result<(Vec<Datagram>, usize), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let unspecified = SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0);
    let mut out = Vec::new();
    let mut skipped = 0;
    let mut push = |link: DataLink, frame: &[u8]| match capture::LinkType::from_number(link.into())
        .and_then(|l| capture::udp(l, frame))
    {
        Ok(d) => out.push(Datagram {
            src: d.source,
            dst: d.destination,
            payload: d.payload.to_vec(),
        }),
        Err(_) => skipped += 1,
    };
    let err = |e: pcap_file::PcapError| format!("{}: {e}", path.display());
    match ext {
        "pcapng" => {
            let mut r = pcap_file::pcapng::PcapNgReader::new(&bytes[..]).map_err(err)?;
            // Link types by interface id, kept here because a block borrows the reader.
            let mut links: Vec<DataLink> = Vec::new();
            while let Some(block) = r.next_block() {
                match block.map_err(err)? {
                    pcap_file::pcapng::Block::SectionHeader(_) => links.clear(),
                    pcap_file::pcapng::Block::InterfaceDescription(i) => links.push(i.linktype),
                    pcap_file::pcapng::Block::EnhancedPacket(p) => {
                        let link =
                            links.get(p.interface_id as usize).copied().ok_or_else(|| {
                                format!(
                                    "{}: packet on undeclared interface {}",
                                    path.display(),
                                    p.interface_id
                                )
                            })?;
                        push(link, &p.data);
                    }
                    pcap_file::pcapng::Block::SimplePacket(p) => {
                        push(
                            links.first().copied().unwrap_or(DataLink::ETHERNET),
                            &p.data,
                        );
                    }
                    _ => {}
                }
            }
        }
        "pcap" => {
            let mut r = pcap_file::pcap::PcapReader::new(&bytes[..]).map_err(err)?;
            let link = r.header().datalink;
            while let Some(p) = r.next_packet() {
                push(link, &p.map_err(err)?.data);
            }
        }
        _ => out.push(Datagram {
            src: unspecified,
            dst: unspecified,
            payload: bytes,
        }),
    }
    Ok((out, skipped))
}

/// What a replay decoded, by message kind (printed to stderr at the end).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ReplaySummary {
    pub datagrams: usize,
    pub frames: usize,
    pub server_info: usize,
    pub model_defs: usize,
    pub other: usize,
    pub malformed: usize,
    pub skipped_packets: usize,
}

fn replay(args: &Args, path: &Path, mut printer: Printer) -> ExitCode {
    let (datagrams, skipped) = match read_datagrams(path) {
        Ok(d) => d,
        Err(e) => return super::usage_error(e),
    };
    let mut version = args.natnet_version;
    let mut clock = None;
    let mut s = ReplaySummary {
        datagrams: datagrams.len(),
        skipped_packets: skipped,
        ..Default::default()
    };
    let mut printed = 0u64;
    for d in &datagrams {
        if args.count.is_some_and(|c| printed >= c) {
            break;
        }
        let Ok(p) = Packet::new_checked(&d.payload[..]) else {
            s.malformed += 1;
            continue;
        };
        match p.message() {
            MessageId::ServerInfo => match ServerInfoRepr::parse(p) {
                Ok(info) => {
                    s.server_info += 1;
                    version = Some(args.natnet_version.unwrap_or(info.sender.natnet()));
                    clock = info.server.map(|f| f.clock_frequency);
                }
                Err(_) => s.malformed += 1,
            },
            MessageId::ModelDef => match version.map(|v| ModelDef::parse(p, v)) {
                Some(Ok(m)) => {
                    s.model_defs += 1;
                    for b in m.rigid_bodies() {
                        printer
                            .names
                            .insert(b.id, String::from_utf8_lossy(b.name).into_owned());
                    }
                }
                _ => s.malformed += 1,
            },
            MessageId::FrameOfData => {
                let Some(v) = version else {
                    eprintln!(
                        "error: {}: a frame before any NAT_SERVERINFO; pass --natnet-version M.m",
                        path.display()
                    );
                    return ExitCode::from(2);
                };
                match Frame::parse(p, v) {
                    Ok(f) => {
                        s.frames += 1;
                        if printer.frame(&f, latency(&f, clock)).is_err() {
                            return ExitCode::SUCCESS;
                        }
                        printed += 1;
                    }
                    Err(e) => {
                        eprintln!(
                            "mocap: datagram {} does not decode as NatNet {v}: {e}",
                            s.frames + s.other + s.malformed
                        );
                        s.malformed += 1;
                    }
                }
            }
            _ => s.other += 1,
        }
    }
    eprintln!(
        "replay: {} datagrams: {} frames, {} server info, {} model definitions, {} other messages, {} malformed; {} non-UDP packets skipped",
        s.datagrams, s.frames, s.server_info, s.model_defs, s.other, s.malformed, s.skipped_packets
    );
    if s.malformed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn server_address_defaults_the_port() {
        assert_eq!(
            parse_server("10.0.0.2"),
            Ok(SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 2), 1510))
        );
        assert_eq!(
            parse_server("127.0.0.1:1600"),
            Ok(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1600))
        );
        assert!(parse_server("motive.local").is_err());
    }
}
