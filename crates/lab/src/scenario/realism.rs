//! The `[realism]` table of a scenario: what every key may hold, the named presets
//! (`spfc sim --preset`), and overrides (`spfc sim --realism KEY=VALUE`) laid over a scenario's
//! own table. Every error names the file (or the preset, or the flag), the line, the key, the
//! value and what is allowed.

use super::Realism;
use serde::{Deserialize, Serialize};
use spfc_config::{ConfigError, from_toml, line_of};

/// `solve_delay_ms`: a fixed delay (ms) or the step's measured wall-clock time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SolveDelay {
    Fixed(f64),
    /// Only the word "measured" is valid (checked in [`validate`]).
    Word(String),
}

impl Default for SolveDelay {
    fn default() -> Self {
        SolveDelay::Fixed(0.0)
    }
}

impl SolveDelay {
    /// The fixed delay (s), or `None` for "measured".
    pub fn fixed_s(&self) -> Option<f64> {
        match self {
            SolveDelay::Fixed(ms) => Some(ms / 1000.0),
            SolveDelay::Word(_) => None,
        }
    }
}

/// Named realism presets: TOML `[realism]` tables laid over the scenario's.
/// - `hand`: robots placed by hand (σ 5 cm, 10° around each slot; the default is σ 2 cm, 3°).
/// - `lab`: a typical lab: hand placement, wheel bias σ 2 %, 10 % message
///   loss at 10 ± 5 ms, mocap latency 12 ± 4 ms with 5 % dropped frames, clocks ±20 ms apart
///   and ±50 ppm, random control phases, 0.3 ms from each step to its command (the
///   executive's step-to-serial p99 as measured in docs/concepts/realtime.md: 299-408 µs; any delay
///   under 1 ms lands on the same 5 ms physics tick, and a fixed one keeps runs reproducible,
///   which "measured" does not once a loaded machine makes a step take over 1 ms).
pub const PRESETS: [(&str, &str); 2] = [
    ("hand", "start_error_pos = 0.05\nstart_error_rot = 10.0\n"),
    (
        "lab",
        "start_error_pos = 0.05\nstart_error_rot = 10.0\nwheel_spread = 0.02\n\
         net_delay_ms = 10.0\nnet_jitter_ms = 5.0\nnet_loss = 0.1\n\
         mocap_latency_ms = 12.0\nmocap_jitter_ms = 4.0\nmocap_drop = 0.05\n\
         clock_offset_ms = 20.0\nclock_drift_ppm = 50.0\ncontrol_phase = \"random\"\n\
         solve_delay_ms = 0.3\n",
    ),
];

/// (key, lowest, highest, unit) of every numeric key.
const RANGES: [(&str, f64, f64, &str); 18] = [
    ("wheel_accel", 0.01, 10.0, "m/s²"),
    ("wheel_lag", 0.0, 1.0, "s"),
    ("wheel_spread", 0.0, 0.2, "(fraction, σ per wheel)"),
    ("mocap_rate", 1.0, 1000.0, "Hz"),
    ("mocap_noise_pos", 0.0, 0.1, "m"),
    ("mocap_noise_rot", 0.0, 10.0, "°"),
    ("mocap_latency_ms", 0.0, 1000.0, "ms"),
    ("mocap_jitter_ms", 0.0, 1000.0, "ms"),
    ("mocap_drop", 0.0, 0.99, "(probability)"),
    ("mocap_lost", 0.0, 0.99, "(probability)"),
    ("net_delay_ms", 0.0, 10_000.0, "ms"),
    ("net_jitter_ms", 0.0, 10_000.0, "ms"),
    ("net_loss", 0.0, 1.0, "(probability)"),
    ("start_error_pos", 0.0, 0.5, "m (σ)"),
    ("start_error_rot", 0.0, 90.0, "° (σ)"),
    ("clock_offset_ms", 0.0, 10_000.0, "ms (± bound)"),
    ("clock_drift_ppm", 0.0, 1000.0, "ppm (± bound)"),
    ("solve_delay_ms", 0.0, 1000.0, "ms"),
];

fn value_of(r: &Realism, key: &str) -> f64 {
    match key {
        "wheel_accel" => r.wheel_accel,
        "wheel_lag" => r.wheel_lag,
        "wheel_spread" => r.wheel_spread,
        "mocap_rate" => r.mocap_rate,
        "mocap_noise_pos" => r.mocap_noise_pos,
        "mocap_noise_rot" => r.mocap_noise_rot,
        "mocap_latency_ms" => r.mocap_latency_ms,
        "mocap_jitter_ms" => r.mocap_jitter_ms,
        "mocap_drop" => r.mocap_drop,
        "mocap_lost" => r.mocap_lost,
        "net_delay_ms" => r.net_delay_ms,
        "net_jitter_ms" => r.net_jitter_ms,
        "net_loss" => r.net_loss,
        "start_error_pos" => r.start_error_pos,
        "start_error_rot" => r.start_error_rot,
        "clock_offset_ms" => r.clock_offset_ms,
        "clock_drift_ppm" => r.clock_drift_ppm,
        "solve_delay_ms" => r.solve_delay_ms.fixed_s().map_or(0.0, |s| s * 1000.0),
        _ => 0.0,
    }
}

/// Check every key of `r`; `text` is the TOML it came from and `table` the path of the realism
/// table in it (`["realism"]` in a scenario file, `[]` in a preset or an override), so the
/// error can name the line.
pub fn validate(r: &Realism, file: &str, text: &str, table: &[&str]) -> Result<(), ConfigError> {
    let err = |key: &str, value: String, allowed: String| {
        let mut path = table.to_vec();
        path.push(key);
        ConfigError {
            file: file.into(),
            line: line_of(text, &path),
            key: path.join("."),
            value,
            allowed,
        }
    };
    for (key, lo, hi, unit) in RANGES {
        let v = value_of(r, key);
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(err(
                key,
                v.to_string(),
                format!("allowed {lo} ..= {hi} {unit}"),
            ));
        }
    }
    // Jitter is symmetric around the delay; a frame or message cannot arrive before it left
    // (lab-emu's --netem asks the same: jitter ≤ delay).
    for (j, d) in [
        ("mocap_jitter_ms", "mocap_latency_ms"),
        ("net_jitter_ms", "net_delay_ms"),
    ] {
        if value_of(r, j) > value_of(r, d) {
            return Err(err(
                j,
                value_of(r, j).to_string(),
                format!("allowed 0 ..= {d} ({})", value_of(r, d)),
            ));
        }
    }
    if !matches!(r.control_phase.as_str(), "random" | "aligned") {
        return Err(err(
            "control_phase",
            format!("{:?}", r.control_phase),
            "\"random\" (each agent's deadlines at its own phase) or \"aligned\"".into(),
        ));
    }
    if let SolveDelay::Word(w) = &r.solve_delay_ms
        && w != "measured"
    {
        return Err(err(
            "solve_delay_ms",
            format!("{w:?}"),
            "a number of ms (0 ..= 1000) or \"measured\" (each step's own wall-clock time)".into(),
        ));
    }
    Ok(())
}

/// `base` with the keys of the TOML table `text` (named `file` in errors) laid over it,
/// validated.
pub fn overlay(base: &Realism, file: &str, text: &str) -> Result<Realism, ConfigError> {
    // Unknown keys and wrong types, with their line.
    let _: Realism = from_toml(file, text)?;
    let over: toml::Table = from_toml(file, text)?;
    let mut t = match toml::Table::try_from(base) {
        Ok(t) => t,
        Err(e) => {
            return Err(ConfigError {
                file: file.into(),
                line: None,
                key: "realism".into(),
                value: String::new(),
                allowed: e.to_string(),
            });
        }
    };
    t.extend(over);
    let merged: Realism = from_toml(file, &toml::to_string(&t).unwrap_or_default())?;
    validate(&merged, file, text, &[])?;
    Ok(merged)
}

/// The preset called `name`, laid over `base`.
pub fn preset(base: &Realism, name: &str) -> Result<Realism, ConfigError> {
    let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name) else {
        let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
        return Err(ConfigError {
            file: "--preset".into(),
            line: None,
            key: "preset".into(),
            value: format!("{name:?}"),
            allowed: format!("one of {names:?}"),
        });
    };
    overlay(base, &format!("preset {name}"), text)
}

/// The preset called `name` as settings of the scenario's `realism` table, to lay over the
/// file before the `--set` overrides (which therefore win).
pub fn preset_settings(name: &str) -> Result<Vec<spfc_config::set::Setting>, ConfigError> {
    // Checked (and its name) as `preset` checks it.
    preset(&Realism::default(), name)?;
    let text = PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map_or("", |(_, t)| t);
    let table: toml::Table = from_toml(&format!("preset {name}"), text)?;
    Ok(table
        .into_iter()
        .map(|(k, value)| spfc_config::set::Setting {
            target: spfc_config::set::Target::Scenario,
            typed: format!("realism.{k}={value} (--preset {name})"),
            key: format!("realism.{k}"),
            value,
        })
        .collect())
}

/// One `--realism KEY=VALUE` override (VALUE as TOML: `0.1`, `"measured"`), laid over `base`.
pub fn set(base: &Realism, kv: &str) -> Result<Realism, ConfigError> {
    let Some((k, v)) = kv.split_once('=') else {
        return Err(ConfigError {
            file: "--realism".into(),
            line: None,
            key: kv.into(),
            value: String::new(),
            allowed: "KEY=VALUE, e.g. net_loss=0.1 or solve_delay_ms=\"measured\"".into(),
        });
    };
    overlay(base, "--realism", &format!("{} = {}\n", k.trim(), v.trim()))
}

/// Lay `preset` (if any), then every `KEY=VALUE` of `sets`, over the scenario's realism.
pub fn apply(
    sc: &mut super::Scenario,
    preset_name: Option<&str>,
    sets: &[String],
) -> Result<(), ConfigError> {
    if let Some(p) = preset_name {
        sc.realism = preset(&sc.realism, p)?;
    }
    for kv in sets {
        sc.realism = set(&sc.realism, kv)?;
    }
    Ok(())
}

/// The keys of `r` that `spfc demo` cannot apply on the emulated lab, with why: the demo's
/// agents are real processes on one machine's clock, computing in real time, and talk over
/// loopback (the network is impaired with `--netns --netem` instead).
pub fn demo_cannot_apply(r: &super::Realism) -> Vec<&'static str> {
    let mut v = Vec::new();
    if r.clock_offset_ms != 0.0 || r.clock_drift_ppm != 0.0 {
        v.push("clock_offset_ms / clock_drift_ppm (the agents share this machine's clock)");
    }
    if r.control_phase == "aligned" {
        v.push("control_phase = \"aligned\" (each agent process keeps its own phase)");
    }
    if !matches!(&r.solve_delay_ms, SolveDelay::Fixed(d) if *d == 0.0)
        && !matches!(&r.solve_delay_ms, SolveDelay::Word(_))
    {
        v.push("solve_delay_ms (the agents' commands go out after their real solve time)");
    }
    if r.net_delay_ms != 0.0 || r.net_jitter_ms != 0.0 || r.net_loss != 0.0 {
        v.push("net_delay_ms / net_jitter_ms / net_loss (use --netns --netem D,J,LOSS)");
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario_text(realism: &str) -> String {
        format!(
            "name = \"t\"\nformation = \"../triangle/formation.toml\"\n\n[path]\n\
             from = [0.0, 0.0, 0.0]\nto = [7.0, 3.0, 0.0]\nradius = 1.0\n\n[realism]\n{realism}"
        )
    }

    fn load(realism: &str) -> Result<super::super::Scenario, ConfigError> {
        let dir = std::env::temp_dir().join(format!("spfc-realism-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("s")).unwrap();
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        realism.hash(&mut h);
        let f = dir.join(format!("s/{:x}.toml", h.finish()));
        std::fs::write(&f, scenario_text(realism)).unwrap();
        let _ = std::fs::create_dir_all(dir.join("triangle"));
        let src = super::super::config_dir().join("triangle");
        for n in ["formation.toml", "formation.key"] {
            std::fs::copy(src.join(n), dir.join("triangle").join(n)).unwrap();
        }
        let _ = std::fs::copy(
            src.join("../test-station.pub"),
            dir.join("test-station.pub"),
        );
        super::super::Scenario::load(&f)
    }

    #[test]
    fn out_of_range_keys_name_file_line_key_value_and_range() {
        let e = load("wheel_lag = 0.05\nnet_loss = 1.5\n").unwrap_err();
        assert_eq!(e.key, "realism.net_loss");
        assert_eq!(e.line, Some(11));
        assert_eq!(e.value, "1.5");
        assert!(e.allowed.contains("0 ..= 1"), "{e}");
        assert!(e.file.ends_with(".toml"), "{e}");
        let e = load("mocap_latency_ms = 5\nmocap_jitter_ms = 6\n").unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.line),
            ("realism.mocap_jitter_ms", Some(11))
        );
        assert!(e.allowed.contains("mocap_latency_ms (5)"), "{e}");
        let e = load("control_phase = \"sometimes\"\n").unwrap_err();
        assert_eq!(e.key, "realism.control_phase");
        assert!(e.allowed.contains("aligned"), "{e}");
        let e = load("solve_delay_ms = \"slow\"\n").unwrap_err();
        assert!(e.allowed.contains("measured"), "{e}");
        let e = load("clock_offset_ms = -3\n").unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("realism.clock_offset_ms", "-3")
        );
        let e = load("net_jiter_ms = 3\n").unwrap_err();
        assert_eq!(e.value, "(unknown key)", "{e}");
        assert_eq!(e.line, Some(10));
        let ok =
            load("net_delay_ms = 10\nnet_jitter_ms = 5\nsolve_delay_ms = \"measured\"\n").unwrap();
        assert_eq!(ok.realism.net_jitter_ms, 5.0);
        assert_eq!(ok.realism.solve_delay_ms.fixed_s(), None);
    }

    #[test]
    fn presets_and_overrides_lay_over_the_scenario_and_are_checked() {
        let base = Realism {
            wheel_lag: 0.07,
            ..Realism::default()
        };
        let lab = preset(&base, "lab").unwrap();
        assert_eq!(
            (
                lab.start_error_pos,
                lab.net_loss,
                lab.mocap_drop,
                lab.wheel_lag
            ),
            (0.05, 0.1, 0.05, 0.07)
        );
        let hand = preset(&base, "hand").unwrap();
        assert_eq!((hand.start_error_rot, hand.net_loss), (10.0, 0.0));
        let e = preset(&base, "moon").unwrap_err();
        assert!(e.allowed.contains("lab"), "{e}");
        let r = set(&lab, "net_loss=0.2").unwrap();
        assert_eq!((r.net_loss, r.net_delay_ms), (0.2, 10.0));
        let e = set(&lab, "net_jitter_ms = 11").unwrap_err();
        assert_eq!(
            (e.file.as_str(), e.key.as_str()),
            ("--realism", "net_jitter_ms")
        );
        let e = set(&lab, "net_loss=lots").unwrap_err();
        assert_eq!(e.file, "--realism");
        let e = set(&lab, "nope=1").unwrap_err();
        assert_eq!(e.value, "(unknown key)");
        assert!(set(&lab, "net_loss").is_err());
    }

    #[test]
    fn the_demo_names_what_it_cannot_apply() {
        let lab = preset(&Realism::default(), "lab").unwrap();
        let v = demo_cannot_apply(&lab);
        assert_eq!(v.len(), 3, "{v:?}");
        assert!(v[0].starts_with("clock_offset_ms") && v[2].starts_with("net_delay_ms"));
        assert!(demo_cannot_apply(&Realism::default()).is_empty());
    }
}
