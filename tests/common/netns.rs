//! Shared by the tests that put spfc's processes on hosts of their own (network namespaces
//! made by `lab_emu::net::NetLab`): a `spfc` command that runs inside a host, the emulated
//! Motive started on the emulator's host, and a child that is killed when dropped.
#![allow(dead_code)]

use crate::common::SPFC;
use lab_emu::net::{Host, ns};
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// Root is needed for namespaces; without it the caller says SKIPPED and passes.
pub fn root() -> bool {
    let r = crate::common::is_root();
    if !r {
        eprintln!("SKIPPED: network namespaces need root");
    }
    r
}

/// `spfc ARGS…` run inside `host`'s namespace (entered between fork and exec: one setns(2)).
pub fn spfc_in(host: &Host) -> Command {
    let file = ns::open(&host.ns).expect("open the host's namespace");
    let mut c = Command::new(SPFC);
    // SAFETY: the closure makes one system call (setns) on an fd opened before the fork.
    unsafe {
        c.pre_exec(move || ns::enter(&file));
    }
    c.stdin(Stdio::null());
    c
}

/// A child process killed (SIGKILL) and reaped when dropped; its stderr lines so far.
pub struct Running {
    pub child: Child,
    lines: mpsc::Receiver<String>,
    pub stderr: Vec<String>,
}

impl Running {
    /// Spawn `cmd` (stderr piped) and wait up to `limit` for a stderr line containing `ready`.
    pub fn until(mut cmd: Command, ready: &str, limit: Duration) -> Running {
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        let err = child.stderr.take().expect("piped stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    return;
                }
            }
        });
        let mut r = Running {
            child,
            lines,
            stderr: Vec::new(),
        };
        let deadline = std::time::Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match r.lines.recv_timeout(left) {
                Ok(l) => {
                    let done = l.contains(ready);
                    r.stderr.push(l);
                    if done {
                        return r;
                    }
                }
                Err(e) => panic!("no {ready:?} within {limit:?} ({e}): {:?}", r.stderr),
            }
        }
    }

    /// Every stderr line so far.
    pub fn stderr(&mut self) -> &[String] {
        while let Ok(l) = self.lines.try_recv() {
            self.stderr.push(l);
        }
        &self.stderr
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `spfc lab-emu` on `host` with Motive bound to the host's address, one Create per start
/// pose (ptys in `pty_dir`), and `extra` flags; returned once it says it is ready.
pub fn motive_on(
    host: &Host,
    starts: &[&str],
    pty_dir: &std::path::Path,
    extra: &[&str],
) -> Running {
    let mut c = spfc_in(host);
    c.args(["lab-emu", "--duration", "120", "--mocap-bind"])
        .arg(host.addr.to_string())
        .arg("--pty-dir")
        .arg(pty_dir);
    for s in starts {
        c.arg(format!("--start={s}"));
    }
    c.args(extra);
    Running::until(c, "lab-emu: ready", Duration::from_secs(15))
}
