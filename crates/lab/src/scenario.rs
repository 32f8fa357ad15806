//! Scenario files (`config/scenarios/*.toml`): the path, the formation, where the robots start,
//! how realistic the emulated lab is, and scripted faults. `spfc demo` (real time, emulated
//! lab) and `spfc sim` (lockstep) read the same file.

use serde::{Deserialize, Serialize};
use spfc_config::ConfigError;
use spfc_core::formation::Formation;
use spfc_core::path::{Path, Pose2, dubins};
use spfc_core::spatial::point_at;
use std::path::{Path as FsPath, PathBuf};

pub mod realism;
pub mod settings;
pub use realism::{PRESETS, SolveDelay};
use spfc_config::set::{self, Setting, Target};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// Formation start pose [x m, y m, heading deg] (the front agent's slot at s = 0 is ahead).
    pub from: [f64; 3],
    pub to: [f64; 3],
    /// Turning radius (m).
    pub radius: f64,
}

/// Emulator realism; defaults resemble a Create in a Flex 13 lab. Ranges: [`realism`].
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Realism {
    /// Per-wheel acceleration limit (m/s²).
    #[serde(default = "d_accel")]
    pub wheel_accel: f64,
    /// Per-wheel first-order lag (s).
    #[serde(default = "d_lag")]
    pub wheel_lag: f64,
    /// Per-wheel speed bias drawn once per robot from N(0, σ = this) (fraction, e.g. 0.01 = σ 1 %).
    #[serde(default = "d_spread")]
    pub wheel_spread: f64,
    /// Mocap frame rate (Hz).
    #[serde(default = "d_rate")]
    pub mocap_rate: f64,
    /// Mocap position noise σ (m) and orientation noise σ (deg).
    #[serde(default = "d_npos")]
    pub mocap_noise_pos: f64,
    #[serde(default = "d_nrot")]
    pub mocap_noise_rot: f64,
    /// Mocap latency (ms), reflected in the frame timestamps.
    #[serde(default = "d_lat")]
    pub mocap_latency_ms: f64,
    /// Probability of a dropped frame, and of a tracking-lost frame.
    #[serde(default = "d_drop")]
    pub mocap_drop: f64,
    #[serde(default = "d_lost")]
    pub mocap_lost: f64,
    /// One-way network delay (ms) and loss (fraction) between agents (sim and netns runs).
    #[serde(default)]
    pub net_delay_ms: f64,
    #[serde(default)]
    pub net_loss: f64,
    /// Start pose error: position (m) and heading (deg) spread around each robot's slot.
    #[serde(default = "d_start_pos")]
    pub start_error_pos: f64,
    #[serde(default = "d_start_rot")]
    pub start_error_rot: f64,
    /// Network delay jitter (ms): each message's delay is net_delay_ms ± this, uniform (netem).
    #[serde(default)]
    pub net_jitter_ms: f64,
    /// Mocap latency jitter (ms): each frame arrives mocap_latency_ms ± this after exposure,
    /// uniform, while its stamps report mocap_latency_ms (the unseen part of the delay).
    #[serde(default)]
    pub mocap_jitter_ms: f64,
    /// Each agent's clock is off by a uniform draw from ± this (ms).
    #[serde(default)]
    pub clock_offset_ms: f64,
    /// Each agent's clock runs fast or slow by a uniform draw from ± this (ppm).
    #[serde(default)]
    pub clock_drift_ppm: f64,
    /// Control-period phase of each agent: "random" (uniform in the period, separate
    /// machines) or "aligned" (every deadline at the same instant).
    #[serde(default = "d_phase")]
    pub control_phase: String,
    /// Delay from a control step's start to its command reaching the wheels: a fixed time
    /// (ms) or "measured" (the step's own wall-clock time).
    #[serde(default)]
    pub solve_delay_ms: SolveDelay,
    /// Identify each robot before the run (`identify::excitation` on its own wheels, fitted to
    /// its mocap poses with this realism's noise) and divide its wheel commands by the
    /// identified gains. Default false: every robot driven as the nominal one.
    #[serde(default)]
    pub identified_model: bool,
}

fn d_phase() -> String {
    "random".into()
}

fn d_accel() -> f64 {
    0.5
}
fn d_lag() -> f64 {
    0.05
}
fn d_spread() -> f64 {
    0.01
}
fn d_rate() -> f64 {
    120.0
}
fn d_npos() -> f64 {
    0.0005
}
fn d_nrot() -> f64 {
    0.05
}
fn d_lat() -> f64 {
    5.0
}
fn d_drop() -> f64 {
    0.001
}
fn d_lost() -> f64 {
    0.002
}
fn d_start_pos() -> f64 {
    0.02
}
fn d_start_rot() -> f64 {
    3.0
}

impl Default for Realism {
    fn default() -> Self {
        toml::from_str("").expect("realism defaults")
    }
}

pub const FAULT_KINDS: [&str; 12] = [
    "hold",
    "hide",
    "wheeldrop",
    "bump",
    "cliff",
    "unplug",
    "garbage",
    "corrupt",
    "kill",
    "wrong_path",
    "mocap_off",
    "stop_all",
];

/// A scripted fault.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    pub agent: u32,
    /// "hold" (wheels blocked), "hide" (rigid body not tracked), "wheeldrop", "unplug" (pty
    /// gone for the interval), "garbage" / "corrupt" (bytes on the serial stream), "kill"
    /// (SIGKILL to the agent's process at `from`), "wrong_path" (the agent is configured with
    /// another path instead of taking the planner's), "mocap_off" (every body untracked),
    /// "stop_all" (the operator's signed stop-all at `from`, resume at `to`; `agent` unused).
    pub kind: String,
    /// Seconds after the formation's start.
    pub from: f64,
    pub to: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    formation: String,
    #[serde(default = "d_formed")]
    formed_after: f64,
    #[serde(default = "d_duration")]
    duration: f64,
    path: PathSpec,
    #[serde(default)]
    realism: Realism,
    #[serde(default)]
    fault: Vec<Fault>,
    /// Per-agent controller settings merged into every generated agent file (TOML table).
    #[serde(default)]
    controller: toml::Table,
}

fn d_formed() -> f64 {
    5.0
}
fn d_duration() -> f64 {
    120.0
}

/// A loaded, validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub file: PathBuf,
    pub formation_file: PathBuf,
    pub formation: Formation,
    pub formed_after: f64,
    pub duration: f64,
    pub path_spec: PathSpec,
    pub path: Path,
    pub realism: Realism,
    pub faults: Vec<Fault>,
    pub controller: toml::Table,
    /// The realism preset laid over the file (`--preset`), if any.
    pub preset: Option<String>,
    /// Every `--set` of the run, in order (the scenario's and the formation file's are laid
    /// already; the agent file's are laid on each generated agent file).
    pub sets: Vec<Setting>,
}

/// Where the scenario files live: `config/scenarios/` of the source tree, so `spfc demo` works
/// from a checkout without arguments.
pub fn scenarios_dir() -> PathBuf {
    config_dir().join("scenarios")
}

/// The source tree's `config/` (two folders above this crate).
pub fn config_dir() -> PathBuf {
    let crate_dir = FsPath::new(env!("CARGO_MANIFEST_DIR"));
    crate_dir
        .parent()
        .and_then(FsPath::parent)
        .unwrap_or(crate_dir)
        .join("config")
}

/// Find a scenario by name (in [`scenarios_dir`]) or path.
pub fn resolve(name_or_path: &str) -> PathBuf {
    let p = PathBuf::from(name_or_path);
    if p.extension().is_some() || p.components().count() > 1 {
        p
    } else {
        scenarios_dir().join(format!("{name_or_path}.toml"))
    }
}

fn err(file: &FsPath, key: &str, value: String, allowed: &str) -> ConfigError {
    ConfigError {
        file: file.display().to_string(),
        line: None,
        key: key.into(),
        value,
        allowed: allowed.into(),
    }
}

/// The formation file a scenario names: a path relative to the scenario file's own folder, or
/// the bare name of a shipped formation (`"triangle"`: `config/triangle/formation.toml`), so
/// a copy of a scenario works from any folder.
fn formation_path(file: &FsPath, named: &str) -> PathBuf {
    let p = FsPath::new(named);
    if p.components().count() == 1 && p.extension().is_none() {
        return config_dir().join(named).join("formation.toml");
    }
    file.parent().unwrap_or(FsPath::new(".")).join(p)
}

impl Scenario {
    pub fn load(file: &FsPath) -> Result<Scenario, ConfigError> {
        Scenario::load_with(file, None, &[])
    }

    /// Load `file` with a realism preset and `--set` overrides: the preset's keys, then the
    /// `scenario.` settings, laid over the file; the `formation_file.` settings over the
    /// formation file it names; the agent file's settings checked on every member's generated
    /// agent file. Each is checked as its file is, before anything runs.
    pub fn load_with(
        file: &FsPath,
        preset: Option<&str>,
        sets: &[Setting],
    ) -> Result<Scenario, ConfigError> {
        let text = std::fs::read_to_string(file).map_err(|e| {
            err(
                file,
                "(file)",
                String::new(),
                &format!("a readable scenario file ({e})"),
            )
        })?;
        let mut layered = match preset {
            Some(p) => realism::preset_settings(p)?,
            None => Vec::new(),
        };
        layered.extend(set::of(sets, Target::Scenario));
        let name = file.display().to_string();
        let mut sc = set::parse_with(&name, &text, &layered, |name, text| {
            Scenario::parse(file, name, text, &set::of(sets, Target::FormationFile))
        })?;
        sc.preset = preset.map(str::to_string);
        sc.sets = sets.to_vec();
        for m in sc.formation.members() {
            crate::sim::agent_config(&sc, m.id)?;
        }
        Ok(sc)
    }

    fn parse(
        file: &FsPath,
        name: &str,
        text: &str,
        formation_sets: &[Setting],
    ) -> Result<Scenario, ConfigError> {
        let f: File = spfc_config::from_toml(name, text)?;
        realism::validate(&f.realism, name, text, &["realism"])?;
        let formation_file = formation_path(file, &f.formation);
        if !formation_file.is_file() {
            return Err(ConfigError {
                file: name.into(),
                line: spfc_config::line_of(text, &["formation"]),
                key: "formation".into(),
                value: format!("{:?}", f.formation),
                allowed: format!(
                    "a formation file relative to the scenario's folder, or a shipped \
                     formation's name (\"triangle\"); {} does not exist",
                    formation_file.display()
                ),
            });
        }
        let formation = spfc_config::read_formation_with(&formation_file, formation_sets)?;
        let pose = |a: [f64; 3]| Pose2::new(a[0], a[1], a[2].to_radians());
        let path = dubins::shortest(pose(f.path.from), pose(f.path.to), f.path.radius)
            .map_err(|e| err(file, "path", format!("{:?}", f.path), &e.to_string()))?
            .path;
        for (i, ft) in f.fault.iter().enumerate() {
            if formation.member(ft.agent).is_none() {
                return Err(err(
                    file,
                    &format!("fault[{i}].agent"),
                    ft.agent.to_string(),
                    "an agent of the formation",
                ));
            }
            if !FAULT_KINDS.contains(&ft.kind.as_str()) {
                return Err(err(
                    file,
                    &format!("fault[{i}].kind"),
                    format!("{:?}", ft.kind),
                    &format!("one of {FAULT_KINDS:?}"),
                ));
            }
            if !(ft.from.is_finite() && ft.to.is_finite() && ft.from >= 0.0 && ft.to > ft.from) {
                return Err(err(
                    file,
                    &format!("fault[{i}].to"),
                    ft.to.to_string(),
                    "finite, 0 ≤ from < to",
                ));
            }
        }
        if !(f.duration > 0.0 && f.duration <= 3600.0) {
            return Err(err(
                file,
                "duration",
                f.duration.to_string(),
                "allowed 0 < duration ≤ 3600 s",
            ));
        }
        Ok(Scenario {
            name: f.name,
            file: file.to_path_buf(),
            formation_file,
            formation,
            formed_after: f.formed_after,
            duration: f.duration,
            path_spec: f.path,
            path,
            realism: f.realism,
            faults: f.fault,
            controller: f.controller,
            preset: None,
            sets: Vec::new(),
        })
    }

    /// The same scenario driven `n` times out and back along one path (out: the scenario's
    /// Dubins path; back: the Dubins path from its end to its start), for soak runs: the
    /// processes run on without a restart. At most `path_msg::MAX_SEGMENTS` segments, so the
    /// planner can still send it.
    pub fn round_trips(mut self, n: usize) -> Result<Scenario, String> {
        let p = &self.path_spec;
        let pose = |a: [f64; 3]| Pose2::new(a[0], a[1], a[2].to_radians());
        let back = dubins::shortest(pose(p.to), pose(p.from), p.radius)
            .map_err(|e| format!("the way back of {}: {e}", self.name))?
            .path;
        let lap: Vec<(f64, f64)> = self
            .path
            .segments()
            .iter()
            .chain(back.segments())
            .map(|g| (g.length, g.kappa))
            .collect();
        let max = spfc_wire::path_msg::MAX_SEGMENTS;
        if n == 0 || n.checked_mul(lap.len()).is_none_or(|k| k > max) {
            return Err(format!(
                "--round-trips {n}: allowed 1…{} for {} ({} segments a round trip, {max} in a path message)",
                max / lap.len().max(1),
                self.name,
                lap.len()
            ));
        }
        let pieces: Vec<(f64, f64)> = (0..n).flat_map(|_| lap.iter().copied()).collect();
        self.path =
            Path::from_pieces(self.path.start_pose(), &pieces).map_err(|e| e.to_string())?;
        self.duration *= 2.0 * n as f64;
        Ok(self)
    }

    /// Arc length of the front agent's slot at the start: everyone starts on the path (s ≥ 0).
    pub fn s0(&self) -> f64 {
        self.formation.front_start_s()
    }

    /// Each member's slot pose at the start, in formation order: (id, pose).
    pub fn slots(&self) -> Vec<(u32, Pose2)> {
        let s0 = self.s0();
        self.formation
            .members()
            .iter()
            .map(|m| {
                let s = s0 + m.delta_s;
                let (x, y) = point_at(&self.path, s, m.ey_ref);
                (m.id, Pose2::new(x, y, self.path.pose(s).theta))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_core::path::wrap_angle;

    fn triangle() -> Scenario {
        let f = scenarios_dir().join("triangle.toml");
        Scenario::load(&f).unwrap()
    }

    #[test]
    fn a_copy_elsewhere_names_its_formation_by_path_or_by_shipped_name() {
        let d = std::env::temp_dir().join(format!("spfc-scenario-copy-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let text = std::fs::read_to_string(scenarios_dir().join("triangle.toml")).unwrap();
        // As copied: "../triangle/formation.toml" is relative to the copy's folder, where
        // there is none; the error names the key and the file it looked for.
        let f = d.join("mine.toml");
        std::fs::write(&f, &text).unwrap();
        let e = Scenario::load(&f).unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("formation", Some(5)), "{e}");
        assert!(e.allowed.contains("does not exist"), "{e}");
        // By the shipped formation's name.
        let named = text.replace("\"../triangle/formation.toml\"", "\"triangle\"");
        std::fs::write(&f, named).unwrap();
        let sc = Scenario::load(&f).unwrap();
        assert_eq!(sc.formation.members().len(), 3);
        assert_eq!(
            sc.formation_file,
            config_dir().join("triangle/formation.toml")
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn round_trips_chain_out_and_back_and_refuse_what_a_path_message_cannot_hold() {
        let one = triangle();
        let (len, segs) = (one.path.length(), one.path.segments().len());
        let three = triangle().round_trips(3).unwrap();
        assert_eq!(three.path.segments().len() % 3, 0);
        assert!(
            three.path.length() > 6.0 * len * 0.99,
            "{}",
            three.path.length()
        );
        // Each round trip ends where the path started, heading as it started.
        let (a, b) = (three.path.start_pose(), three.path.end_pose());
        assert!((a.x - b.x).hypot(a.y - b.y) < 1e-6 && wrap_angle(a.theta - b.theta).abs() < 1e-6);
        assert!(
            three.path.segments().len() >= 6 * segs - 3,
            "out, back, three times"
        );
        for n in [0, 11, usize::MAX] {
            let e = triangle().round_trips(n).unwrap_err();
            assert!(e.contains("--round-trips"), "{n}: {e}");
        }
    }
}
