//! The mocap side: the interface address, Motive's frames with this agent's body, Wi-Fi.

use super::Check;
use spfc_config::AgentConfig;
use spfc_hal::natnet::Client;
use spfc_hal::pose::PoseSource;
use std::ffi::CStr;
use std::net::Ipv4Addr;
use std::path::Path;
use std::time::{Duration, Instant};

/// This host's IPv4 interfaces as (name, address).
pub(super) fn interfaces() -> Vec<(String, Ipv4Addr)> {
    let mut out = Vec::new();
    // SAFETY: getifaddrs allocates a list we walk read-only and free once.
    unsafe {
        let mut head: *mut libc::ifaddrs = std::ptr::null_mut();
        if libc::getifaddrs(&mut head) != 0 {
            return out;
        }
        let mut p = head;
        while !p.is_null() {
            let a = (*p).ifa_addr;
            if !a.is_null() && (*a).sa_family as i32 == libc::AF_INET {
                let sin = &*(a as *const libc::sockaddr_in);
                let ip = Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
                let name = CStr::from_ptr((*p).ifa_name).to_string_lossy().into_owned();
                out.push((name, ip));
            }
            p = (*p).ifa_next;
        }
        libc::freeifaddrs(head);
    }
    out
}

/// The interface address the client will use: `mocap.interface`, or with `"auto"` the address
/// of the route to `mocap.server`.
fn effective_interface(cfg: &AgentConfig) -> Result<Ipv4Addr, String> {
    if cfg.mocap.interface != "auto" {
        return cfg.mocap.interface.parse().map_err(|_| {
            format!(
                "mocap.interface = {:?} is not an IPv4 address",
                cfg.mocap.interface
            )
        });
    }
    let server: std::net::SocketAddrV4 = cfg.mocap.server.parse().map_err(|_| {
        format!(
            "mocap.server = {:?} is not IPv4 host:port",
            cfg.mocap.server
        )
    })?;
    spfc_hal::natnet::route_to(server)
        .map_err(|e| format!("mocap.interface = \"auto\": no route to mocap.server {server} ({e})"))
}

pub(super) fn iface_name_of(cfg: &AgentConfig) -> Option<String> {
    let ip = effective_interface(cfg).ok()?;
    interfaces()
        .into_iter()
        .find(|(_, a)| *a == ip)
        .map(|(n, _)| n)
}

pub(super) fn mocap_interface(cfg: &AgentConfig) -> Check {
    const C: &str = "mocap interface";
    let want = &cfg.mocap.interface;
    let have = interfaces();
    let list = have
        .iter()
        .map(|(n, a)| format!("{n} {a}"))
        .collect::<Vec<_>>()
        .join(", ");
    let ip = match effective_interface(cfg) {
        Ok(ip) => ip,
        Err(e) => {
            return Check::fail(
                C,
                e,
                format!(
                    "connect this computer to Motive's network, or set mocap.interface to its \
                     address there ({list})"
                ),
            );
        }
    };
    let how = if want == "auto" {
        format!(" (auto: the route to {})", cfg.mocap.server)
    } else {
        String::new()
    };
    match have.iter().find(|(_, a)| *a == ip) {
        Some((name, _)) => Check::ok(C, format!("{ip} is {name}{how}")),
        None => Check::fail(
            C,
            format!("no interface of this computer has {ip} (it has {list})"),
            "set mocap.interface to the address of the interface on Motive's network \
             (`ip -4 addr`; a DHCP lease may have changed it: give the robot a fixed lease)",
        ),
    }
}

pub(super) fn mocap_stream(cfg: &AgentConfig, wait: Duration) -> Check {
    const C: &str = "mocap stream";
    let mut c = cfg.clone();
    c.mocap.connect_timeout = c.mocap.connect_timeout.min(wait.as_secs_f64());
    let mut client: Client = match crate::cli::run::connect_mocap(&c) {
        Ok(cl) => cl,
        Err(e) => {
            return Check::fail(
                C,
                e,
                format!(
                    "check Motive is streaming at {} (Streaming pane: Broadcast Frame Data on, \
                     Local Interface on the lab network{}) and that no firewall drops UDP from \
                     {} or to {}",
                    cfg.mocap.server,
                    match cfg.mocap.multicast.as_str() {
                        "auto" => String::new(),
                        "" => ", Transmission Type unicast".to_string(),
                        g => format!(", multicast group {g}"),
                    },
                    cfg.mocap.server,
                    cfg.mocap
                        .data_port
                        .map_or("the data port Motive announces".to_string(), |p| format!(
                            "port {p}"
                        ))
                ),
            );
        }
    };
    let body = client.settings().body_id;
    let deadline = Instant::now() + wait;
    let mut poses = 0u64;
    while Instant::now() < deadline && poses < 10 {
        let left = deadline.saturating_duration_since(Instant::now());
        if client.next(left).is_ok() {
            poses += 1;
        }
    }
    let k = client.counters();
    let secs = wait.as_secs_f64();
    if poses > 0 {
        return Check::ok(
            C,
            format!(
                "rigid body {body} tracked ({poses} poses, {} frames, NatNet {}; {})",
                k.frames,
                client.version(),
                crate::cli::run::describe_mocap(cfg, client.settings()),
            ),
        );
    }
    if k.frames == 0 {
        Check::fail(
            C,
            format!(
                "no NatNet frame ({}) on {} within {secs:.1} s ({} datagrams)",
                client.settings().transport,
                client.settings().iface,
                k.datagrams
            ),
            "Motive answers but its frames do not reach this interface: check Motive's \
             Streaming pane (multicast group, Local Interface) and that mocap.interface is the \
             interface on Motive's network",
        )
    } else if k.tracking_lost > 0 {
        Check::fail(
            C,
            format!(
                "rigid body {body} streamed but not tracked in {} of {} frames",
                k.tracking_lost, k.frames
            ),
            "put the robot in the capture volume with its markers visible (Motive shows the \
             body grey when untracked); check the markers and camera calibration",
        )
    } else if k.missing_body > 0 {
        Check::fail(
            C,
            format!("{} frames, none with rigid body {body}", k.frames),
            "create the rigid body in Motive, or set agent.rigid_body to its name or id",
        )
    } else {
        Check::fail(
            C,
            format!(
                "{} frames, no usable pose of body {body} ({} jumps, {} non-finite)",
                k.frames, k.jumps, k.non_finite
            ),
            "check the rigid body's markers (Motive shows it jumping) and mocap.max_jump",
        )
    }
}

pub(super) fn wifi_power_save(iface: Option<&str>) -> Check {
    const C: &str = "wifi power save";
    let Some(name) = iface else {
        return Check::skip(C, "mocap interface unknown");
    };
    let sys = Path::new("/sys/class/net").join(name);
    if !sys.join("wireless").exists() && !sys.join("phy80211").exists() {
        return Check::ok(C, format!("{name} is not Wi-Fi"));
    }
    let out = std::process::Command::new("iw")
        .args(["dev", name, "get", "power_save"])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout).to_lowercase();
            if text.contains("off") {
                Check::ok(C, format!("{name}: power save off"))
            } else {
                Check::fail(
                    C,
                    format!(
                        "{name}: power save on (the radio dozes between beacons, ~100 ms apart: mocap frames arrive late and in bursts)"
                    ),
                    format!(
                        "sudo iw dev {name} set power_save off; to keep it: NetworkManager \
                         wifi.powersave = 2 in /etc/NetworkManager/conf.d/"
                    ),
                )
            }
        }
        _ => Check::fail(
            C,
            format!("{name} is Wi-Fi; cannot read its power saving"),
            "sudo apt-get install iw, and run the doctor again",
        ),
    }
}
