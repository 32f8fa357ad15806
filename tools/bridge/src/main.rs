//! `spfc-bridge`: see the crate's documentation and docs/guide/ros2.md.

use clap::Parser;
use spfc_bridge::{config, node};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The lab's ROS 2 face over rmw_zenoh (Jazzy and newer; Humble has no type hashes and is not
/// supported), and Foxglove live. It takes the station's place: it hears the agents at the
/// formation's `station` address and reads the mocap stream.
#[derive(Parser, Debug)]
#[command(name = "spfc-bridge", version)]
struct Args {
    /// The formation file: agents, keys, the `station` address the agents report to.
    #[arg(long, value_name = "FILE")]
    formation: PathBuf,
    /// Zenoh endpoint to connect to (repeatable), e.g. the lab's router tcp/192.168.1.10:7447.
    /// Default: rmw_zenoh's tcp/localhost:7447.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable). Default in peer mode: tcp/localhost:0.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh session mode: peer (as rmw_zenoh's nodes, beside a router) or client (through a
    /// router only).
    #[arg(long, value_name = "MODE")]
    mode: Option<String>,
    /// A Zenoh session config file (JSON5), as rmw_zenoh's ZENOH_SESSION_CONFIG_URI (which is
    /// read when this is not given). ZENOH_CONFIG_OVERRIDE="path=value;…" applies last.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// ROS domain id. Default: $ROS_DOMAIN_ID, else 0.
    #[arg(long, value_name = "N")]
    domain: Option<u32>,
    /// The station's secret key. Default: the formation's station_key file with `.key`
    /// (not looked for with --stop-key). Without it the bridge still publishes, but refuses
    /// goals and resume, and stop unless it has --stop-key.
    #[arg(long, value_name = "FILE")]
    station_key: Option<PathBuf>,
    /// Publish only: do not load the station key.
    #[arg(long)]
    no_station_key: bool,
    /// The secret half of one of the formation's stop_keys (`spfc keygen --formation DIR
    /// --stop-key NAME`): /formation/stop works without the station's key.
    #[arg(long, value_name = "FILE")]
    stop_key: Option<PathBuf>,
    /// Motive's command address (NatNet server).
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:1510")]
    mocap: SocketAddrV4,
    /// Local interface for the NatNet stream. Default: the address of the route to Motive.
    #[arg(long)]
    mocap_interface: Option<Ipv4Addr>,
    /// NatNet multicast group. Default: multicast or unicast, group and port as Motive
    /// announces them (NatNet ≥ 3).
    #[arg(long)]
    mocap_group: Option<Ipv4Addr>,
    /// NatNet data port. Default: as Motive announces it (1511 with --mocap-group).
    #[arg(long)]
    mocap_data_port: Option<u16>,
    /// Also serve Foxglove's WebSocket protocol here (open ws://IP:PORT in Foxglove).
    #[arg(long, value_name = "IP:PORT")]
    foxglove: Option<SocketAddr>,
    /// Write the session id, the liveliness tokens and the Foxglove address here (JSON).
    #[arg(long, value_name = "FILE")]
    info: Option<PathBuf>,
}

fn fail(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("spfc-bridge: {e}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let a = Args::parse();
    let f = match spfc_config::read_formation(&a.formation) {
        Ok(f) => f,
        Err(e) => return fail(e),
    };
    let stop_key = match &a.stop_key {
        None => None,
        Some(file) => match spfc_lab::operator::stop_key_for(&f, file) {
            Ok(k) => Some(k),
            Err(e) => return fail(e),
        },
    };
    let station = if a.no_station_key || (stop_key.is_some() && a.station_key.is_none()) {
        None
    } else {
        match spfc_lab::operator::Station::for_formation(&f, a.station_key.as_deref()) {
            Ok(s) => Some(s),
            Err(e) => return fail(format!("{e} (or --no-station-key to publish only)")),
        }
    };
    let domain = match a.domain {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Err(_) => 0,
            Ok(v) => match v.parse::<u32>() {
                Ok(d) if d <= 232 => d,
                _ => return fail(format!("ROS_DOMAIN_ID={v}: allowed 0 ..= 232")),
            },
        },
    };
    let zenoh = match config::session_config(
        &config::SessionArgs {
            file: a.zenoh_config,
            mode: a.mode,
            connect: a.connect,
            listen: a.listen,
        },
        &config::Env::from_process(),
    ) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    let r = match node::start(node::Options {
        formation: f,
        station,
        stop_key,
        mocap: spfc_lab::station::mocap_settings(
            a.mocap,
            a.mocap_interface.unwrap_or(Ipv4Addr::UNSPECIFIED),
            match a.mocap_group {
                Some(group) => spfc_hal::natnet::Transport::Multicast {
                    group,
                    data_port: a.mocap_data_port.unwrap_or(1511),
                },
                None => spfc_hal::natnet::Transport::AsServer {
                    data_port: a.mocap_data_port,
                },
            },
        ),
        zenoh,
        domain,
        foxglove: a.foxglove,
        info_file: a.info,
    }) {
        Ok(r) => r,
        Err(e) => return fail(e),
    };
    eprintln!(
        "spfc-bridge: ROS 2 node /{} up (Zenoh session {}, domain {domain}, {} endpoints)",
        node::NODE_NAME,
        r.zid,
        r.tokens.len() - 1
    );
    if let Some(a) = r.foxglove {
        eprintln!("spfc-bridge: Foxglove live at ws://{a}");
    }
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let c = r.counters.pairs();
    r.shutdown();
    let c: Vec<String> = c.into_iter().map(|(k, v)| format!("{k} {v}")).collect();
    eprintln!("spfc-bridge: stopped ({})", c.join(", "));
    ExitCode::SUCCESS
}
