//! `--set KEY=VALUE` on the command line: one key of a file changed without copying the file.
//!
//! One namespace for the three kinds of file, no key ambiguous:
//! - the agent file's dotted keys as they are: `controller.w_ey=300`,
//!   `formation.predict_neighbours=true`;
//! - the formation file's under `formation_file.`: `formation_file.gain=1.5`;
//! - the scenario file's under `scenario.`: `scenario.realism.net_loss=0.1`, `scenario.duration=60`.
//!
//! VALUE is a TOML value (`300`, `true`, `"measured"`, `[1.0, 2.0]`); anything that is not one
//! is taken as a string (`control_phase=aligned`). An override is laid on the file's TOML tree,
//! and the file's own parser and checks then run on the result, so an override is held to
//! exactly what the file is; its errors name the flag, the key, the value and what is allowed.

use spfc_core::input::{ConfigError, from_toml, line_of};

/// The file an override belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Agent,
    FormationFile,
    Scenario,
}

/// The prefix of the formation file's keys.
pub const FORMATION_FILE: &str = "formation_file.";
/// The prefix of the scenario file's keys.
pub const SCENARIO: &str = "scenario.";

/// One `--set KEY=VALUE`.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    pub target: Target,
    /// The key inside its file (the prefix removed), dotted: `realism.net_loss`.
    pub key: String,
    pub value: toml::Value,
    /// As typed: `scenario.realism.net_loss=0.1`.
    pub typed: String,
}

impl Setting {
    /// The key as typed, with its prefix.
    pub fn full_key(&self) -> String {
        match self.target {
            Target::Agent => self.key.clone(),
            Target::FormationFile => format!("{FORMATION_FILE}{}", self.key),
            Target::Scenario => format!("{SCENARIO}{}", self.key),
        }
    }
}

fn flag_error(kv: &str, key: &str, value: &str, allowed: &str) -> ConfigError {
    ConfigError {
        file: format!("--set {kv}"),
        line: None,
        key: key.into(),
        value: value.into(),
        allowed: allowed.into(),
    }
}

/// Parse one `KEY=VALUE`; the key's prefix says its file. Only the form is checked here: the
/// key and the value are checked by the file's parser ([`parse_with`]).
pub fn parse(kv: &str) -> Result<Setting, ConfigError> {
    let Some((k, v)) = kv.split_once('=') else {
        return Err(flag_error(
            kv,
            kv,
            "",
            "KEY=VALUE, e.g. controller.w_ey=300, formation_file.gain=1.5 or \
             scenario.realism.net_loss=0.1",
        ));
    };
    let (k, v) = (k.trim(), v.trim());
    let (target, key) = if let Some(rest) = k.strip_prefix(FORMATION_FILE) {
        (Target::FormationFile, rest)
    } else if let Some(rest) = k.strip_prefix(SCENARIO) {
        (Target::Scenario, rest)
    } else {
        (Target::Agent, k)
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| {
        p.is_empty()
            || !p
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    }) {
        return Err(flag_error(
            kv,
            k,
            v,
            "a dotted key of letters, digits and _ (agent file keys as they are, formation \
             file keys under formation_file., scenario keys under scenario.)",
        ));
    }
    let value = toml::from_str::<toml::Table>(&format!("v = {v}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(v.to_string()));
    Ok(Setting {
        target,
        key: key.to_string(),
        value,
        typed: format!("{k}={v}"),
    })
}

/// Parse every `KEY=VALUE`.
pub fn parse_all(kvs: &[String]) -> Result<Vec<Setting>, ConfigError> {
    kvs.iter().map(|kv| parse(kv)).collect()
}

/// The settings of `target` among `all`.
pub fn of(all: &[Setting], target: Target) -> Vec<Setting> {
    all.iter().filter(|s| s.target == target).cloned().collect()
}

/// Lay `settings` on `table`, making the tables a key needs; a key that runs through a value
/// which is not a table is an error naming it.
pub fn lay(table: &mut toml::Table, settings: &[Setting]) -> Result<(), ConfigError> {
    for s in settings {
        let parts: Vec<&str> = s.key.split('.').collect();
        let (last, inner) = parts.split_last().unwrap_or((&"", &[]));
        let mut t = &mut *table;
        for (i, p) in inner.iter().enumerate() {
            let entry = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            t = match entry {
                toml::Value::Table(t) => t,
                other => {
                    return Err(flag_error(
                        &s.typed,
                        &s.full_key(),
                        &other.to_string(),
                        &format!("{} is a value, not a table", parts[..=i].join(".")),
                    ));
                }
            };
        }
        t.insert(last.to_string(), s.value.clone());
    }
    Ok(())
}

/// Run `parser` on file `name`'s `text` with `settings` laid over it. Without settings this is
/// `parser(name, text)`. With them, the parser sees the changed text; an error on a key that
/// was set is reported against the flag (`--set controller.w_ey=-1`), any other against the
/// file at the line of its own text.
pub fn parse_with<T>(
    name: &str,
    text: &str,
    settings: &[Setting],
    parser: impl FnOnce(&str, &str) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    if settings.is_empty() {
        return parser(name, text);
    }
    let mut table: toml::Table = from_toml(name, text)?;
    lay(&mut table, settings)?;
    let changed = toml::to_string(&table).map_err(|e| ConfigError {
        file: name.into(),
        line: None,
        key: "(file)".into(),
        value: String::new(),
        allowed: e.to_string(),
    })?;
    parser(name, &changed).map_err(|e| relabel(e, name, text, settings))
}

/// The error `e` (from the changed text) against the flag that set its key, or against the
/// file's own line.
pub fn relabel(mut e: ConfigError, name: &str, text: &str, settings: &[Setting]) -> ConfigError {
    if e.file != name {
        // From another file (the formation a scenario names): its own lines stand.
        return e;
    }
    let hit = settings.iter().rev().find(|s| {
        s.key == e.key
            || e.key.starts_with(&format!("{}.", s.key))
            || s.key.starts_with(&format!("{}.", e.key))
    });
    match hit {
        Some(s) => {
            e.file = format!("--set {}", s.typed);
            e.key = match s.target {
                Target::Agent => e.key,
                Target::FormationFile => format!("{FORMATION_FILE}{}", e.key),
                Target::Scenario => format!("{SCENARIO}{}", e.key),
            };
            e.line = None;
        }
        None => {
            let path: Vec<&str> = e.key.split('.').collect();
            e.line = line_of(text, &path);
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    const AGENT: &str = "[agent]\nid = 1\n\n[robot]\nport = \"pty/create1\"\n\n\
                         [controller]\nw_ey = 100.0\n\n[path]\nsource = \"planner\"\n";

    fn agent(sets: &[&str]) -> Result<crate::AgentConfig, ConfigError> {
        let s: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        parse_with("a.toml", AGENT, &parse_all(&s)?, crate::parse)
    }

    #[test]
    fn the_prefix_names_the_file_and_values_are_toml_or_else_strings() {
        let s = parse("scenario.realism.net_loss=0.1").unwrap();
        assert_eq!(
            (s.target, s.key.as_str(), s.value.as_float()),
            (Target::Scenario, "realism.net_loss", Some(0.1))
        );
        let s = parse("formation_file.gain = 1.5").unwrap();
        assert_eq!((s.target, s.key.as_str()), (Target::FormationFile, "gain"));
        assert_eq!(s.full_key(), "formation_file.gain");
        let s = parse("formation.predict_neighbours=true").unwrap();
        assert_eq!(
            (s.target, s.value.as_bool()),
            (Target::Agent, Some(true)),
            "formation. is the agent file's own section"
        );
        let s = parse("scenario.realism.control_phase=aligned").unwrap();
        assert_eq!(s.value.as_str(), Some("aligned"));
        for bad in ["controller.w_ey", "=3", "controller..w_ey=3", "a b=1"] {
            let e = parse(bad).unwrap_err();
            assert!(e.file.starts_with("--set"), "{bad}: {e}");
        }
    }

    #[test]
    fn an_override_is_checked_like_the_file_and_its_error_names_the_flag() {
        assert_eq!(
            agent(&["controller.w_ey=300"]).unwrap().controller.w_ey,
            300.0
        );
        // An integer where the file has a float: the file's parser decides, as for the file.
        assert_eq!(agent(&[]).unwrap().controller.w_ey, 100.0);
        let e = agent(&["controller.w_ey=-1"]).unwrap_err();
        assert_eq!(
            (e.file.as_str(), e.key.as_str(), e.value.as_str(), e.line),
            ("--set controller.w_ey=-1", "controller.w_ey", "-1", None)
        );
        assert!(e.allowed.contains("0 ..= 1000000"), "{e}");
        let e = agent(&["controller.w_ey=lots"]).unwrap_err();
        assert_eq!(
            (e.file.as_str(), e.key.as_str()),
            ("--set controller.w_ey=lots", "controller.w_ey")
        );
        assert!(e.allowed.contains("expected"), "{e}");
        let e = agent(&["controller.w_eyy=3"]).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("controller.w_eyy", "(unknown key)")
        );
        assert!(e.file.contains("w_eyy"), "{e}");
        let e = agent(&["controller.w_ey.x=3"]).unwrap_err();
        assert!(e.allowed.contains("not a table"), "{e}");
    }

    #[test]
    fn an_error_elsewhere_in_the_file_keeps_the_files_own_line() {
        let text = AGENT.replace("w_ey = 100.0", "w_ey = 100.0\nnp = 0");
        let sets = parse_all(&["controller.w_du=2".to_string()]).unwrap();
        let e = parse_with("a.toml", &text, &sets, crate::parse).unwrap_err();
        assert_eq!(
            (e.file.as_str(), e.key.as_str(), e.line),
            ("a.toml", "controller.np", Some(9))
        );
    }
}
