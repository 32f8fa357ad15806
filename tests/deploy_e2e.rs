//! The robot computer's install path: `scripts/install.sh` into a scratch root, the installed
//! unit through `systemd-analyze verify`, the udev rule through udev's own rule parser, the
//! installed `spfc doctor` against the emulated lab, and the unit's `ExecStopPost=`
//! (`spfc base --stop`) halting a robot whose executive hangs holding the port.

mod common;
#[path = "common/guide.rs"]
mod guide;

use common::*;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [4.0, 3.0, 90.0]\nradius = 0.5\n";

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// `scripts/install.sh --root ROOT --bin SPFC ARGS…`: its exit code and stderr.
fn install(root: &Path, args: &[&str]) -> (i32, String) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/install.sh");
    let out = Command::new("bash")
        .arg(script)
        .arg("--root")
        .arg(root)
        .args(["--bin", SPFC])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spfc-deploy-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().permissions().mode() & 0o7777
}

#[test]
fn install_into_a_scratch_root_then_the_installed_doctor_passes() {
    let root = scratch("root");
    let (code, err) = install(&root, &["--cable-serial", "DN02ABCD"]);
    assert_eq!(code, 0, "{err}");
    for (f, m) in [
        ("usr/local/bin/spfc", 0o755),
        ("etc/systemd/system/spfc@.service", 0o644),
        ("etc/udev/rules.d/70-spfc-create.rules", 0o644),
        ("etc/security/limits.d/spfc.conf", 0o644),
        ("etc/spfc", 0o750),
        ("etc/spfc/robot.toml.example", 0o640),
        ("usr/local/share/doc/spfc/README.md", 0o644),
        ("var/log/spfc", 0o755),
    ] {
        assert_eq!(mode(&root.join(f)), m, "{f}");
    }
    let rule = std::fs::read_to_string(root.join("etc/udev/rules.d/70-spfc-create.rules")).unwrap();
    let line = rule.lines().find(|l| !l.starts_with('#')).unwrap();
    assert!(
        line.contains(r#"ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6015", ATTRS{serial}=="DN02ABCD", SYMLINK+="create""#),
        "{line}"
    );
    // Re-running updates in place; a serial that could inject udev syntax is refused.
    assert_eq!(install(&root, &["--cable-serial", "DN02ABCD"]).0, 0);
    let (code, err) = install(&root, &["--cable-serial", "x\", RUN+=\"/bin/sh"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--cable-serial"), "{err}");
    // The example agent file is a valid config (its path source needs the formation file,
    // which a lab writes; `spfc check` reads the agent file alone).
    let ex = root.join("etc/spfc/robot.toml.example");
    let out = Command::new(root.join("usr/local/bin/spfc"))
        .arg("check")
        .arg(&ex)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() || said.contains("formation.toml"),
        "example agent file: {said}"
    );
    // The installed binary's doctor, against the emulated lab.
    let lab = Lab::start("deploy-doc", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "[threads]\npriority = 10\n");
    let mut child = Command::new(root.join("usr/local/bin/spfc"))
        .args(["doctor", "--wait", "1.5", "--config"])
        .arg(&cfg)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(20), "installed spfc doctor");
    let mut text = String::new();
    use std::io::Read;
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    eprintln!("{text}");
    assert!(st.success(), "{text}");
    assert!(text.lines().last().unwrap().starts_with("ready"), "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn systemd_analyze_verify_accepts_the_installed_unit_and_rejects_a_broken_one() {
    if !have("systemd-analyze") {
        eprintln!("SKIPPED: systemd-analyze not installed (apt-get install systemd; .ci/run does)");
        return;
    }
    let root = scratch("verify");
    assert_eq!(install(&root, &[]).0, 0);
    // The unit's dependencies (network-online.target, sysinit.target, …) come from the host's
    // systemd; the ExecStart= binaries are checked inside the scratch root.
    std::fs::create_dir_all(root.join("usr/lib/systemd")).unwrap();
    let st = Command::new("cp")
        .args(["-r", "/usr/lib/systemd/system"])
        .arg(root.join("usr/lib/systemd"))
        .status()
        .unwrap();
    assert!(st.success());
    let verify = || {
        let out = Command::new("systemd-analyze")
            .args(["verify", "--man=no", "--root"])
            .arg(&root)
            .arg("spfc@robot1.service")
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = verify();
    // Unknown keys and bad values are only warnings (exit 0): none may appear.
    assert!(ok && err.trim().is_empty(), "systemd-analyze verify: {err}");
    // A check that can fail: one bad value and one misspelt key are reported.
    let unit = root.join("etc/systemd/system/spfc@.service");
    let text = std::fs::read_to_string(&unit).unwrap();
    std::fs::write(
        &unit,
        text.replace("Restart=on-failure", "Restart=sometimes\nLimitRTPRO=90"),
    )
    .unwrap();
    let (_, err) = verify();
    assert!(
        err.contains("sometimes") && err.contains("LimitRTPRO"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// udev's complaints about the rule file `rule` (empty: none), or `None` when no udev parser
/// can run here.
fn udev_complaints(rule: &Path) -> Option<String> {
    let help = Command::new("udevadm")
        .args(["verify", "--help"])
        .output()
        .ok()?;
    if help.status.success() {
        // systemd ≥ 254.
        let out = Command::new("udevadm")
            .arg("verify")
            .arg(rule)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        return Some(if out.status.success() {
            String::new()
        } else {
            err + " (exit != 0)"
        });
    }
    // Debian 12's udev 252 has no `verify`: load the rule with `udevadm test` (udev's own rule
    // parser, which reports file:line for every bad rule) in a private mount namespace where
    // /etc/udev/rules.d holds only our file, so the host is not touched.
    if !is_root() || !have("unshare") {
        return None;
    }
    let script = format!(
        "mount -t tmpfs none /etc/udev/rules.d && cp {} /etc/udev/rules.d/70-spfc-create.rules \
         && udevadm test /sys/class/tty/tty0",
        rule.display()
    );
    let out = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Reading rules file: /etc/udev/rules.d/70-spfc-create.rules"),
        "the rule was not read: {text}"
    );
    Some(
        text.lines()
            .filter(|l| l.contains("70-spfc-create.rules:"))
            .collect::<Vec<_>>()
            .join("\n"),
    )
}

#[test]
fn udev_parses_the_installed_rule_without_complaint() {
    if !have("udevadm") {
        eprintln!("SKIPPED: udevadm not installed (apt-get install udev; .ci/run does)");
        return;
    }
    let root = scratch("udev");
    assert_eq!(install(&root, &["--cable-serial", "DN02ABCD"]).0, 0);
    let rule = root.join("etc/udev/rules.d/70-spfc-create.rules");
    let Some(complaints) = udev_complaints(&rule) else {
        eprintln!(
            "SKIPPED: udev 252 has no `udevadm verify`; the `udevadm test` fallback needs root and unshare"
        );
        return;
    };
    assert!(complaints.trim().is_empty(), "udev complains: {complaints}");
    // A check that can fail: an assignment where a match belongs is reported.
    let text = std::fs::read_to_string(&rule).unwrap();
    std::fs::write(&rule, text.replace("ATTRS{serial}==", "ATTRS{serial}=")).unwrap();
    let complaints = udev_complaints(&rule).unwrap();
    assert!(
        complaints.contains("Invalid operator for ATTRS"),
        "{complaints:?}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn base_stop_halts_a_robot_whose_executive_hangs_holding_the_port() {
    let lab = Lab::start("deploy-stop", &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, "");
    let mut exec = Command::new(SPFC)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    // Frozen, not dead: it still holds the port (opened with TIOCEXCL) and the robot keeps the
    // last Drive Direct, as a real Create does.
    unsafe { libc::kill(exec.id() as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(500));
    let before = *lab.truth().last().unwrap();
    let result = std::panic::catch_unwind(|| {
        assert!(
            before.cmd != [0.0, 0.0] && before.v > 0.05,
            "still driving: {before:?}"
        );
        let pts = std::fs::canonicalize(lab.dir.join("create1")).unwrap();
        if is_root() {
            // An ordinary user (the service's) cannot open the held port: the error names the
            // holder. Root, as the unit's ExecStopPost=+ runs it, can.
            std::fs::set_permissions(&pts, std::fs::Permissions::from_mode(0o666)).unwrap();
            let mut cmd = Command::new(SPFC);
            cmd.args(["base", "--stop", "--config"]).arg(&cfg);
            // SAFETY: become_nobody makes only set*id calls.
            unsafe { cmd.pre_exec(become_nobody) };
            let out = cmd.output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{err}");
            // nobody may not read root's /proc/PID/fd, so the holder is not named here.
            assert!(
                err.contains("create1 is held exclusively by another process"),
                "{err}"
            );
        } else {
            eprintln!("not root: the held-port refusal for other users is not exercised");
        }
        let out = Command::new(SPFC)
            .args(["base", "--stop", "--config"])
            .arg(&cfg)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{said} {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(said.contains("[145, 0, 0, 0, 0, 128, 173]"), "{said}");
        // The emulator applies commands as they arrive; its wheels lag 50 ms.
        std::thread::sleep(Duration::from_millis(300));
        let end = *lab.truth().last().unwrap();
        assert_eq!(end.cmd, [0.0, 0.0], "Drive Direct 0,0 reached the robot");
        assert_eq!(end.mode, 0, "Stop (173) left the robot in Off: {end:?}");
    });
    let _ = exec.kill();
    let _ = exec.wait();
    if let Err(e) = result {
        std::panic::resume_unwind(e);
    }
}

/// The real install (no --root: the `spfc` user, its groups, ownerships), in a mount namespace
/// where /etc is a copy and /usr/local, /var/log, /var/lib, /var/mail are empty tmpfs, so the
/// host is untouched; then the installed doctor as the `spfc` user against the emulated lab,
/// whose pty is given to group dialout as the udev rule does for the cable.
#[test]
fn real_install_in_a_private_namespace_lets_the_spfc_user_pass_the_doctor() {
    if !is_root() || !have("unshare") || !have("setpriv") || !have("useradd") {
        eprintln!("SKIPPED: the namespaced real install needs root, unshare, setpriv and useradd");
        return;
    }
    let lab = Lab::start("deploy-real", &["0,0,0"], &[]);
    // The limits.d file grants real time at a login (pam_limits), which setpriv skips, and this
    // container refuses to raise RLIMIT_RTPRIO even as root: the agent opts out here, and the
    // real-time checks are shown in doctor_e2e and realtime_e2e.
    let cfg = lab.agent_file(
        1,
        PATH,
        "[threads]\npriority = \"none\"\nmlockall = false\n",
    );
    let text = std::fs::read_to_string(&cfg).unwrap();
    let log_line = text.lines().find(|l| l.starts_with("dir = ")).unwrap();
    std::fs::write(
        &cfg,
        text.replace(log_line, "dir = \"/var/log/spfc/robot1\""),
    )
    .unwrap();
    let pts = std::fs::canonicalize(lab.dir.join("create1")).unwrap();
    let scratch = scratch("real");
    // The lab folder as `spfc lab init` writes it, installed with the guide's own commands
    // (its netbook block, the doctor aside: this formation's neighbours are not running).
    let lab_dir = scratch.join("lab");
    let init = Command::new(SPFC)
        .args(["lab", "init"])
        .arg(&lab_dir)
        .args([
            "--motive",
            "127.0.0.1",
            "--station",
            "127.0.0.2",
            "--formation",
            "triangle",
        ])
        .args(["--robot", &format!("1,127.0.0.11,{}", pts.display())])
        .args([
            "--robot",
            "2,127.0.0.12,/dev/create",
            "--robot",
            "3,127.0.0.13,/dev/create",
        ])
        .output()
        .unwrap();
    assert!(
        init.status.success(),
        "{}",
        String::from_utf8_lossy(&init.stderr)
    );
    let install_block = guide::blocks("install")
        .into_iter()
        .find(|b| b.contains("/etc/spfc/robotN.toml"))
        .expect("the guide's netbook install block");
    let install_lab: String = guide::as_root(&guide::substitute(
        &install_block,
        &[
            ("LAB", lab_dir.display().to_string()),
            ("robotN", "robot1".into()),
        ],
    ))
    .lines()
    .filter(|l| !l.contains("spfc doctor"))
    .map(|l| format!("{l}\n"))
    .collect();
    let script = format!(
        r#"set -e
cp -a /etc {s}/etc && mount --bind {s}/etc /etc
for d in /usr/local /var/log /var/lib /var/mail; do mount -t tmpfs none $d; done
bash {repo}/scripts/install.sh --bin {spfc} --cable-serial DN02ABCD
echo "groups: $(id -nG spfc)"
echo "etc: $(stat -c '%U:%G %a' /etc/spfc)"
echo "logs: $(stat -c '%U:%G %a' /var/log/spfc)"
{install_lab}
for f in /etc/spfc/robot1.toml /etc/spfc/formation.toml /etc/spfc/station.pub /etc/spfc/formation.key; do
  if setpriv --reuid=spfc --regid=spfc --init-groups cat "$f" >/dev/null; then echo "spfc reads $f"; fi
done
echo "key: $(stat -c '%U:%G %a' /etc/spfc/formation.key)"
setpriv --reuid=spfc --regid=spfc --init-groups /usr/local/bin/spfc check /etc/spfc/formation.toml
chgrp dialout {pts} && chmod 660 {pts}
install -m 640 -g spfc {cfg} /etc/spfc/robot1.toml
setpriv --reuid=spfc --regid=spfc --init-groups /usr/local/bin/spfc doctor --json --wait 1.5 --config /etc/spfc/robot1.toml
"#,
        s = scratch.display(),
        repo = env!("CARGO_MANIFEST_DIR"),
        spfc = SPFC,
        pts = pts.display(),
        cfg = cfg.display(),
    );
    let mut child = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(60), "namespaced install");
    let (mut out, mut err) = (String::new(), String::new());
    use std::io::Read;
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let _ = std::fs::remove_dir_all(&scratch);
    eprintln!("{out}\n{err}");
    assert!(st.success(), "{out}\n{err}");
    assert!(out.contains("groups: spfc dialout"), "{out}");
    assert!(out.contains("etc: root:spfc 750"), "{out}");
    assert!(out.contains("logs: spfc:spfc 755"), "{out}");
    // install.sh says what to install next, with the commands that keep files readable.
    assert!(
        out.contains("sudo install -m 640 -g spfc LAB/robotN.toml"),
        "{out}"
    );
    for f in [
        "robot1.toml",
        "formation.toml",
        "station.pub",
        "formation.key",
    ] {
        assert!(
            out.contains(&format!("spfc reads /etc/spfc/{f}")),
            "{f}: {out}\n{err}"
        );
    }
    assert!(out.contains("key: spfc:spfc 600"), "{out}");
    assert!(out.contains("/etc/spfc/formation.toml: ok"), "{out}\n{err}");
    let json = out.lines().last().unwrap();
    let r: serde_json::Value = serde_json::from_str(json).unwrap();
    assert_eq!(r["ok"], true, "{r}");
    let serial = r["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == "serial port")
        .unwrap();
    assert!(
        serial["detail"]
            .as_str()
            .unwrap()
            .contains("read/write for spfc (group dialout, mode 660)"),
        "{serial}"
    );
}
