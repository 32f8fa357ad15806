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
    /// Motive's command address (NatNet server).
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:1510")]
    pub mocap: SocketAddrV4,
    /// Local interface for the NatNet stream.
    #[arg(long, default_value = "127.0.0.1")]
    pub mocap_interface: Ipv4Addr,
    /// NatNet multicast group.
    #[arg(long, default_value = "239.255.42.99")]
    pub mocap_group: Ipv4Addr,
    /// NatNet data port.
    #[arg(long, default_value_t = 1511)]
    pub mocap_data_port: u16,
    /// Where the page is served. Default loopback only; give a lab address to open it to the
    /// lab network.
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:8018")]
    pub http: SocketAddr,
    /// The station's secret key. Default: the formation's station_key file with `.key`.
    #[arg(long, value_name = "FILE")]
    pub station_key: Option<PathBuf>,
    /// Keep the operator token in FILE (made, mode 0600, with a fresh token when missing), so
    /// a restarted station keeps its token and the operator's open page keeps working.
    /// Default: a fresh token at every start.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
}

pub fn run(a: Args) -> ExitCode {
    let (f, station) =
        match crate::cli::operator::load_with_station(&a.formation, a.station_key.as_deref()) {
            Ok(v) => v,
            Err(code) => return code,
        };
    let token = match a
        .token_file
        .as_deref()
        .map(spfc_lab::station::token::load_or_create)
    {
        None => None,
        Some(Ok(t)) => Some(t),
        Some(Err(e)) => return super::usage_error(format!("--token-file {e}")),
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    let r = match spfc_lab::station::start(spfc_lab::station::Options {
        formation: f,
        station,
        mocap: mocap_settings(a.mocap, a.mocap_interface, a.mocap_group, a.mocap_data_port),
        http: a.http,
        token,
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
