//! `spfc lab init DIR`: a lab folder from the lab's facts (Motive's address, the station's,
//! each robot's id, netbook address and serial device, a formation): the formation file with
//! the real addresses and fresh keys, one agent file per robot, the station's command and the
//! placement sheet. Every fact is checked before anything is written; the files are written
//! into a scratch folder beside DIR and moved in only once all of them are there.

pub mod facts;
pub mod render;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Write a lab folder (formation, keys, agent files, station command, placement sheet)
    /// from the lab's facts.
    Init(InitArgs),
}

#[derive(clap::Args, Debug)]
pub struct InitArgs {
    /// The lab folder to write (created; an existing non-empty one needs --force).
    pub dir: PathBuf,
    /// A facts file (TOML: motive, station, formation, start, up_axis, multicast, model,
    /// log_dir, keys, and one `[[robot]]` table per robot with id, address, serial). Flags
    /// override its keys; --robot flags replace its robots.
    #[arg(long, value_name = "FILE")]
    pub facts: Option<PathBuf>,
    /// Motive's address (IP, or IP:PORT; port 1510 by default).
    #[arg(long, value_name = "IP")]
    pub motive: Option<String>,
    /// The station computer's address (the agents report to IP:7200).
    #[arg(long, value_name = "IP")]
    pub station: Option<String>,
    /// One robot: agent id, its netbook's address, the Create's serial device there
    /// (repeat for each robot).
    #[arg(long, value_name = "ID,NETBOOK_IP,SERIAL")]
    pub robot: Vec<String>,
    /// The formation: a shipped one (triangle, six-lab, twelve-lab) or a formation file.
    /// Default triangle.
    #[arg(long, value_name = "NAME|FILE")]
    pub formation: Option<String>,
    /// The front robot's pose before the first Go, floor frame (m, m, degrees). Default 0,0,0.
    #[arg(long, value_name = "X,Y,THETA", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Motive's up axis (y, Motive's default, or z).
    #[arg(long, value_name = "AXIS")]
    pub up_axis: Option<String>,
    /// Motive's multicast group, or "" for unicast. Default: as Motive announces it.
    #[arg(long, value_name = "IP")]
    pub multicast: Option<String>,
    /// The robots' model (create1 or create2). Default create2.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<String>,
    /// Where each robot logs (LOG_DIR/robotN). Default /var/log/spfc, the service's.
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<String>,
    /// Reuse this lab's keys from a folder (formation.key, station.key, station.pub) instead
    /// of making fresh ones.
    #[arg(long, value_name = "DIR")]
    pub keys: Option<PathBuf>,
    /// Write into an existing non-empty DIR (files of the same names are replaced).
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: Args) -> ExitCode {
    match a.command {
        Command::Init(a) => match init(&a) {
            Ok(files) => {
                for f in &files {
                    println!("{}", f.display());
                }
                eprintln!(
                    "spfc lab init: wrote {} files into {}; next: `spfc check {}`, then README.md there \
                     says which file goes to which computer",
                    files.len(),
                    a.dir.display(),
                    a.dir.display()
                );
                ExitCode::SUCCESS
            }
            Err(e) => super::usage_error(e),
        },
    }
}

/// Check the facts and write the lab folder; returns the files written (in DIR).
pub fn init(a: &InitArgs) -> Result<Vec<PathBuf>, String> {
    let given = facts::Given {
        facts: a.facts.clone(),
        motive: a.motive.clone(),
        station: a.station.clone(),
        formation: a.formation.clone(),
        robots: a.robot.clone(),
        start: a.start.clone(),
        up_axis: a.up_axis.clone(),
        multicast: a.multicast.clone(),
        model: a.model.clone(),
        log_dir: a.log_dir.clone(),
        keys: a.keys.clone(),
    };
    let f = facts::read(&given).map_err(|e| e.to_string())?;
    check_target(&a.dir, a.force)?;
    let parent = match a.dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = a
        .dir
        .file_name()
        .map_or_else(|| "lab".into(), |n| n.to_string_lossy().into_owned());
    let scratch = parent.join(format!(".{name}.lab-init-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let written = write_all(&f, &scratch);
    let moved = written.and_then(|names| move_in(&scratch, &a.dir, &names));
    let _ = std::fs::remove_dir_all(&scratch);
    moved
}

/// DIR may be new or empty; a non-empty one needs `--force`.
fn check_target(dir: &Path, force: bool) -> Result<(), String> {
    match std::fs::read_dir(dir) {
        Ok(mut entries) => {
            if entries.next().is_some() && !force {
                return Err(format!(
                    "{}: the lab folder exists and is not empty; pass --force to write into it \
                     (its formation, keys and agent files are replaced), or name a new folder",
                    dir.display()
                ));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => Err(format!(
            "{}: is a file, not a folder; name a folder for the lab",
            dir.display()
        )),
        Err(e) => Err(format!("{}: {e}", dir.display())),
    }
}

/// Every file of the lab folder into `dir` (a fresh scratch folder); returns their names.
fn write_all(f: &facts::Facts, dir: &Path) -> Result<Vec<String>, String> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let put = |name: &str, text: &str, mode: u32| -> Result<String, String> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode))
            .map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(name.to_string())
    };
    let mut names = Vec::new();
    match &f.keys {
        None => {
            super::operator::keygen(dir, false)?;
        }
        Some(src) => {
            for (k, mode) in [
                ("formation.key", 0o600),
                ("station.key", 0o600),
                ("station.pub", 0o644),
            ] {
                let text = std::fs::read_to_string(src.join(k))
                    .map_err(|e| format!("{}: {e}", src.join(k).display()))?;
                put(k, &text, mode)?;
            }
        }
    }
    names.extend(["formation.key", "station.key", "station.pub"].map(String::from));
    let formation = render::formation(f);
    // What `spfc run` will read must parse: the shape and graph were checked, the addresses
    // are new.
    spfc_core::formation::Formation::parse(
        "formation.toml",
        &formation,
        spfc_wire::Key::new(&[0; 32]),
    )
    .map_err(|e| format!("spfc lab init wrote a formation it cannot read (a bug): {e}"))?;
    names.push(put("formation.toml", &formation, 0o644)?);
    for m in f.chosen.formation.members() {
        names.push(put(
            &format!("{}.toml", render::agent_name(m.id)),
            &render::agent(f, m),
            0o644,
        )?);
    }
    names.push(put("station.sh", &render::station(f), 0o755)?);
    let slots = render::slots(f);
    names.push(put("placement.md", &render::placement(f, &slots), 0o644)?);
    names.push(put("placement.csv", &render::placement_csv(&slots), 0o644)?);
    names.push(put("README.md", &render::readme(f), 0o644)?);
    let marks: Vec<_> = slots
        .iter()
        .map(|s| spfc_lab::plots::SlotMark {
            id: s.id,
            x: s.x,
            y: s.y,
            theta: s.theta,
        })
        .collect();
    let axes = if f.up_axis == "z" {
        "x = Motive x, y = Motive y"
    } else {
        "x = Motive x, y = −Motive z"
    };
    spfc_lab::plots::write_placement(
        &dir.join("placement.png"),
        &format!(
            "{}: start slots before the first Go",
            f.chosen.formation.name
        ),
        axes,
        &marks,
        f.chosen.formation.footprint,
    )
    .map_err(|e| e.to_string())?;
    names.push("placement.png".into());
    Ok(names)
}

/// Move the finished files from `scratch` into `dir` (created if need be).
fn move_in(scratch: &Path, dir: &Path, names: &[String]) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    names
        .iter()
        .map(|n| {
            let to = dir.join(n);
            std::fs::rename(scratch.join(n), &to).map_err(|e| format!("{}: {e}", to.display()))?;
            Ok(to)
        })
        .collect()
}
