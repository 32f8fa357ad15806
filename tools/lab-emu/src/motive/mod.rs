//! The emulated OptiTrack Motive: a NatNet server (on loopback by default) that observes the robots of the
//! shared [`World`] and streams one rigid body per robot (`create1`, … with ids 1, …).
//!
//! - `command`: the command port — NAT_CONNECT/NAT_DISCOVERY → NAT_SERVERINFO,
//!   NAT_REQUEST_MODELDEF → NAT_MODELDEF, echo, keep-alive, `FrameRate`, `Bitstream` (and in
//!   unicast the per-client `Bitstream,M.m` switch), unrecognized requests.
//! - `stream`: NAT_FRAMEOFDATA at a fixed rate on absolute deadlines, to the multicast group
//!   (sent on the bound interface) or to every unicast client that connected.
//! - `realism`: what a Flex 13 lab shows — position and orientation noise, latency in the
//!   timestamps, dropped frames, tracking-lost frames, scripted hidden intervals.
//!
//! The robot's floor pose becomes a Motive pose through `spfc_hal::natnet::UpAxis::from_floor`,
//! the inverse of the mapping the client uses; nothing about axes is re-derived here.

mod command;
pub mod mistake;
mod realism;
mod stream;

use crate::world::World;
use spfc_hal::natnet::{UpAxis, Version};
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

pub use realism::Hide;

/// The Motive emulator's flags (flattened into the lab-emu command line).
#[derive(clap::Args, Debug, Clone)]
// Its own group id: `creates::Args` is also called `Args`, and clap names groups by type.
#[group(id = "mocap")]
pub struct Args {
    /// Do not start the Motive emulator.
    #[arg(long = "mocap-off")]
    pub off: bool,
    /// NatNet version streamed (3.1 or 4.1; any 2.6–4.x is emitted by the same code).
    #[arg(long = "mocap-version", default_value = "4.1")]
    pub version: Version,
    /// Frame rate (Hz).
    #[arg(long = "mocap-rate", default_value_t = 120.0)]
    pub rate_hz: f64,
    /// Address the server binds: loopback (the default), or its address on an emulated lab
    /// network (`spfc demo --netns`).
    #[arg(long = "mocap-bind", default_value = "127.0.0.1")]
    pub bind: Ipv4Addr,
    /// Command port (NAT_CONNECT etc.).
    #[arg(long = "mocap-command-port", default_value_t = 1510)]
    pub command_port: u16,
    /// Data port: frames are sent from it, and to it on the multicast group.
    #[arg(long = "mocap-data-port", default_value_t = 1511)]
    pub data_port: u16,
    /// Multicast group.
    #[arg(long = "mocap-multicast", default_value = "239.255.42.99")]
    pub group: Ipv4Addr,
    /// Stream unicast to the clients that sent NAT_CONNECT instead of multicast.
    #[arg(long = "mocap-unicast")]
    pub unicast: bool,
    /// Motive up axis (y: Motive's default, or z).
    #[arg(long = "mocap-up", default_value = "y")]
    pub up: UpAxis,
    /// Height of each rigid body's origin above the floor (m).
    #[arg(long = "mocap-height", default_value_t = 0.08)]
    pub height_m: f64,
    /// Position noise σ per axis (m); a Flex 13 lab shows about 0.5 mm.
    #[arg(long = "mocap-noise-pos", default_value_t = 0.0005)]
    pub noise_pos_m: f64,
    /// Orientation noise σ per axis (degrees).
    #[arg(long = "mocap-noise-rot", default_value_t = 0.05)]
    pub noise_rot_deg: f64,
    /// Mocap latency from mid-exposure to transmit (ms), reflected in the frame timestamps.
    #[arg(long = "mocap-latency-ms", default_value_t = 5.0)]
    pub latency_ms: f64,
    /// Each frame's real latency is the stamped one ± this (ms), uniform, as `[realism]
    /// mocap_jitter_ms` in `spfc sim`: the stamps no longer say exactly how old the pose is.
    #[arg(long = "mocap-jitter-ms", default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Probability that a frame is not sent at all.
    #[arg(long = "mocap-drop", default_value_t = 0.001)]
    pub drop_p: f64,
    /// Probability that a body is streamed as not tracked in a frame.
    #[arg(long = "mocap-lost", default_value_t = 0.002)]
    pub lost_p: f64,
    /// Hide a body for an interval: BODY:T0:T1 (name or id; seconds since start). Repeatable.
    #[arg(long = "mocap-hide", value_parser = realism::parse_hide)]
    pub hide: Vec<Hide>,
    /// Stream a set-up mistake for a body: BODY:rotated:DEG (its +x DEG from the robot's
    /// front), BODY:mirrored (ground plane upside down), BODY:swap:OTHER (streaming ids
    /// exchanged). BODY is a name or id. Repeatable.
    #[arg(long = "mocap-body", value_name = "SPEC", value_parser = mistake::parse)]
    pub mistakes: Vec<mistake::Mistake>,
    /// Random seed of the noise and faults.
    #[arg(long = "mocap-seed", default_value_t = 1)]
    pub seed: u64,
}

impl Default for Args {
    fn default() -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            a: Args,
        }
        Only::parse_from(["motive"]).a
    }
}

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

impl Args {
    /// Check every flag once; the message names the flag, the value and what is allowed.
    pub fn validate(&self) -> io::Result<()> {
        let v = self.version;
        if !(v.at_least(2, 6) && v.major <= 4) {
            return Err(invalid(format!(
                "--mocap-version {v}: the emulator streams 2.6 … 4.x"
            )));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(invalid(format!(
                "--mocap-rate {}: must be in (0, 1000] Hz",
                self.rate_hz
            )));
        }
        if !lab_address(self.bind) {
            return Err(invalid(format!(
                "--mocap-bind {}: allowed a loopback or private (RFC 1918) address",
                self.bind
            )));
        }
        if !self.group.is_multicast() {
            return Err(invalid(format!(
                "--mocap-multicast {}: must be in 224.0.0.0/4",
                self.group
            )));
        }
        for (flag, x) in [
            ("--mocap-noise-pos", self.noise_pos_m),
            ("--mocap-noise-rot", self.noise_rot_deg),
            ("--mocap-latency-ms", self.latency_ms),
            ("--mocap-jitter-ms", self.jitter_ms),
            ("--mocap-height", self.height_m),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(invalid(format!("{flag} {x}: must be a finite number ≥ 0")));
            }
        }
        if self.jitter_ms > self.latency_ms {
            return Err(invalid(format!(
                "--mocap-jitter-ms {}: must be at most --mocap-latency-ms ({})",
                self.jitter_ms, self.latency_ms
            )));
        }
        for (flag, p) in [("--mocap-drop", self.drop_p), ("--mocap-lost", self.lost_p)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(invalid(format!(
                    "{flag} {p}: must be a probability in [0, 1]"
                )));
            }
        }
        Ok(())
    }
}

/// High-resolution clock of the emulated server (ticks/s), reported in NAT_SERVERINFO.
pub const CLOCK_HZ: u64 = 10_000_000;

/// State shared by the command and stream threads.
pub(crate) struct Shared {
    pub args: Args,
    pub world: Arc<World>,
    /// Clock origin of the high-resolution ticks.
    pub epoch: Instant,
    /// Unicast subscribers: when each was last heard from and the bitstream it asked for.
    pub clients: Mutex<Vec<Subscriber>>,
}

/// A client that sent NAT_CONNECT: frames go to its address in its version.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Subscriber {
    pub addr: SocketAddr,
    pub seen: Instant,
    /// The server's version until the client asks for another with `"Bitstream,M.m"`.
    pub version: Version,
    /// Set by a version switch; the next frame to this client carries the "bitstream version
    /// changed" params bit, then it is cleared.
    pub changed: bool,
}

impl Shared {
    /// High-resolution tick count at `at`. Like a host clock it has run for a while before
    /// Motive starts (1000 s here), so "now minus the latency" never goes below zero.
    pub fn ticks(&self, at: Instant) -> u64 {
        let d = at.saturating_duration_since(self.epoch);
        (1000 + d.as_secs()) * CLOCK_HZ + u64::from(d.subsec_nanos()) * CLOCK_HZ / 1_000_000_000
    }
}

/// An emulator must not stream onto, or answer, a real network: only loopback or a private
/// address (the emulated lab network of `spfc demo --netns` is 10.77.0.0/24).
pub(crate) fn lab_address(a: Ipv4Addr) -> bool {
    a.is_loopback() || a.is_private()
}

/// Start the command and stream threads. Stops when `stop` becomes true. If the command port
/// is taken (another lab-emu on the default ports), the Motive stream is left off with a
/// warning rather than failing the emulated Creates.
pub fn spawn(
    args: &Args,
    world: Arc<World>,
    stop: Arc<AtomicBool>,
) -> io::Result<Vec<JoinHandle<()>>> {
    if args.off {
        return Ok(Vec::new());
    }
    args.validate()?;
    mistake::Mistakes::resolve(&args.mistakes, &world).map_err(invalid)?;
    for h in &args.hide {
        if h.resolve(&world).is_none() {
            return Err(invalid(format!("--mocap-hide {}: no such body", h.body)));
        }
    }
    let command = match UdpSocket::bind(SocketAddrV4::new(args.bind, args.command_port)) {
        Ok(s) => s,
        Err(e) if e.kind() == io::ErrorKind::AddrInUse => {
            eprintln!(
                "lab-emu: motive: {}:{} is in use; running without the Motive stream (pick free --mocap-command-port/--mocap-data-port)",
                args.bind, args.command_port
            );
            return Ok(Vec::new());
        }
        Err(e) => return Err(e),
    };
    let data = stream::data_socket(args)?;
    let shared = Arc::new(Shared {
        args: args.clone(),
        world,
        epoch: Instant::now(),
        clients: Mutex::new(Vec::new()),
    });
    let mut handles = Vec::new();
    {
        let (shared, stop) = (shared.clone(), stop.clone());
        handles.push(
            std::thread::Builder::new()
                .name("motive-cmd".into())
                .spawn(move || command::run(command, &shared, &stop))?,
        );
    }
    handles.push(
        std::thread::Builder::new()
            .name("motive-stream".into())
            .spawn(move || {
                crate::realtime_thread(crate::STREAM_PRIORITY);
                stream::run(data, &shared, &stop)
            })?,
    );
    Ok(handles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_hal::natnet::client::{Client, ClientSettings, Transport};
    use spfc_hal::pose::PoseSource;
    use std::sync::atomic::Ordering;
    use std::time::Duration;

    use spfc_test_support::free_port;

    /// Emulator → hal client over real loopback sockets; poses equal truth within 6 σ.
    fn round_trip(version: Version, unicast: bool) {
        let starts = [
            (1.0, 2.0, 30f64.to_radians()),
            (-0.5, 0.25, -120f64.to_radians()),
        ];
        let world = Arc::new(World::new(&starts));
        let (command_port, data_port) = (free_port(), free_port());
        let args = Args {
            version,
            unicast,
            command_port,
            data_port,
            drop_p: 0.0,
            lost_p: 0.0,
            ..Args::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let handles = spawn(&args, world.clone(), stop.clone()).unwrap();
        assert_eq!(handles.len(), 2);
        let transport = if unicast {
            Transport::Unicast
        } else {
            Transport::Multicast {
                group: args.group,
                data_port,
            }
        };
        for (i, &(x, y, th)) in starts.iter().enumerate() {
            let mut c = Client::connect(ClientSettings {
                server: SocketAddrV4::new(Ipv4Addr::LOCALHOST, command_port),
                transport,
                body_id: i as i32 + 1,
                ..ClientSettings::default()
            })
            .unwrap();
            assert_eq!(c.version(), version);
            let info = c.server_info().unwrap().clone();
            assert_eq!(
                (info.app_name.as_str(), info.clock_frequency),
                ("Motive", Some(CLOCK_HZ))
            );
            let names = c.rigid_body_names(Duration::from_secs(2)).unwrap();
            assert_eq!(
                names,
                [(1, "create1".to_string()), (2, "create2".to_string())]
            );
            for _ in 0..30 {
                let s = c.next(Duration::from_secs(2)).unwrap();
                // 6 σ of 0.5 mm; heading σ 0.05° per axis → 6 σ ≈ 0.3°.
                assert!((s.x - x).abs() < 0.003 && (s.y - y).abs() < 0.003, "{s:?}");
                let dth = (s.theta - th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                assert!(dth.abs() < 0.3f64.to_radians(), "{s:?}");
                assert!(
                    (s.latency_s - 0.005).abs() < 1e-4,
                    "latency {}",
                    s.latency_s
                );
            }
            let k = c.counters();
            assert_eq!((k.accepted, k.malformed, k.tracking_lost), (30, 0, 0));
        }
        stop.store(true, Ordering::SeqCst);
        for h in handles {
            h.join().unwrap();
        }
    }

    #[test]
    fn round_trip_natnet31_multicast() {
        round_trip(Version::V3_1, false);
    }

    #[test]
    fn round_trip_natnet41_multicast() {
        round_trip(Version::V4_1, false);
    }

    #[test]
    fn round_trip_natnet41_unicast() {
        round_trip(Version::V4_1, true);
    }

    #[test]
    fn a_hidden_body_reaches_the_executive_only_after_its_interval() {
        let world = Arc::new(World::new(&[(0.5, 0.5, 0.0)]));
        let (command_port, data_port) = (free_port(), free_port());
        let args = Args {
            command_port,
            data_port,
            drop_p: 0.0,
            lost_p: 0.0,
            hide: vec![realism::parse_hide("create1:0:1").unwrap()],
            ..Args::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let handles = spawn(&args, world.clone(), stop.clone()).unwrap();
        let mut c = Client::connect(ClientSettings {
            server: SocketAddrV4::new(Ipv4Addr::LOCALHOST, command_port),
            transport: Transport::Multicast {
                group: args.group,
                data_port,
            },
            ..ClientSettings::default()
        })
        .unwrap();
        let s = c.next(Duration::from_secs(3)).unwrap();
        // Frames are stamped at mid-exposure; the first valid one is from after 1 s.
        assert!(world.now() >= 1.0, "valid pose at {} s", world.now());
        assert!((s.x - 0.5).abs() < 0.003 && (s.y - 0.5).abs() < 0.003);
        let k = c.counters();
        assert!(k.tracking_lost > 0 && k.accepted == 1, "{k:?}");
        stop.store(true, Ordering::SeqCst);
        for h in handles {
            h.join().unwrap();
        }
    }

    #[test]
    fn the_lab_emu_command_line_is_well_formed() {
        use clap::CommandFactory;
        crate::Args::command().debug_assert();
        let a = <crate::Args as clap::Parser>::try_parse_from([
            "lab-emu",
            "--mocap-version",
            "3.1",
            "--mocap-hide",
            "create1:1:2",
            "--mocap-up",
            "z",
        ])
        .unwrap();
        assert_eq!(
            (a.motive.version, a.motive.up, a.motive.hide.len()),
            (Version::V3_1, UpAxis::Z, 1)
        );
    }

    #[test]
    fn flags_are_validated() {
        assert!(Args::default().validate().is_ok());
        // Loopback or a private (emulated lab) network; never a public address.
        let e = Args {
            bind: Ipv4Addr::new(8, 8, 8, 8),
            ..Args::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("--mocap-bind 8.8.8.8"), "{e}");
        let lab = Args {
            bind: Ipv4Addr::new(10, 77, 0, 2),
            ..Args::default()
        };
        assert!(lab.validate().is_ok());
        assert!(
            Args {
                drop_p: 1.5,
                ..Args::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Args {
                rate_hz: 0.0,
                ..Args::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Args {
                version: Version::new(2, 5),
                ..Args::default()
            }
            .validate()
            .is_err()
        );
    }
}
