//! `spfc demo --netns`: the same run with every process on a host of its own — the emulator
//! and each `spfc run` in a network namespace of the emulated lab network
//! (`lab_emu::net`), robots behind impaired Wi-Fi-like links.

use lab_emu::net::{self, Impairment, LinkStats, NetLab};
use std::fs::File;
use std::os::unix::process::CommandExt;
use std::process::Command;

/// The links of a `--netns` run.
#[derive(Debug, Clone, Copy)]
pub struct NetnsOptions {
    /// Each robot's outgoing traffic (default: 4 ms ± 2 ms, 2 % loss).
    pub egress: Impairment,
    /// Each robot's incoming traffic (default: none).
    pub ingress: Impairment,
}

impl Default for NetnsOptions {
    fn default() -> Self {
        NetnsOptions {
            egress: Impairment::WIFI,
            ingress: Impairment::NONE,
        }
    }
}

/// Build the lab network for `n` robots and point `hosts` at it.
pub fn create(
    n: usize,
    o: &NetnsOptions,
    seed: u64,
    hosts: &mut super::setup::Hosts,
) -> Result<NetLab, String> {
    let lab = NetLab::create(net::Spec {
        agents: n,
        egress: o.egress,
        ingress: o.ingress,
        seed,
    })
    .map_err(|e| format!("--netns: {e}"))?;
    hosts.emu = lab.emu.addr;
    hosts.agents = lab.agents.iter().map(|h| h.addr).collect();
    Ok(lab)
}

/// Start `cmd` inside namespace `ns` (held open until the child has started).
pub fn enter_on_spawn(cmd: &mut Command, ns: File) {
    // SAFETY: between fork and exec the closure makes one system call (setns) on an fd the
    // closure owns; it allocates nothing and takes no lock.
    unsafe {
        cmd.pre_exec(move || net::ns::enter(&ns));
    }
}

/// Open a namespace of the lab for `enter_on_spawn`.
pub fn open(host: &net::Host) -> Result<File, String> {
    net::ns::open(&host.ns).map_err(|e| format!("--netns: {e}"))
}

/// The network part of metrics.json: the impairments and each robot's link counters.
pub fn report(o: &NetnsOptions, stats: &[LinkStats]) -> serde_json::Value {
    let dir = |c: &net::impair::Counters| serde_json::json!({"frames": c.frames, "lost": c.lost, "released": c.released});
    serde_json::json!({
        "egress": o.egress.to_string(),
        "ingress": o.ingress.to_string(),
        "links": stats.iter().enumerate().map(|(i, s)| serde_json::json!({
            "robot": i + 1,
            "egress": dir(&s.egress),
            "ingress": dir(&s.ingress),
        })).collect::<Vec<_>>(),
    })
}
