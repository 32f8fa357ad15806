//! Reading an agent file: parse, validate, and build what it names (its path, its formation).

use crate::schema::AgentConfig;
use crate::set::Setting;
use crate::validate::validate;
use spfc_core::input::{ConfigError, from_toml, line_of};
use std::path::Path as FsPath;

/// The path this agent follows, if it is known before start (`dubins` or `file`); `None` for
/// `planner`, whose path arrives over the network.
pub fn build_path(c: &AgentConfig) -> Result<Option<spfc_core::path::Path>, ConfigError> {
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
            let pose = |a: [f64; 3]| spfc_core::path::Pose2::new(a[0], a[1], a[2].to_radians());
            spfc_core::path::dubins::shortest(pose(f), pose(t), r)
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
            spfc_core::path::file::parse(&full.display().to_string(), &text)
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
    path: Option<&spfc_core::path::Path>,
) -> Result<Option<spfc_core::formation::Formation>, ConfigError> {
    load_formation_with(c, path, &[])
}

/// [`load_formation`] with `--set formation_file.KEY=VALUE` overrides laid over the
/// formation file.
pub fn load_formation_with(
    c: &AgentConfig,
    path: Option<&spfc_core::path::Path>,
    settings: &[Setting],
) -> Result<Option<spfc_core::formation::Formation>, ConfigError> {
    let Some(sec) = &c.formation else {
        return Ok(None);
    };
    let f = crate::read_formation_with(&c.resolve(&sec.file), settings)?;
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
            &spfc_core::formation::cap::CapLimits::from_mpc(&c.mpc_params()),
        )?;
    }
    Ok(Some(f))
}

/// Read, parse and validate one agent file.
pub fn load(file: &FsPath) -> Result<AgentConfig, ConfigError> {
    load_with(file, &[])
}

/// [`load`] with `--set KEY=VALUE` overrides laid over the file (checked as the file is).
pub fn load_with(file: &FsPath, settings: &[Setting]) -> Result<AgentConfig, ConfigError> {
    let name = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: name.clone(),
        line: None,
        key: "(file)".into(),
        value: String::new(),
        allowed: format!("a readable TOML file ({e})"),
    })?;
    let mut cfg = crate::set::parse_with(&name, &text, settings, parse)?;
    cfg.source_file = name.clone();
    cfg.base_dir = file.parent().map(FsPath::to_path_buf).unwrap_or_default();
    Ok(cfg)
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
