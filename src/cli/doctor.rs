//! `spfc doctor --config FILE`: is this computer ready to run this agent? One line per check,
//! ✓ / ✗ / ⚠ and, for each ✗ or ⚠, the fix. Exit 0 only when every check the executive needs
//! passes (✗ is such a check failing; ⚠ is advice: Wi-Fi power saving, CPU governor, clock,
//! neighbour latency, which degrade a run but do not stop it). `--json` prints one object.
//!
//! It tests rather than guesses where it can: it starts the robot (and stops it again, as
//! `spfc base` does), asks the kernel for SCHED_FIFO on a scratch thread, and reads the mocap
//! stream for this agent's rigid body. Run it as the user the service runs as (`sudo -u spfc`):
//! the serial permissions and real-time limits it reports are this process's.

use crate::config::{self, AgentConfig};
use spfc_hal::base::BaseError as _;
use spfc_hal::natnet::Client;
use spfc_hal::pose::PoseSource;
use std::ffi::CStr;
use std::net::Ipv4Addr;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The agent's configuration file (as `spfc run --config`).
    #[arg(long)]
    pub config: PathBuf,
    /// Print one JSON object instead of lines.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the robot and for the rigid body in the mocap stream (s).
    #[arg(long, default_value_t = 3.0, value_parser = parse_wait)]
    pub wait: f64,
}

fn parse_wait(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.5..=60.0).contains(&v) => Ok(v),
        _ => Err(format!("expected seconds in 0.5 ..= 60, got {s:?}")),
    }
}

/// Free space the log folder needs (bytes). A telemetry row is ~400 bytes at 10 Hz and the
/// latency log ~1 KiB per 10 s: ~15 MiB for an 8-hour lab day; 100 MiB leaves a week.
const MIN_LOG_FREE: u64 = 100 << 20;
/// Extrapolation error (m) a latency mismatch may cause before the neighbour check warns:
/// ṡ_form × |RTT/2 − configured latency| (formation/consensus.rs), a quarter of the 2 cm
/// tracking goal of the end-to-end tests.
const LATENCY_ERROR_BUDGET_M: f64 = 0.005;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Fail,
    Warn,
    Skip,
}

/// One check's verdict.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub check: &'static str,
    pub status: Status,
    /// Whether the executive needs it (a failure makes the exit code 1).
    pub required: bool,
    pub detail: String,
    pub fix: Option<String>,
}

impl Check {
    fn ok(check: &'static str, detail: impl Into<String>) -> Check {
        Check {
            check,
            status: Status::Ok,
            required: true,
            detail: detail.into(),
            fix: None,
        }
    }
    fn fail(check: &'static str, detail: impl Into<String>, fix: impl Into<String>) -> Check {
        Check {
            status: Status::Fail,
            fix: Some(fix.into()),
            ..Check::ok(check, detail)
        }
    }
    fn skip(check: &'static str, because: &str) -> Check {
        Check {
            status: Status::Skip,
            ..Check::ok(check, format!("not checked: {because}"))
        }
    }
    /// Advice, not a requirement: a failure becomes ⚠ and leaves the exit code alone.
    fn advisory(mut self) -> Check {
        self.required = false;
        if self.status == Status::Fail {
            self.status = Status::Warn;
        }
        self
    }
    fn mark(&self) -> &'static str {
        match self.status {
            Status::Ok => "✓",
            Status::Fail => "✗",
            Status::Warn => "⚠",
            Status::Skip => "-",
        }
    }
}

pub fn run(a: Args) -> ExitCode {
    let checks = diagnose(&a.config, Duration::from_secs_f64(a.wait));
    let ok = checks
        .iter()
        .all(|c| !c.required || c.status != Status::Fail);
    if a.json {
        let o = serde_json::json!({
            "config": a.config.display().to_string(),
            "ok": ok,
            "checks": checks,
        });
        println!("{o}");
    } else {
        for c in &checks {
            match &c.fix {
                Some(f) => println!("{} {}: {} — fix: {f}", c.mark(), c.check, c.detail),
                None => println!("{} {}: {}", c.mark(), c.check, c.detail),
            }
        }
        let failed = checks.iter().filter(|c| c.status == Status::Fail).count();
        let warned = checks.iter().filter(|c| c.status == Status::Warn).count();
        println!(
            "{}: {failed} failed, {warned} advisory",
            if ok { "ready" } else { "NOT READY" }
        );
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// Every check, in the order printed.
pub fn diagnose(file: &Path, wait: Duration) -> Vec<Check> {
    let cfg = match load(file) {
        Ok(c) => c,
        Err(e) => {
            return vec![Check::fail(
                "config",
                e,
                "correct the file (`spfc check FILE` names the key; config/README.md lists them)",
            )];
        }
    };
    let mut out = vec![Check::ok("config", format!("{} is valid", file.display()))];
    let port = cfg.resolve(&cfg.robot.port);
    let port_check = serial_port(&port);
    let port_ok = port_check.status == Status::Ok;
    out.push(port_check);
    let iface = mocap_interface(&cfg);
    let iface_ok = iface.status == Status::Ok;
    let iface_name = iface_name_of(&cfg);
    out.push(iface);
    // The robot and the mocap stream each wait up to `wait`; side by side, not one after the other.
    let (robot, mocap) = std::thread::scope(|s| {
        let r = s.spawn(|| {
            if port_ok {
                robot(&cfg, wait)
            } else {
                Check::skip("robot", "the serial port failed")
            }
        });
        let m = if iface_ok {
            mocap_stream(&cfg, wait)
        } else {
            Check::skip("mocap stream", "the mocap interface failed")
        };
        let r = r
            .join()
            .unwrap_or_else(|_| Check::fail("robot", "check panicked", "report a bug"));
        (r, m)
    });
    out.push(robot);
    out.push(mocap);
    out.push(realtime(cfg.threads.priority));
    out.push(memlock(cfg.threads.mlockall));
    out.push(log_disk(&cfg));
    out.push(key_file(&cfg));
    out.push(neighbours(&cfg).advisory());
    out.push(clock().advisory());
    out.push(wifi_power_save(iface_name.as_deref()).advisory());
    out.push(cpu_governor().advisory());
    out
}

/// The agent file, its path and its formation, validated as `spfc run` does.
fn load(file: &Path) -> Result<AgentConfig, String> {
    let cfg = config::load(file).map_err(|e| e.to_string())?;
    let path = config::build_path(&cfg).map_err(|e| e.to_string())?;
    config::load_formation(&cfg, path.as_ref()).map_err(|e| e.to_string())?;
    Ok(cfg)
}

fn user_name() -> String {
    // SAFETY: getpwuid returns a pointer into static storage or null; read at once.
    unsafe {
        let pw = libc::getpwuid(libc::geteuid());
        if pw.is_null() {
            return format!("uid {}", libc::geteuid());
        }
        CStr::from_ptr((*pw).pw_name).to_string_lossy().into_owned()
    }
}

fn group_name(gid: u32) -> String {
    // SAFETY: as in `user_name`.
    unsafe {
        let gr = libc::getgrgid(gid);
        if gr.is_null() {
            return gid.to_string();
        }
        CStr::from_ptr((*gr).gr_name).to_string_lossy().into_owned()
    }
}

fn serial_port(port: &Path) -> Check {
    const C: &str = "serial port";
    let shown = port.display();
    let meta = match std::fs::metadata(port) {
        Ok(m) => m,
        Err(e) => {
            return Check::fail(
                C,
                format!("{shown}: {e}"),
                "plug in the Create's cable and power the robot; `ls -l /dev/ttyUSB* /dev/create` \
                 shows the device; for /dev/create install the udev rule with the cable's serial \
                 (scripts/install.sh --cable-serial, README \"Deployment\") or set robot.port",
            );
        }
    };
    let real = std::fs::canonicalize(port).unwrap_or_else(|_| port.to_path_buf());
    let via = if real != port {
        format!("{shown} → {}", real.display())
    } else {
        shown.to_string()
    };
    if !meta.file_type().is_char_device() {
        return Check::fail(
            C,
            format!("{via} is not a character device"),
            "set robot.port to the serial device (e.g. /dev/create or /dev/ttyUSB0)",
        );
    }
    let group = group_name(meta.gid());
    let Ok(c) = std::ffi::CString::new(port.as_os_str().as_encoded_bytes()) else {
        return Check::fail(C, format!("{via}: NUL in path"), "fix robot.port");
    };
    // SAFETY: a valid NUL-terminated path; access only reads it.
    let writable = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) } == 0;
    let user = user_name();
    let mode = meta.mode() & 0o777;
    if writable {
        Check::ok(
            C,
            format!("{via} read/write for {user} (group {group}, mode {mode:o})"),
        )
    } else {
        Check::fail(
            C,
            format!("{via} not read/writable by {user} (group {group}, mode {mode:o})"),
            format!(
                "sudo usermod -aG {group} {user}, then log in again (the service gets it \
                 from SupplementaryGroups=dialout; the udev rule makes /dev/create group dialout)"
            ),
        )
    }
}

fn robot(cfg: &AgentConfig, wait: Duration) -> Check {
    const C: &str = "robot";
    let mut s = super::run::base_settings(cfg);
    s.startup_timeout = wait;
    let baud = s.baud.unwrap_or(s.model.baud());
    let model = s.model;
    let port = s.port.clone();
    // Root may open a port another process holds exclusively: never start a robot under a
    // running agent's feet.
    if let Some(who) = super::base::stop::exclusive_holder(&port) {
        return Check::fail(
            C,
            format!("{} is in use by {who}", port.display()),
            "stop it first (a running agent: systemctl stop spfc@NAME), then run the doctor again",
        );
    }
    match spfc_hal::oi::Create::open(s) {
        Ok(mut robot) => {
            let st = robot.state();
            let _ = spfc_hal::base::Base::shutdown(&mut robot);
            Check::ok(
                C,
                format!(
                    "{model} answers at {baud} baud (mode {:?}, battery {:.1} V, {:.2}/{:.2} Ah); left stopped in Passive/Off",
                    st.mode, st.voltage_v, st.charge_ah, st.capacity_ah
                ),
            )
        }
        Err(e) => {
            let fix = if e.kind() == spfc_hal::base::BaseErrorKind::Protocol {
                "lift the robot off the charger and check the wheels are on the floor (wheel drop)"
                    .to_string()
            } else {
                format!(
                    "switch the robot on (Create 2: press Clean once; it sleeps after 5 min in \
                     Passive), check the cable, and that robot.model = {model} is right \
                     ({baud} baud; create1 57600, create2 115200)"
                )
            };
            Check::fail(C, e.to_string(), fix)
        }
    }
}

/// This host's IPv4 interfaces as (name, address).
fn interfaces() -> Vec<(String, Ipv4Addr)> {
    let mut out = Vec::new();
    // SAFETY: getifaddrs allocates a list we walk read-only and free once.
    unsafe {
        let mut head: *mut libc::ifaddrs = std::ptr::null_mut();
        if libc::getifaddrs(&mut head) != 0 {
            return out;
        }
        let mut p = head;
        while !p.is_null() {
            let a = (*p).ifa_addr;
            if !a.is_null() && (*a).sa_family as i32 == libc::AF_INET {
                let sin = &*(a as *const libc::sockaddr_in);
                let ip = Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
                let name = CStr::from_ptr((*p).ifa_name).to_string_lossy().into_owned();
                out.push((name, ip));
            }
            p = (*p).ifa_next;
        }
        libc::freeifaddrs(head);
    }
    out
}

fn iface_name_of(cfg: &AgentConfig) -> Option<String> {
    let ip: Ipv4Addr = cfg.mocap.interface.parse().ok()?;
    interfaces()
        .into_iter()
        .find(|(_, a)| *a == ip)
        .map(|(n, _)| n)
}

fn mocap_interface(cfg: &AgentConfig) -> Check {
    const C: &str = "mocap interface";
    let want = &cfg.mocap.interface;
    let have = interfaces();
    let list = have
        .iter()
        .map(|(n, a)| format!("{n} {a}"))
        .collect::<Vec<_>>()
        .join(", ");
    let Ok(ip) = want.parse::<Ipv4Addr>() else {
        return Check::fail(
            C,
            format!("mocap.interface = {want:?} is not an IPv4 address"),
            format!("set mocap.interface to this computer's address on the mocap network ({list})"),
        );
    };
    match have.iter().find(|(_, a)| *a == ip) {
        Some((name, _)) => Check::ok(C, format!("{ip} is {name}")),
        None => Check::fail(
            C,
            format!("no interface of this computer has {ip} (it has {list})"),
            "set mocap.interface to the address of the interface on Motive's network \
             (`ip -4 addr`; a DHCP lease may have changed it: give the robot a fixed lease)",
        ),
    }
}

fn mocap_stream(cfg: &AgentConfig, wait: Duration) -> Check {
    const C: &str = "mocap stream";
    let mut c = cfg.clone();
    c.mocap.connect_timeout = c.mocap.connect_timeout.min(wait.as_secs_f64());
    let mut client: Client = match super::run::connect_mocap(&c) {
        Ok(cl) => cl,
        Err(e) => {
            return Check::fail(
                C,
                e,
                format!(
                    "check Motive is streaming to {} (Streaming pane: Broadcast Frame Data on, \
                     the same multicast group {:?}, Local Interface on the lab network) and \
                     that no firewall drops UDP from {} or to port {}",
                    cfg.mocap.server, cfg.mocap.multicast, cfg.mocap.server, cfg.mocap.data_port
                ),
            );
        }
    };
    let body = client.settings().body_id;
    let deadline = Instant::now() + wait;
    let mut poses = 0u64;
    while Instant::now() < deadline && poses < 10 {
        let left = deadline.saturating_duration_since(Instant::now());
        if client.next(left).is_ok() {
            poses += 1;
        }
    }
    let k = client.counters();
    let secs = wait.as_secs_f64();
    if poses > 0 {
        return Check::ok(
            C,
            format!(
                "rigid body {body} tracked ({poses} poses, {} frames, NatNet {})",
                k.frames,
                client.version()
            ),
        );
    }
    if k.frames == 0 {
        Check::fail(
            C,
            format!(
                "no NatNet frame on {} within {secs:.1} s ({} datagrams)",
                cfg.mocap.interface, k.datagrams
            ),
            "Motive answers but its frames do not reach this interface: check Motive's \
             Streaming pane (multicast group, Local Interface) and that mocap.interface is the \
             interface on Motive's network",
        )
    } else if k.tracking_lost > 0 {
        Check::fail(
            C,
            format!(
                "rigid body {body} streamed but not tracked in {} of {} frames",
                k.tracking_lost, k.frames
            ),
            "put the robot in the capture volume with its markers visible (Motive shows the \
             body grey when untracked); check the markers and camera calibration",
        )
    } else if k.missing_body > 0 {
        Check::fail(
            C,
            format!("{} frames, none with rigid body {body}", k.frames),
            "create the rigid body in Motive, or set agent.rigid_body to its name or id",
        )
    } else {
        Check::fail(
            C,
            format!(
                "{} frames, no usable pose of body {body} ({} jumps, {} non-finite)",
                k.frames, k.jumps, k.non_finite
            ),
            "check the rigid body's markers (Motive shows it jumping) and mocap.max_jump",
        )
    }
}

fn rlimit(res: libc::__rlimit_resource_t) -> (u64, u64) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct we pass.
    unsafe { libc::getrlimit(res, &mut r) };
    (r.rlim_cur, r.rlim_max)
}

fn show_limit(v: u64) -> String {
    if v == libc::RLIM_INFINITY {
        "unlimited".into()
    } else {
        v.to_string()
    }
}

/// Whether the kernel grants SCHED_FIFO `priority` to a new thread of this process: the thread
/// asks for it and exits, so the doctor itself never runs real time.
fn fifo_allowed(priority: u8) -> Result<(), String> {
    std::thread::spawn(move || {
        let p = libc::sched_param {
            sched_priority: priority as i32,
        };
        // SAFETY: sets this scratch thread's own policy.
        let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
        if r == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(r).to_string())
        }
    })
    .join()
    .unwrap_or_else(|_| Err("scratch thread panicked".into()))
}

fn realtime(priority: Option<u8>) -> Check {
    const C: &str = "real-time priority";
    let (soft, hard) = rlimit(libc::RLIMIT_RTPRIO);
    let limits = format!("RLIMIT_RTPRIO {}/{}", show_limit(soft), show_limit(hard));
    let Some(p) = priority else {
        return Check::ok(
            C,
            format!(
                "[threads] priority not set: the executive runs at normal priority ({limits}); \
                 set priority (≤ 90, the unit's LimitRTPRIO) for SCHED_FIFO"
            ),
        );
    };
    match fifo_allowed(p) {
        Ok(()) => {
            let how = if soft >= p as u64 {
                ""
            } else {
                ", CAP_SYS_NICE"
            };
            Check::ok(C, format!("SCHED_FIFO {p} allowed ({limits}{how})"))
        }
        Err(e) => Check::fail(
            C,
            format!("SCHED_FIFO {p} refused: {e} ({limits})"),
            format!(
                "run under spfc@.service (LimitRTPRIO=90), or for a shell add \
                 /etc/security/limits.d/spfc.conf (scripts/install.sh does) and log in again; \
                 or lower [threads] priority to ≤ {soft}"
            ),
        ),
    }
}

/// Whether this process has capability `cap` in its effective set (/proc/self/status CapEff).
fn has_capability(cap: u32) -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|bits| bits & (1 << cap) != 0)
}

fn memlock(mlockall: bool) -> Check {
    const C: &str = "memory lock";
    const CAP_IPC_LOCK: u32 = 14;
    let (soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
    let limit = format!("RLIMIT_MEMLOCK {}", show_limit(soft));
    if !mlockall {
        return Check::ok(C, format!("[threads] mlockall off ({limit})"));
    }
    // MCL_FUTURE under a finite limit makes later allocations fail; the executive needs all.
    if soft == libc::RLIM_INFINITY || has_capability(CAP_IPC_LOCK) {
        Check::ok(
            C,
            format!(
                "mlockall allowed ({limit}{})",
                if soft == libc::RLIM_INFINITY {
                    ""
                } else {
                    ", CAP_IPC_LOCK"
                }
            ),
        )
    } else {
        Check::fail(
            C,
            format!("mlockall needs an unlimited memlock limit ({limit})"),
            "run under spfc@.service (LimitMEMLOCK=infinity) or add the limits.d file \
             (scripts/install.sh), or set [threads] mlockall = false",
        )
    }
}

fn log_disk(cfg: &AgentConfig) -> Check {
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
fn key_path(cfg: &AgentConfig) -> Option<PathBuf> {
    let f = cfg.resolve(&cfg.formation.as_ref()?.file);
    let v: toml::Table = std::fs::read_to_string(&f).ok()?.parse().ok()?;
    let k = v.get("key_file")?.as_str()?;
    Some(f.parent().unwrap_or(Path::new("")).join(k))
}

fn key_file(cfg: &AgentConfig) -> Check {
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
    // Anyone who can read the key can forge consensus messages; as ssh does for its keys,
    // refuse world access and group write.
    if mode & 0o027 != 0 {
        Check::fail(
            C,
            format!(
                "{} is mode {mode:o} (group-writable or world-accessible)",
                k.display()
            ),
            format!("chmod 640 {} (owner root, group spfc)", k.display()),
        )
    } else {
        Check::ok(C, format!("{} mode {mode:o}", k.display()))
    }
}

fn neighbours(cfg: &AgentConfig) -> Check {
    const C: &str = "neighbours";
    let (Some(sec), Ok(Some(f))) = (
        &cfg.formation,
        config::build_path(cfg).and_then(|p| config::load_formation(cfg, p.as_ref())),
    ) else {
        return Check::ok(C, "no [formation]: drives alone");
    };
    let Some(me) = f.member(cfg.agent.id) else {
        return Check::skip(C, "agent not in the formation");
    };
    let mut lines = Vec::new();
    let mut bad = Vec::new();
    for id in &me.neighbours {
        let Some(n) = f.member(*id) else { continue };
        let settings = latency_hist::probe::PingSettings {
            to: n.address,
            count: 20,
            rate_hz: 50.0,
            // The consensus datagram's size.
            size: spfc_hal::peer::message::LEN,
            wait: Duration::from_millis(300),
            interval: Duration::from_secs(1),
            log: None,
        };
        let stop = std::sync::atomic::AtomicBool::new(false);
        match latency_hist::probe::ping(&settings, &stop) {
            Ok(o) if o.received > 0 => {
                let half = o.rtt_half.value_at_quantile(0.5) as f64 / 1e9;
                let err = f.sdot_form * (half - sec.latency).abs();
                lines.push(format!(
                    "agent {id} {}: RTT/2 {:.2} ms ({}/{} answered)",
                    n.address,
                    half * 1e3,
                    o.received,
                    o.sent
                ));
                if err > LATENCY_ERROR_BUDGET_M {
                    bad.push(format!(
                        "agent {id}: one-way {:.1} ms vs formation.latency {:.1} ms ({:.0} mm error)",
                        half * 1e3,
                        sec.latency * 1e3,
                        err * 1e3
                    ));
                }
            }
            Ok(_) | Err(_) => bad.push(format!(
                "agent {id} {}: no answer (its agent not running yet?)",
                n.address
            )),
        }
    }
    if bad.is_empty() {
        Check::ok(C, lines.join("; "))
    } else {
        Check::fail(
            C,
            bad.join("; "),
            "start the neighbours' agents (they answer probes on their consensus socket); set \
             [formation] latency to the measured one-way time",
        )
    }
}

fn clock() -> Check {
    const C: &str = "clock";
    // SAFETY: modes = 0 only reads the kernel's NTP state.
    let (state, est_us) = unsafe {
        let mut t: libc::timex = std::mem::zeroed();
        let s = libc::adjtimex(&mut t);
        (s, t.esterror)
    };
    // Consensus never compares clocks of two agents (formation/consensus.rs, "Clocks"), so an
    // offset costs nothing in control; it only misaligns logs of different robots.
    if state == libc::TIME_ERROR {
        Check::fail(
            C,
            "system clock not synchronised (logs of different robots will not line up; \
             control does not use it)",
            "enable NTP: timedatectl set-ntp true (or chrony against the lab's server)",
        )
    } else {
        Check::ok(
            C,
            format!("synchronised (estimated error {est_us} µs); control does not use it"),
        )
    }
}

fn wifi_power_save(iface: Option<&str>) -> Check {
    const C: &str = "wifi power save";
    let Some(name) = iface else {
        return Check::skip(C, "mocap interface unknown");
    };
    let sys = Path::new("/sys/class/net").join(name);
    if !sys.join("wireless").exists() && !sys.join("phy80211").exists() {
        return Check::ok(C, format!("{name} is not Wi-Fi"));
    }
    let out = std::process::Command::new("iw")
        .args(["dev", name, "get", "power_save"])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout).to_lowercase();
            if text.contains("off") {
                Check::ok(C, format!("{name}: power save off"))
            } else {
                Check::fail(
                    C,
                    format!("{name}: power save on (frames arrive in bursts, 100 ms late)"),
                    format!(
                        "sudo iw dev {name} set power_save off; to keep it: NetworkManager \
                         wifi.powersave = 2 in /etc/NetworkManager/conf.d/"
                    ),
                )
            }
        }
        _ => Check::fail(
            C,
            format!("{name} is Wi-Fi; cannot read its power saving"),
            "sudo apt-get install iw, and run the doctor again",
        ),
    }
}

fn cpu_governor() -> Check {
    const C: &str = "cpu governor";
    let mut govs = std::collections::BTreeSet::new();
    if let Ok(rd) = std::fs::read_dir("/sys/devices/system/cpu") {
        for e in rd.flatten() {
            let p = e.path().join("cpufreq/scaling_governor");
            if let Ok(g) = std::fs::read_to_string(p) {
                govs.insert(g.trim().to_string());
            }
        }
    }
    if govs.is_empty() {
        return Check::ok(C, "no cpufreq scaling (fixed clock or a VM)");
    }
    let list = govs.iter().cloned().collect::<Vec<_>>().join(", ");
    if govs.iter().all(|g| g == "performance") {
        Check::ok(C, list)
    } else {
        Check::fail(
            C,
            format!("{list} (clock ramps add latency to the first steps after idle)"),
            "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor \
             (keep it: cpufrequtils GOVERNOR=performance)",
        )
    }
}
