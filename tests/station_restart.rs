//! The lab station as a process of its own (`spfc station` on the demo's formation file, with
//! `station_heartbeat = 2`), restarted and lost while the formation drives:
//! - agents that start driving with no station heard hold (their own path's forming counts as
//!   driving) until the station's Resume;
//! - the station SIGKILLed mid-goal and started again at once: every robot drives on (its wheel
//!   commands in the ground truth never 0), the open page reconnects by itself and shows every
//!   robot running (headless Chromium, when installed), and with `--token-file` its token is
//!   the same;
//! - the station SIGKILLed for good: every robot's wheels at 0 (ground truth) no later than
//!   the heartbeat limit and a control period after the kill, and not before the limit less
//!   two heartbeat intervals (the last one sent before the kill, one lost); each agent logs why;
//! - a station started again refuses a goal while the robots stand off the formation's floor
//!   area (the reason on the page), and its Resume drives the formation on.

mod common;
#[path = "common/station.rs"]
mod station;
#[path = "common/webdriver.rs"]
mod webdriver;

use common::{Reaped, SPFC, read_truth};
use station::{all_are, request, signal, state, unix_s, wait_for};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const LIMIT_S: f64 = 2.0;

/// `spfc station` on the demo's formation and emulator; its stderr in `log`.
fn start_station(out: &Path, http: &str, token_file: &Path, log: &Path) -> Reaped {
    let agent: toml::Table = std::fs::read_to_string(out.join("agent1.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let server = agent["mocap"]["server"].as_str().unwrap().to_string();
    let data = agent["mocap"]["data_port"]
        .as_integer()
        .unwrap()
        .to_string();
    let child = Command::new(SPFC)
        .args(["station", "--formation"])
        .arg(out.join("formation.toml"))
        .args([
            "--mocap",
            &server,
            "--mocap-data-port",
            &data,
            "--http",
            http,
        ])
        .arg("--token-file")
        .arg(token_file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let c = Reaped(child);
    wait_for(Duration::from_secs(10), "the station serving", || {
        std::net::TcpStream::connect(http).is_ok()
    });
    c
}

fn kill(c: &mut Reaped) -> f64 {
    signal(c.0.id() as i32, 9);
    let _ = c.0.wait();
    unix_s()
}

#[test]
fn the_station_restarted_leaves_robots_driving_and_lost_holds_them() {
    let _one = common::one_demo_at_a_time();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("target/station-restart");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The triangle with a station of its own and its heartbeat.
    let station_port = common::free_port();
    let triangle = std::fs::read_to_string(root.join("config/triangle/formation.toml")).unwrap();
    let formation = triangle
        .replace(
            "key_file = \"formation.key\"",
            &format!(
                "key_file = {:?}\nstation = \"127.0.0.1:{station_port}\"\nstation_heartbeat = \
                 {LIMIT_S}\nfloor = [-1.5, -1.5, 2.0, 1.5]",
                root.join("config/triangle/formation.key")
                    .display()
                    .to_string()
            ),
        )
        .replace(
            "station_key = \"../test-station.pub\"",
            &format!(
                "station_key = {:?}",
                root.join("config/test-station.pub").display().to_string()
            ),
        );
    let ffile = dir.join("formation.toml");
    std::fs::write(&ffile, formation).unwrap();
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"restart\"\nformation = {:?}\nformed_after = 3.0\nduration = 100.0\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [14.0, 0.0, 0.0]\nradius = 1.0\n",
            ffile.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let demo = Command::new(SPFC)
        .args(["demo", "--quiet", "--hold", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("demo.stdout")).unwrap())
        .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
        .spawn()
        .unwrap();
    // Ctrl-C first (the demo stops its agents and emulator), then SIGKILL.
    let _demo = Interrupted(Reaped(demo));
    let logs: Vec<PathBuf> = (1..=3).map(|i| out.join(format!("agent{i}.log"))).collect();
    let log_has = |what: &str| {
        logs.iter().all(|l| {
            std::fs::read_to_string(l)
                .unwrap_or_default()
                .contains(what)
        })
    };
    // No station yet: every agent holds once it has driven for the limit without one.
    wait_for(
        Duration::from_secs(40),
        "every agent held: no station",
        || log_has("the station silent for"),
    );
    let http = format!("127.0.0.1:{}", common::free_port());
    let token_file = dir.join("station.token");
    let mut a = start_station(&out, &http, &token_file, &dir.join("station-a.log"));
    let token = std::fs::read_to_string(&token_file)
        .unwrap()
        .trim()
        .to_string();
    let control_body = |path: &str, body: &str| {
        request(&http, "POST", path, Some(&format!("Bearer {token}")), body)
    };
    let control = |path: &str| control_body(path, "");
    wait_for(Duration::from_secs(10), "every agent stopped", || {
        all_are(&state(&http), "stopped")
    });
    let s = state(&http);
    assert_eq!(s["heartbeat"]["limit_s"], LIMIT_S, "{}", s["heartbeat"]);
    assert_eq!(s["heartbeat"]["every_s"], 0.5, "{}", s["heartbeat"]);
    let (code, r) = control("/api/resume");
    assert_eq!(code, 200, "{r}");
    wait_for(Duration::from_secs(10), "running after the resume", || {
        all_are(&state(&http), "running")
    });
    let browser = webdriver::find().ok().map(|_| {
        let b = webdriver::Browser::start(dir.join("chromium-profile"));
        b.goto(&format!("http://{http}/?token={token}"));
        b
    });
    let page = |b: &webdriver::Browser| {
        b.eval(
            "return [document.getElementById('conn').textContent, \
             [...document.querySelectorAll('#agents tbody td[data-col=status]')]\
             .map(td => td.textContent)];",
        )
    };
    if let Some(b) = &browser {
        wait_for(Duration::from_secs(5), "the page live", || {
            page(b)[0] == "live"
        });
    }
    std::thread::sleep(Duration::from_secs(2));
    // Restarted at once: the robots drive on.
    let killed = kill(&mut a);
    let t_restart = unix_s();
    let mut b_station = start_station(&out, &http, &token_file, &dir.join("station-b.log"));
    eprintln!(
        "station restarted: serving {:.2} s after the kill",
        unix_s() - t_restart
    );
    if let Some(b) = &browser {
        let t0 = std::time::Instant::now();
        let mut p = page(b);
        while !(p[0] == "live"
            && p[1]
                .as_array()
                .is_some_and(|v| v.len() == 3 && v.iter().all(|s| s == "running")))
        {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "the page did not reconnect with every robot running: {p}"
            );
            std::thread::sleep(Duration::from_millis(100));
            p = page(b);
        }
        eprintln!(
            "the page live again {:.2} s after the restart",
            t0.elapsed().as_secs_f64()
        );
    }
    assert_eq!(
        std::fs::read_to_string(&token_file).unwrap().trim(),
        token,
        "the token was kept"
    );
    std::thread::sleep(Duration::from_secs(3));
    let truth = read_truth(&out.join("truth.csv"));
    let emu0 = emu0(&out);
    for id in 1..=3 {
        let idle = truth
            .iter()
            .filter(|t| t.robot == id && t.t + emu0 >= killed && t.t + emu0 <= killed + 3.0)
            .filter(|t| t.cmd == [0.0, 0.0])
            .count();
        assert_eq!(
            idle, 0,
            "robot {id}: wheels at 0 after the station's restart"
        );
    }
    wait_for(Duration::from_secs(10), "every agent running", || {
        all_are(&state(&http), "running")
    });
    // Lost for good: every robot holds within the limit and a heartbeat interval.
    let lost = kill(&mut b_station);
    wait_for(Duration::from_secs(6), "every robot standing", || {
        let truth = read_truth(&out.join("truth.csv"));
        (1..=3).all(|id| {
            truth
                .iter()
                .rev()
                .find(|t| t.robot == id)
                .is_some_and(|t| t.t + emu0 > lost && t.cmd == [0.0, 0.0])
        })
    });
    let truth = read_truth(&out.join("truth.csv"));
    for id in 1..=3 {
        let zero_at = truth
            .iter()
            .filter(|t| t.robot == id && t.t + emu0 >= lost && t.cmd == [0.0, 0.0])
            .map(|t| t.t + emu0 - lost)
            .fold(f64::INFINITY, f64::min);
        eprintln!("robot {id}: wheels 0 {zero_at:.2} s after the station was lost");
        // The last heartbeat left at most one interval (0.5 s) before the kill, and one lost
        // on the way (or sent late on a loaded machine) is allowed for; after the limit, a
        // control period and the serial thread's next write.
        assert!(
            (LIMIT_S - 1.0..=LIMIT_S + 0.3).contains(&zero_at),
            "robot {id}: held {zero_at:.2} s after the station was lost (limit {LIMIT_S} s)"
        );
    }
    // Back, with the same token: Resume drives on.
    let _c = start_station(&out, &http, &token_file, &dir.join("station-c.log"));
    wait_for(Duration::from_secs(10), "every agent stopped", || {
        all_are(&state(&http), "stopped")
    });
    // Standing beyond x = 2 m, off the floor area: a goal on the floor is refused (its plan
    // starts where they stand): at the preview, or previewed with the floor's warning and then
    // refused at Go, the reason on the page too; nothing is sent.
    let (code, r) = control_body("/api/goal", "{\"x\":1.0,\"y\":0.5,\"theta_deg\":180}");
    assert!(r.contains("floor area"), "{code} {r}");
    let (code, r) = control("/api/go");
    assert!(code >= 400, "Go off the floor area: {code} {r}");
    assert!(
        state(&http)["path"]["sent"].is_null(),
        "{}",
        state(&http)["path"]
    );
    eprintln!("Go off the floor area: {code} {r}");
    if let Some(b) = &browser {
        b.type_into("#goal-x", "1.0");
        b.type_into("#goal-y", "0.5");
        b.type_into("#goal-theta", "180");
        b.click("#set-goal");
        b.click("#go");
        wait_for(Duration::from_secs(5), "the page says why", || {
            b.eval(
                "return ['warn','refused','reply'].map(i => document.getElementById(i)\
                 .textContent).join(' | ');",
            )
            .as_str()
            .is_some_and(|t| t.contains("refused") && t.contains("floor area"))
        });
    }
    let resumed = unix_s();
    let (code, r) = control("/api/resume");
    assert_eq!(code, 200, "{r}");
    wait_for(Duration::from_secs(10), "driving after the resume", || {
        let truth = read_truth(&out.join("truth.csv"));
        (1..=3).all(|id| {
            truth
                .iter()
                .any(|t| t.robot == id && t.t + emu0 > resumed && t.cmd != [0.0, 0.0])
        })
    });
}

/// A demo interrupted (SIGINT, ≤ 15 s for it to stop its children) before it is reaped: a
/// SIGKILLed demo would leave its agents and emulator running.
struct Interrupted(Reaped);

impl Drop for Interrupted {
    fn drop(&mut self) {
        signal(self.0.0.id() as i32, 2);
        let t0 = std::time::Instant::now();
        while t0.elapsed() < Duration::from_secs(15) {
            if let Ok(Some(_)) = self.0.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// The emulator's truth time 0 (UNIX s), from its clock line.
fn emu0(out: &Path) -> f64 {
    std::fs::read_to_string(out.join("lab-emu.log"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix(lab_emu::CLOCK_LINE))
        .and_then(|v| v.trim().parse::<u64>().ok())
        .unwrap() as f64
        / 1e9
}
