//! The formation file: the whole formation table in one TOML file that every agent file names,
//! validated as a whole (ids, graph, addresses, and the offsets against a path's curvature).
//!
//! ```toml
//! name = "triangle"
//! key_file = "formation.key"   # group key: 64 hex digits (32 bytes), relative to this file, mode 0600
//! station_key = "station.pub"  # the operator station's Ed25519 public key (64 hex digits)
//! stop_keys = ["bridge-stop.pub"] # optional: public keys that may sign a stop-all and nothing else
//! test_keys = false            # true only for emulated-lab formations using shipped test keys
//! clock_tolerance = 0.5        # s: replay window of the state messages (clock offset + delay)
//! gain = 0.3                   # consensus gain g
//! sdot_form = 0.2              # formation speed ṡ_form (m/s)
//! sdot_max = 0.5               # upper clip of ṡ_ref (m/s)
//! neighbour_timeout = 0.5      # s
//! on_isolated = "stop"         # no neighbour heard for neighbour_timeout: "stop" or "continue"
//! station = "127.0.0.1:7200"   # optional: the lab station (`spfc station`) hears every agent's state here
//! station_heartbeat = 2.0      # optional, s: robots that drive hold when the station has been silent this long
//! turning_radius = 0.5         # m: the station plans its Dubins paths with this radius
//! footprint = 0.34             # m: robot diameter (iRobot Create); `spfc check` keeps them apart
//! margin = 0.05                # m: clearance kept between two footprints
//! sim_only = false             # true: robots would touch; a simulation-only formation
//!
//! [agents.1]
//! delta_s = 0.0                # m, ≤ 0: behind the front agent
//! ey_ref = 0.0                 # m, + left of the path direction
//! address = "127.0.0.1:7101"   # consensus socket, IP:port
//! neighbours = [2, 3]
//! rigid_body = 7               # optional: its mocap rigid body for the station (id, or "name")
//! ```
//!
//! Agents are keyed by id (`[agents.<id>]`), so a repeated id is a TOML error that names its
//! line. Errors are [`ConfigError`]s naming the file, the line, the key and the value.

use super::cap::{CapLimits, lane_speed};
use crate::input::{ConfigError, line_of};
use crate::path::Path;
use serde::Deserialize;
use spfc_wire::{Key, OperatorKey};
use std::collections::BTreeMap;
use std::net::SocketAddr;

/// Most agents one formation may hold.
pub const MAX_AGENTS: usize = 64;
/// Lanes must keep `1 − κ·e_y ≥ LANE_MARGIN` on every arc: an agent at the centre of curvature
/// (1 − κ e_y = 0) would have to turn in place, and the spatial model divides by it.
pub const LANE_MARGIN: f64 = 0.2;

/// The `[formation]` section of an agent file (for `config::AgentConfig`).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FormationSection {
    /// The formation file, relative to the agent file.
    pub file: String,
    /// Local address the consensus socket binds (IP:port). Default: this agent's own
    /// `address` in the formation table.
    pub bind: Option<String>,
    /// Assumed one-way latency of a consensus message (s), added to its age when a
    /// neighbour's progress is extrapolated (0 ..= 0.5). Default 0.002 (loopback/LAN; the
    /// thesis measured ~4 ms per Wi-Fi hop).
    #[serde(default = "d_latency")]
    pub latency: f64,
    /// Give the MPC the consensus law evaluated along its horizon (`consensus::ReferenceBasis`,
    /// docs/concepts/formation.md) instead of holding ṡ_ref constant over it. Default false (the
    /// thesis's behaviour, and the better one on formation error: docs/results/simulation.md).
    #[serde(default)]
    pub predict_neighbours: bool,
    /// Folder where the agent keeps what must survive its restarts (the operator number it
    /// last acted on, `operator.last`), relative to the agent file. Default: `log.dir`.
    pub state_dir: Option<String>,
}

fn d_latency() -> f64 {
    0.002
}

impl FormationSection {
    /// The address to bind: `bind` if given, else this agent's table address.
    pub fn bind_addr(
        &self,
        agent_file: &str,
        formation: &Formation,
        me: u32,
    ) -> Result<SocketAddr, ConfigError> {
        let err = |value: String, allowed: String| ConfigError {
            file: agent_file.into(),
            line: None,
            key: "formation.bind".into(),
            value,
            allowed,
        };
        if !(self.latency.is_finite() && (0.0..=0.5).contains(&self.latency)) {
            return Err(ConfigError {
                key: "formation.latency".into(),
                ..err(self.latency.to_string(), "allowed 0 ..= 0.5".into())
            });
        }
        match &self.bind {
            Some(b) => b.parse().map_err(|_| {
                err(
                    format!("{b:?}"),
                    "an IP:port such as \"0.0.0.0:7101\"".into(),
                )
            }),
            None => formation.member(me).map(|m| m.address).ok_or_else(|| {
                err(
                    "(missing)".into(),
                    format!(
                        "agent {me} is not in formation {:?} ({}); add it or set bind",
                        formation.name, formation.file
                    ),
                )
            }),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct FormationToml {
    name: String,
    key_file: String,
    station_key: Option<String>,
    #[serde(default)]
    stop_keys: Vec<String>,
    #[serde(default)]
    test_keys: bool,
    #[serde(default = "d_clock_tolerance")]
    clock_tolerance: f64,
    #[serde(default = "d_gain")]
    gain: f64,
    #[serde(default = "d_sdot_form")]
    sdot_form: f64,
    #[serde(default = "d_sdot_max")]
    sdot_max: f64,
    #[serde(default = "d_timeout")]
    neighbour_timeout: f64,
    #[serde(default = "d_lookahead")]
    cap_lookahead: f64,
    #[serde(default = "d_on_isolated")]
    on_isolated: String,
    station: Option<String>,
    #[serde(default)]
    station_heartbeat: Option<f64>,
    #[serde(default = "d_turning_radius")]
    turning_radius: f64,
    #[serde(default = "d_footprint")]
    footprint: f64,
    #[serde(default = "d_margin")]
    margin: f64,
    #[serde(default)]
    sim_only: bool,
    #[serde(default)]
    floor: Option<[f64; 4]>,
    agents: BTreeMap<String, AgentToml>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentToml {
    delta_s: f64,
    #[serde(default)]
    ey_ref: f64,
    address: String,
    neighbours: Vec<u32>,
    #[serde(default)]
    rigid_body: Option<BodyRef>,
}

fn d_gain() -> f64 {
    0.3
}
fn d_clock_tolerance() -> f64 {
    0.5
}
fn d_sdot_form() -> f64 {
    0.2
}
fn d_sdot_max() -> f64 {
    0.5
}
fn d_timeout() -> f64 {
    0.5
}
fn d_on_isolated() -> String {
    "stop".into()
}
fn d_turning_radius() -> f64 {
    0.5
}
fn d_lookahead() -> f64 {
    1.0
}
/// An iRobot Create is 0.34 m across (Create 2 owner's guide).
fn d_footprint() -> f64 {
    0.34
}
fn d_margin() -> f64 {
    0.05
}

/// Which mocap rigid body is a robot: by NatNet id or by its name in Motive.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum BodyRef {
    Id(i32),
    Name(String),
}

/// One agent of the formation.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Agent id (≥ 1), as in the agent file's `[agent] id`.
    pub id: u32,
    /// Δs: path distance to the front agent (m, ≤ 0).
    pub delta_s: f64,
    /// e_y,ref: the agent's lane (m, + left).
    pub ey_ref: f64,
    /// Where its consensus socket listens.
    pub address: SocketAddr,
    /// Ids of its neighbours, sorted, no duplicates.
    pub neighbours: Vec<u32>,
    /// Its mocap rigid body (NatNet id or Motive name) as the station finds it; `None`: the
    /// rigid body whose id is the agent id. (`spfc run` reads the agent file's
    /// `agent.rigid_body`; the two name the same body.)
    pub rigid_body: Option<BodyRef>,
}

/// A validated formation table.
#[derive(Debug, Clone)]
pub struct Formation {
    pub name: String,
    /// The file it was read from (for messages).
    pub file: String,
    /// The folder of the formation file (where `spfc keygen` puts the keys).
    pub dir: std::path::PathBuf,
    /// The group key: HMAC of the agents' state messages.
    pub key: Key,
    /// The station's public key: verifies plans, stop-all and resume.
    pub operator: OperatorKey,
    /// Its file (`station_key`, resolved). The station's secret key is by default the same
    /// path with the extension `.key` (`station.pub` → `station.key`).
    pub station_key_file: std::path::PathBuf,
    /// Keys that may sign a stop-all and nothing else (`stop_keys`: a ROS 2 bridge's, a
    /// stop button's), so a tool without the station's authority can still stop every robot.
    pub stop_keys: Vec<OperatorKey>,
    /// The formation uses test keys (emulated lab only): zero or shipped keys and any file
    /// mode are accepted. Default false.
    pub test_keys: bool,
    /// Half-width of the state messages' replay window (s, 0.01 ..= 5): the agents' wall
    /// clocks must agree within this, less the network delay. Default 0.5.
    pub clock_tolerance: f64,
    /// Consensus gain g (0 < g ≤ 10). Default 0.3 (thesis).
    pub gain: f64,
    /// Formation speed ṡ_form (m/s, 0 < · ≤ sdot_max). Default 0.2 (thesis).
    pub sdot_form: f64,
    /// Upper clip of ṡ_ref (m/s, ≤ 2). Default 0.5.
    pub sdot_max: f64,
    /// A neighbour silent for longer than this (s) is dropped from the consensus
    /// (0.05 ..= 10). Default 0.5.
    pub neighbour_timeout: f64,
    /// How far ahead (m) the speed cap looks for curvature (0 ..= 100); the cap never looks
    /// less far than braking from v_max needs. Default 1.0.
    pub cap_lookahead: f64,
    /// An agent that has heard no neighbour for `neighbour_timeout` stops (`on_isolated =
    /// "stop"`, the default) until one is heard again, or drives on at ṡ_form ("continue").
    pub stop_when_isolated: bool,
    /// The lab station's address (`station`): every agent sends its state messages there too.
    pub station: Option<SocketAddr>,
    /// Robots that drive hold when no station heartbeat has been heard for this long (s,
    /// `station_heartbeat`, 0.2 ..= 60; needs `station`). Default none: the station's silence
    /// changes nothing.
    pub station_heartbeat: Option<f64>,
    /// The station's Dubins turning radius (m, 0.05 ..= 100). Default 0.5.
    pub turning_radius: f64,
    /// Robot diameter (m, 0.01 ..= 5; default 0.34, a Create) and the clearance kept between
    /// two robots (m, 0 ..= 5; default 0.05): slots closer than their sum would touch
    /// ([`super::footprint`]).
    pub footprint: f64,
    pub margin: f64,
    /// The robots would touch: a thesis formation kept for simulation only (`sim_only`).
    pub sim_only: bool,
    /// The floor area the station plans on (`floor = [x_min, y_min, x_max, y_max]`, m, in the
    /// mocap frame): no start slot and no lane of a plan outside it. Default none (anywhere).
    pub floor: Option<[f64; 4]>,
    /// Members sorted by id.
    members: Vec<Member>,
    text: String,
}

impl Formation {
    /// Parse and validate formation text with a group key already in hand; `name` is the file
    /// name used in errors. `station_key` is not read: the operator key is the shipped test
    /// station's (for formations built in code: tests, generators).
    pub fn parse(name: &str, text: &str, key: Key) -> Result<Formation, ConfigError> {
        let table = parse_table(name, text)?;
        build(name, text.to_string(), table, key)
    }

    /// Members, sorted by id.
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The front agent's arc length at the start of a path that has every slot on it (s ≥ 0):
    /// the formation's depth. Forming's slots, the scenarios' placements and the station's
    /// plans all put the front agent there.
    pub fn front_start_s(&self) -> f64 {
        self.members.iter().map(|m| -m.delta_s).fold(0.0, f64::max)
    }

    pub fn member(&self, id: u32) -> Option<&Member> {
        self.index_of(id).map(|i| &self.members[i])
    }

    /// Position of agent `id` in [`Formation::members`].
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.members.binary_search_by_key(&id, |m| m.id).ok()
    }

    fn error(&self, id: u32, key: &'static str, value: String, allowed: String) -> ConfigError {
        let idk = id.to_string();
        ConfigError {
            file: self.file.clone(),
            line: line_of(&self.text, &["agents", &idk, key]),
            key: format!("agents.{id}.{key}"),
            value,
            allowed,
        }
    }

    /// Check that every lane is drivable on `path` within `limits`: on every segment each
    /// agent keeps `1 − κ e_y ≥` [`LANE_MARGIN`] (clear of the centre of curvature), and some
    /// path speed ṡ > 0 keeps its ground speed at least `v_min` while its wheel speeds, yaw rate
    /// and ground speed stay within the limits. The error names the agent's `ey_ref`.
    pub fn check_path(&self, path: &Path, limits: &CapLimits) -> Result<(), ConfigError> {
        for m in &self.members {
            for seg in path.segments() {
                let k = seg.kappa;
                let g = 1.0 - k * m.ey_ref;
                if g < LANE_MARGIN {
                    let r = 1.0 / k.abs();
                    return Err(self.error(
                        m.id,
                        "ey_ref",
                        m.ey_ref.to_string(),
                        format!(
                            "this lane passes within {:.3} m of the centre of an arc of radius \
                             {r:.3} m (κ = {k}); lanes on the inside of a turn need \
                             |e_y| ≤ {:.3} m",
                            (r - m.ey_ref.abs()).max(0.0),
                            (1.0 - LANE_MARGIN) * r
                        ),
                    ));
                }
                let top = lane_speed(k, m.ey_ref, limits);
                let need = limits.v_min / g;
                if !(top > 0.0 && top >= need) {
                    return Err(self.error(
                        m.id,
                        "ey_ref",
                        m.ey_ref.to_string(),
                        format!(
                            "on an arc of κ = {k} this lane needs ṡ ≥ {need:.4} m/s to keep \
                             v ≥ v_min = {} m/s, but the wheel, yaw-rate and v limits allow \
                             at most ṡ = {top:.4} m/s",
                            limits.v_min
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

fn parse_table(name: &str, text: &str) -> Result<FormationToml, ConfigError> {
    crate::input::from_toml(name, text)
}

/// The key files a formation file names (relative to it), for the loader that reads them.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyFiles {
    pub key_file: String,
    pub station_key: Option<String>,
    pub stop_keys: Vec<String>,
    pub test_keys: bool,
}

/// The key files named by formation text `text` of file `name`.
pub fn key_files(name: &str, text: &str) -> Result<KeyFiles, ConfigError> {
    let t = parse_table(name, text)?;
    Ok(KeyFiles {
        key_file: t.key_file,
        station_key: t.station_key,
        stop_keys: t.stop_keys,
        test_keys: t.test_keys,
    })
}

/// The shipped test station's public key: the operator of formations built from text in
/// code (tests, generators). A compile-time constant, checked by a test below.
fn test_operator() -> OperatorKey {
    spfc_wire::parse_hex32(include_str!("../../../../config/test-station.pub"))
        .ok()
        .and_then(|b| OperatorKey::from_bytes(&b))
        .expect("config/test-station.pub is a valid Ed25519 public key")
}

/// (key path, value, allowed) of the first problem.
type Invalid = (Vec<String>, String, String);

fn invalid(path: &[&str], value: impl ToString, allowed: impl ToString) -> Invalid {
    (
        path.iter().map(|s| s.to_string()).collect(),
        value.to_string(),
        allowed.to_string(),
    )
}

fn range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(&[key], v, format!("allowed {lo} ..= {hi}")))
    }
}

fn build(name: &str, text: String, t: FormationToml, key: Key) -> Result<Formation, ConfigError> {
    let members = validate(&t).map_err(|(path, value, allowed)| {
        let refs: Vec<&str> = path.iter().map(String::as_str).collect();
        ConfigError {
            file: name.into(),
            line: line_of(&text, &refs),
            key: path.join("."),
            value,
            allowed,
        }
    })?;
    Ok(Formation {
        name: t.name,
        file: name.into(),
        dir: std::path::PathBuf::new(),
        station_key_file: std::path::PathBuf::new(),
        stop_keys: Vec::new(),
        key,
        operator: test_operator(),
        test_keys: t.test_keys,
        clock_tolerance: t.clock_tolerance,
        gain: t.gain,
        sdot_form: t.sdot_form,
        sdot_max: t.sdot_max,
        neighbour_timeout: t.neighbour_timeout,
        cap_lookahead: t.cap_lookahead,
        stop_when_isolated: t.on_isolated == "stop",
        station: t.station.as_deref().and_then(|a| a.parse().ok()),
        station_heartbeat: t.station_heartbeat,
        turning_radius: t.turning_radius,
        footprint: t.footprint,
        margin: t.margin,
        sim_only: t.sim_only,
        floor: t.floor,
        members,
        text,
    })
}

/// The rigid body a member is tracked as: its id (default: the agent id) or its name.
fn body_key(m: &Member) -> BodyRef {
    m.rigid_body.clone().unwrap_or(BodyRef::Id(m.id as i32))
}

fn list(ids: impl IntoIterator<Item = u32>) -> String {
    let v: Vec<String> = ids.into_iter().map(|i| i.to_string()).collect();
    v.join(", ")
}

/// Long on purpose: a flat list of checks, one per key in the file's order, each naming its
/// key; split up, the list of what a formation file must satisfy would no longer read in one place.
fn validate(t: &FormationToml) -> Result<Vec<Member>, Invalid> {
    if t.name.trim().is_empty() {
        return Err(invalid(&["name"], "\"\"", "a non-empty formation name"));
    }
    range("gain", t.gain, 1e-6, 10.0)?;
    range("sdot_max", t.sdot_max, 0.01, 2.0)?;
    range("sdot_form", t.sdot_form, 0.001, t.sdot_max)?;
    range("neighbour_timeout", t.neighbour_timeout, 0.05, 10.0)?;
    range("clock_tolerance", t.clock_tolerance, 0.01, 5.0)?;
    range("cap_lookahead", t.cap_lookahead, 0.0, 100.0)?;
    range("turning_radius", t.turning_radius, 0.05, 100.0)?;
    range("footprint", t.footprint, 0.01, 5.0)?;
    range("margin", t.margin, 0.0, 5.0)?;
    if let Some(f) = t.floor
        && !(f.iter().all(|v| v.is_finite() && v.abs() <= 1000.0) && f[0] < f[2] && f[1] < f[3])
    {
        return Err(invalid(
            &["floor"],
            format!("{f:?}"),
            "[x_min, y_min, x_max, y_max] in m, |v| ≤ 1000, x_min < x_max, y_min < y_max",
        ));
    }
    if let Some(a) = &t.station
        && a.parse::<SocketAddr>().is_err()
    {
        return Err(invalid(
            &["station"],
            format!("{a:?}"),
            "an IP:port, e.g. \"192.168.1.5:7200\"",
        ));
    }
    if let Some(h) = t.station_heartbeat {
        range("station_heartbeat", h, 0.2, 60.0)?;
        if t.station.is_none() {
            return Err(invalid(
                &["station_heartbeat"],
                h.to_string(),
                "a heartbeat needs the station's address: add station = \"IP:PORT\" or remove \
                 station_heartbeat",
            ));
        }
    }
    if !matches!(t.on_isolated.as_str(), "stop" | "continue") {
        return Err(invalid(
            &["on_isolated"],
            format!("{:?}", t.on_isolated),
            "\"stop\" (stop while no neighbour is heard) or \"continue\" (drive on at sdot_form)",
        ));
    }
    if t.agents.is_empty() || t.agents.len() > MAX_AGENTS {
        return Err(invalid(
            &["agents"],
            format!("{} agents", t.agents.len()),
            format!("1 ..= {MAX_AGENTS} agents, each as [agents.<id>]"),
        ));
    }
    let mut members = Vec::with_capacity(t.agents.len());
    for (key, a) in &t.agents {
        let id = match key.parse::<u32>() {
            Ok(id) if id >= 1 && id.to_string() == *key => id,
            _ => {
                return Err(invalid(
                    &["agents", key],
                    format!("{key:?}"),
                    "agent ids are whole numbers 1 ..= 4294967295 written without leading zeros",
                ));
            }
        };
        let at = |k: &str| vec![String::from("agents"), key.clone(), k.to_string()];
        if !(a.delta_s.is_finite() && (-100.0..=0.0).contains(&a.delta_s)) {
            return Err((
                at("delta_s"),
                a.delta_s.to_string(),
                "allowed -100 ..= 0 (m behind the front agent)".into(),
            ));
        }
        if !(a.ey_ref.is_finite() && (-2.0..=2.0).contains(&a.ey_ref)) {
            return Err((
                at("ey_ref"),
                a.ey_ref.to_string(),
                "allowed -2 ..= 2".into(),
            ));
        }
        let address: SocketAddr = a.address.parse().map_err(|_| {
            (
                at("address"),
                format!("{:?}", a.address),
                "an IP:port such as \"127.0.0.1:7101\" (host names are not resolved)".into(),
            )
        })?;
        let mut neighbours = a.neighbours.clone();
        neighbours.sort_unstable();
        if let Some(w) = neighbours.windows(2).find(|w| w[0] == w[1]) {
            return Err((
                at("neighbours"),
                format!("{:?}", a.neighbours),
                format!("each neighbour once; {} is listed twice", w[0]),
            ));
        }
        if neighbours.contains(&id) {
            return Err((
                at("neighbours"),
                format!("{:?}", a.neighbours),
                format!("the ids of other agents; agent {id} lists itself"),
            ));
        }
        match &a.rigid_body {
            Some(BodyRef::Id(b)) if *b < 0 => {
                return Err((
                    at("rigid_body"),
                    b.to_string(),
                    "a NatNet rigid body id ≥ 0, or its name in Motive as a string".into(),
                ));
            }
            Some(BodyRef::Name(n)) if n.trim().is_empty() => {
                return Err((
                    at("rigid_body"),
                    format!("{n:?}"),
                    "a rigid body's name in Motive (non-empty), or its NatNet id".into(),
                ));
            }
            _ => {}
        }
        members.push(Member {
            id,
            delta_s: a.delta_s,
            ey_ref: a.ey_ref,
            address,
            neighbours,
            rigid_body: a.rigid_body.clone(),
        });
    }
    members.sort_by_key(|m| m.id);
    // Two agents cannot be one rigid body (by id, the default being the agent id, or by name).
    for (i, m) in members.iter().enumerate() {
        if let Some(o) = members[..i].iter().find(|o| body_key(o) == body_key(m)) {
            return Err((
                vec!["agents".into(), m.id.to_string(), "rigid_body".into()],
                format!("{:?}", body_key(m)),
                format!(
                    "a rigid body of its own; agent {} is already that body",
                    o.id
                ),
            ));
        }
    }
    let known = |id: u32| members.binary_search_by_key(&id, |m| m.id).ok();
    for m in &members {
        let key = m.id.to_string();
        let at = || {
            vec![
                String::from("agents"),
                key.clone(),
                String::from("neighbours"),
            ]
        };
        let shown = format!("{:?}", m.neighbours);
        for &n in &m.neighbours {
            let Some(j) = known(n) else {
                return Err((
                    at(),
                    shown,
                    format!(
                        "ids of agents in this formation ({}); agent {n} is not one",
                        list(members.iter().map(|m| m.id))
                    ),
                ));
            };
            if !members[j].neighbours.contains(&m.id) {
                return Err((
                    at(),
                    shown,
                    format!(
                        "a symmetric graph: agent {} lists {n}, but agent {n} does not list {}",
                        m.id, m.id
                    ),
                ));
            }
        }
        if let Some(o) = members
            .iter()
            .find(|o| o.id != m.id && o.address == m.address)
        {
            return Err((
                vec![String::from("agents"), key.clone(), String::from("address")],
                m.address.to_string(),
                format!("a distinct address per agent; agent {} has it too", o.id),
            ));
        }
    }
    // Connected: breadth-first from the first member.
    let mut seen = vec![false; members.len()];
    let mut queue = vec![0usize];
    seen[0] = true;
    while let Some(i) = queue.pop() {
        for &n in &members[i].neighbours {
            if let Some(j) = known(n)
                && !seen[j]
            {
                seen[j] = true;
                queue.push(j);
            }
        }
    }
    if seen.iter().any(|s| !s) {
        let reached = list(members.iter().zip(&seen).filter(|p| *p.1).map(|p| p.0.id));
        let cut = list(members.iter().zip(&seen).filter(|p| !*p.1).map(|p| p.0.id));
        return Err(invalid(
            &["agents"],
            format!("agents {{{reached}}} and {{{cut}}} are not linked"),
            format!(
                "a connected graph: no chain of neighbours leads from agent {} to agents {cut}",
                members[0].id
            ),
        ));
    }
    Ok(members)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::Pose2;

    fn key() -> Key {
        Key::new(&[3; 32])
    }

    const TRIANGLE: &str = r#"name = "triangle"
key_file = "formation.key"

[agents.1]
delta_s = 0.0
ey_ref = 0.0
address = "127.0.0.1:7101"
neighbours = [2, 3]

[agents.2]
delta_s = -0.6
ey_ref = 0.25
address = "127.0.0.1:7102"
neighbours = [1, 3]

[agents.3]
delta_s = -0.6
ey_ref = -0.25
address = "127.0.0.1:7103"
neighbours = [1, 2]
"#;

    #[test]
    fn triangle_parses_with_thesis_defaults() {
        let f = Formation::parse("f.toml", TRIANGLE, key()).unwrap();
        assert_eq!(f.name, "triangle");
        assert_eq!((f.gain, f.sdot_form, f.neighbour_timeout), (0.3, 0.2, 0.5));
        assert_eq!(f.members().len(), 3);
        let m3 = f.member(3).unwrap();
        assert_eq!((m3.delta_s, m3.ey_ref), (-0.6, -0.25));
        assert_eq!(m3.neighbours, vec![1, 2]);
        assert_eq!(m3.address, "127.0.0.1:7103".parse().unwrap());
        assert_eq!(f.index_of(2), Some(1));
        assert_eq!(f.member(4), None);
    }

    #[test]
    fn asymmetric_edge_is_refused_naming_both_agents() {
        let t = TRIANGLE.replace("neighbours = [1, 2]", "neighbours = [1]");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!(e.key, "agents.2.neighbours");
        assert_eq!(e.line, Some(14));
        let msg = e.to_string();
        assert!(
            msg.starts_with("tri.toml:14: agents.2.neighbours = [1, 3]:"),
            "{msg}"
        );
        assert!(
            msg.contains("agent 2 lists 3, but agent 3 does not list 2"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_neighbour_is_refused_naming_it() {
        let t = TRIANGLE.replace("neighbours = [2, 3]", "neighbours = [2, 3, 9]");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str(), e.line),
            ("agents.1.neighbours", "[2, 3, 9]", Some(8))
        );
        assert!(e.allowed.contains("agent 9 is not one"), "{e}");
        assert!(e.allowed.contains("(1, 2, 3)"), "{e}");
    }

    #[test]
    fn disconnected_graph_is_refused_naming_the_parts() {
        // 1–2 and 3–4: two pairs, nothing between them.
        let t = r#"name = "split"
key_file = "k"
[agents.1]
delta_s = 0.0
address = "127.0.0.1:7101"
neighbours = [2]
[agents.2]
delta_s = -0.5
address = "127.0.0.1:7102"
neighbours = [1]
[agents.3]
delta_s = -1.0
address = "127.0.0.1:7103"
neighbours = [4]
[agents.4]
delta_s = -1.5
address = "127.0.0.1:7104"
neighbours = [3]
"#;
        let e = Formation::parse("split.toml", t, key()).unwrap_err();
        assert_eq!(e.key, "agents");
        assert_eq!(e.value, "agents {1, 2} and {3, 4} are not linked");
        assert!(e.allowed.contains("from agent 1 to agents 3, 4"), "{e}");
        assert_eq!(e.line, Some(3), "{e}");
    }

    #[test]
    fn repeated_id_self_loop_and_bad_values_are_refused() {
        let t = format!("{TRIANGLE}\n[agents.3]\ndelta_s = 0.0\n");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        // The second [agents.3] header is on line 22; TOML names it a duplicate key.
        assert_eq!((e.key.as_str(), e.line), ("(syntax)", Some(22)), "{e}");
        assert!(e.allowed.contains("duplicate"), "{e}");
        let t = TRIANGLE.replace("neighbours = [2, 3]", "neighbours = [1, 2, 3]");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert!(e.allowed.contains("agent 1 lists itself"), "{e}");
        let t = TRIANGLE.replace(
            "delta_s = -0.6\ney_ref = 0.25",
            "delta_s = 0.6\ney_ref = 0.25",
        );
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("agents.2.delta_s", Some(11)));
        let t = TRIANGLE.replace("127.0.0.1:7103", "robot3:7103");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!(e.key, "agents.3.address");
        let t = TRIANGLE.replace("127.0.0.1:7103", "127.0.0.1:7102");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert!(e.allowed.contains("agent 3 has it too"), "{e}");
        let t = TRIANGLE.replace("[agents.3]", "[agents.03]");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!(e.key, "agents.03");
        let t = TRIANGLE.replace("key_file", "gain = 0\nkey_file");
        let e = Formation::parse("tri.toml", &t, key()).unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("gain", Some(2)));
    }

    #[test]
    fn lanes_too_wide_for_the_path_are_refused() {
        let f = Formation::parse("tri.toml", TRIANGLE, key()).unwrap();
        let limits = CapLimits::default();
        // R = 1 m: every lane fits.
        let wide = Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (1.0, 1.0)]).unwrap();
        assert_eq!(f.check_path(&wide, &limits), Ok(()));
        // R = 0.3 m turning left: agent 2 (e = +0.25, inside) would pass 5 cm from the centre.
        let tight = Path::from_pieces(Pose2::default(), &[(1.0, 0.0), (1.0, 1.0 / 0.3)]).unwrap();
        let e = f.check_path(&tight, &limits).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("agents.2.ey_ref", "0.25")
        );
        assert_eq!(e.line, Some(12));
        assert!(e.allowed.contains("within 0.050 m"), "{e}");
        // A wheel limit so low that v_min cannot be reached on the outer lane's wheel.
        let slow = CapLimits {
            wheel_speed_max: Some(0.01),
            ..CapLimits::default()
        };
        let e = f.check_path(&wide, &slow).unwrap_err();
        assert!(e.allowed.contains("at most ṡ"), "{e}");
    }

    #[test]
    fn section_bind_defaults_to_the_table_address() {
        let f = Formation::parse("tri.toml", TRIANGLE, key()).unwrap();
        let s: FormationSection = toml::from_str("file = \"f.toml\"").unwrap();
        assert_eq!((s.latency, s.predict_neighbours), (0.002, false));
        assert_eq!(
            s.bind_addr("a.toml", &f, 2).unwrap(),
            "127.0.0.1:7102".parse().unwrap()
        );
        assert!(s.bind_addr("a.toml", &f, 7).is_err());
        let s: FormationSection =
            toml::from_str("file = \"f.toml\"\nbind = \"0.0.0.0:9000\"").unwrap();
        assert_eq!(
            s.bind_addr("a.toml", &f, 7).unwrap(),
            "0.0.0.0:9000".parse().unwrap()
        );
    }
}
