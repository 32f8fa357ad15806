//! The NatNet UDP client: version discovery, multicast or unicast subscription, and
//! validated poses for the executive ([`crate::pose::PoseSource`]).
//!
//! Transport (after PacketClient.cpp 4.1 and NatNetClient.py 4.3): a command socket on an ephemeral port of the chosen interface sends NAT_CONNECT to the
//! server's command port and receives NAT_SERVERINFO and other replies. The interface, unless
//! configured, is the one the route to the server leaves by; the transport, unless configured,
//! is the one NAT_SERVERINFO announces ([`Transport::AsServer`]). In multicast, frames
//! arrive on a second socket bound to the group and data port (SO_REUSEADDR, so `spfc mocap`
//! can run next to the executive) and joined on the interface. In unicast, the server sends
//! frames to the socket that sent NAT_CONNECT, which therefore keeps sending NAT_KEEPALIVE.
//!
//! Blocking: [`Client::next_frame`] and [`PoseSource::next`] block for at most their timeout.
//! The receive buffer is allocated once in [`Client::connect`]; the receive path does not
//! allocate. Each datagram is parsed once: the frame that passes is lent to the caller's
//! closure rather than returned (it borrows the buffer the next receive overwrites).

use super::axes::{FloorPose, UpAxis};
use super::command::emit_empty;
use super::frame::Frame;
use super::header::{MessageId, Packet};
use super::modeldef::ModelDef;
use super::sender::{ConnectRepr, ServerInfoRepr};
use super::{DEFAULT_COMMAND_PORT, DEFAULT_DATA_PORT, DEFAULT_MULTICAST_GROUP, Version};
use crate::pose::{PoseError, PoseErrorKind, PoseSample, PoseSource};
use socket2::{Domain, Protocol, Socket, Type};
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

/// How frames reach us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// Join `group` on the settings' interface and receive on `data_port`.
    Multicast { group: Ipv4Addr, data_port: u16 },
    /// Frames are sent to our command socket; we send NAT_KEEPALIVE.
    Unicast,
    /// As the server's NAT_SERVERINFO says: NatNet ≥ 3.0 servers send `sSender_Server`
    /// (NatNetTypes.h 4.3; natnet.md §4.1) with the data port, whether they multicast, and the
    /// group. A server that says nothing (NatNet 2.x) is taken to multicast on Motive's
    /// default 239.255.42.99:1511. `data_port`, when given, replaces the announced port.
    /// [`Client::connect`] replaces this with what it resolved to.
    AsServer { data_port: Option<u16> },
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Multicast { group, data_port } => write!(f, "multicast {group}:{data_port}"),
            Transport::Unicast => f.write_str("unicast"),
            Transport::AsServer { data_port: None } => f.write_str("as the server streams"),
            Transport::AsServer { data_port: Some(p) } => {
                write!(f, "as the server streams, data port {p}")
            }
        }
    }
}

impl Transport {
    /// What `AsServer` becomes given the server's announcement (`None`: it announced nothing).
    /// Other transports are kept as configured.
    pub fn resolve(self, announced: Option<&Announced>) -> Transport {
        let Transport::AsServer { data_port } = self else {
            return self;
        };
        match announced {
            Some(a) if !a.multicast => Transport::Unicast,
            Some(a) => Transport::Multicast {
                group: a.group,
                data_port: data_port.unwrap_or(a.data_port),
            },
            None => Transport::Multicast {
                group: DEFAULT_MULTICAST_GROUP,
                data_port: data_port.unwrap_or(DEFAULT_DATA_PORT),
            },
        }
    }
}

/// How a NatNet ≥ 3.0 server says it streams (the tail of its NAT_SERVERINFO).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Announced {
    pub data_port: u16,
    pub multicast: bool,
    pub group: Ipv4Addr,
}

/// The address this host sends from to reach `server`: a UDP socket connected to it (no
/// datagram is sent; the kernel picks the route and its source address, as `ip route get`).
pub fn route_to(server: SocketAddrV4) -> io::Result<Ipv4Addr> {
    let s = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, 0))?;
    s.connect(server)?;
    match s.local_addr()? {
        SocketAddr::V4(a) => Ok(*a.ip()),
        SocketAddr::V6(a) => Err(io::Error::other(format!("IPv6 source address {a}"))),
    }
}

/// Client settings; checked once by [`ClientSettings::validate`] (called by `connect`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClientSettings {
    /// Server command address. Default 127.0.0.1:1510.
    pub server: SocketAddrV4,
    /// Local interface address: the command socket binds it and the multicast group is joined
    /// on it. Default (and 0.0.0.0) = the address of the route to `server` ([`route_to`]).
    pub iface: Ipv4Addr,
    /// Default: as the server announces ([`Transport::AsServer`]).
    pub transport: Transport,
    /// Parse frames with this version instead of asking the server. Default `None`.
    pub version: Option<Version>,
    /// The rigid body whose poses [`PoseSource::next`] returns. Default 1.
    pub body_id: i32,
    /// Which Motive axis is up. Default Y.
    pub up_axis: UpAxis,
    /// A pose farther than this (m) from the previous accepted one, within `jump_window`, is
    /// rejected. Default 0.5 m (a Create drives ≤ 0.5 m/s: 4 mm per 8.3 ms frame).
    pub max_jump_m: f64,
    /// Jumps are judged against accepted poses younger than this; after it the next valid pose
    /// is accepted wherever it is (the body may have been hidden while it moved). Default 0.5 s.
    pub jump_window: Duration,
    /// How long to wait for NAT_SERVERINFO. Default 10 s.
    pub connect_timeout: Duration,
    /// Unicast keep-alive period. Default 1 s (the SDK samples send one at least every 2 s).
    pub keepalive_interval: Duration,
}

impl Default for ClientSettings {
    fn default() -> Self {
        ClientSettings {
            server: SocketAddrV4::new(Ipv4Addr::LOCALHOST, DEFAULT_COMMAND_PORT),
            iface: Ipv4Addr::UNSPECIFIED,
            transport: Transport::AsServer { data_port: None },
            version: None,
            body_id: 1,
            up_axis: UpAxis::Y,
            // The agent file's defaults (`config::MocapSection`) are these, read from here.
            max_jump_m: 0.5,
            jump_window: Duration::from_millis(500),
            connect_timeout: Duration::from_secs(10),
            keepalive_interval: Duration::from_secs(1),
        }
    }
}

impl ClientSettings {
    pub fn validate(&self) -> Result<(), ClientError> {
        let bad = |key: &str, value: String, allowed: &str| {
            Err(ClientError::Config(format!("{key} = {value}: {allowed}")))
        };
        if let Transport::Multicast { group, data_port } = self.transport {
            if !group.is_multicast() {
                // mocap_optitrack #20/#26: a host address where a group belongs.
                return bad(
                    "multicast group",
                    group.to_string(),
                    "must be in 224.0.0.0/4",
                );
            }
            if data_port == 0 {
                return bad("data port", "0".into(), "must be 1..=65535");
            }
        }
        if let Transport::AsServer { data_port: Some(0) } = self.transport {
            return bad("data port", "0".into(), "must be 1..=65535");
        }
        if self.server.port() == 0 {
            return bad("server", self.server.to_string(), "needs a port");
        }
        if !(self.max_jump_m.is_finite() && self.max_jump_m > 0.0) {
            return bad(
                "max jump",
                self.max_jump_m.to_string(),
                "must be a positive number of metres",
            );
        }
        if let Some(v) = self.version
            && !(2..=4).contains(&v.major)
        {
            return bad(
                "natnet version",
                v.to_string(),
                "this client decodes 2.x to 4.x",
            );
        }
        if self.connect_timeout.is_zero() || self.keepalive_interval.is_zero() {
            return bad(
                "timeouts",
                format!("{:?}", (self.connect_timeout, self.keepalive_interval)),
                "must be > 0",
            );
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("socket: {0}")]
    Io(#[from] io::Error),
    #[error(
        "no route to the mocap server {0} ({1}): is this computer on Motive's network? (`ip route get {ip}`)",
        ip = .0.ip()
    )]
    NoRoute(SocketAddrV4, io::Error),
    #[error("the server announces {0}, which cannot be received: {1}")]
    BadAnnouncement(Transport, String),
    #[error(
        "no NAT_SERVERINFO from {0} (is Motive streaming, and is this its address? a NatNet version and a transport given together skip the wait)"
    )]
    NoServer(SocketAddrV4),
    #[error("server speaks NatNet {0}, this client decodes 2.x to 4.x")]
    Unsupported(Version),
    #[error("nothing received within the timeout")]
    Timeout,
}

impl PoseError for ClientError {
    fn kind(&self) -> PoseErrorKind {
        match self {
            ClientError::Timeout => PoseErrorKind::Timeout,
            ClientError::Io(_) => PoseErrorKind::Io,
            _ => PoseErrorKind::Other,
        }
    }
}

/// What the client dropped, and why. Monotonic counts since `connect`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Datagrams received on the frame socket.
    pub datagrams: u64,
    /// Frames decoded and in order.
    pub frames: u64,
    /// Datagrams that did not decode.
    pub malformed: u64,
    /// Other messages on the frame socket (replies in unicast, etc.).
    pub other_messages: u64,
    /// Frames out of step with the numbering: not increasing, or jumping far from it (a
    /// stray or forged frame; two in step with each other re-synchronise, see `resyncs`).
    pub backwards: u64,
    /// Times the numbering was re-synchronised after a far jump confirmed by a second frame.
    pub resyncs: u64,
    /// Datagrams from another address than the configured server's (refused unread).
    pub foreign_source: u64,
    /// Frames without the configured body.
    pub missing_body: u64,
    /// Frames where the body was streamed but not tracked.
    pub tracking_lost: u64,
    /// Poses with NaN or infinite values.
    pub non_finite: u64,
    /// Poses that jumped farther than `max_jump_m`.
    pub jumps: u64,
    /// Poses returned.
    pub accepted: u64,
}

/// What the server said about itself (owned; read once at connect).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    pub app_name: String,
    pub app_version: [u8; 4],
    pub natnet_version: Version,
    pub clock_frequency: Option<u64>,
    /// How it says it streams (NatNet ≥ 3.0 servers only).
    pub announced: Option<Announced>,
}

/// A decoded frame and the monotonic time its datagram arrived.
pub struct Received<'a> {
    pub frame: Frame<'a>,
    pub received: Instant,
    /// Age of the frame at transmit, per the server's stamps (s; 0 if unknown).
    pub latency_s: f64,
}

/// Backward frames tolerated in a row before the numbering is taken as restarted (1 s at 120 Hz).
const RESTART_AFTER: u32 = 120;
/// Largest step of the frame number still taken as the same numbering (10 s at 120 Hz); a
/// farther frame is taken only once a second frame follows it in step (one forged
/// frame numbered i32::MAX made the next 120 real frames count as backwards).
const MAX_STEP: i64 = 1200;

pub struct Client {
    settings: ClientSettings,
    command: UdpSocket,
    data: Option<UdpSocket>,
    version: Version,
    server: Option<ServerInfo>,
    buf: Vec<u8>,
    counters: Counters,
    numbering: Numbering,
    last_pose: Option<(FloorPose, Instant)>,
    last_keepalive: Instant,
}

/// The multicast data socket: bound to the group address (so only this group's datagrams
/// arrive) with SO_REUSEADDR, and joined on `iface`.
fn data_socket(group: Ipv4Addr, data_port: u16, iface: Ipv4Addr) -> io::Result<UdpSocket> {
    let s = udp(SocketAddrV4::new(group, data_port), true)?;
    s.join_multicast_v4(&group, &iface)?;
    Ok(s.into())
}

fn udp(bind: SocketAddrV4, reuse: bool) -> io::Result<Socket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    if reuse {
        s.set_reuse_address(true)?;
    }
    // Frames are at most 64 KiB; keep a few hundred ms of them if the reader stalls.
    let _ = s.set_recv_buffer_size(1 << 20);
    s.bind(&SocketAddr::V4(bind).into())?;
    Ok(s)
}

impl Client {
    /// Open the sockets, learn the server's version (unless configured) and how it streams
    /// (unless configured), and subscribe. [`Client::settings`] then holds the interface and
    /// transport resolved.
    pub fn connect(mut settings: ClientSettings) -> Result<Client, ClientError> {
        settings.validate()?;
        if settings.iface.is_unspecified() {
            settings.iface =
                route_to(settings.server).map_err(|e| ClientError::NoRoute(settings.server, e))?;
        }
        let command: UdpSocket = udp(SocketAddrV4::new(settings.iface, 0), false)?.into();
        // A configured group is joined before the connect, so no frame after it is missed.
        let data = match settings.transport {
            Transport::Multicast { group, data_port } => {
                Some(data_socket(group, data_port, settings.iface)?)
            }
            Transport::Unicast | Transport::AsServer { .. } => None,
        };
        let mut c = Client {
            version: settings.version.unwrap_or(Version::V3_0),
            settings,
            command,
            data,
            server: None,
            buf: vec![0; 1 << 16],
            counters: Counters::default(),
            numbering: Numbering::default(),
            last_pose: None,
            last_keepalive: Instant::now(),
        };
        c.discover()?;
        if let Transport::AsServer { .. } = c.settings.transport {
            let announced = c.server.as_ref().and_then(|s| s.announced);
            let t = c.settings.transport.resolve(announced.as_ref());
            c.settings.transport = t;
            c.settings
                .validate()
                .map_err(|e| ClientError::BadAnnouncement(t, e.to_string()))?;
            if let Transport::Multicast { group, data_port } = t {
                c.data = Some(data_socket(group, data_port, c.settings.iface)?);
            }
        }
        Ok(c)
    }

    fn send(&self, packet: &[u8]) -> io::Result<()> {
        self.command
            .send_to(packet, self.settings.server)
            .map(|_| ())
    }

    /// Send `request` on the command socket, resent every 250 ms (one lost datagram on Wi-Fi
    /// is not an error), until `answer` takes a reply or `timeout` passes (`expired`).
    fn request<T>(
        &mut self,
        request: &[u8],
        timeout: Duration,
        expired: ClientError,
        mut answer: impl FnMut(Packet<&[u8]>, Version) -> Option<Result<T, ClientError>>,
    ) -> Result<T, ClientError> {
        self.send(request)?;
        let deadline = Instant::now() + timeout;
        let mut resend = Instant::now() + Duration::from_millis(250);
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(expired);
            }
            if now >= resend {
                self.send(request)?;
                resend = now + Duration::from_millis(250);
            }
            self.command.set_read_timeout(Some(
                (resend.min(deadline) - now).max(Duration::from_millis(1)),
            ))?;
            let len = match self.command.recv(&mut self.buf) {
                Ok(len) => len,
                Err(e) if is_timeout(&e) => continue,
                Err(e) => return Err(e.into()),
            };
            let Ok(p) = Packet::new_checked(&self.buf[..len]) else {
                continue;
            };
            if let Some(r) = answer(p, self.version) {
                return r;
            }
        }
    }

    /// NAT_CONNECT → NAT_SERVERINFO (resent every 250 ms). With a configured version and
    /// transport, the connect still goes out (a unicast server needs it) but the reply is not
    /// awaited; a configured version is kept whatever the server says.
    fn discover(&mut self) -> Result<(), ClientError> {
        let mut out = [0u8; 8];
        let n = ConnectRepr::BARE
            .emit(MessageId::Connect, &mut out)
            .map_err(|e| ClientError::Config(e.to_string()))?;
        let transport_known = !matches!(self.settings.transport, Transport::AsServer { .. });
        if self.settings.version.is_some() && transport_known {
            self.send(&out[..n])?;
            return Ok(());
        }
        let (timeout, server) = (self.settings.connect_timeout, self.settings.server);
        let info = self.request(&out[..n], timeout, ClientError::NoServer(server), |p, _| {
            let info = ServerInfoRepr::parse(p).ok()?;
            let v = info.sender.natnet();
            if !(2..=4).contains(&v.major) {
                return Some(Err(ClientError::Unsupported(v)));
            }
            Some(Ok(ServerInfo {
                app_name: String::from_utf8_lossy(info.sender.name).into_owned(),
                app_version: info.sender.app_version,
                natnet_version: v,
                clock_frequency: info.server.map(|s| s.clock_frequency),
                announced: info.server.map(|s| Announced {
                    data_port: s.data_port,
                    multicast: s.multicast,
                    group: s.multicast_group,
                }),
            }))
        })?;
        self.version = self.settings.version.unwrap_or(info.natnet_version);
        self.server = Some(info);
        Ok(())
    }

    /// The version frames are decoded with.
    pub fn version(&self) -> Version {
        self.version
    }
    /// `None` when the version was configured and the server was not asked.
    pub fn server_info(&self) -> Option<&ServerInfo> {
        self.server.as_ref()
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn settings(&self) -> &ClientSettings {
        &self.settings
    }

    /// Ask for NAT_MODELDEF and return the rigid bodies as `(id, name)` (allocates; call at
    /// start-up, not in the loop). In unicast, frames arriving meanwhile are dropped.
    pub fn rigid_body_names(
        &mut self,
        timeout: Duration,
    ) -> Result<Vec<(i32, String)>, ClientError> {
        let mut out = [0u8; 4];
        let n = emit_empty(MessageId::RequestModelDef, &mut out)
            .map_err(|e| ClientError::Config(e.to_string()))?;
        self.request(&out[..n], timeout, ClientError::Timeout, |p, v| {
            if p.message() != MessageId::ModelDef {
                return None;
            }
            let m = ModelDef::parse(p, v).ok()?;
            Some(Ok(m
                .rigid_bodies()
                .map(|b| (b.id, String::from_utf8_lossy(b.name).into_owned()))
                .collect()))
        })
    }

    /// Block for at most `timeout` until the next in-order frame and return what `f` makes of
    /// it. Malformed datagrams, other messages and frames out of step with the numbering are
    /// counted and skipped.
    ///
    /// The frame borrows the receive buffer, so it is lent to `f` (smoltcp's
    /// `UdpSocket::recv(|payload| ..)` shape) instead of returned: a loop that returns a borrow
    /// on one path and overwrites the buffer on the other is refused by today's borrow checker
    /// (NLL "problem case #3"), which is why this client used to parse every datagram twice.
    pub fn next_frame<R>(
        &mut self,
        timeout: Duration,
        f: impl FnOnce(&Received<'_>) -> R,
    ) -> Result<R, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let unicast = self.data.is_none();
            if unicast
                && now.duration_since(self.last_keepalive) >= self.settings.keepalive_interval
            {
                self.send(&[10, 0, 0, 0])?; // NAT_KEEPALIVE, exactly 4 bytes as PacketClient 4.1
                self.last_keepalive = now;
            }
            if now >= deadline {
                return Err(ClientError::Timeout);
            }
            let mut wait = deadline - now;
            if unicast {
                wait = wait.min(self.settings.keepalive_interval);
            }
            let sock = self.data.as_ref().unwrap_or(&self.command);
            sock.set_read_timeout(Some(wait.max(Duration::from_micros(100))))?;
            let (len, from) = match sock.recv_from(&mut self.buf) {
                Ok(r) => r,
                Err(e) if is_timeout(&e) => continue,
                Err(e) => return Err(e.into()),
            };
            let received = Instant::now();
            self.counters.datagrams += 1;
            // Motive sends frames from the host it answers commands on: anything else on the
            // data port (any host can send to a multicast group) is refused unread.
            if from.ip() != std::net::IpAddr::V4(*self.settings.server.ip()) {
                self.counters.foreign_source += 1;
                continue;
            }
            // The one parse of this datagram; `frame` borrows `self.buf` until `f` returns.
            let Some(frame) = classify(&self.buf[..len], self.version, &mut self.counters) else {
                continue;
            };
            if !self
                .numbering
                .in_order(frame.frame_number(), &mut self.counters)
            {
                continue;
            }
            let latency_s = latency(&frame, self.server.as_ref().and_then(|s| s.clock_frequency));
            return Ok(f(&Received {
                frame,
                received,
                latency_s,
            }));
        }
    }
}

/// Parse one datagram as a frame of data, counting it as malformed or another message if it
/// is not one.
fn classify<'a>(bytes: &'a [u8], version: Version, counters: &mut Counters) -> Option<Frame<'a>> {
    let Ok(p) = Packet::new_checked(bytes) else {
        counters.malformed += 1;
        return None;
    };
    if p.message() != MessageId::FrameOfData {
        counters.other_messages += 1;
        return None;
    }
    match Frame::parse(p, version) {
        Ok(f) => Some(f),
        Err(_) => {
            counters.malformed += 1;
            None
        }
    }
}

/// Where the server's frame numbering is: a frame is taken when its number is a small step
/// up from the last one taken.
#[derive(Debug, Default)]
struct Numbering {
    last_frame: Option<i32>,
    backwards_run: u32,
    /// A frame number far from `last_frame`, waiting for a second in step with it.
    candidate: Option<i32>,
}

impl Numbering {
    /// `true` for a frame in order (counted in `frames`); `false` for one to drop (counted).
    fn in_order(&mut self, n: i32, counters: &mut Counters) -> bool {
        let in_step =
            |last: i32, n: i32| (1..=MAX_STEP).contains(&(i64::from(n) - i64::from(last)));
        if let Some(last) = self.last_frame
            && !in_step(last, n)
        {
            let far = (i64::from(n) - i64::from(last)).abs() > MAX_STEP;
            if far && self.candidate.is_some_and(|c| in_step(c, n)) {
                // Two frames of a new numbering in a row: Motive restarted or jumped.
                counters.resyncs += 1;
            } else if !far && self.backwards_run < RESTART_AFTER {
                self.backwards_run += 1;
                counters.backwards += 1;
                return false;
            } else if far {
                self.candidate = Some(n);
                counters.backwards += 1;
                return false;
            }
        }
        self.candidate = None;
        self.backwards_run = 0;
        self.last_frame = Some(n);
        counters.frames += 1;
        true
    }
}

/// System latency as SampleClient prints it: (transmit − camera mid-exposure) / clock
/// frequency for ≥3.0 (the frame suffix's timestamps), the frame's own software latency before.
pub fn latency(frame: &Frame<'_>, clock_frequency: Option<u64>) -> f64 {
    match (frame.stamps(), clock_frequency) {
        (Some(s), Some(f)) if f > 0 => {
            s.transmit.saturating_sub(s.camera_mid_exposure) as f64 / f as f64
        }
        _ => frame
            .software_latency()
            .map_or(0.0, |ms| (ms as f64 / 1000.0).max(0.0)),
    }
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}

/// Why a body's pose in a frame is not passed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    MissingBody,
    TrackingLost,
    NonFinite,
    Jump,
}

/// The validation rules of the client, as a pure function (time is an argument): returns the
/// floor pose, or why it is rejected. `last` is the previous accepted pose and its time.
pub fn validate_pose(
    frame: &Frame<'_>,
    settings: &ClientSettings,
    last: Option<(FloorPose, Instant)>,
    now: Instant,
) -> Result<FloorPose, Rejection> {
    let b = frame
        .rigid_body(settings.body_id)
        .ok_or(Rejection::MissingBody)?;
    if !b.tracking_valid() {
        return Err(Rejection::TrackingLost);
    }
    if !b
        .position
        .iter()
        .chain(&b.orientation)
        .all(|c| c.is_finite())
    {
        return Err(Rejection::NonFinite);
    }
    let pose = settings
        .up_axis
        .to_floor(b.position.map(f64::from), b.orientation.map(f64::from));
    if !(pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite()) {
        return Err(Rejection::NonFinite);
    }
    if let Some((prev, at)) = last {
        let recent = now.saturating_duration_since(at) <= settings.jump_window;
        if recent && (pose.x - prev.x).hypot(pose.y - prev.y) > settings.max_jump_m {
            return Err(Rejection::Jump);
        }
    }
    Ok(pose)
}

impl PoseSource for Client {
    type Error = ClientError;

    fn next(&mut self, timeout: Duration) -> Result<PoseSample, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let (last, settings) = (self.last_pose, self.settings);
            let (verdict, received, latency_s, frame_no, parsed) = self.next_frame(left, |r| {
                let verdict = validate_pose(&r.frame, &settings, last, r.received);
                let frame_no = r.frame.frame_number();
                (verdict, r.received, r.latency_s, frame_no, Instant::now())
            })?;
            match verdict {
                Ok(pose) => {
                    self.counters.accepted += 1;
                    self.last_pose = Some((pose, received));
                    return Ok(PoseSample {
                        body_id: settings.body_id,
                        x: pose.x,
                        y: pose.y,
                        theta: pose.theta,
                        frame: frame_no.max(0) as u64,
                        latency_s,
                        received,
                        parsed,
                    });
                }
                Err(Rejection::MissingBody) => self.counters.missing_body += 1,
                Err(Rejection::TrackingLost) => self.counters.tracking_lost += 1,
                Err(Rejection::NonFinite) => self.counters.non_finite += 1,
                Err(Rejection::Jump) => self.counters.jumps += 1,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::frame::{FrameRepr, HiResStamps, RigidBody};

    fn body(id: i32, x: f32, z: f32, params: i16) -> RigidBody {
        RigidBody {
            id,
            position: [x, 0.1, z],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.0,
            params: Some(params),
        }
    }

    fn emit(bodies: &[RigidBody], number: i32, buf: &mut [u8]) -> usize {
        FrameRepr {
            frame_number: number,
            rigid_bodies: bodies,
            software_latency: 0.0,
            timecode: 0,
            timecode_subframe: 0,
            timestamp: 1.0,
            stamps: HiResStamps {
                camera_mid_exposure: 1_000,
                camera_data_received: 1_040,
                transmit: 1_050,
            },
            precision_timestamp: None,
            params: 0,
        }
        .emit(Version::V3_1, buf)
        .unwrap()
    }

    fn verdict(
        b: RigidBody,
        last: Option<(FloorPose, Instant)>,
        now: Instant,
    ) -> Result<FloorPose, Rejection> {
        let mut buf = [0u8; 256];
        let n = emit(&[b], 1, &mut buf);
        let f = Frame::parse(Packet::new_checked(&buf[..n]).unwrap(), Version::V3_1).unwrap();
        validate_pose(&f, &ClientSettings::default(), last, now)
    }

    #[test]
    fn poses_are_validated_before_they_are_passed_on() {
        let now = Instant::now();
        // Y-up: Motive (1.0, 0.1, −2.0) is floor (1.0, 2.0).
        let p = verdict(body(1, 1.0, -2.0, 1), None, now).unwrap();
        assert_eq!((p.x, p.y, p.theta), (1.0, 2.0, 0.0));
        assert_eq!(
            verdict(body(2, 1.0, -2.0, 1), None, now),
            Err(Rejection::MissingBody)
        );
        assert_eq!(
            verdict(body(1, 1.0, -2.0, 0), None, now),
            Err(Rejection::TrackingLost)
        );
        assert_eq!(
            verdict(body(1, f32::NAN, -2.0, 1), None, now),
            Err(Rejection::NonFinite)
        );
        assert_eq!(
            verdict(body(1, 1.0, f32::INFINITY, 1), None, now),
            Err(Rejection::NonFinite)
        );
        let last = Some((
            FloorPose {
                x: 1.0,
                y: 1.4,
                theta: 0.0,
            },
            now,
        ));
        // 0.6 m from the last pose within the window (default limit 0.5 m): a jump; 0.5 m: fine.
        assert_eq!(
            verdict(body(1, 1.0, -2.0, 1), last, now),
            Err(Rejection::Jump)
        );
        assert!(verdict(body(1, 1.0, -1.9, 1), last, now).is_ok());
        assert!(verdict(body(1, 1.0, -1.6, 1), last, now).is_ok());
        // After the jump window the far pose is accepted (the body may have moved while hidden).
        assert!(verdict(body(1, 1.0, -2.0, 1), last, now + Duration::from_secs(1)).is_ok());
    }

    #[test]
    fn settings_are_checked_once() {
        let ok = ClientSettings::default();
        assert!(ok.validate().is_ok());
        let host_as_group = ClientSettings {
            transport: Transport::Multicast {
                group: Ipv4Addr::new(192, 168, 0, 5),
                data_port: 1511,
            },
            ..ok
        };
        let e = host_as_group.validate().unwrap_err().to_string();
        assert!(e.contains("multicast group = 192.168.0.5"), "{e}");
        assert!(
            ClientSettings {
                max_jump_m: f64::NAN,
                ..ok
            }
            .validate()
            .is_err()
        );
        assert!(
            ClientSettings {
                version: Some(Version::new(5, 0)),
                ..ok
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn latency_uses_the_server_clock() {
        // Motive 2.1 capture frame 162734: (transmit − mid-exposure) = 18204 ticks at
        // 3312787 ticks/s = 5.50 ms, SampleClient's "System latency".
        let bytes = crate::natnet::capture("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin");
        let f = Frame::parse(Packet::new_checked(&bytes[..]).unwrap(), Version::V3_0).unwrap();
        assert!((latency(&f, Some(3_312_787)) * 1e3 - 5.495).abs() < 1e-3);
        // test_Client.py: transmit time 427584.91 s; SampleClient: software latency 0.88 ms.
        let st = f.stamps().unwrap();
        // (427584.9153 s; the source gives it to 2 places.)
        assert!((st.transmit as f64 / 3_312_787.0 - 427_584.91).abs() < 0.01);
        let software = (st.transmit - st.camera_data_received) as f64 / 3_312_787.0;
        assert!((software * 1e3 - 0.88).abs() < 0.005);
        assert_eq!(latency(&f, None), 0.0);
    }

    #[test]
    fn frames_that_go_backwards_are_dropped_and_counted() {
        // Drive `accept` through a real loopback socket pair.
        let (mut c, server, from) = client_and_server();
        let mut buf = [0u8; 256];
        for number in [10, 11, 9, 11, 12] {
            let n = emit(&[body(1, 0.0, 0.0, 1)], number, &mut buf);
            server.send_to(&buf[..n], from).unwrap();
        }
        server.send_to(&[7, 0, 9, 0, 1], from).unwrap(); // truncated frame
        let mut got = Vec::new();
        for _ in 0..3 {
            got.push(c.next(Duration::from_secs(2)).unwrap().frame);
        }
        assert_eq!(got, [10, 11, 12]);
        assert!(matches!(
            c.next(Duration::from_millis(50)),
            Err(ClientError::Timeout)
        ));
        let k = c.counters();
        assert_eq!(
            (k.datagrams, k.frames, k.backwards, k.malformed, k.accepted),
            (6, 3, 2, 1, 3)
        );
    }

    #[test]
    fn each_datagram_is_parsed_once() {
        use crate::natnet::frame::PARSES;
        let (mut c, server, to) = client_and_server();
        let mut buf = [0u8; 256];
        // Three in order, one backwards, one without the body: five frames reach the parser;
        // the truncated datagram fails the header check before it. Parsing the accepted ones
        // a second time would make this 5 + 4.
        for (number, id) in [(1, 1), (2, 1), (1, 1), (3, 2), (4, 1)] {
            let n = emit(&[body(id, 0.0, 0.0, 1)], number, &mut buf);
            server.send_to(&buf[..n], to).unwrap();
        }
        server.send_to(&[7, 0, 9, 0, 1], to).unwrap();
        let before = PARSES.with(|n| n.get());
        let got: Vec<u64> = (0..3)
            .map(|_| c.next(Duration::from_secs(2)).unwrap().frame)
            .collect();
        assert_eq!(got, [1, 2, 4]);
        assert!(c.next(Duration::from_millis(50)).is_err());
        assert_eq!(PARSES.with(|n| n.get()) - before, 5);
        let k = c.counters();
        assert_eq!(
            (k.frames, k.backwards, k.missing_body, k.malformed),
            (4, 1, 1, 1)
        );
    }

    /// A unicast client on loopback against a server socket that never answers, with the
    /// version configured; returns both and the address the client listens on.
    fn client_and_server() -> (Client, UdpSocket, SocketAddr) {
        let server = UdpSocket::bind("127.0.0.1:0").unwrap();
        let SocketAddr::V4(addr) = server.local_addr().unwrap() else {
            unreachable!()
        };
        let c = Client::connect(ClientSettings {
            server: addr,
            transport: Transport::Unicast,
            version: Some(Version::V3_1),
            ..ClientSettings::default()
        })
        .unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let mut connect = [0u8; 16];
        let (n, from) = server.recv_from(&mut connect).unwrap();
        assert_eq!(&connect[..n], &[0, 0, 0, 0], "bare NAT_CONNECT first");
        (c, server, from)
    }

    #[test]
    fn one_far_frame_costs_nothing_and_a_confirmed_jump_resyncs() {
        let (mut c, server, to) = client_and_server();
        let mut buf = [0u8; 256];
        // A forged frame numbered i32::MAX between real ones; later Motive's
        // numbering restarts at 5 (two frames in step confirm it).
        for number in [100_000, 100_001, i32::MAX, 100_002, 100_003, 5, 6, 7] {
            let n = emit(&[body(1, 0.0, 0.0, 1)], number, &mut buf);
            server.send_to(&buf[..n], to).unwrap();
        }
        let mut got = Vec::new();
        for _ in 0..6 {
            got.push(c.next(Duration::from_secs(2)).unwrap().frame);
        }
        assert_eq!(got, [100_000, 100_001, 100_002, 100_003, 6, 7]);
        let k = c.counters();
        assert_eq!((k.backwards, k.resyncs), (2, 1));
    }

    #[test]
    fn the_transport_is_the_one_the_server_announces() {
        let auto = Transport::AsServer { data_port: None };
        let multicast = Announced {
            data_port: 1600,
            multicast: true,
            group: Ipv4Addr::new(239, 1, 2, 3),
        };
        assert_eq!(
            auto.resolve(Some(&multicast)),
            Transport::Multicast {
                group: Ipv4Addr::new(239, 1, 2, 3),
                data_port: 1600
            }
        );
        let unicast = Announced {
            multicast: false,
            ..multicast
        };
        assert_eq!(auto.resolve(Some(&unicast)), Transport::Unicast);
        // NatNet 2.x says nothing: Motive's defaults.
        assert_eq!(
            auto.resolve(None),
            Transport::Multicast {
                group: DEFAULT_MULTICAST_GROUP,
                data_port: DEFAULT_DATA_PORT
            }
        );
        // A configured port replaces the announced one; a configured transport is kept.
        let port = Transport::AsServer {
            data_port: Some(1700),
        };
        assert!(matches!(
            port.resolve(Some(&multicast)),
            Transport::Multicast {
                data_port: 1700,
                ..
            }
        ));
        assert_eq!(
            Transport::Unicast.resolve(Some(&multicast)),
            Transport::Unicast
        );
    }

    #[test]
    fn with_nothing_configured_the_route_and_the_announcement_decide() {
        use crate::natnet::sender::{SenderRepr, ServerFields, ServerInfoRepr};
        assert_eq!(
            route_to(SocketAddrV4::new(Ipv4Addr::new(127, 0, 0, 7), 1510)).unwrap(),
            Ipv4Addr::LOCALHOST
        );
        let server = UdpSocket::bind("127.0.0.1:0").unwrap();
        let SocketAddr::V4(addr) = server.local_addr().unwrap() else {
            unreachable!()
        };
        let answer = std::thread::spawn(move || {
            let mut buf = [0u8; 512];
            let (_, from) = server.recv_from(&mut buf).unwrap();
            let n = ServerInfoRepr {
                sender: SenderRepr {
                    name: b"Motive",
                    app_version: [3, 1, 0, 0],
                    natnet_version: [4, 1, 0, 0],
                },
                server: Some(ServerFields {
                    clock_frequency: 10_000_000,
                    data_port: 1511,
                    multicast: false,
                    multicast_group: DEFAULT_MULTICAST_GROUP,
                }),
            }
            .emit(&mut buf)
            .unwrap();
            server.send_to(&buf[..n], from).unwrap();
            (server, from)
        });
        let c = Client::connect(ClientSettings {
            server: addr,
            connect_timeout: Duration::from_secs(2),
            ..ClientSettings::default()
        })
        .unwrap();
        let (_server, from) = answer.join().unwrap();
        assert_eq!(c.settings().iface, Ipv4Addr::LOCALHOST);
        assert_eq!(c.settings().transport, Transport::Unicast);
        assert_eq!(c.version(), Version::new(4, 1));
        assert_eq!(from.ip(), std::net::IpAddr::V4(Ipv4Addr::LOCALHOST));
    }

    #[test]
    fn frames_from_another_address_are_refused() {
        let (mut c, server, to) = client_and_server();
        let mut buf = [0u8; 256];
        // 127.0.0.2 is loopback too, but not the configured server's address.
        let stranger = UdpSocket::bind("127.0.0.2:0").unwrap();
        let n = emit(&[body(1, 5.0, 5.0, 1)], 50, &mut buf);
        stranger.send_to(&buf[..n], to).unwrap();
        let n = emit(&[body(1, 0.0, 0.0, 1)], 10, &mut buf);
        server.send_to(&buf[..n], to).unwrap();
        assert_eq!(c.next(Duration::from_secs(2)).unwrap().frame, 10);
        assert_eq!(c.counters().foreign_source, 1);
    }
}
