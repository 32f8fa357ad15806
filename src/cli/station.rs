//! `spfc station`: the lab station in a browser ([`spfc_lab::station`]).

use spfc_lab::station::mocap_settings;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The formation file: agents, keys, the `station` address the agents report to.
    #[arg(long, value_name = "FILE")]
    pub formation: PathBuf,
    /// Motive's command address (NatNet server), ADDR or ADDR:PORT (port 1510 if omitted). The
    /// stream is received as Motive announces it (multicast group and data port, or unicast).
    #[arg(long, value_name = "IP[:PORT]", default_value = "127.0.0.1:1510", value_parser = super::mocap::parse_server)]
    pub mocap: SocketAddrV4,
    /// This computer's address on Motive's network, to receive the stream on. Default: the
    /// address of the route to --mocap (`ip route get MOTIVE_IP`).
    #[arg(long, value_name = "IP")]
    pub mocap_interface: Option<Ipv4Addr>,
    /// NatNet multicast group, instead of the one Motive announces.
    #[arg(long, value_name = "GROUP", conflicts_with = "mocap_unicast")]
    pub mocap_group: Option<Ipv4Addr>,
    /// NatNet data port, instead of the one Motive announces.
    #[arg(long, value_name = "PORT")]
    pub mocap_data_port: Option<u16>,
    /// Receive the stream by unicast, whatever Motive announces.
    #[arg(long)]
    pub mocap_unicast: bool,
    /// Where the page is served. Default loopback only; give a lab address to open it to the
    /// lab network.
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:8018")]
    pub http: SocketAddr,
    /// The station's secret key. Default: the formation's station_key file with `.key`.
    #[arg(long, value_name = "FILE")]
    pub station_key: Option<PathBuf>,
}

pub fn run(a: Args) -> ExitCode {
    let (f, station) =
        match crate::cli::operator::load_with_station(&a.formation, a.station_key.as_deref()) {
            Ok(v) => v,
            Err(code) => return code,
        };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    let r = match spfc_lab::station::start(spfc_lab::station::Options {
        formation: f,
        station,
        mocap: mocap_settings(
            a.mocap,
            a.mocap_interface.unwrap_or(Ipv4Addr::UNSPECIFIED),
            super::mocap::transport(a.mocap_unicast, a.mocap_group, a.mocap_data_port),
        ),
        http: a.http,
        token: None,
    }) {
        Ok(r) => r,
        Err(e) => return super::usage_error(e),
    };
    eprintln!("spfc station: {}?token={}", r.url, r.token);
    eprintln!(
        "spfc station: operator token {} (control calls: Authorization: Bearer TOKEN)",
        r.token
    );
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    r.shutdown();
    ExitCode::SUCCESS
}
