//! The lab's facts for `spfc lab init`: where Motive and the station are, each robot's id,
//! netbook address and serial device, and the formation to drive. Read from a small TOML file
//! (`--facts`), from flags, or both (a flag wins over the file's key; `--robot` flags replace
//! the file's robots). Everything is checked here, before anything is written.

use spfc_core::formation::Formation;
use spfc_core::input::ConfigError;
use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

/// The formations shipped in `config/`, by name: the formation file and the scenario whose
/// `[controller]` drives it to our goals (docs/results/demo.md). The shipped formations'
/// gains (g = 2.0) are the ones the goals were met with, not the thesis's 0.3.
pub const SHIPPED: [(&str, &str, &str); 5] = [
    (
        "triangle",
        include_str!("../../../config/triangle/formation.toml"),
        include_str!("../../../config/scenarios/triangle.toml"),
    ),
    (
        "six-lab",
        include_str!("../../../config/six/formation-lab.toml"),
        include_str!("../../../config/scenarios/six-lab.toml"),
    ),
    (
        "twelve-lab",
        include_str!("../../../config/twelve/formation-lab.toml"),
        include_str!("../../../config/scenarios/twelve-lab.toml"),
    ),
    (
        "six",
        include_str!("../../../config/six/formation.toml"),
        include_str!("../../../config/scenarios/six.toml"),
    ),
    (
        "twelve",
        include_str!("../../../config/twelve/formation.toml"),
        include_str!("../../../config/scenarios/twelve.toml"),
    ),
];

/// Motive's NatNet command port (NatNet SDK 4.1, `NatNetClient.py`: `command_port = 1510`).
pub const MOTIVE_COMMAND_PORT: u16 = 1510;
/// The port every agent's consensus socket listens on (each netbook has its own address).
pub const AGENT_PORT: u16 = 7101;
/// The port of the station's state listener (the formation's `station = "IP:PORT"`).
pub const STATION_PORT: u16 = 7200;

/// The facts file as written (every key optional: flags may give it instead).
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FactsToml {
    motive: Option<String>,
    station: Option<String>,
    formation: Option<String>,
    start: Option<[f64; 3]>,
    up_axis: Option<String>,
    multicast: Option<String>,
    model: Option<String>,
    log_dir: Option<String>,
    keys: Option<String>,
    #[serde(default)]
    robot: Vec<RobotToml>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotToml {
    id: u32,
    address: String,
    serial: String,
}

/// What the flags say (each `None` leaves the facts file's value).
#[derive(Debug, Default, Clone)]
pub struct Given {
    pub facts: Option<PathBuf>,
    pub motive: Option<String>,
    pub station: Option<String>,
    pub formation: Option<String>,
    pub robots: Vec<String>,
    pub start: Option<String>,
    pub up_axis: Option<String>,
    pub multicast: Option<String>,
    pub model: Option<String>,
    pub log_dir: Option<String>,
    pub keys: Option<PathBuf>,
}

/// One robot: its agent id, its netbook's address and the Create's serial device there.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub id: u32,
    pub address: Ipv4Addr,
    pub serial: String,
}

/// The formation to drive, as read (its keys are not read: the lab gets its own).
pub struct Chosen {
    /// What the facts called it (a shipped name or a file).
    pub source: String,
    pub formation: Formation,
    /// The `[controller]` table of the agent files (the shipped scenario's, or the Create's
    /// wheel limit alone for a formation given as a file).
    pub controller: toml::Table,
}

/// The checked facts.
pub struct Facts {
    pub motive: SocketAddrV4,
    pub station: Ipv4Addr,
    pub chosen: Chosen,
    pub robots: Vec<Robot>,
    /// The front agent's pose before the first Go, in the floor frame (m, m, rad).
    pub start: (f64, f64, f64),
    pub up_axis: String,
    pub multicast: String,
    pub model: String,
    pub log_dir: String,
    /// Existing lab keys to reuse (`formation.key`, `station.key`, `station.pub`), already read
    /// and checked; `None`: fresh keys.
    pub keys: Option<PathBuf>,
}

/// An error about fact `key` (value `value`) from `src` (the facts file or "command line").
fn bad(
    src: &str,
    key: &str,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> ConfigError {
    ConfigError {
        file: src.to_string(),
        line: None,
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// Where a fact came from, for its error: the flag, or the facts file and its key.
struct At {
    src: String,
    key: String,
}

impl At {
    fn bad(&self, value: impl std::fmt::Display, allowed: impl Into<String>) -> ConfigError {
        bad(&self.src, &self.key, value, allowed)
    }
}

/// The flag's value if given, else the facts file's, with where it came from.
fn pick(
    flag: &Option<String>,
    file: &Option<String>,
    name: &str,
    facts: &str,
) -> Option<(String, At)> {
    match (flag, file) {
        (Some(v), _) => Some((
            v.clone(),
            At {
                src: "command line".into(),
                key: format!("--{}", name.replace('_', "-")),
            },
        )),
        (None, Some(v)) => Some((
            v.clone(),
            At {
                src: facts.into(),
                key: name.into(),
            },
        )),
        (None, None) => None,
    }
}

/// [`pick`], or `default` (from the facts file's key `name`).
fn pick_or(
    flag: &Option<String>,
    file: &Option<String>,
    name: &str,
    facts: &str,
    default: &str,
) -> (String, At) {
    pick(flag, file, name, facts).unwrap_or_else(|| {
        (
            default.into(),
            At {
                src: facts.into(),
                key: name.into(),
            },
        )
    })
}

fn required(
    v: Option<(String, At)>,
    name: &str,
    facts: &str,
    example: &str,
) -> Result<(String, At), ConfigError> {
    v.ok_or_else(|| {
        bad(
            facts,
            name,
            "(missing)",
            format!(
                "{name} = \"{example}\" in the facts file, or --{} {example}",
                name.replace('_', "-")
            ),
        )
    })
}

/// Read the facts file (if any) and the flags, and check every fact.
pub fn read(g: &Given) -> Result<Facts, ConfigError> {
    let (file_name, t) = match &g.facts {
        Some(f) => {
            let name = f.display().to_string();
            let text = std::fs::read_to_string(f)
                .map_err(|e| bad(&name, "(file)", "", format!("a readable facts file ({e})")))?;
            let t: FactsToml = spfc_core::input::from_toml(&name, &text)?;
            (name, t)
        }
        None => ("command line".to_string(), FactsToml::default()),
    };
    let f = file_name.as_str();
    let (v, at) = required(
        pick(&g.motive, &t.motive, "motive", f),
        "motive",
        f,
        "192.168.1.10",
    )?;
    let motive = parse_motive(&v).ok_or_else(|| {
        at.bad(
            &v,
            "Motive's IPv4 address, or IP:PORT (port 1510 by default)",
        )
    })?;

    let (v, at) = required(
        pick(&g.station, &t.station, "station", f),
        "station",
        f,
        "192.168.1.5",
    )?;
    let station: Ipv4Addr = v.parse().map_err(|_| {
        at.bad(&v, "the station computer's IPv4 address on the lab network (the station listens on port 7200 there)")
    })?;

    let (v, at) = pick_or(&g.formation, &t.formation, "formation", f, "triangle");
    let chosen = choose(&v, &at, g.facts.as_deref())?;

    let robots = if g.robots.is_empty() {
        t.robot
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let address = r.address.parse().map_err(|_| {
                    bad(
                        &file_name,
                        &format!("robot[{i}].address"),
                        &r.address,
                        "the netbook's IPv4 address on the lab network",
                    )
                })?;
                Ok(Robot {
                    id: r.id,
                    address,
                    serial: r.serial.clone(),
                })
            })
            .collect::<Result<Vec<_>, ConfigError>>()?
    } else {
        g.robots
            .iter()
            .map(|r| parse_robot(r))
            .collect::<Result<Vec<_>, _>>()?
    };
    let robots_src = if g.robots.is_empty() {
        file_name.as_str()
    } else {
        "command line"
    };
    check_robots(&robots, robots_src, &chosen, station)?;

    let start = match (&g.start, t.start) {
        (Some(v), _) => {
            let p: Vec<f64> = v
                .split(',')
                .map(|x| x.trim().parse().unwrap_or(f64::NAN))
                .collect();
            if p.len() != 3 || p.iter().any(|x| !x.is_finite()) {
                return Err(bad(
                    "command line",
                    "--start",
                    v,
                    "X,Y,THETA: the front robot's pose (m, m, degrees) in the floor frame",
                ));
            }
            [p[0], p[1], p[2]]
        }
        (None, Some(p)) => {
            if p.iter().any(|x| !x.is_finite()) {
                return Err(bad(
                    &file_name,
                    "start",
                    format!("{p:?}"),
                    "[x, y, theta]: finite numbers (m, m, degrees)",
                ));
            }
            p
        }
        (None, None) => [0.0, 0.0, 0.0],
    };

    let word = |flag: &Option<String>,
                file: &Option<String>,
                name: &str,
                default: &str,
                allowed: &[&str]| {
        let (v, at) = pick_or(flag, file, name, f, default);
        if allowed.contains(&v.as_str()) {
            Ok(v)
        } else {
            Err(at.bad(&v, format!("one of {allowed:?}")))
        }
    };
    let up_axis = word(&g.up_axis, &t.up_axis, "up_axis", "y", &["y", "z"])?;
    let model = word(
        &g.model,
        &t.model,
        "model",
        "create2",
        &["create1", "create2"],
    )?;
    let (multicast, at) = pick_or(&g.multicast, &t.multicast, "multicast", f, "auto");
    if !["auto", ""].contains(&multicast.as_str())
        && !multicast
            .parse::<Ipv4Addr>()
            .is_ok_and(|a| a.is_multicast())
    {
        return Err(at.bad(
            &multicast,
            "\"auto\" (the default: as Motive announces it), a multicast group (224.0.0.0/4), \
             or \"\" for unicast",
        ));
    }
    let (log_dir, at) = pick_or(&g.log_dir, &t.log_dir, "log_dir", f, "/var/log/spfc");
    if log_dir.is_empty() {
        return Err(at.bad(
            "\"\"",
            "a folder: each robot logs to LOG_DIR/robotN (the service's is /var/log/spfc)",
        ));
    }

    let keys = match (&g.keys, &t.keys) {
        (Some(d), _) => Some(("command line", "--keys", d.clone())),
        (None, Some(d)) => {
            let base = g
                .facts
                .as_deref()
                .and_then(Path::parent)
                .unwrap_or(Path::new(""));
            Some((file_name.as_str(), "keys", base.join(d)))
        }
        (None, None) => None,
    };
    if let Some((s, k, d)) = &keys {
        check_keys(d, s, k)?;
    }

    Ok(Facts {
        motive,
        station,
        chosen,
        robots,
        start: (start[0], start[1], start[2].to_radians()),
        up_axis,
        multicast,
        model,
        log_dir,
        keys: keys.map(|k| k.2),
    })
}

fn parse_motive(v: &str) -> Option<SocketAddrV4> {
    v.parse::<SocketAddrV4>().ok().or_else(|| {
        v.parse::<Ipv4Addr>()
            .ok()
            .map(|ip| SocketAddrV4::new(ip, MOTIVE_COMMAND_PORT))
    })
}

/// `--robot ID,NETBOOK_IP,SERIAL`.
fn parse_robot(v: &str) -> Result<Robot, ConfigError> {
    let allowed = "ID,NETBOOK_IP,SERIAL: the agent id, its netbook's IPv4 address and the \
                   Create's serial device on it, e.g. 1,192.168.1.21,/dev/create";
    let mut p = v.splitn(3, ',');
    let (Some(id), Some(ip), Some(serial)) = (p.next(), p.next(), p.next()) else {
        return Err(bad("command line", "--robot", v, allowed));
    };
    let (Ok(id), Ok(address)) = (id.trim().parse::<u32>(), ip.trim().parse::<Ipv4Addr>()) else {
        return Err(bad("command line", "--robot", v, allowed));
    };
    if id == 0 || serial.trim().is_empty() {
        return Err(bad("command line", "--robot", v, allowed));
    }
    Ok(Robot {
        id,
        address,
        serial: serial.trim().to_string(),
    })
}

/// A shipped formation by name, or a formation file (relative to the facts file's folder when
/// the facts file names it).
fn choose(v: &str, at: &At, facts: Option<&Path>) -> Result<Chosen, ConfigError> {
    let (src, key) = (at.src.as_str(), at.key.as_str());
    let names: Vec<&str> = SHIPPED.iter().map(|s| s.0).collect();
    let zero = spfc_wire::Key::new(&[0; spfc_wire::KEY_LEN]);
    if let Some((name, text, scenario)) = SHIPPED.iter().find(|s| s.0 == v) {
        let formation =
            Formation::parse(name, text, zero).map_err(|e| bad(src, key, v, e.to_string()))?;
        if formation.sim_only {
            return Err(bad(
                src,
                key,
                v,
                format!(
                    "a formation whose robots keep apart: {v} is simulation-only (its Creates would touch); use {v}-lab"
                ),
            ));
        }
        let sc: toml::Table = scenario
            .parse()
            .map_err(|e| bad(src, key, v, format!("{e}")))?;
        let controller = sc
            .get("controller")
            .and_then(|c| c.as_table())
            .cloned()
            .unwrap_or_default();
        return Ok(Chosen {
            source: v.to_string(),
            formation,
            controller,
        });
    }
    let p = match facts.and_then(Path::parent) {
        Some(base) if at.src != "command line" => base.join(v),
        _ => PathBuf::from(v),
    };
    let p = p.as_path();
    if Path::new(v).extension().is_none() && p.components().count() == 1 {
        return Err(bad(
            src,
            key,
            v,
            format!(
                "a shipped formation ({}) or a formation file (path.toml)",
                names[..3].join(", ")
            ),
        ));
    }
    let text = std::fs::read_to_string(p).map_err(|e| {
        bad(
            src,
            key,
            v,
            format!(
                "a readable formation file ({e}), or one of {}",
                names[..3].join(", ")
            ),
        )
    })?;
    let formation = Formation::parse(v, &text, zero)?;
    if formation.sim_only {
        return Err(bad(
            src,
            key,
            v,
            "a formation whose robots keep apart (this one says sim_only = true)",
        ));
    }
    let mut controller = toml::Table::new();
    // The Create's own wheel limit (OI spec: ±500 mm/s), as every shipped scenario sets it.
    controller.insert("wheel_speed_max".into(), toml::Value::Float(0.5));
    Ok(Chosen {
        source: v.to_string(),
        formation,
        controller,
    })
}

/// Unique ids and addresses, exactly the formation's agents, the station elsewhere.
fn check_robots(
    robots: &[Robot],
    src: &str,
    chosen: &Chosen,
    station: Ipv4Addr,
) -> Result<(), ConfigError> {
    let key = if src == "command line" {
        "--robot"
    } else {
        "robot"
    };
    let want: Vec<u32> = chosen.formation.members().iter().map(|m| m.id).collect();
    if robots.is_empty() {
        return Err(bad(
            src,
            key,
            "(none)",
            format!(
                "one robot per agent of formation {} (ids {want:?}): --robot ID,NETBOOK_IP,SERIAL or [[robot]] tables",
                chosen.source
            ),
        ));
    }
    let mut ids = BTreeMap::new();
    let mut addrs: BTreeMap<IpAddr, u32> = BTreeMap::new();
    for r in robots {
        if ids.insert(r.id, ()).is_some() {
            return Err(bad(
                src,
                key,
                format!("id {}", r.id),
                "each robot its own agent id: this id is given twice",
            ));
        }
        if let Some(other) = addrs.insert(IpAddr::V4(r.address), r.id) {
            return Err(bad(
                src,
                key,
                format!("{} (robots {other} and {})", r.address, r.id),
                "each robot's netbook its own address: two robots are given the same one",
            ));
        }
        if r.address == station {
            return Err(bad(
                src,
                key,
                format!("{} (robot {})", r.address, r.id),
                "a netbook address other than the station's: the station runs on its own computer",
            ));
        }
    }
    let have: Vec<u32> = ids.keys().copied().collect();
    if have != want {
        let missing: Vec<u32> = want.iter().filter(|i| !have.contains(i)).copied().collect();
        let extra: Vec<u32> = have.iter().filter(|i| !want.contains(i)).copied().collect();
        return Err(bad(
            src,
            key,
            format!("ids {have:?}"),
            format!(
                "the agent ids of formation {} exactly, {want:?} (missing {missing:?}, not in it {extra:?})",
                chosen.source
            ),
        ));
    }
    Ok(())
}

/// Existing lab keys in `dir`: the group key and the station's pair, readable, owner-only
/// secrets, no test keys (the same checks `spfc run` and `spfc station` make).
fn check_keys(dir: &Path, src: &str, key: &str) -> Result<(), ConfigError> {
    let e = |why: String| {
        bad(
            src,
            key,
            dir.display(),
            format!("a folder with this lab's keys from `spfc keygen --formation DIR` ({why})"),
        )
    };
    spfc_config::keys::group_key(&dir.join("formation.key"), false)
        .map_err(|x| e(x.to_string()))?;
    spfc_config::keys::operator_key(&dir.join("station.pub"), false)
        .map_err(|x| e(x.to_string()))?;
    spfc_config::keys::station_key(&dir.join("station.key"), false)
        .map_err(|x| e(x.to_string()))?;
    Ok(())
}
