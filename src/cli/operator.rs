//! The operator's station: `spfc keygen`, `spfc stop`, `spfc resume`, and the
//! signing and numbering that `spfc plan --send` shares with them.
//!
//! The station holds the formation's Ed25519 secret key (mode 0600; by default the formation's
//! `station_key` file with the extension `.key`: `station.pub` → `station.key`) and its
//! command number (the same path with `.number`), which it raises and persists before every plan or
//! command it sends. Agents hold only the public half (`station.pub`).

use spfc_core::formation::Formation;
use spfc_core::formation::operator::COMMAND_REPEAT_S;
use spfc_lab::operator::{Station, random_key, send_command};
use spfc_wire::command::Command;
use spfc_wire::{self as peer, KEY_LEN, StationKey};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The formation file and its station's signing key, as every operator command needs them;
/// a problem is a usage error (exit 2) naming the file and key.
pub fn load_with_station(
    formation: &Path,
    station_key: Option<&Path>,
) -> Result<(Formation, Station), ExitCode> {
    let f = spfc_config::read_formation(formation).map_err(super::usage_error)?;
    let station = Station::for_formation(&f, station_key).map_err(super::usage_error)?;
    Ok((f, station))
}

#[derive(clap::Args, Debug)]
pub struct CommandArgs {
    /// The formation file (every agent's address, the station's public key).
    #[arg(long, value_name = "FILE")]
    pub formation: PathBuf,
    /// The station's secret key. Default: the formation's station_key file with `.key`.
    #[arg(long, value_name = "FILE")]
    pub station_key: Option<PathBuf>,
    /// `spfc stop` only: sign with this stop key (the secret half of one of the formation's
    /// stop_keys) instead of the station's key.
    #[arg(long, value_name = "FILE", conflicts_with = "station_key")]
    pub stop_key: Option<PathBuf>,
}

/// What `spfc stop` / `spfc resume` say once the command is sent (`what`: "stop-all 17"…), or
/// the error (exit 1).
fn said(f: &Formation, sent: Result<String, String>, tail: &str) -> ExitCode {
    match sent {
        Ok(what) => {
            eprintln!(
                "{what} sent to the {} agents of formation {:?}, repeated for \
                 {COMMAND_REPEAT_S} s{tail}",
                f.members().len(),
                f.name
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// `spfc stop --stop-key FILE`: a stop-all signed with a stop key.
fn stop_with_key(formation: &Path, file: &Path) -> ExitCode {
    let f = match spfc_config::read_formation(formation) {
        Ok(f) => f,
        Err(e) => return super::usage_error(e),
    };
    let key = match spfc_lab::operator::stop_key_for(&f, file) {
        Ok(k) => k,
        Err(e) => return super::usage_error(e),
    };
    let sent = spfc_lab::operator::send_stop_with(&f, &key, COMMAND_REPEAT_S)
        .map(|_| format!("stop-all signed with the stop key {}", file.display()));
    said(&f, sent, "; the station resumes")
}

/// `spfc stop` / `spfc resume`.
pub fn run_command(a: CommandArgs, cmd: Command) -> ExitCode {
    if let Some(file) = &a.stop_key {
        if cmd != Command::StopAll {
            return super::usage_error(format!(
                "--stop-key {}: a stop key can only stop; resume with the station's key \
                 (--station-key, or the formation's station_key file with .key)",
                file.display()
            ));
        }
        return stop_with_key(&a.formation, file);
    }
    let (f, station) = match load_with_station(&a.formation, a.station_key.as_deref()) {
        Ok(v) => v,
        Err(code) => return code,
    };
    let name = match cmd {
        Command::StopAll => "stop-all",
        Command::Resume => "resume",
        Command::Heartbeat => "heartbeat",
    };
    let sent =
        send_command(&f, &station, cmd, COMMAND_REPEAT_S).map(|(n, _)| format!("{name} {n}"));
    said(&f, sent, "")
}

#[derive(clap::Args, Debug)]
pub struct KeygenArgs {
    /// Folder of the formation file: writes formation.key (group key), station.key (the
    /// station's secret) and station.pub there.
    #[arg(long, value_name = "DIR")]
    pub formation: PathBuf,
    /// Replace keys that are already there.
    #[arg(long)]
    pub force: bool,
    /// Write only a stop key pair, NAME.key (secret) and NAME.pub, for a tool that may stop
    /// the formation and nothing else (`spfc-bridge --stop-key`); list NAME.pub in the
    /// formation's stop_keys.
    #[arg(long, value_name = "NAME")]
    pub stop_key: Option<String>,
}

fn write_key(file: &Path, bytes: &[u8; KEY_LEN], mode: u32, force: bool) -> Result<(), String> {
    let mut o = std::fs::OpenOptions::new();
    o.write(true).mode(mode);
    if force {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    let mut f = o.open(file).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            format!("{} exists; pass --force to replace it", file.display())
        } else {
            format!("{}: {e}", file.display())
        }
    })?;
    // `mode` applies to new files only: set it on a replaced one too.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(file, std::fs::Permissions::from_mode(mode))
        .map_err(|e| format!("{}: {e}", file.display()))?;
    writeln!(f, "{}", peer::to_hex32(bytes)).map_err(|e| format!("{}: {e}", file.display()))
}

/// Write `keys` (file, bytes, mode) into `dir`, none of them if any exists without `force`.
fn write_keys(
    dir: &Path,
    keys: &[(&PathBuf, &[u8; KEY_LEN], u32)],
    force: bool,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    if !force && let Some((f, _, _)) = keys.iter().find(|(f, _, _)| f.exists()) {
        return Err(format!(
            "{} exists; pass --force to replace it",
            f.display()
        ));
    }
    for (f, bytes, mode) in keys {
        write_key(f, bytes, *mode, force)?;
    }
    Ok(())
}

/// Write the three key files into `dir`; returns their paths.
pub fn keygen(dir: &Path, force: bool) -> Result<[PathBuf; 3], String> {
    let group = random_key()?;
    let seed = random_key()?;
    let public = StationKey::from_seed(&seed).public().to_bytes();
    let files = [
        dir.join("formation.key"),
        dir.join("station.key"),
        dir.join("station.pub"),
    ];
    let keys = [
        (&files[0], &group, 0o600),
        (&files[1], &seed, 0o600),
        (&files[2], &public, 0o644),
    ];
    write_keys(dir, &keys, force)?;
    Ok(files)
}

/// Write a stop key pair `NAME.key` (0600) and `NAME.pub` into `dir`; returns their paths.
pub fn stop_keygen(dir: &Path, name: &str, force: bool) -> Result<[PathBuf; 2], String> {
    if name.is_empty()
        || !name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_".contains(&b))
    {
        return Err(format!(
            "--stop-key {name:?}: a file name of letters, digits, '-' and '_' (e.g. bridge-stop)"
        ));
    }
    let seed = random_key()?;
    let public = StationKey::from_seed(&seed).public().to_bytes();
    let files = [
        dir.join(format!("{name}.key")),
        dir.join(format!("{name}.pub")),
    ];
    write_keys(
        dir,
        &[(&files[0], &seed, 0o600), (&files[1], &public, 0o644)],
        force,
    )?;
    Ok(files)
}

pub fn run_keygen(a: KeygenArgs) -> ExitCode {
    if let Some(name) = &a.stop_key {
        return match stop_keygen(&a.formation, name, a.force) {
            Ok([s, p]) => {
                eprintln!(
                    "wrote {} (stop key secret: the tool that may stop, e.g. spfc-bridge \
                     --stop-key) and {} (public); add stop_keys = [\"{name}.pub\"] to the \
                     formation file and give it to every agent",
                    s.display(),
                    p.display()
                );
                ExitCode::SUCCESS
            }
            Err(e) => super::usage_error(e),
        };
    }
    match keygen(&a.formation, a.force) {
        Ok([g, s, p]) => {
            eprintln!(
                "wrote {} (group key: every agent's netbook), {} (station secret: the \
                 operator's station only) and {} (public: every agent); the formation file \
                 needs key_file = \"formation.key\" and station_key = \"station.pub\"",
                g.display(),
                s.display(),
                p.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => super::usage_error(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn keygen_writes_fresh_keys_with_owner_only_secrets_and_never_overwrites() {
        let d = std::env::temp_dir().join(format!("spfc-keygen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let [g, s, p] = keygen(&d, false).unwrap();
        let mode = |f: &Path| std::fs::metadata(f).unwrap().permissions().mode() & 0o777;
        assert_eq!((mode(&g), mode(&s), mode(&p)), (0o600, 0o600, 0o644));
        // The lab loader takes them (not test keys, right modes), and they pair up.
        use spfc_config::keys;
        let group = keys::group_key(&g, false).unwrap();
        let station = keys::station_key(&s, false).unwrap();
        assert_eq!(keys::operator_key(&p, false).unwrap(), station.public());
        assert_ne!(group.tag(b"x"), peer::Key::new(&[0; 32]).tag(b"x"));
        let before = std::fs::read_to_string(&s).unwrap();
        assert!(
            keygen(&d, false)
                .unwrap_err()
                .contains("exists; pass --force")
        );
        assert_eq!(std::fs::read_to_string(&s).unwrap(), before);
        keygen(&d, true).unwrap();
        assert_ne!(std::fs::read_to_string(&s).unwrap(), before);
        // A stop key pair beside them: its own key, the same modes, never overwritten.
        let [ss, sp] = stop_keygen(&d, "bridge-stop", false).unwrap();
        assert_eq!((mode(&ss), mode(&sp)), (0o600, 0o644));
        let stop = keys::station_key(&ss, false).unwrap();
        assert_eq!(keys::operator_key(&sp, false).unwrap(), stop.public());
        assert_ne!(
            stop.public(),
            keys::station_key(&s, false).unwrap().public()
        );
        assert!(
            stop_keygen(&d, "bridge-stop", false)
                .unwrap_err()
                .contains("exists")
        );
        assert!(
            stop_keygen(&d, "../x", false)
                .unwrap_err()
                .contains("letters, digits")
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
