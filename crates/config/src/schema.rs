//! The agent file's schema: one struct per TOML table, each field with its unit; defaults
//! are in [`crate::defaults`], checks in [`crate::validate`].

use crate::defaults::*;
use serde::{Deserialize, Serialize};
use spfc_core::mpc::MpcParams;
use std::path::{Path as FsPath, PathBuf};

/// Which mocap rigid body is this robot (defined beside the formation table, which names
/// them too).
pub use spfc_core::formation::BodyRef;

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

/// `[model]`: the robot's wheel model as identified (`spfc_lab::identify`), replacing the
/// nominal one: the wheel commands are divided by the gains, the wheel base is this one, the
/// latency prediction adds the lag to `actuation_delay`, and the MPC's acceleration limit is at
/// most this one.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    /// What the right wheel does per unit commanded (1 + its bias).
    pub gain_right: f64,
    /// The same for the left wheel.
    pub gain_left: f64,
    /// First-order lag of the wheels (s).
    pub lag: f64,
    /// Wheel acceleration limit (m/s²).
    pub accel: f64,
    /// Distance between the wheels (m).
    pub wheel_base: f64,
    /// RMS of the fit's position residuals (m), for the record.
    pub residual_position_m: Option<f64>,
    /// RMS of the fit's heading residuals (rad), for the record.
    pub residual_heading_rad: Option<f64>,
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
    /// Multicast group of the data stream; empty string = unicast; `"auto"` (the default) =
    /// as Motive announces in NAT_SERVERINFO.
    #[serde(default = "d_group")]
    pub multicast: String,
    /// Local interface address to join the group on; `"auto"` (the default) = the address of
    /// the route to `server`.
    #[serde(default = "d_iface")]
    pub interface: String,
    /// Data port (UDP); default: the one Motive announces (1511 if it does not say).
    pub data_port: Option<u16>,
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

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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
    /// (`control/forming.rs`). Default true: robots are placed by hand. The start then comes
    /// at the planner's instant or, if someone is not in the slot yet, when they all are.
    #[serde(default = "d_true")]
    pub forming: bool,
    /// Align control deadlines just before mocap frame arrivals (reduces pose age).
    #[serde(default = "d_true")]
    pub phase_lock: bool,
    /// Longest wait (s) after a deadline for the next mocap frame; 0 = use the newest pose.
    #[serde(default = "d_pose_wait")]
    pub pose_wait: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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
    /// CPU of the real-time threads (serial, mocap, control, consensus): `"auto"` (the last
    /// allowed CPU, once SCHED_FIFO is granted), a CPU number, or `"none"` (free). Default
    /// "auto": one agent's hand-offs stay on one CPU (`spfc_hal::rt::Affinity`,
    /// docs/concepts/realtime.md).
    #[serde(default)]
    pub cpu: CpuSetting,
    /// CPU for the control loop alone, overriding `cpu` for it; none = as `cpu`.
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
            cpu: CpuSetting::default(),
            control_cpu: None,
            mlockall: true,
        }
    }
}

/// `[threads] cpu` as written: a number, or `"auto"` / `"none"` (validated in `validate`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum CpuSetting {
    Number(i64),
    Word(String),
}

impl Default for CpuSetting {
    fn default() -> Self {
        CpuSetting::Word("auto".into())
    }
}

impl CpuSetting {
    /// The affinity of the real-time threads. Only meaningful after validation (anything
    /// unknown reads as free).
    pub fn affinity(&self) -> spfc_hal::rt::Affinity {
        use spfc_hal::rt::Affinity;
        match self {
            CpuSetting::Number(n) => usize::try_from(*n).map_or(Affinity::Free, Affinity::Cpu),
            CpuSetting::Word(w) if w == "auto" => Affinity::Auto,
            CpuSetting::Word(_) => Affinity::Free,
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
        PrioritySetting::Number(spfc_hal::rt::DEFAULT_PRIORITY as i64)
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
    pub formation: Option<spfc_core::formation::FormationSection>,
    /// This robot's identified wheel model; none = the nominal robot.
    #[serde(default)]
    pub model: Option<ModelSection>,
    /// Folder of the config file (for relative paths); not a TOML key.
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The file this was read from, for messages; not a TOML key.
    #[serde(skip)]
    pub source_file: String,
}

impl AgentConfig {
    /// Per-wheel gains `[right, left]` the wheel commands are divided by: the `[model]`'s, else 1.
    pub fn wheel_gain(&self) -> [f64; 2] {
        self.model
            .as_ref()
            .map_or([1.0; 2], |m| [m.gain_right, m.gain_left])
    }

    /// Wheel base (m): the identified `[model]`'s, else configured, else the robot model's.
    pub fn wheel_base(&self) -> f64 {
        if let Some(m) = &self.model {
            return m.wheel_base;
        }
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
            // an identified wheel acceleration limit bounds the MPC's
            accel_max: match (c.accel_max, &self.model) {
                (a, None) => a,
                (None, Some(m)) => Some(m.accel),
                (Some(a), Some(m)) => Some(a.min(m.accel)),
            },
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

impl AgentConfig {
    /// The control step's settings from this agent file (and its formation's lane, if any).
    pub fn controller_settings(
        &self,
        formation: Option<&spfc_core::formation::Formation>,
    ) -> spfc_core::control::ControllerSettings {
        let mut settings = spfc_core::control::ControllerSettings::new(self.mpc_params());
        let member = formation.and_then(|f| f.member(self.agent.id));
        settings.ey_ref = member.map_or(self.controller.ey_ref, |m| m.ey_ref);
        // A follower stops in its slot when the front agent stops at the end of the path.
        settings.end_offset = member.map_or(0.0, |m| m.delta_s.min(0.0));
        // a first-order lag delays a ramp by its time constant: the prediction carries the
        // pose that much further
        settings.actuation_delay =
            self.controller.actuation_delay + self.model.as_ref().map_or(0.0, |m| m.lag);
        settings.bias.distance = self.controller.bias_distance;
        // The slot it forms into before the start: the front agent's slot at the arc length
        // that puts every follower on the path (as `Scenario::slots`).
        settings.forming.slot_s = formation
            .zip(member)
            .filter(|_| self.controller.forming)
            .map(|(f, m)| f.front_start_s() + m.delta_s);
        settings.pose_timeout = self.safety.pose_timeout;
        settings.max_fallback_steps = self.safety.max_fallback_steps;
        settings.v_cap = self.safety.v_cap;
        settings.w_cap = self.safety.w_cap;
        settings.predict_neighbours = self
            .formation
            .as_ref()
            .is_some_and(|f| f.predict_neighbours);
        settings.stall.after = match self.safety.stall_after {
            a if a > 0.0 => a,
            _ => f64::INFINITY,
        };
        settings
    }

    /// The core agent's settings; the executive and the lockstep simulator both build their
    /// agents with this.
    pub fn agent_settings(
        &self,
        formation: Option<&spfc_core::formation::Formation>,
    ) -> spfc_core::agent::AgentSettings {
        spfc_core::agent::AgentSettings {
            id: self.agent.id,
            controller: self.controller_settings(formation),
            sdot_ref: self.controller.sdot_ref,
            resume_when_cleared: self.safety.resume_when_cleared,
        }
    }
}
