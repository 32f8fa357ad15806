//! `spfc doctor` against the emulated lab (Creates on real pseudo-terminals, a NatNet stream on
//! loopback): a good agent file passes; each fault the issue names fails with its cause named
//! in the failing check. The "not writable" and "no rtprio" faults are made for real in the
//! child before exec: a non-root uid (when the test runs as root, as CI does) or a read-only
//! port (otherwise), and RLIMIT_RTPRIO 0 without CAP_SYS_NICE.

mod common;

use common::*;
use serde_json::Value;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n";

/// Run `spfc doctor --json --wait 1.5 --config CFG`, with `pre` run in the child before exec.
/// Returns the exit code and the report; bounded to 20 s.
fn doctor(cfg: &Path, pre: Option<fn() -> std::io::Result<()>>) -> (i32, Value) {
    let mut cmd = Command::new(SPFC);
    cmd.args(["doctor", "--json", "--wait", "1.5", "--config"])
        .arg(cfg)
        .stdout(std::process::Stdio::piped());
    if let Some(f) = pre {
        // SAFETY: `f` only makes async-signal-safe system calls (setrlimit, prctl, set*id).
        unsafe { cmd.pre_exec(f) };
    }
    let t0 = Instant::now();
    let mut child = cmd.spawn().unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(20), "spfc doctor");
    let mut text = String::new();
    use std::io::Read;
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    eprintln!("doctor took {:.2} s: {text}", t0.elapsed().as_secs_f64());
    let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text:?}"));
    (st.code().unwrap_or(-1), v)
}

/// The named check of a report.
fn check<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == name)
        .unwrap_or_else(|| panic!("no check {name:?} in {report}"))
}

/// The report failed exactly because of `name`: exit 1, `name` failed with `cause` in its
/// detail and a fix, and no other required check failed.
fn fails_only_on(code: i32, report: &Value, name: &str, cause: &str) {
    assert_eq!(code, 1, "{report}");
    assert_eq!(report["ok"], false);
    let c = check(report, name);
    assert_eq!(c["status"], "fail", "{c}");
    assert!(
        c["detail"].as_str().unwrap().contains(cause),
        "{name}: {:?} does not name {cause:?}",
        c["detail"]
    );
    assert!(c["fix"].as_str().is_some_and(|f| !f.is_empty()), "{c}");
    for other in report["checks"].as_array().unwrap() {
        if other["check"] != name && other["required"] == true {
            assert_ne!(other["status"], "fail", "also failed: {other}");
        }
    }
}

#[test]
fn good_config_passes_and_leaves_the_robot_stopped() {
    let lab = Lab::start("doc-good", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[threads]\npriority = 10\nmlockall = true\n");
    let (code, r) = doctor(&cfg, None);
    assert_eq!(code, 0, "{r}");
    assert_eq!(r["ok"], true);
    for name in [
        "config",
        "serial port",
        "mocap interface",
        "robot",
        "mocap stream",
        "real-time priority",
        "memory lock",
        "log folder",
    ] {
        assert_eq!(check(&r, name)["status"], "ok", "{}", check(&r, name));
    }
    assert!(
        check(&r, "mocap stream")["detail"]
            .as_str()
            .unwrap()
            .contains("rigid body 1 tracked")
    );
    // The agent file names no interface: the route to Motive gives it, and the check says so.
    let iface = check(&r, "mocap interface")["detail"].as_str().unwrap();
    assert!(
        iface.starts_with("127.0.0.1 is lo (auto: the route to 127.0.0.1:"),
        "{iface}"
    );
    // The robot check started the robot and must have left it as `spfc base` does.
    std::thread::sleep(Duration::from_millis(300));
    let end = *lab.truth().last().unwrap();
    assert!(end.mode <= 1, "left in mode {}", end.mode);
    assert_eq!(end.cmd, [0.0, 0.0]);
    // Text mode: one line per check with its mark, then the verdict.
    let out = Command::new(SPFC)
        .args(["doctor", "--wait", "1.5", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("✓ robot: create2 answers"))
    );
    assert!(text.lines().last().unwrap().starts_with("ready: 0 failed"));
}

#[test]
fn missing_port_fails_naming_the_device() {
    let lab = Lab::start("doc-noport", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("/create1\"", "/create9\"");
    std::fs::write(&cfg, text).unwrap();
    let (code, r) = doctor(&cfg, None);
    fails_only_on(
        code,
        &r,
        "serial port",
        "create9: No such file or directory",
    );
    assert_eq!(check(&r, "robot")["status"], "skip");
}

#[test]
fn port_not_writable_fails_with_the_group_to_join() {
    let lab = Lab::start("doc-perm", &["0,0,0"], &[]);
    // nobody cannot write the lab folder; the log folder check would fail too, so point it
    // at a folder every user may write. Nor may nobody run real time: opted out here.
    let cfg = lab.agent_file(
        1,
        PATH,
        "[threads]\npriority = \"none\"\nmlockall = false\n",
    );
    let text = std::fs::read_to_string(&cfg).unwrap();
    let logs = std::env::temp_dir().join(format!("spfc-doc-perm-{}", std::process::id()));
    std::fs::create_dir_all(&logs).unwrap();
    // SAFETY: chmod on a path we just created.
    let c = std::ffi::CString::new(logs.to_str().unwrap()).unwrap();
    unsafe { libc::chmod(c.as_ptr(), 0o777) };
    let log_line = text.lines().find(|l| l.starts_with("dir = ")).unwrap();
    std::fs::write(
        &cfg,
        text.replace(log_line, &format!("dir = \"{}\"", logs.display())),
    )
    .unwrap();
    let (code, r) = if is_root() {
        doctor(&cfg, Some(become_nobody))
    } else {
        eprintln!("not root: the port is made read-only instead of changing the uid");
        let pts = std::fs::canonicalize(lab.dir.join("create1")).unwrap();
        let c = std::ffi::CString::new(pts.to_str().unwrap()).unwrap();
        // SAFETY: chmod on our own pty.
        unsafe { libc::chmod(c.as_ptr(), 0o400) };
        doctor(&cfg, None)
    };
    let _ = std::fs::remove_dir_all(&logs);
    fails_only_on(code, &r, "serial port", "not read/writable by");
    let fix = check(&r, "serial port")["fix"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(fix.contains("usermod -aG"), "{fix}");
}

#[test]
fn silent_robot_fails_naming_the_timeout() {
    let lab = Lab::start("doc-silent", &["0,0,0"], &[]);
    // A pseudo-terminal nobody answers: a robot switched off at the end of its cable.
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty fills the two fds; names and settings are left to the defaults.
    let r = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(r, 0);
    let name = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
    // SAFETY: our own fd; the master alone keeps the pty alive.
    unsafe { libc::close(slave) };
    let cfg = lab.agent_file(1, PATH, "");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let port_line = text.lines().find(|l| l.starts_with("port = ")).unwrap();
    std::fs::write(
        &cfg,
        text.replace(port_line, &format!("port = \"{}\"", name.display())),
    )
    .unwrap();
    let (code, r) = doctor(&cfg, None);
    // SAFETY: our own fd.
    unsafe { libc::close(master) };
    fails_only_on(code, &r, "robot", "no valid stream frame");
    assert!(
        check(&r, "robot")["fix"]
            .as_str()
            .unwrap()
            .contains("switch the robot on")
    );
}

#[test]
fn wrong_mocap_interface_fails_listing_the_ones_there_are() {
    let lab = Lab::start("doc-iface", &["0,0,0"], &[]);
    // 127.0.0.2 routes to lo but is no interface's address: a DHCP lease that moved.
    let cfg = lab.agent_file(1, PATH, "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[mocap]\n", "[mocap]\ninterface = \"127.0.0.2\"\n");
    std::fs::write(&cfg, text).unwrap();
    let (code, r) = doctor(&cfg, None);
    fails_only_on(
        code,
        &r,
        "mocap interface",
        "no interface of this computer has 127.0.0.2 (it has lo 127.0.0.1",
    );
    assert_eq!(check(&r, "mocap stream")["status"], "skip");
}

#[test]
fn rigid_body_not_tracked_fails_and_an_unknown_body_is_named() {
    // Body 1 streamed as untracked for the whole run (markers hidden).
    let lab = Lab::start("doc-hidden", &["0,0,0"], &["--mocap-hide", "1:0:1000"]);
    let cfg = lab.agent_file(1, PATH, "");
    let (code, r) = doctor(&cfg, None);
    fails_only_on(
        code,
        &r,
        "mocap stream",
        "rigid body 1 streamed but not tracked",
    );
    drop(lab);
    // Motive streams body 1 only; an agent asking for body 7 is told it is not there.
    let lab = Lab::start("doc-nobody", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[agent]\nid = 1\n", "[agent]\nid = 1\nrigid_body = 7\n");
    std::fs::write(&cfg, text).unwrap();
    let (code, r) = doctor(&cfg, None);
    fails_only_on(code, &r, "mocap stream", "none with rigid body 7");
}

#[test]
fn no_rtprio_fails_the_priority_check_and_names_the_limit() {
    let lab = Lab::start("doc-rt", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[threads]\npriority = 50\nmlockall = false\n");
    let (code, r) = doctor(&cfg, Some(no_realtime_limits));
    fails_only_on(
        code,
        &r,
        "real-time priority",
        "SCHED_FIFO 50 refused: Operation not permitted (os error 1) (RLIMIT_RTPRIO 0/0)",
    );
    // The same limits with mlockall asked for (real time opted out): the memlock check fails.
    let cfg = lab.agent_file(1, PATH, "[threads]\npriority = \"none\"\nmlockall = true\n");
    let (code, r) = doctor(&cfg, Some(no_realtime_limits));
    fails_only_on(
        code,
        &r,
        "memory lock",
        "mlockall needs an unlimited memlock limit (RLIMIT_MEMLOCK 65536)",
    );
    assert_eq!(check(&r, "real-time priority")["status"], "ok");
    // The defaults ask for real time (SCHED_FIFO 80, memory locked): both checks fail, and
    // the fix names the opt-out too.
    let cfg = lab.agent_file(1, PATH, "");
    let (code, r) = doctor(&cfg, Some(no_realtime_limits));
    assert_eq!(code, 1, "{r}");
    let rt = check(&r, "real-time priority");
    assert_eq!(rt["status"], "fail", "{rt}");
    assert!(
        rt["detail"]
            .as_str()
            .unwrap()
            .contains("SCHED_FIFO 80 refused"),
        "{rt}"
    );
    assert!(
        rt["fix"].as_str().unwrap().contains("priority = \"none\""),
        "{rt}"
    );
    assert_eq!(check(&r, "memory lock")["status"], "fail");
}

/// A two-agent formation beside the lab's agent file: agent 1 (us) and agent 2 at `peer`.
fn write_formation(dir: &Path, me: u16, peer: u16, key_mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(
        dir.join("formation.toml"),
        format!(
            "name = \"pair\"\nkey_file = \"formation.key\"\nstation_key = \"station.pub\"\n\n\
             [agents.1]\ndelta_s = 0.0\n\
             ey_ref = 0.0\naddress = \"127.0.0.1:{me}\"\nneighbours = [2]\n\n[agents.2]\n\
             delta_s = -0.6\ney_ref = 0.0\naddress = \"127.0.0.1:{peer}\"\nneighbours = [1]\n"
        ),
    )
    .unwrap();
    let station = spfc_wire::StationKey::from_seed(&[7; 32]).public();
    std::fs::write(
        dir.join("station.pub"),
        spfc_wire::to_hex32(&station.to_bytes()),
    )
    .unwrap();
    let key = dir.join("formation.key");
    std::fs::write(&key, format!("{}\n", "5a".repeat(32))).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(key_mode)).unwrap();
}

/// Answer probe requests on `sock` as an agent's consensus socket does, until `stop`.
fn echo(sock: std::net::UdpSocket, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let mut buf = [0u8; 2048];
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        if let Ok((n, from)) = sock.recv_from(&mut buf)
            && spfc_hal::probe::make_reply_in_place(&mut buf[..n]).is_ok()
        {
            let _ = sock.send_to(&buf[..n], from);
        }
    }
}

#[test]
fn key_file_permissions_and_neighbour_probes_are_checked() {
    let lab = Lab::start("doc-form", &["0,0,0"], &[]);
    let (me, peer) = (free_port(), free_port());
    write_formation(&lab.dir, me, peer, 0o644);
    let cfg = lab.agent_file(1, PATH, "[formation]\nfile = \"formation.toml\"\n");
    // A world-readable key: anyone on the computer could forge consensus messages. The agent
    // refuses to load it, so the config check already fails, with the chmod.
    let (code, r) = doctor(&cfg, None);
    fails_only_on(code, &r, "config", "mode 644");
    assert!(
        check(&r, "config")["detail"]
            .as_str()
            .unwrap()
            .contains("run `chmod 600"),
        "{r}"
    );
    // Key 0600 and the neighbour answering probes: ready, with its round trip measured.
    write_formation(&lab.dir, me, peer, 0o600);
    let sock = std::net::UdpSocket::bind(("127.0.0.1", peer)).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let t = {
        let stop = stop.clone();
        std::thread::spawn(move || echo(sock, stop))
    };
    let (code, r) = doctor(&cfg, None);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    t.join().unwrap();
    assert_eq!(code, 0, "{r}");
    assert_eq!(check(&r, "key file")["status"], "ok");
    let n = check(&r, "neighbours");
    assert_eq!(n["status"], "ok", "{n}");
    assert!(
        n["detail"].as_str().unwrap().contains("20/20 answered"),
        "{n}"
    );
    // Key 0600 and the neighbour not running: advice, not a failure.
    let (code, r) = doctor(&cfg, None);
    assert_eq!(code, 0, "{r}");
    let quiet = check(&r, "neighbours");
    assert_eq!(quiet["status"], "warn", "{quiet}");
    assert_eq!(quiet["required"], false);
    assert!(
        quiet["detail"].as_str().unwrap().contains("agent 2"),
        "{quiet}"
    );
}

#[test]
fn a_running_agent_is_named_and_its_robot_left_alone() {
    let lab = Lab::start("doc-busy", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "");
    let mut exec = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let (code, r) = doctor(&cfg, None);
    std::thread::sleep(Duration::from_millis(300));
    let end = *lab.truth().last().unwrap();
    let _ = exec.kill();
    let _ = exec.wait();
    // The emulator (also `spfc`) keeps its end of the pty open too, so both are listed.
    fails_only_on(code, &r, "robot", "is in use by pid");
    let detail = check(&r, "robot")["detail"].as_str().unwrap().to_string();
    assert!(
        detail.contains(&format!("pid {} (spfc)", exec.id())),
        "{detail}"
    );
    // Root could have opened the port; the doctor did not, so the agent still drives.
    assert!(end.cmd != [0.0, 0.0] && end.mode == 2, "{end:?}");
}

#[test]
fn an_invalid_agent_file_is_the_one_failure_reported() {
    let dir = std::env::temp_dir().join(format!("spfc-doc-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("agent.toml");
    std::fs::write(
        &cfg,
        format!("[agent]\nid = 1\n[robot]\nport = \"/dev/null\"\n[controller]\nperiod = 7\n{PATH}"),
    )
    .unwrap();
    let (code, r) = doctor(&cfg, None);
    let _ = std::fs::remove_dir_all(&dir);
    fails_only_on(code, &r, "config", "agent.toml:6: controller.period = 7");
    assert_eq!(r["checks"].as_array().unwrap().len(), 1, "{r}");
}

#[test]
fn a_full_log_disk_fails_the_log_folder_check() {
    if !is_root() {
        eprintln!("SKIPPED: a small tmpfs for the log folder needs root (mount namespace)");
        return;
    }
    let lab = Lab::start("doc-disk", &["0,0,0"], &[]);
    let logs = lab.dir.join("small");
    std::fs::create_dir_all(&logs).unwrap();
    let cfg = lab.agent_file(1, PATH, "");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let log_line = text.lines().find(|l| l.starts_with("dir = ")).unwrap();
    std::fs::write(
        &cfg,
        text.replace(log_line, &format!("dir = \"{}\"", logs.display())),
    )
    .unwrap();
    // A 16 MiB file system at the log folder, in a mount namespace of the doctor's own.
    let script = format!(
        "mount -t tmpfs -o size=16m none {} && exec {SPFC} doctor --json --wait 1.5 --config {}",
        logs.display(),
        cfg.display()
    );
    let out = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let r: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text:?}"));
    fails_only_on(
        out.status.code().unwrap_or(-1),
        &r,
        "log folder",
        "16 MiB free, needs 100 MiB",
    );
}
