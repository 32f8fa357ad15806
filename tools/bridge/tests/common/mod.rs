//! Shared by the bridge's tests: the venv's Python with eclipse-zenoh, zenoh-ros2-sdk and
//! rosbags (scripts/py-venv.sh), the SDK's offline message cache, a Zenoh router on a free
//! loopback port, and children that are killed when dropped.
#![allow(dead_code)]

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace root (this file is shared by the bridge's tests and the root package's).
pub fn workspace() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .find(|d| d.join("tools/bridge/tests/py").is_dir())
        .unwrap_or(here)
        .to_path_buf()
}

/// A child killed and reaped when dropped.
pub struct Reaped(pub Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub struct Py {
    pub python: PathBuf,
    script: PathBuf,
    cache: PathBuf,
}

/// The venv's interpreter, or None (SKIPPED, except under CI where it fails).
pub fn python() -> Option<Py> {
    let p = std::env::var_os("SPFC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/py-venv/bin/python"));
    let ok = Command::new(&p)
        .args(["-c", "import zenoh, zenoh_ros2_sdk, rosbags"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        let why = format!(
            "no Python with eclipse-zenoh, zenoh-ros2-sdk and rosbags at {} (run \
             scripts/py-venv.sh or set SPFC_PYTHON)",
            p.display()
        );
        assert!(std::env::var_os("CI").is_none(), "{why}");
        eprintln!("SKIPPED: {why}");
        return None;
    }
    let here = workspace().join("tools/bridge/tests/py");
    // Once per test process (its tests run in parallel and share the cache).
    static CACHE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    let cache = CACHE
        .get_or_init(|| {
            let cache = std::env::temp_dir().join(format!("spfc-sdk-cache-{}", std::process::id()));
            let st = Command::new(&p)
                .arg(here.join("msgdefs.py"))
                .arg(&cache)
                .status()
                .unwrap();
            assert!(st.success(), "msgdefs.py");
            cache
        })
        .clone();
    Some(Py {
        python: p,
        script: here.join("ros2_client.py"),
        cache,
    })
}

impl Py {
    fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(&self.python);
        c.arg(&self.script)
            .args(args)
            .env("ZENOH_ROS2_SDK_CACHE", &self.cache)
            .env("PYTHONUNBUFFERED", "1");
        c
    }

    /// Run to the end (≤ `limit`); the JSON of its last stdout line.
    pub fn run(&self, args: &[&str], limit: Duration) -> Value {
        let mut child = Reaped(
            self.cmd(args)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        );
        let t0 = Instant::now();
        let st = loop {
            if let Some(st) = child.0.try_wait().unwrap() {
                break st;
            }
            assert!(
                t0.elapsed() < limit,
                "ros2_client {args:?}: no end within {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut out = String::new();
        let mut err = String::new();
        use std::io::Read;
        child
            .0
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        child
            .0
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        assert!(st.success(), "ros2_client {args:?}: {st}\n{err}");
        let last = out
            .lines()
            .last()
            .unwrap_or_else(|| panic!("{args:?}: no output\n{err}"));
        serde_json::from_str(last).unwrap_or_else(|e| panic!("{args:?}: {e}: {last}"))
    }

    /// Start a long-running command (router, tokens); returns once its first line is out.
    /// It ends when its stdin closes (dropped) or it is killed.
    pub fn serve(&self, args: &[&str]) -> (Reaped, ChildStdin, Value) {
        let mut child = self
            .cmd(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let v = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{args:?}: {e}: {line}"));
        (Reaped(child), stdin, v)
    }
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn wait_for(limit: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The liveliness events a `tokens` watcher wrote: (kind, key) in order.
pub fn token_events(file: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(file)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .map(|v| {
            (
                v["kind"].as_str().unwrap_or("").to_string(),
                v["key"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect()
}

/// The tokens the bridge of session `zid` declares for the agents `ids` (rmw_zenoh's format,
/// written out here independently of the bridge's code).
pub fn expected_tokens(zid: &str, ids: &[u32]) -> Vec<String> {
    let pre = format!("@ros2_lv/0/{zid}/0");
    let node = "%/%/formation_bridge";
    let pose = "geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";
    let odom = "nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0";
    let tf = "tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
    let diag = "diagnostic_msgs::msg::dds_::DiagnosticArray_/RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e";
    let path = "nav_msgs::msg::dds_::Path_/RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b";
    let trigger = "std_srvs::srv::dds_::Trigger_/RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f";
    let mut t = vec![format!("{pre}/0/NN/{node}")];
    let mut e = 0;
    let mut ep = |kind: &str, topic: &str, ty: &str, qos: &str| {
        e += 1;
        format!("{pre}/{e}/{kind}/{node}/{topic}/{ty}/{qos}")
    };
    for i in ids {
        t.push(ep("MP", &format!("%robot{i}%pose"), pose, "2::,5:,:,:,,"));
        t.push(ep("MP", &format!("%robot{i}%odom"), odom, "2::,5:,:,:,,"));
    }
    t.push(ep("MP", "%tf", tf, "::,100:,:,:,,"));
    t.push(ep("MP", "%formation%status", diag, "::,10:,:,:,,"));
    t.push(ep("MP", "%formation%path", path, "::,10:,:,:,,"));
    t.push(ep("MS", "%goal_pose", pose, "::,5:,:,:,,"));
    t.push(ep("SS", "%formation%stop", trigger, "::,10:,:,:,,"));
    t.push(ep("SS", "%formation%resume", trigger, "::,10:,:,:,,"));
    t
}

/// The triangle formation in `dir` with the agents' state address `station` (absolute key
/// paths: the test keys of config/).
pub fn triangle_formation(dir: &Path, station: u16) -> PathBuf {
    let cfg = workspace().join("config");
    let text = std::fs::read_to_string(cfg.join("triangle/formation.toml")).unwrap();
    let text = text
        .replace(
            "key_file = \"formation.key\"",
            &format!(
                "station = \"127.0.0.1:{station}\"\nkey_file = {:?}",
                cfg.join("triangle/formation.key").display().to_string()
            ),
        )
        .replace(
            "station_key = \"../test-station.pub\"",
            &format!(
                "station_key = {:?}",
                cfg.join("test-station.pub").display().to_string()
            ),
        );
    let f = dir.join("formation.toml");
    std::fs::write(&f, text).unwrap();
    f
}
