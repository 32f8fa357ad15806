//! The lab's network, emulated: the emulator (Motive) and each robot's netbook in a network
//! namespace of its own, joined to one bridge. The emulator's link is a veth pair (the wired
//! Motive PC); each robot's link is a pair of TAP devices with a [`wire`] thread between them
//! that delays and drops frames like `tc netem` on a Wi-Fi link ([`impair`]). NatNet
//! multicast crosses the bridge (snooping off, so every port sees the group); the serial
//! ptys stay on the filesystem, which namespaces do not separate.
//!
//! Everything lives in namespaces named `spfc<pid>x<k>-…` that [`NetLab`] removes when
//! dropped, also on an error half-way or a panic; a lab whose process was SIGKILLed is
//! removed by the next one ([`ns::sweep_stale`]).

pub mod impair;
pub mod ns;
pub mod wire;

pub use impair::Impairment;
pub use wire::LinkStats;

use std::io;
use std::net::Ipv4Addr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use tun_tap::{Iface, Mode};

/// The emulator's address on the lab network.
pub const EMU_ADDR: Ipv4Addr = Ipv4Addr::new(10, 77, 0, 2);

/// Robot `i`'s (0-based) address on the lab network.
pub fn agent_addr(i: usize) -> Ipv4Addr {
    Ipv4Addr::new(10, 77, 0, 10 + i as u8)
}

/// What to build.
#[derive(Debug, Clone, Copy)]
pub struct Spec {
    pub agents: usize,
    /// Each robot's outgoing traffic (host → bridge), where `tc netem` would sit.
    pub egress: Impairment,
    /// Each robot's incoming traffic (bridge → host).
    pub ingress: Impairment,
    pub seed: u64,
}

/// One host of the lab.
#[derive(Debug, Clone)]
pub struct Host {
    /// Namespace name, for `ns::open` / `ns::within`.
    pub ns: String,
    pub addr: Ipv4Addr,
}

/// A built lab network; dropping it stops the links and deletes every namespace.
pub struct NetLab {
    pub prefix: String,
    pub emu: Host,
    pub agents: Vec<Host>,
    bridge_ns: String,
    namespaces: Vec<String>,
    stop: Arc<AtomicBool>,
    wires: Vec<JoinHandle<LinkStats>>,
    stats: Vec<LinkStats>,
}

impl NetLab {
    /// Build the namespaces, the bridge and the links. Needs root (CAP_NET_ADMIN).
    pub fn create(spec: Spec) -> io::Result<NetLab> {
        // SAFETY: geteuid(2) has no failure mode and touches no memory.
        if unsafe { libc::geteuid() } != 0 {
            return Err(io::Error::new(
                io::ErrorKind::PermissionDenied,
                "network namespaces need root (CAP_NET_ADMIN): run as root, or without --netns",
            ));
        }
        if spec.agents == 0 || spec.agents > 200 {
            return Err(io::Error::other(format!(
                "{} robots: allowed 1…200",
                spec.agents
            )));
        }
        ns::sweep_stale();
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let prefix = format!(
            "spfc{}x{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let mut lab = NetLab {
            emu: Host {
                ns: format!("{prefix}-emu"),
                addr: EMU_ADDR,
            },
            agents: (0..spec.agents)
                .map(|i| Host {
                    ns: format!("{prefix}-a{}", i + 1),
                    addr: agent_addr(i),
                })
                .collect(),
            bridge_ns: format!("{prefix}-br"),
            prefix,
            namespaces: Vec::new(),
            stop: Arc::new(AtomicBool::new(false)),
            wires: Vec::new(),
            stats: Vec::new(),
        };
        // On an error from here on, `lab` is dropped and removes what was made.
        lab.build(spec)?;
        Ok(lab)
    }

    fn add_ns(&mut self, name: &str) -> io::Result<()> {
        ns::ip(&["netns", "add", name])?;
        self.namespaces.push(name.to_string());
        ns::ip(&["-n", name, "link", "set", "lo", "up"])
    }

    fn build(&mut self, spec: Spec) -> io::Result<()> {
        let br = self.bridge_ns.clone();
        self.add_ns(&br)?;
        ns::ip(&[
            "-n",
            &br,
            "link",
            "add",
            "br0",
            "type",
            "bridge",
            "mcast_snooping",
            "0",
        ])?;
        ns::ip(&["-n", &br, "link", "set", "br0", "up"])?;
        // The emulator: a plain veth pair, as the wired Motive PC.
        let emu = self.emu.clone();
        self.add_ns(&emu.ns)?;
        ns::ip(&[
            "-n", &br, "link", "add", "emu", "type", "veth", "peer", "name", "eth0", "netns",
            &emu.ns,
        ])?;
        ns::ip(&["-n", &br, "link", "set", "emu", "master", "br0", "up"])?;
        configure_host(&emu)?;
        for (i, host) in self.agents.clone().iter().enumerate() {
            self.add_ns(&host.ns)?;
            let port = format!("a{}", i + 1);
            let inner = ns::within(&host.ns, || Iface::without_packet_info("eth0", Mode::Tap))?;
            let p = port.clone();
            let outer = ns::within(&br, move || Iface::without_packet_info(&p, Mode::Tap))?;
            ns::ip(&["-n", &br, "link", "set", &port, "master", "br0", "up"])?;
            configure_host(host)?;
            self.wires.push(wire::spawn(
                port,
                inner,
                outer,
                spec.egress,
                spec.ingress,
                spec.seed.wrapping_add(i as u64),
                self.stop.clone(),
            )?);
        }
        Ok(())
    }

    /// Stop the links and return each robot's link counters (in robot order).
    pub fn finish(&mut self) -> Vec<LinkStats> {
        self.stop.store(true, Ordering::SeqCst);
        for w in self.wires.drain(..) {
            self.stats.push(w.join().unwrap_or_default());
        }
        self.stats.clone()
    }
}

/// Address, link up, and a default route (multicast included) on the host's `eth0`.
fn configure_host(h: &Host) -> io::Result<()> {
    let cidr = format!("{}/24", h.addr);
    ns::ip(&["-n", &h.ns, "addr", "add", &cidr, "dev", "eth0"])?;
    ns::ip(&["-n", &h.ns, "link", "set", "eth0", "up"])?;
    ns::ip(&["-n", &h.ns, "route", "add", "default", "dev", "eth0"])
}

impl Drop for NetLab {
    fn drop(&mut self) {
        self.finish();
        // Devices inside a deleted namespace go with it (veth, bridge; TAPs with their fds).
        for n in self.namespaces.drain(..).rev() {
            if let Err(e) = ns::ip(&["netns", "del", &n]) {
                eprintln!("lab-emu: net: {e}");
            }
        }
    }
}
