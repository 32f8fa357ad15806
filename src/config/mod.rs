//! Per-agent configuration (TOML). Every field has a unit and a default documented in
//! `config/README.md`; [`load`] validates once and reports errors naming the file, the line,
//! the key, the bad value and what is allowed.

mod span;

use crate::mpc::MpcParams;
use serde::Deserialize;
use std::path::{Path as FsPath, PathBuf};

pub use span::line_of;

/// A configuration problem, fully located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: {key} = {value}: {allowed}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: String,
    pub line: Option<usize>,
    pub key: String,
    pub value: String,
    pub allowed: String,
}

/// Which mocap rigid body is this robot: by NatNet id or by its name in Motive.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum BodyRef {
    Id(i32),
    Name(String),
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSection {
    /// Agent id in the formation (≥ 1).
    pub id: u32,
    /// Mocap rigid body: NatNet id or name. Default: the agent id.
    pub rigid_body: Option<BodyRef>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    Create1,
    Create2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OiModeSetting {
    Safe,
    Full,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Serial device of the Open Interface, e.g. /dev/ttyUSB0.
    pub port: String,
    /// Robot model; sets baud rate and the default wheel base.
    #[serde(default = "d_model")]
    pub model: Model,
    /// Wheel base (m). Default: 0.258 (Create 1) / 0.235 (Create 2).
    pub wheel_base: Option<f64>,
    /// OI mode to drive in. Full turns off the robot's own cliff, wheel-drop and charger
    /// safety, so it needs `allow_full = true` as well.
    #[serde(default = "d_mode")]
    pub mode: OiModeSetting,
    /// Consent to `mode = "full"` (default false).
    #[serde(default)]
    pub allow_full: bool,
    /// Longest serial read between commands (ms): a command arriving meanwhile waits this.
    #[serde(default = "d_read_timeout_ms")]
    pub read_timeout_ms: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    Y,
    Z,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapSection {
    /// Motive's command address (host:port), for version discovery and unicast.
    #[serde(default = "d_server")]
    pub server: String,
    /// Multicast group of the data stream; empty string = unicast.
    #[serde(default = "d_group")]
    pub multicast: String,
    /// Local interface address to join the group on.
    #[serde(default = "d_iface")]
    pub interface: String,
    /// Data port (UDP).
    #[serde(default = "d_data_port")]
    pub data_port: u16,
    /// NatNet version override "M.m" (default: discovered from the server).
    pub natnet_version: Option<String>,
    /// Motive's up axis.
    #[serde(default = "d_up")]
    pub up_axis: UpAxis,
    /// Largest mocap latency (s) believed for the pose prediction: a frame stamp that claims
    /// more (a bad clock, a stalled Motive) is clamped to this instead of shifting the pose.
    #[serde(default = "d_max_latency")]
    pub max_latency: f64,
    /// Largest believable pose jump between frames (m).
    #[serde(default = "d_jump")]
    pub max_jump: f64,
    /// How long to wait for Motive's NAT_SERVERINFO at start (s): long enough for Motive
    /// starting late or a lossy Wi-Fi link (ARP alone retries once a second).
    #[serde(default = "d_connect_timeout")]
    pub connect_timeout: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Control period (s): 0.01 ..= 1.0.
    #[serde(default = "d_period")]
    pub period: f64,
    #[serde(default = "d_np")]
    pub np: usize,
    #[serde(default = "d_np")]
    pub nc: usize,
    /// Spatial step Δs (m).
    #[serde(default = "d_ds")]
    pub ds: f64,
    #[serde(default = "d_w_ey")]
    pub w_ey: f64,
    #[serde(default = "d_w_epsi")]
    pub w_epsi: f64,
    #[serde(default = "d_w_sdot")]
    pub w_sdot: f64,
    #[serde(default = "d_w_du")]
    pub w_du: f64,
    #[serde(default = "d_v_min")]
    pub v_min: f64,
    #[serde(default = "d_v_max")]
    pub v_max: f64,
    #[serde(default = "d_w_min")]
    pub w_min: f64,
    #[serde(default = "d_w_max")]
    pub w_max: f64,
    /// Per-wheel speed limit (m/s); none = only the v/w boxes.
    pub wheel_speed_max: Option<f64>,
    /// Linear acceleration limit (m/s²) as a rate limit on v; none = off.
    pub accel_max: Option<f64>,
    /// Reference path speed ṡ_ref (m/s).
    #[serde(default = "d_sdot")]
    pub sdot_ref: f64,
    /// Lateral reference e_y,ref (m), the agent's lane.
    #[serde(default)]
    pub ey_ref: f64,
    /// Expected delay from command to wheel motion (s), used in latency compensation.
    #[serde(default = "d_act_delay")]
    pub actuation_delay: f64,
    /// Distance constant (m) of the turning-bias estimator that cancels wheel bias (offset-free
    /// tracking, `control/bias.rs`); 0 = off. Default 0.5.
    #[serde(default = "d_bias_distance")]
    pub bias_distance: f64,
    /// In a formation, drive into the slot before the start (within 15 cm / 30°) and start
    /// only when every agent is within 2 cm / 3° of its slot or 15 s have passed
    /// (`control/forming.rs`). Default false: a planned start instant that leaves no time
    /// to form would otherwise be delayed.
    #[serde(default)]
    pub forming: bool,
    /// Align control deadlines just before mocap frame arrivals (reduces pose age).
    #[serde(default = "d_true")]
    pub phase_lock: bool,
    /// Longest wait (s) after a deadline for the next mocap frame; 0 = use the newest pose.
    #[serde(default = "d_pose_wait")]
    pub pose_wait: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// A pose older than this (s) stops the robot.
    #[serde(default = "d_pose_timeout")]
    pub pose_timeout: f64,
    /// The serial driver stops the wheels if no command came for this long (s).
    #[serde(default = "d_latch")]
    pub command_latch: f64,
    /// Hard caps applied to every command (m/s, rad/s).
    #[serde(default = "d_v_cap")]
    pub v_cap: f64,
    #[serde(default = "d_w_cap")]
    pub w_cap: f64,
    /// Consecutive solver failures (each using the shifted previous plan) before stopping.
    #[serde(default = "d_fallbacks")]
    pub max_fallback_steps: u32,
    /// Resume automatically when Passive/wheel drop clears.
    #[serde(default = "d_true")]
    pub resume_when_cleared: bool,
    /// A pressed bumper stops the robot (until released).
    #[serde(default = "d_true")]
    pub stop_on_bump: bool,
    /// A cliff sensor that sees no floor stops the robot (until it sees floor again).
    #[serde(default = "d_true")]
    pub stop_on_cliff: bool,
    /// Commanded motion the robot does not show for this long (s) is a stall (held robot):
    /// command 0, neighbours told, retried after a second; 0 = never.
    #[serde(default = "d_stall_after")]
    pub stall_after: f64,
    /// A dropped wheel stops the robot (until it is down again).
    #[serde(default = "d_true")]
    pub stop_on_wheel_drop: bool,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathSection {
    /// "dubins" (from/to/radius), "file" (a segment file) or "planner" (sent by `spfc plan --send`).
    #[serde(default = "d_source")]
    pub source: String,
    /// Dubins start pose [x m, y m, heading deg].
    pub from: Option<[f64; 3]>,
    /// Dubins goal pose [x m, y m, heading deg].
    pub to: Option<[f64; 3]>,
    /// Dubins turning radius (m).
    pub radius: Option<f64>,
    /// Segment file, relative to this config file.
    pub file: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThreadsSection {
    /// SCHED_FIFO priority (1..=99) of the serial thread, the highest of the executive's;
    /// the mocap, control and consensus threads run below it (`executive::rt::Role`).
    /// `"none"` = normal scheduling. Default 80.
    #[serde(default)]
    pub priority: PrioritySetting,
    /// CPU to pin the control loop to; none = no affinity.
    pub control_cpu: Option<usize>,
    /// mlockall(MCL_CURRENT|MCL_FUTURE) at start, where the memlock limit allows all of it.
    /// Default true.
    #[serde(default = "d_true")]
    pub mlockall: bool,
}

impl Default for ThreadsSection {
    fn default() -> Self {
        ThreadsSection {
            priority: PrioritySetting::default(),
            control_cpu: None,
            mlockall: true,
        }
    }
}

/// `[threads] priority` as written: a number, or the word `"none"` (validated in `validate`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PrioritySetting {
    Number(i64),
    Word(String),
}

impl Default for PrioritySetting {
    fn default() -> Self {
        PrioritySetting::Number(crate::executive::rt::DEFAULT_PRIORITY as i64)
    }
}

impl PrioritySetting {
    /// The serial thread's SCHED_FIFO priority; `None` = normal scheduling (`"none"`).
    /// Only meaningful after validation (out-of-range numbers read as none).
    pub fn top(&self) -> Option<u8> {
        match self {
            PrioritySetting::Number(n) => u8::try_from(*n).ok().filter(|p| (1..=99).contains(p)),
            PrioritySetting::Word(_) => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSection {
    /// Log directory (telemetry.csv, latency.hlog), relative to this config file's folder.
    #[serde(default = "d_log_dir")]
    pub dir: String,
    /// Seconds between one-line latency summaries on stderr.
    #[serde(default = "d_summary")]
    pub summary_period: f64,
}

/// One agent's whole configuration, as read from its TOML file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    pub agent: AgentSection,
    pub robot: RobotSection,
    #[serde(default = "d_mocap")]
    pub mocap: MocapSection,
    #[serde(default = "d_controller")]
    pub controller: ControllerSection,
    #[serde(default = "d_safety")]
    pub safety: SafetySection,
    pub path: PathSection,
    #[serde(default)]
    pub threads: ThreadsSection,
    #[serde(default = "d_log")]
    pub log: LogSection,
    /// Membership of a formation (consensus with neighbours); none = drive alone.
    #[serde(default)]
    pub formation: Option<crate::formation::FormationSection>,
    /// Folder of the config file (for relative paths); not a TOML key.
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The file this was read from, for messages; not a TOML key.
    #[serde(skip)]
    pub source_file: String,
}

fn d_model() -> Model {
    Model::Create2
}
fn d_mode() -> OiModeSetting {
    OiModeSetting::Safe
}
fn d_server() -> String {
    "127.0.0.1:1510".into()
}
fn d_group() -> String {
    "239.255.42.99".into()
}
fn d_iface() -> String {
    "127.0.0.1".into()
}
fn d_data_port() -> u16 {
    1511
}
fn d_up() -> UpAxis {
    UpAxis::Y
}
fn d_stall_after() -> f64 {
    0.5
}
fn d_max_latency() -> f64 {
    0.1
}
fn d_jump() -> f64 {
    spfc_hal::natnet::ClientSettings::default().max_jump_m
}
fn d_read_timeout_ms() -> f64 {
    0.1
}
fn d_connect_timeout() -> f64 {
    spfc_hal::natnet::ClientSettings::default()
        .connect_timeout
        .as_secs_f64()
}
fn d_period() -> f64 {
    0.1
}
fn d_np() -> usize {
    5
}
fn d_ds() -> f64 {
    0.1
}
fn d_w_ey() -> f64 {
    100.0
}
fn d_w_epsi() -> f64 {
    5.0
}
fn d_w_sdot() -> f64 {
    2.0
}
fn d_w_du() -> f64 {
    1.0
}
fn d_v_min() -> f64 {
    0.01
}
fn d_v_max() -> f64 {
    1.0
}
fn d_w_min() -> f64 {
    -0.5
}
fn d_w_max() -> f64 {
    0.5
}
fn d_sdot() -> f64 {
    0.2
}
fn d_act_delay() -> f64 {
    0.03
}
fn d_bias_distance() -> f64 {
    0.5
}
fn d_pose_wait() -> f64 {
    0.003
}
fn d_true() -> bool {
    true
}
fn d_pose_timeout() -> f64 {
    0.3
}
fn d_latch() -> f64 {
    0.2
}
fn d_v_cap() -> f64 {
    0.5
}
fn d_w_cap() -> f64 {
    2.0
}
fn d_fallbacks() -> u32 {
    3
}
fn d_source() -> String {
    "dubins".into()
}
fn d_log_dir() -> String {
    "logs".into()
}
fn d_summary() -> f64 {
    5.0
}
fn d_mocap() -> MocapSection {
    toml::from_str("").expect("mocap defaults")
}
fn d_controller() -> ControllerSection {
    toml::from_str("").expect("controller defaults")
}
fn d_safety() -> SafetySection {
    toml::from_str("").expect("safety defaults")
}
fn d_log() -> LogSection {
    toml::from_str("").expect("log defaults")
}

impl AgentConfig {
    /// Wheel base (m): configured, else the model's.
    pub fn wheel_base(&self) -> f64 {
        self.robot.wheel_base.unwrap_or(match self.robot.model {
            Model::Create1 => 0.258,
            Model::Create2 => 0.235,
        })
    }

    /// The MPC parameters this configuration asks for.
    pub fn mpc_params(&self) -> MpcParams {
        let c = &self.controller;
        MpcParams {
            np: c.np,
            nc: c.nc,
            ds: c.ds,
            w_ey: c.w_ey,
            w_epsi: c.w_epsi,
            w_sdot: c.w_sdot,
            w_du: c.w_du,
            v_min: c.v_min,
            v_max: c.v_max,
            w_min: c.w_min,
            w_max: c.w_max,
            wheel_base: self.wheel_base(),
            wheel_speed_max: c.wheel_speed_max,
            accel_max: c.accel_max,
            period: c.period,
            ..MpcParams::default()
        }
    }

    /// Resolve a path relative to the config file's folder.
    pub fn resolve(&self, p: &str) -> PathBuf {
        let p = FsPath::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

/// The path this agent follows, if it is known before start (`dubins` or `file`); `None` for
/// `planner`, whose path arrives over the network.
pub fn build_path(c: &AgentConfig) -> Result<Option<crate::path::Path>, ConfigError> {
    let p = &c.path;
    let err = |key: &str, value: String, allowed: String| ConfigError {
        file: c.source_file.clone(),
        line: None,
        key: format!("path.{key}"),
        value,
        allowed,
    };
    match p.source.as_str() {
        "dubins" => {
            let (Some(f), Some(t), Some(r)) = (p.from, p.to, p.radius) else {
                return Err(err(
                    "from/to/radius",
                    "(missing)".into(),
                    "all three for source = \"dubins\"".into(),
                ));
            };
            let pose = |a: [f64; 3]| crate::path::Pose2::new(a[0], a[1], a[2].to_radians());
            crate::path::dubins::shortest(pose(f), pose(t), r)
                .map(|d| Some(d.path))
                .map_err(|e| err("radius", r.to_string(), e.to_string()))
        }
        "file" => {
            let name = p.file.clone().unwrap_or_default();
            let full = c.resolve(&name);
            let text = std::fs::read_to_string(&full).map_err(|e| {
                err(
                    "file",
                    format!("{name:?}"),
                    format!("a readable segment file ({}: {e})", full.display()),
                )
            })?;
            crate::path::file::parse(&full.display().to_string(), &text)
                .map(Some)
                .map_err(|e| err("file", format!("{name:?}"), e))
        }
        _ => Ok(None),
    }
}

/// The formation this agent belongs to, validated as a whole and against the agent: the
/// agent is a member, and (when the path is known) every lane is feasible on it.
pub fn load_formation(
    c: &AgentConfig,
    path: Option<&crate::path::Path>,
) -> Result<Option<crate::formation::Formation>, ConfigError> {
    let Some(sec) = &c.formation else {
        return Ok(None);
    };
    let f = crate::formation::Formation::load(&c.resolve(&sec.file))?;
    if f.member(c.agent.id).is_none() {
        return Err(ConfigError {
            file: c.source_file.clone(),
            line: None,
            key: "agent.id".into(),
            value: c.agent.id.to_string(),
            allowed: format!("an agent of formation {:?} ({})", f.name, f.file),
        });
    }
    sec.bind_addr(&c.source_file, &f, c.agent.id)?;
    if let Some(p) = path {
        f.check_path(
            p,
            &crate::formation::cap::CapLimits::from_mpc(&c.mpc_params()),
        )?;
    }
    Ok(Some(f))
}

/// Read, parse and validate one agent file.
pub fn load(file: &FsPath) -> Result<AgentConfig, ConfigError> {
    let name = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: name.clone(),
        line: None,
        key: "(file)".into(),
        value: String::new(),
        allowed: format!("a readable TOML file ({e})"),
    })?;
    let mut cfg = parse(&name, &text)?;
    cfg.source_file = name.clone();
    cfg.base_dir = file.parent().map(FsPath::to_path_buf).unwrap_or_default();
    Ok(cfg)
}

/// Deserialize TOML `text` of file `name`, turning a parse error into a located
/// [`ConfigError`]: its line and full dotted key from the error's span, the value as written
/// and what is allowed in words. Shared by every TOML file spfc reads.
pub fn from_toml<T: serde::de::DeserializeOwned>(name: &str, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let span = e.span();
        let message = e.message().trim().to_string();
        let line = span
            .as_ref()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        let key = span.as_ref().and_then(|s| span::key_at(text, s.start));
        let written = span
            .as_ref()
            .and_then(|s| text.get(s.clone()))
            .map(|w| w.trim().to_string())
            .unwrap_or_default();
        let (key, value, allowed) = match (key, message.strip_prefix("invalid type: ")) {
            (Some(k), Some(rest)) => {
                let expected = rest.rsplit_once(", expected ").map_or(rest, |(_, x)| x);
                (
                    k,
                    written,
                    format!("expected {}", span::expected_in_words(expected)),
                )
            }
            (Some(k), None) if message.starts_with("unknown field") => {
                (k, "(unknown key)".to_string(), message)
            }
            (Some(k), None) => (k, written, message),
            (None, _) => ("(syntax)".to_string(), String::new(), message),
        };
        ConfigError {
            file: name.into(),
            line,
            key,
            value,
            allowed,
        }
    })
}

/// Parse and validate config text; `name` is the file name used in errors.
pub fn parse(name: &str, text: &str) -> Result<AgentConfig, ConfigError> {
    let cfg: AgentConfig = from_toml(name, text)?;
    let mut cfg = cfg;
    cfg.source_file = name.into();
    validate(&cfg).map_err(|(path, value, allowed)| ConfigError {
        file: name.into(),
        line: line_of(text, &path),
        key: path.join("."),
        value,
        allowed,
    })?;
    Ok(cfg)
}

type Invalid = (Vec<&'static str>, String, String);

fn range(sec: &'static str, key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err((
            vec![sec, key],
            v.to_string(),
            format!("allowed {lo} ..= {hi}"),
        ))
    }
}

fn validate(c: &AgentConfig) -> Result<(), Invalid> {
    if c.agent.id == 0 {
        return Err((
            vec!["agent", "id"],
            "0".into(),
            "allowed 1 ..= 4294967295".into(),
        ));
    }
    if c.robot.port.is_empty() {
        return Err((
            vec!["robot", "port"],
            "\"\"".into(),
            "a serial device path".into(),
        ));
    }
    if let Some(b) = c.robot.wheel_base {
        range("robot", "wheel_base", b, 0.05, 1.0)?;
    }
    let k = &c.controller;
    range("controller", "period", k.period, 0.01, 1.0)?;
    range("controller", "np", k.np as f64, 1.0, 200.0)?;
    range("controller", "nc", k.nc as f64, 1.0, k.np as f64)?;
    range("controller", "ds", k.ds, 0.001, 1.0)?;
    for (key, w) in [
        ("w_ey", k.w_ey),
        ("w_epsi", k.w_epsi),
        ("w_sdot", k.w_sdot),
        ("w_du", k.w_du),
    ] {
        range("controller", key, w, 0.0, 1e6)?;
    }
    range("controller", "v_min", k.v_min, 0.0, 2.0)?;
    range("controller", "v_max", k.v_max, k.v_min.max(0.0) + 1e-6, 2.0)?;
    range("controller", "w_min", k.w_min, -10.0, 0.0)?;
    range("controller", "w_max", k.w_max, 0.0, 10.0)?;
    if let Some(v) = k.wheel_speed_max {
        range("controller", "wheel_speed_max", v, 0.01, 0.5)?;
    }
    if let Some(a) = k.accel_max {
        range("controller", "accel_max", a, 0.01, 10.0)?;
    }
    range("controller", "sdot_ref", k.sdot_ref, 0.0, k.v_max)?;
    range("controller", "ey_ref", k.ey_ref, -2.0, 2.0)?;
    range("controller", "actuation_delay", k.actuation_delay, 0.0, 0.5)?;
    range("controller", "bias_distance", k.bias_distance, 0.0, 10.0)?;
    range("controller", "pose_wait", k.pose_wait, 0.0, k.period / 2.0)?;
    let s = &c.safety;
    // Bounds a robot stays safe within: a pose a second old, a command latched a second, or
    // twenty shifted plans in a row already mean metres driven blind at full speed.
    range("safety", "pose_timeout", s.pose_timeout, 0.01, 1.0)?;
    range("safety", "command_latch", s.command_latch, 0.05, 1.0)?;
    range(
        "safety",
        "max_fallback_steps",
        s.max_fallback_steps as f64,
        0.0,
        20.0,
    )?;
    if c.robot.mode == OiModeSetting::Full && !c.robot.allow_full {
        return Err((
            vec!["robot", "mode"],
            "\"full\"".into(),
            "\"safe\", or \"full\" together with robot.allow_full = true (Full mode turns off \
             the robot's own cliff and wheel-drop stops)"
                .into(),
        ));
    }
    range("mocap", "max_latency", c.mocap.max_latency, 0.0, 1.0)?;
    range("safety", "stall_after", s.stall_after, 0.0, 10.0)?;
    range("safety", "v_cap", s.v_cap, 0.0, 0.5)?;
    range("safety", "w_cap", s.w_cap, 0.0, 10.0)?;
    range("mocap", "max_jump", c.mocap.max_jump, 0.001, 100.0)?;
    range(
        "mocap",
        "connect_timeout",
        c.mocap.connect_timeout,
        0.1,
        600.0,
    )?;
    if let Some(v) = &c.mocap.natnet_version {
        let ok = v
            .split_once('.')
            .is_some_and(|(a, b)| a.parse::<u8>().is_ok() && b.parse::<u8>().is_ok());
        if !ok {
            return Err((
                vec!["mocap", "natnet_version"],
                format!("{v:?}"),
                "\"M.m\", e.g. \"3.1\" or \"4.1\"".into(),
            ));
        }
    }
    let bad_priority = |v: String| {
        Err((
            vec!["threads", "priority"],
            v,
            "a SCHED_FIFO priority 1 ..= 99, or \"none\" (normal scheduling)".into(),
        ))
    };
    match &c.threads.priority {
        PrioritySetting::Number(n) if !(1..=99).contains(n) => return bad_priority(n.to_string()),
        PrioritySetting::Word(w) if w != "none" => return bad_priority(format!("{w:?}")),
        _ => {}
    }
    range("log", "summary_period", c.log.summary_period, 0.1, 3600.0)?;
    let p = &c.path;
    match p.source.as_str() {
        "dubins" => {
            for (key, v) in [("from", p.from), ("to", p.to)] {
                match v {
                    None => {
                        return Err((
                            vec!["path", key],
                            "(missing)".into(),
                            "[x m, y m, heading deg] for source = \"dubins\"".into(),
                        ));
                    }
                    Some(a) if a.iter().any(|x| !x.is_finite()) => {
                        return Err((
                            vec!["path", key],
                            format!("{a:?}"),
                            "three finite numbers".into(),
                        ));
                    }
                    _ => {}
                }
            }
            match p.radius {
                None => {
                    return Err((
                        vec!["path", "radius"],
                        "(missing)".into(),
                        "a turning radius > 0 (m) for source = \"dubins\"".into(),
                    ));
                }
                Some(r) => range("path", "radius", r, 1e-3, 1e3)?,
            }
        }
        "file" => {
            if p.file.is_none() {
                return Err((
                    vec!["path", "file"],
                    "(missing)".into(),
                    "a segment file for source = \"file\"".into(),
                ));
            }
        }
        "planner" => {}
        other => {
            return Err((
                vec!["path", "source"],
                format!("{other:?}"),
                "\"dubins\", \"file\" or \"planner\"".into(),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[agent]
id = 1

[robot]
port = "/tmp/lab/create1"

[controller]
period = 0.1

[path]
from = [0.0, 0.0, 0.0]
to = [4.0, 3.0, 90.0]
radius = 0.5
"#;

    #[test]
    fn minimal_file_takes_thesis_defaults() {
        let c = parse("a.toml", GOOD).unwrap();
        assert_eq!(c.controller.np, 5);
        assert_eq!(c.controller.w_ey, 100.0);
        assert_eq!(c.robot.model, Model::Create2);
        assert_eq!(c.wheel_base(), 0.235);
        assert_eq!(c.mocap.multicast, "239.255.42.99");
        assert_eq!(c.safety.pose_timeout, 0.3);
    }

    #[test]
    fn range_error_names_file_line_key_value_and_range() {
        let t = GOOD.replace("period = 0.1", "period = 7");
        let e = parse("agent1.toml", &t).unwrap_err();
        assert_eq!(e.key, "controller.period");
        assert_eq!(e.value, "7");
        assert_eq!(e.line, Some(9));
        let msg = e.to_string();
        assert!(
            msg.starts_with("agent1.toml:9: controller.period = 7: allowed 0.01 ..= 1"),
            "{msg}"
        );
    }

    #[test]
    fn real_time_is_the_default_and_none_opts_out() {
        let c = parse("a.toml", GOOD).unwrap();
        assert_eq!(c.threads.priority.top(), Some(80));
        assert!(c.threads.mlockall);
        let with = |t: &str| parse("a.toml", &format!("{GOOD}\n[threads]\n{t}\n"));
        assert_eq!(
            with("priority = 40").unwrap().threads.priority.top(),
            Some(40)
        );
        let none = with("priority = \"none\"\nmlockall = false").unwrap();
        assert_eq!(none.threads.priority.top(), None);
        assert!(!none.threads.mlockall);
        for (bad, value) in [
            ("priority = 0", "0"),
            ("priority = 100", "100"),
            ("priority = \"off\"", "\"off\""),
        ] {
            let e = with(bad).unwrap_err();
            assert_eq!(e.key, "threads.priority", "{e}");
            assert_eq!(e.value, value, "{e}");
            assert!(e.to_string().contains("1 ..= 99, or \"none\""), "{e}");
        }
    }

    #[test]
    fn unknown_key_and_wrong_type_are_syntax_errors_with_line() {
        let e = parse("a.toml", &GOOD.replace("period = 0.1", "perod = 0.1")).unwrap_err();
        assert_eq!(e.line, Some(9), "{e}");
        assert!(e.to_string().contains("perod"), "{e}");
        let e = parse("a.toml", &GOOD.replace("id = 1", "id = \"one\"")).unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.key, "agent.id", "{e}");
        let e = parse(
            "agent1.toml",
            &GOOD.replace("period = 0.1", "period = \"fast\""),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "agent1.toml:9: controller.period = \"fast\": expected a number"
        );
    }

    #[test]
    fn missing_dubins_fields_and_bad_source_are_named() {
        let e = parse("a.toml", &GOOD.replace("radius = 0.5", "")).unwrap_err();
        assert_eq!(e.key, "path.radius");
        let e = parse(
            "a.toml",
            &GOOD.replace("[path]", "[path]\nsource = \"gps\""),
        )
        .unwrap_err();
        assert_eq!(e.key, "path.source");
        assert!(e.allowed.contains("planner"));
        let e = parse(
            "a.toml",
            &GOOD.replace("[controller]", "[controller]\nnc = 9"),
        )
        .unwrap_err();
        assert_eq!(e.key, "controller.nc");
    }

    #[test]
    fn unsafe_bounds_and_full_mode_without_consent_are_refused() {
        let e = parse(
            "a.toml",
            &format!("{GOOD}[safety]\nmax_fallback_steps = 4294967295\n"),
        )
        .unwrap_err();
        assert_eq!(e.key, "safety.max_fallback_steps", "{e}");
        let e = parse("a.toml", &format!("{GOOD}[safety]\ncommand_latch = 5\n")).unwrap_err();
        assert_eq!(e.key, "safety.command_latch", "{e}");
        let full = GOOD.replace("[robot]", "[robot]\nmode = \"full\"");
        let e = parse("a.toml", &full).unwrap_err();
        assert_eq!(e.key, "robot.mode", "{e}");
        let ok = full.replace("[robot]", "[robot]\nallow_full = true");
        assert!(parse("a.toml", &ok).is_ok());
    }

    #[test]
    fn missing_file_is_an_error_not_a_panic() {
        let e = load(FsPath::new("/nonexistent/agent.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/agent.toml"));
    }
}
