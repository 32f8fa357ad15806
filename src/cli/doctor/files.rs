//! Files the executive writes or guards: the log folder's space, the key file's mode.

use super::Check;
use super::serial::user_name;
use spfc_config::AgentConfig;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Free space the log folder needs (bytes). Measured: a 10 s `spfc run` (period 0.1 s) wrote
/// 11.4 kB of telemetry.csv and 10.2 kB of latency.hlog, 2.2 kB/s or ~62 MB in an 8-hour lab
/// day; 100 MiB is about 13 hours of running.
const MIN_LOG_FREE: u64 = 100 << 20;

pub(super) fn log_disk(cfg: &AgentConfig) -> Check {
    const C: &str = "log folder";
    let dir = Path::new(&cfg.log.dir);
    // As the executive does: relative to the working directory (the unit's is /var/log/spfc/NAME).
    let full = std::env::current_dir()
        .map(|d| d.join(dir))
        .unwrap_or(dir.to_path_buf());
    let Some(existing) = full.ancestors().find(|a| a.exists()) else {
        return Check::fail(
            C,
            format!("{}: no such folder", full.display()),
            "create it",
        );
    };
    let Ok(c) = std::ffi::CString::new(existing.as_os_str().as_encoded_bytes()) else {
        return Check::fail(C, "NUL in log.dir", "fix log.dir");
    };
    // SAFETY: valid C string; statvfs writes the struct we pass.
    let (writable, free) = unsafe {
        let mut s: libc::statvfs = std::mem::zeroed();
        let free = if libc::statvfs(c.as_ptr(), &mut s) == 0 {
            s.f_bavail as u64 * s.f_frsize as u64
        } else {
            0
        };
        (libc::access(c.as_ptr(), libc::W_OK) == 0, free)
    };
    let mib = free >> 20;
    let what = if existing == full {
        full.display().to_string()
    } else {
        format!(
            "{} (to be created in {})",
            full.display(),
            existing.display()
        )
    };
    if !writable {
        Check::fail(
            C,
            format!("{what} not writable by {}", user_name()),
            format!(
                "sudo chown {} {}, or set log.dir to a folder it owns",
                user_name(),
                existing.display()
            ),
        )
    } else if free < MIN_LOG_FREE {
        Check::fail(
            C,
            format!("{what}: {mib} MiB free, needs {} MiB", MIN_LOG_FREE >> 20),
            "delete old runs' logs (telemetry.csv, latency.hlog) or move log.dir",
        )
    } else {
        Check::ok(C, format!("{what} writable, {mib} MiB free"))
    }
}

/// The formation's key file, from the formation table's `key_file` (relative to it).
pub(super) fn key_path(cfg: &AgentConfig) -> Option<PathBuf> {
    let f = cfg.resolve(&cfg.formation.as_ref()?.file);
    let v: toml::Table = std::fs::read_to_string(&f).ok()?.parse().ok()?;
    let k = v.get("key_file")?.as_str()?;
    Some(f.parent().unwrap_or(Path::new("")).join(k))
}

pub(super) fn key_file(cfg: &AgentConfig) -> Check {
    const C: &str = "key file";
    if cfg.formation.is_none() {
        return Check::ok(C, "no [formation]: no key");
    }
    let Some(k) = key_path(cfg) else {
        return Check::fail(
            C,
            "formation has no key_file",
            "set key_file in the formation",
        );
    };
    let Ok(meta) = std::fs::metadata(&k) else {
        return Check::fail(C, format!("{}: unreadable", k.display()), "restore it");
    };
    let mode = meta.mode() & 0o777;
    // Anyone who can read the key can forge consensus messages: owner only, the rule
    // `spfc run` enforces when it loads the key (formation::keys).
    if mode & 0o077 != 0 {
        Check::fail(
            C,
            format!(
                "{} is mode {mode:o} (readable by group or others)",
                k.display()
            ),
            format!("chmod 600 {}", k.display()),
        )
    } else {
        Check::ok(C, format!("{} mode {mode:o}", k.display()))
    }
}
