//! `spfc check FILE…`: validate agent, formation and scenario files (the kind is detected from
//! the file's top-level keys); one line per file, non-zero exit on any error. Formations and
//! scenarios are also checked for robots that would touch ([`super::footprint`]). A folder is
//! checked as a lab folder, all its files together (`folder`).

mod folder;

use spfc_config::{self as config, ConfigError};
use spfc_lab::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Agent, formation or scenario files to validate, or lab folders (checked as a whole: the
    /// formation, every agent file, the keys).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Check formation files along this scenario's path (name or file) and forming from its
    /// placement, instead of the station's course at the formation's turning_radius.
    #[arg(long, value_name = "SCENARIO")]
    pub scenario: Option<String>,
    /// Realism preset for the placement checked for forming (e.g. hand: σ 5 cm / 10°).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Seeds whose placements are checked for the forming motion (A-B or A).
    #[arg(long, value_name = "A-B", default_value = "1-20")]
    pub seeds: String,
}

/// What a TOML file is, from its top-level keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `[agent]`: one robot's configuration.
    Agent,
    /// `[agents.N]`: a formation.
    Formation,
    /// `formation = "…"` with `[path]`: a demo/sim scenario.
    Scenario,
}

/// Detect the kind of file `f` (its text `text`), or say what was expected.
pub fn kind(f: &Path, text: &str) -> Result<Kind, ConfigError> {
    let table: toml::Table = config::from_toml(&f.display().to_string(), text)?;
    if table.contains_key("agent") {
        Ok(Kind::Agent)
    } else if table.contains_key("agents") {
        Ok(Kind::Formation)
    } else if table.contains_key("formation") && table.contains_key("path") {
        Ok(Kind::Scenario)
    } else {
        Err(ConfigError {
            file: f.display().to_string(),
            line: None,
            key: "(file)".into(),
            value: String::new(),
            allowed: "an agent file ([agent]), a formation file ([agents.N]) or a scenario file \
                      (formation = \"…\" and [path])"
                .into(),
        })
    }
}

fn check_agent(f: &Path) -> Result<(String, Vec<String>), String> {
    let c = config::load(f).map_err(|e| e.to_string())?;
    let p = config::build_path(&c).map_err(|e| e.to_string())?;
    let form = config::load_formation(&c, p.as_ref()).map_err(|e| e.to_string())?;
    // The mocap addresses, exactly as `spfc run` reads them.
    let mocap = super::run::mocap_settings(&c)?;
    let mut warnings = Vec::new();
    if mocap.iface.is_unspecified() {
        if let Err(e) = spfc_hal::natnet::route_to(mocap.server) {
            warnings.push(format!(
                "{}: mocap.interface = \"auto\": no route to mocap.server {} now ({e})",
                c.source_file, mocap.server
            ));
        }
    } else if let Err(e) = std::net::UdpSocket::bind((mocap.iface, 0)) {
        warnings.push(format!(
            "{}: mocap.interface = \"{}\": not usable on this machine now ({e})",
            c.source_file, mocap.iface
        ));
    }
    let port = c.resolve(&c.robot.port);
    if !port.exists() {
        warnings.push(format!(
            "{}: robot.port = {:?}: {} does not exist now (robot unplugged or off?)",
            c.source_file,
            c.robot.port,
            port.display()
        ));
    }
    Ok((
        format!(
            "ok (agent {}, {} path of {:.2} m{})",
            c.agent.id,
            c.path.source,
            p.map_or(0.0, |p| p.length()),
            form.map(|f| format!(", formation {:?} of {}", f.name, f.members().len()))
                .unwrap_or_default()
        ),
        warnings,
    ))
}

fn check(f: &Path, a: &Args) -> Result<(String, Vec<String>), String> {
    let text = std::fs::read_to_string(f).map_err(|e| {
        format!(
            "{}: (file) = : a readable agent, formation or scenario file ({e})",
            f.display()
        )
    })?;
    match kind(f, &text).map_err(|e| e.to_string())? {
        Kind::Agent => check_agent(f),
        Kind::Formation => {
            let fm = spfc_config::read_formation(f).map_err(|e| e.to_string())?;
            let sc = match &a.scenario {
                Some(name) => {
                    let mut sc = Scenario::load(&spfc_lab::scenario::resolve(name))
                        .map_err(|e| e.to_string())?;
                    sc.formation = fm.clone();
                    Some(sc)
                }
                None => None,
            };
            let (sizes, warnings) = super::footprint::report(&fm, sc, a)?;
            Ok((
                format!(
                    "ok (formation {:?} of {} agents; {sizes})",
                    fm.name,
                    fm.members().len()
                ),
                warnings,
            ))
        }
        Kind::Scenario => {
            let s = Scenario::load(f).map_err(|e| e.to_string())?;
            let line = format!(
                "{} robots, {:.2} m path",
                s.formation.members().len(),
                s.path.length()
            );
            let name = s.name.clone();
            let fm = s.formation.clone();
            let (sizes, warnings) = super::footprint::report(&fm, Some(s), a)?;
            Ok((format!("ok (scenario {name:?}: {line}; {sizes})"), warnings))
        }
    }
}

pub fn run(a: Args) -> ExitCode {
    let mut bad = 0;
    for f in &a.files {
        if f.is_dir() {
            let r = folder::check(f);
            for w in &r.warnings {
                eprintln!("warning: {w}");
            }
            for e in &r.errors {
                eprintln!("{e}");
            }
            if r.errors.is_empty() {
                println!("{}: {}", f.display(), r.summary);
            } else {
                bad += 1;
            }
            continue;
        }
        match check(f, &a) {
            Ok((line, warnings)) => {
                for w in warnings {
                    eprintln!("warning: {w}");
                }
                println!("{}: {line}", f.display());
            }
            Err(e) => {
                eprintln!("{e}");
                bad += 1;
            }
        }
    }
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
