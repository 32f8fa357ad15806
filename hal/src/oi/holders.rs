//! Who has a serial port open, from /proc/*/fd: for the operator's messages (`spfc base
//! --stop` names the holder of a busy port). Other users' processes are not readable there
//! without root, so the list can be short.

use std::path::Path;

/// Processes other than this one with `port` open, as (pid, command name), from /proc/*/fd.
pub fn holders(port: &Path) -> Vec<(u32, String)> {
    let Ok(target) = std::fs::canonicalize(port) else {
        return Vec::new();
    };
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == std::process::id() {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == target))
        {
            let comm = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
            out.push((pid, comm.trim().to_string()));
        }
    }
    out
}
