//! Network namespaces through iproute2's `ip` (the names live in /run/netns, as `ip netns`
//! makes them) and `setns(2)` for a thread or a child process to enter one.

use std::fs::File;
use std::io;
use std::os::fd::AsRawFd;
use std::process::Command;

/// Run `ip ARGS…`; an error carries the command line and what `ip` printed.
pub fn ip(args: &[&str]) -> io::Result<()> {
    let out = Command::new("ip").args(args).output().map_err(|e| {
        io::Error::new(
            e.kind(),
            format!("cannot run `ip` (Debian package iproute2): {e}"),
        )
    })?;
    if out.status.success() {
        Ok(())
    } else {
        Err(io::Error::other(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        )))
    }
}

/// An open handle on a named namespace, for `setns`.
pub fn open(name: &str) -> io::Result<File> {
    File::open(format!("/run/netns/{name}"))
        .map_err(|e| io::Error::new(e.kind(), format!("/run/netns/{name}: {e}")))
}

/// Move the calling thread into the namespace `ns` (only this thread: CLONE_NEWNET is
/// per-thread). Also safe between fork and exec: one system call.
pub fn enter(ns: &File) -> io::Result<()> {
    // SAFETY: setns(2) on an fd we hold open; no memory is touched.
    if unsafe { libc::setns(ns.as_raw_fd(), libc::CLONE_NEWNET) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Run `f` on a new thread inside namespace `name` and return its result: sockets and TAP
/// devices it creates belong to that namespace, whatever thread uses them afterwards.
pub fn within<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> io::Result<T> + Send + 'static,
) -> io::Result<T> {
    let ns = open(name)?;
    std::thread::spawn(move || {
        enter(&ns)?;
        f()
    })
    .join()
    .map_err(|_| io::Error::other("namespace thread panicked"))?
}

/// Names of the existing namespaces: the files `ip netns add` makes in /run/netns.
pub fn list() -> Vec<String> {
    std::fs::read_dir("/run/netns")
        .map(|d| {
            d.filter_map(|e| e.ok()?.file_name().into_string().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// The pid in a name this crate made (`spfc<pid>x<k>-…`), if it is one.
pub fn owner_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix("spfc")?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    if digits.is_empty() || !rest[digits.len()..].starts_with('x') {
        return None;
    }
    digits.parse().ok()
}

/// Delete namespaces left by emulated labs whose process is gone (killed with SIGKILL, so
/// its clean-up never ran). Returns the names removed.
pub fn sweep_stale() -> Vec<String> {
    let mut gone = Vec::new();
    for n in list() {
        if let Some(pid) = owner_pid(&n)
            && !std::path::Path::new(&format!("/proc/{pid}")).exists()
            && ip(&["netns", "del", &n]).is_ok()
        {
            gone.push(n);
        }
    }
    gone
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owner_pid_reads_only_our_names() {
        assert_eq!(owner_pid("spfc1234x0-br"), Some(1234));
        assert_eq!(owner_pid("spfc1234x12-a3"), Some(1234));
        assert_eq!(owner_pid("spfcx0-br"), None);
        assert_eq!(owner_pid("spfc12-br"), None);
        assert_eq!(owner_pid("other"), None);
    }
}
