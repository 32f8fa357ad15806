//! `spfc check DIR`: a lab folder as a whole (what `spfc lab init` writes, or one made by
//! hand): one formation file; every agent file of the folder in it and every agent of it with
//! a file; unique ids and addresses; the station's address; the key files readable, secrets
//! owner-only; the same Motive settings in every agent file. Each problem is one line naming
//! the file, the key and the fix; all of them are reported, not only the first.

use spfc_config::{self as config, AgentConfig};
use spfc_core::formation::{BodyRef, Formation};
use std::collections::BTreeMap;
use std::net::IpAddr;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// What a folder check found: problems (the exit code) and advice.
#[derive(Debug, Default)]
pub struct Report {
    pub errors: Vec<String>,
    pub warnings: Vec<String>,
    /// The one-line summary when there is no error.
    pub summary: String,
}

fn toml_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: cannot read the folder ({e})", dir.display()))?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml") && p.is_file())
        .collect();
    v.sort();
    Ok(v)
}

/// Check the lab folder `dir`.
pub fn check(dir: &Path) -> Report {
    let mut r = Report::default();
    let files = match toml_files(dir) {
        Ok(f) => f,
        Err(e) => {
            r.errors.push(e);
            return r;
        }
    };
    let mut formations = Vec::new();
    let mut agents = Vec::new();
    for f in &files {
        let text = match std::fs::read_to_string(f) {
            Ok(t) => t,
            Err(e) => {
                r.errors.push(format!(
                    "{}: (file) = : readable by this user ({e}); for the service: \
                     `sudo chgrp spfc {0} && sudo chmod 640 {0}`",
                    f.display()
                ));
                continue;
            }
        };
        match super::kind(f, &text) {
            Ok(super::Kind::Formation) => formations.push(f.clone()),
            Ok(super::Kind::Agent) => agents.push(f.clone()),
            // Scenarios and other TOML files may sit in a lab folder.
            Ok(super::Kind::Scenario) | Err(_) => {}
        }
    }
    let formation_file = match formations.as_slice() {
        [one] => one.clone(),
        [] => {
            r.errors.push(format!(
                "{}: (folder) = : one formation file ([agents.N] tables; `spfc lab init {0}` writes formation.toml)",
                dir.display()
            ));
            return r;
        }
        many => {
            r.errors.push(format!(
                "{}: (folder) = {}: one formation file per lab folder; move the others out",
                dir.display(),
                many.iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            return r;
        }
    };
    // The group key and station.pub: read, mode 0600 for the secret, no test keys (as the
    // agents read them).
    let fm = match config::read_formation(&formation_file) {
        Ok(fm) => fm,
        Err(e) => {
            r.errors.push(e.to_string());
            return r;
        }
    };
    check_formation(&fm, &mut r);
    check_station_key(&fm, &mut r);
    let mut loaded = Vec::new();
    for f in &agents {
        match config::load(f) {
            Ok(c) => loaded.push(c),
            Err(e) => r.errors.push(e.to_string()),
        }
    }
    check_agents(&fm, &formation_file, &loaded, &mut r);
    check_mocap(&loaded, &mut r);
    if r.errors.is_empty() {
        r.summary = format!(
            "ok (lab folder: formation {:?} of {} agents, {} agent files, station {})",
            fm.name,
            fm.members().len(),
            loaded.len(),
            fm.station.map_or("none".into(), |s| s.to_string())
        );
    }
    r
}

/// A station address that is no agent's (the formation's own validation has made the agents'
/// addresses distinct).
fn check_formation(fm: &Formation, r: &mut Report) {
    match fm.station {
        None => r.errors.push(format!(
            "{}: station = (missing): the station computer's address, e.g. station = \"192.168.1.5:7200\" \
             (the agents report there; `spfc station` must run on that computer)",
            fm.file
        )),
        Some(st) => {
            if let Some(m) = fm.members().iter().find(|m| m.address == st) {
                r.errors.push(format!(
                    "{}: station = \"{st}\": agent {} listens there; the station needs an address of its own",
                    fm.file, m.id
                ));
            }
            if st.ip().is_loopback() && fm.members().iter().any(|m| !m.address.ip().is_loopback()) {
                r.errors.push(format!(
                    "{}: station = \"{st}\": loopback, but the agents are on the lab network; give the station computer's lab address",
                    fm.file
                ));
            }
        }
    }
}

/// The station's secret, if it is in the folder, must be owner-only; if it is not, say where
/// it must be.
fn check_station_key(fm: &Formation, r: &mut Report) {
    let secret = fm.station_key_file.with_extension("key");
    match std::fs::metadata(&secret) {
        Ok(md) => {
            let mode = md.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                r.errors.push(format!(
                    "{}: mode {mode:03o}: the station's secret key must be readable by its owner only; run `chmod 600 {0}`",
                    secret.display()
                ));
            } else if let Err(e) = spfc_config::keys::station_key(&secret, fm.test_keys) {
                r.errors.push(format!("{}: {e}", secret.display()));
            }
        }
        Err(_) => r.warnings.push(format!(
            "{}: not here: fine on a netbook; the station's computer needs it (`spfc keygen` wrote it beside station.pub)",
            secret.display()
        )),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

fn body_of(c: &AgentConfig) -> BodyRef {
    c.agent
        .rigid_body
        .clone()
        .unwrap_or(BodyRef::Id(c.agent.id as i32))
}

fn show(b: &BodyRef) -> String {
    match b {
        BodyRef::Id(i) => i.to_string(),
        BodyRef::Name(n) => format!("{n:?}"),
    }
}

/// Every agent file names this formation, ids unique, every agent with a file, the rigid
/// bodies and the netbook addresses agreeing with the formation's.
fn check_agents(fm: &Formation, formation_file: &Path, cs: &[AgentConfig], r: &mut Report) {
    let mut by_id: BTreeMap<u32, &AgentConfig> = BTreeMap::new();
    for c in cs {
        let Some(sec) = &c.formation else {
            r.errors.push(format!(
                "{}: formation.file = (missing): this lab's formation, [formation] file = \"{}\"",
                c.source_file,
                formation_file
                    .file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned())
            ));
            continue;
        };
        if !same_file(&c.resolve(&sec.file), formation_file) {
            r.errors.push(format!(
                "{}: formation.file = {:?}: the folder's formation, {}",
                c.source_file,
                sec.file,
                formation_file.display()
            ));
        }
        if let Some(other) = by_id.insert(c.agent.id, c) {
            r.errors.push(format!(
                "{}: agent.id = {}: {} is agent {} too; each robot its own id",
                c.source_file, c.agent.id, other.source_file, c.agent.id
            ));
            continue;
        }
        let Some(m) = fm.member(c.agent.id) else {
            r.errors.push(format!(
                "{}: agent.id = {}: not an agent of formation {:?} ({}); use one of {:?} or add [agents.{}] there",
                c.source_file,
                c.agent.id,
                fm.name,
                fm.file,
                fm.members().iter().map(|m| m.id).collect::<Vec<_>>(),
                c.agent.id
            ));
            continue;
        };
        let here = body_of(c);
        let there = m.rigid_body.clone().unwrap_or(BodyRef::Id(m.id as i32));
        if here != there {
            r.errors.push(format!(
                "{}: agent.rigid_body = {}: the formation's agents.{}.rigid_body is {}; name the same Motive body in both",
                c.source_file,
                show(&here),
                m.id,
                show(&there)
            ));
        }
        let iface = c.mocap.interface.parse::<IpAddr>().ok();
        if iface.is_some_and(|i| i != m.address.ip()) && !m.address.ip().is_unspecified() {
            r.warnings.push(format!(
                "{}: mocap.interface = {:?}: not the agent's address in {} ({}); fine only if this netbook reaches Motive on another network",
                c.source_file,
                c.mocap.interface,
                fm.file,
                m.address.ip()
            ));
        }
    }
    for m in fm.members() {
        if !by_id.contains_key(&m.id) {
            r.errors.push(format!(
                "{}: agents.{} = (no agent file): an agent file with [agent] id = {} in this folder (`spfc lab init` writes robot{}.toml)",
                fm.file, m.id, m.id, m.id
            ));
        }
    }
}

/// The same Motive in every agent file: server, group, data port, up axis, NatNet version.
fn check_mocap(cs: &[AgentConfig], r: &mut Report) {
    let Some(first) = cs.first() else { return };
    let fields = |c: &AgentConfig| -> [(&'static str, String); 5] {
        [
            ("mocap.server", format!("{:?}", c.mocap.server)),
            ("mocap.multicast", format!("{:?}", c.mocap.multicast)),
            ("mocap.data_port", format!("{:?}", c.mocap.data_port)),
            (
                "mocap.up_axis",
                format!("{:?}", c.mocap.up_axis).to_lowercase(),
            ),
            (
                "mocap.natnet_version",
                format!("{:?}", c.mocap.natnet_version),
            ),
        ]
    };
    let want = fields(first);
    for c in &cs[1..] {
        for ((k, v), (_, w)) in fields(c).iter().zip(&want) {
            if v != w {
                r.errors.push(format!(
                    "{}: {k} = {v}: {} says {w}; one Motive for the whole lab, the same in every agent file",
                    c.source_file, first.source_file
                ));
            }
        }
    }
}
