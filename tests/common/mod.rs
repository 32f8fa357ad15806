//! Shared by the end-to-end tests: an emulated lab (`spfc lab-emu`) on free ports with its
//! ground-truth CSV, agent files pointing at it, and bounded process waits.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub const SPFC: &str = env!("CARGO_BIN_EXE_spfc");

pub use spfc_test_support::free_port;

/// A running emulator; killed and its folder removed on drop.
pub struct Lab {
    child: Child,
    pub dir: PathBuf,
    pub cmd_port: u16,
    pub data_port: u16,
    /// When the truth's t = 0, in ns since the Unix epoch (lab-emu's clock line).
    pub epoch_unix_ns: u64,
}

/// One row of the emulator's truth CSV.
pub use lab_emu::truth::Row as Truth;

impl Lab {
    /// Start `spfc lab-emu` with one robot per start pose and wait (≤ 10 s) for "ready".
    pub fn start(name: &str, starts: &[&str], extra: &[&str]) -> Lab {
        Lab::start_as(name, starts, extra, false)
    }

    /// [`Lab::start`], the emulator run as `nobody` when `nobody` (as root only): its ptys
    /// are then nobody's, for an executive run as an ordinary user.
    pub fn start_as(name: &str, starts: &[&str], extra: &[&str], nobody: bool) -> Lab {
        use std::os::unix::fs::PermissionsExt;
        use std::os::unix::process::CommandExt;
        let dir = std::env::temp_dir().join(format!("spfc-e2e-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        if nobody {
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        }
        let (cmd_port, data_port) = (free_port(), free_port());
        let mut args: Vec<String> = vec!["lab-emu".into(), "--duration".into(), "120".into()];
        for s in starts {
            args.push(format!("--start={s}"));
        }
        for a in [
            "--pty-dir".to_string(),
            dir.display().to_string(),
            "--truth-csv".into(),
            dir.join("truth.csv").display().to_string(),
            "--mocap-command-port".into(),
            cmd_port.to_string(),
            "--mocap-data-port".into(),
            data_port.to_string(),
        ] {
            args.push(a);
        }
        args.extend(extra.iter().map(|s| s.to_string()));
        let mut cmd = Command::new(SPFC);
        cmd.args(&args).stdout(Stdio::null()).stderr(Stdio::piped());
        if nobody {
            cmd.uid(65534).gid(65534);
        }
        let mut child = cmd.spawn().unwrap();
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let mut lab = Lab {
            child,
            dir,
            cmd_port,
            data_port,
            epoch_unix_ns: 0,
        };
        let mut seen = Vec::new();
        loop {
            match rx.recv_timeout(Duration::from_secs(10)) {
                Ok(l) if l.contains("lab-emu: ready") => break,
                Ok(l) => {
                    if let Some(ns) = l.strip_prefix(lab_emu::CLOCK_LINE) {
                        lab.epoch_unix_ns = ns.trim().parse().unwrap();
                    }
                    seen.push(l)
                }
                Err(e) => panic!("lab-emu not ready ({e}): {seen:?}"),
            }
        }
        assert!(lab.epoch_unix_ns > 0, "no clock line: {seen:?}");
        lab
    }

    /// Now on the truth's clock (s since the emulator's start).
    pub fn now(&self) -> f64 {
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as f64;
        (unix - self.epoch_unix_ns as f64) / 1e9
    }

    /// Write an agent file for robot `id` with `body` appended (TOML), return its path.
    pub fn agent_file(&self, id: u32, path_toml: &str, extra: &str) -> PathBuf {
        let f = self.dir.join(format!("agent{id}.toml"));
        let text = format!(
            "[agent]\nid = {id}\n\n[robot]\nport = \"{}\"\n\n[mocap]\nserver = \"127.0.0.1:{}\"\ndata_port = {}\n\n\
             [log]\ndir = \"{}\"\nsummary_period = 30\n\n{path_toml}\n{extra}\n",
            self.dir.join(format!("create{id}")).display(),
            self.cmd_port,
            self.data_port,
            self.dir.join(format!("logs{id}")).display(),
        );
        std::fs::write(&f, text).unwrap();
        f
    }

    pub fn truth(&self) -> Vec<Truth> {
        read_truth(&self.dir.join("truth.csv"))
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn read_truth(file: &Path) -> Vec<Truth> {
    lab_emu::truth::read(file)
}

/// From the emulator's truth: robot `robot`'s wheel commands were 0 within 0.3 s of `t_stop`
/// and not one was non-zero until `t_resume` (truth times). Returns how long after `t_stop`.
pub fn assert_held(truth: &[Truth], robot: usize, t_stop: f64, t_resume: f64) -> f64 {
    let rows = || truth.iter().filter(move |t| t.robot == robot);
    let zero_at = rows()
        .find(|t| t.t >= t_stop && t.cmd == [0.0, 0.0])
        .map(|t| t.t)
        .unwrap_or_else(|| panic!("robot {robot} never stopped"));
    assert!(
        zero_at - t_stop <= 0.3,
        "robot {robot}: wheel commands at 0 {:.3} s after the stop-all",
        zero_at - t_stop
    );
    let moving = rows()
        .filter(|t| t.t >= zero_at && t.t < t_resume && t.cmd != [0.0, 0.0])
        .count();
    assert_eq!(moving, 0, "robot {robot} moved while stopped");
    zero_at - t_stop
}

/// A child killed and reaped when dropped: a failed assertion never leaves an executive
/// running (it would drive on, and hold the test's output open after the test).
pub struct Reaped(pub Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Wait for `child` at most `limit`; kill it and panic past that.
pub fn wait_bounded(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Rows of a telemetry CSV as maps from column name to text.
pub fn telemetry(file: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(file).unwrap_or_default();
    let mut lines = text.lines();
    let Some(head) = lines.next() else {
        return Vec::new();
    };
    let cols: Vec<&str> = head.split(',').collect();
    lines
        .map(|l| {
            cols.iter()
                .map(|c| c.to_string())
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

/// One demo at a time in a test binary: each is a whole lab (an emulator and N executives in
/// real time); side by side on a 2-core CI machine they would measure the machine, not spfc.
static DEMO_SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Run `spfc demo --quiet --scenario SCENARIO EXTRA…` (bounded to 150 s); returns its
/// metrics.json and the demo's pid. The output folder is removed afterwards.
pub fn demo(name: &str, scenario: &str, extra: &[&str]) -> (serde_json::Value, u32) {
    let _one_at_a_time = DEMO_SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("spfc-demo-{}-{name}", std::process::id()));
    let mut child = Command::new(SPFC)
        .args(["demo", "--quiet", "--scenario", scenario, "--out"])
        .arg(&out)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let st = wait_bounded(&mut child, Duration::from_secs(150), "spfc demo");
    let mut table = String::new();
    if let Some(mut o) = child.stdout.take() {
        use std::io::Read;
        let _ = o.read_to_string(&mut table);
    }
    eprintln!("{table}");
    assert!(st.success(), "demo {scenario}: {st:?}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    (m, pid)
}

/// Hold this while a test runs a whole demo lab of its own.
pub fn one_demo_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    DEMO_SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The pid of the running process whose command line holds every one of `words`.
pub fn pid_with_args(words: &[&str]) -> Option<i32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        words.iter().all(|w| cmd.contains(w)).then_some(pid)
    })
}

/// The README's first set-up command as a new user types it: `spfc demo` with no arguments,
/// from the repository root, so the default (relative) output folder, a new
/// `demo-out/triangle-YYYYMMDD-HHMMSS`, is used. Returns its metrics.json and what it printed
/// on stdout (the table).
pub fn readme_demo() -> (serde_json::Value, String) {
    let _one_at_a_time = DEMO_SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut child = Command::new(SPFC)
        .arg("demo")
        .current_dir(root)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = wait_bounded(&mut child, Duration::from_secs(150), "spfc demo");
    let mut table = String::new();
    if let Some(mut o) = child.stdout.take() {
        use std::io::Read;
        let _ = o.read_to_string(&mut table);
    }
    eprintln!("{table}");
    assert!(st.success(), "spfc demo from the repository root: {st:?}");
    let printed = table
        .lines()
        .find_map(|l| l.strip_prefix("metrics: "))
        .expect("the demo prints where metrics.json is");
    assert!(
        printed.contains("demo-out/triangle-"),
        "a new folder named for the scenario and the time: {printed}"
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(printed).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(Path::new(printed).parent().unwrap());
    (m, table)
}

/// A number from a metrics object, or a panic naming the key.
pub fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

/// The failure scenario's goals: the others wait during agent 3's hold (≤ 0.05 m/s) and it
/// is back within 2 cm of its slot at most 5 s after the release.
pub fn assert_failure_goals(m: &serde_json::Value) {
    let fl = &m["failure"];
    assert!(
        f(fl, "hold_max_speed_mps") <= 0.05,
        "others kept driving during the hold: {fl}"
    );
    let r = fl["rejoin_s"].as_f64().expect("agent 3 rejoined");
    assert!(r <= 5.0, "rejoin took {r} s");
}

/// Whether the tests run as root (CI does): some faults are made by dropping privileges.
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// For `CommandExt::pre_exec` as root: become `nobody` (uid/gid 65534, no supplementary
/// groups), the ordinary user a port or a file is then closed to.
pub fn become_nobody() -> std::io::Result<()> {
    // SAFETY: plain system calls in the forked child.
    unsafe {
        if libc::setgroups(0, std::ptr::null()) != 0
            || libc::setgid(65534) != 0
            || libc::setuid(65534) != 0
        {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// RLIMIT_RTPRIO 0 and a 64 KiB memlock limit, and (as root) CAP_SYS_NICE and CAP_IPC_LOCK
/// dropped from the bounding set, so that the exec'd doctor has neither.
pub fn no_realtime_limits() -> std::io::Result<()> {
    const CAP_IPC_LOCK: libc::c_ulong = 14;
    const CAP_SYS_NICE: libc::c_ulong = 23;
    // SAFETY: plain system calls in the forked child.
    unsafe {
        let zero = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        let small = libc::rlimit {
            rlim_cur: 64 << 10,
            rlim_max: 64 << 10,
        };
        if libc::setrlimit(libc::RLIMIT_RTPRIO, &zero) != 0
            || libc::setrlimit(libc::RLIMIT_MEMLOCK, &small) != 0
        {
            return Err(std::io::Error::last_os_error());
        }
        if libc::geteuid() == 0 {
            for cap in [CAP_SYS_NICE, CAP_IPC_LOCK] {
                if libc::prctl(libc::PR_CAPBSET_DROP, cap, 0, 0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
        }
    }
    Ok(())
}
