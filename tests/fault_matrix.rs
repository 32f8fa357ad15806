//! The fault matrix (reliability issue): each row a scripted fault in the emulated lab
//! (`spfc demo` on a short triangle scenario), with its expected outcome asserted from the
//! emulator's ground truth and the agents' own logs. For every row the telemetry of every
//! surviving process has no gap (one row per control period) and its latency log reads back.

mod common;

use common::{SPFC, read_truth, telemetry, wait_bounded};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// One lab at a time: each row is a whole lab in real time on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Run {
    dir: PathBuf,
    m: serde_json::Value,
    /// The demo's exit status and what it printed on stderr.
    status: std::process::ExitStatus,
    stderr: String,
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Run {
    fn start(&self) -> f64 {
        self.m["start_emu_s"].as_f64().unwrap()
    }
    fn log(&self, id: u32) -> String {
        std::fs::read_to_string(self.dir.join(format!("out/agent{id}.log"))).unwrap_or_default()
    }
    fn summary(&self, id: u32) -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(self.dir.join(format!("out/agent{id}/summary.json"))).unwrap(),
        )
        .unwrap()
    }
    /// Ground-truth rows of robot `r` between emulator times [a, b].
    fn truth(&self, r: usize, a: f64, b: f64) -> Vec<common::Truth> {
        read_truth(&self.dir.join("out/truth.csv"))
            .into_iter()
            .filter(|t| t.robot == r && t.t >= a && t.t <= b)
            .collect()
    }
    fn finished(&self) -> bool {
        self.m["time_to_finish_s"].as_f64().is_some()
    }
    /// Telemetry of agent `id` is complete: one row per period, no gap over 2.5 periods.
    fn assert_logs_complete(&self, id: u32) {
        let rows = telemetry(&self.dir.join(format!("out/agent{id}/telemetry.csv")));
        assert!(rows.len() > 50, "agent {id}: {} telemetry rows", rows.len());
        let t: Vec<f64> = rows
            .iter()
            .filter_map(|r| r.get("t")?.parse().ok())
            .collect();
        let gap = t.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
        assert!(gap < 0.25, "agent {id}: telemetry gap of {gap:.3} s");
        let log =
            latency_hist::log::Log::read(&self.dir.join(format!("out/agent{id}/latency.hlog")));
        assert!(log.is_ok(), "agent {id}: latency log: {:?}", log.err());
    }
}

/// Run the short triangle with `faults` (TOML `[[fault]]` tables, times after the start); the
/// demo must exit 0 (a complete run).
fn run(name: &str, faults: &str, duration: f64) -> Run {
    let r = run_any(name, faults, duration);
    assert!(
        r.status.success(),
        "{name}: demo {:?}: {}",
        r.status,
        r.stderr
    );
    r
}

/// The same, whatever the demo's exit status.
fn run_any(name: &str, faults: &str, duration: f64) -> Run {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("spfc-faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let formation = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/triangle/formation.toml");
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"{name}\"\nformation = {:?}\nformed_after = 5.0\nduration = {duration}\n\
             [path]\nfrom = [0.0, 0.0, 0.0]\nto = [5.0, 1.0, 0.0]\nradius = 1.0\n[controller]\nwheel_speed_max = 0.5\n{faults}",
            formation.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let mut child = Command::new(SPFC)
        .args([
            "demo",
            "--quiet",
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("demo.stderr")).unwrap())
        .spawn()
        .unwrap();
    let status = wait_bounded(
        &mut child,
        Duration::from_secs(duration as u64 + 60),
        "spfc demo",
    );
    let stderr = std::fs::read_to_string(dir.join("demo.stderr")).unwrap_or_default();
    let m =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    Run {
        dir,
        m,
        status,
        stderr,
    }
}

/// First emulator time ≥ `from` at which robot `r`'s wheel commands are zero.
fn stopped_at(run: &Run, r: usize, from: f64) -> Option<f64> {
    run.truth(r, from, f64::INFINITY)
        .iter()
        .find(|t| t.cmd == [0.0, 0.0])
        .map(|t| t.t)
}

fn mean_speed(run: &Run, r: usize, a: f64, b: f64) -> f64 {
    let rows = run.truth(r, a, b);
    rows.iter().map(|t| t.v.abs()).sum::<f64>() / rows.len().max(1) as f64
}

#[test]
fn mocap_stream_lost_stops_every_robot_then_all_resume() {
    let r = run(
        "mocap",
        "[[fault]]\nagent = 1\nkind = \"mocap_off\"\nfrom = 8.0\nto = 10.0\n",
        60.0,
    );
    let t0 = r.start() + 8.0;
    for robot in 1..=3 {
        let s = stopped_at(&r, robot, t0).expect("stopped");
        // Pose timeout 0.3 s + one period 0.1 s + serial transit.
        assert!(
            s - t0 <= 0.45,
            "robot {robot} stopped {:.3} s after the stream was lost",
            s - t0
        );
        r.assert_logs_complete(robot as u32);
    }
    assert!(r.finished(), "all resumed and finished: {}", r.m);
}

#[test]
fn one_rigid_body_lost_for_2_s_stops_that_robot_and_the_others_wait() {
    let r = run(
        "hide",
        "[[fault]]\nagent = 2\nkind = \"hide\"\nfrom = 8.0\nto = 10.0\n",
        60.0,
    );
    let t0 = r.start() + 8.0;
    let s = stopped_at(&r, 2, t0).expect("robot 2 stopped");
    assert!(
        s - t0 <= 0.45,
        "robot 2 stopped {:.3} s after it was lost",
        s - t0
    );
    for robot in [1, 3] {
        let v = mean_speed(&r, robot, t0 + 1.0, t0 + 2.0);
        assert!(
            v < 0.1,
            "robot {robot} kept driving at {v:.3} m/s while robot 2 was lost"
        );
    }
    assert!(r.finished(), "{}", r.m);
    for id in 1..=3 {
        r.assert_logs_complete(id);
    }
}

#[test]
fn unplugged_serial_port_reconnects_and_the_formation_resumes() {
    let r = run(
        "unplug",
        "[[fault]]\nagent = 2\nkind = \"unplug\"\nfrom = 8.0\nto = 11.0\n",
        70.0,
    );
    let t1 = r.start() + 11.0;
    assert!(
        r.summary(2)["base"]["reconnects"].as_u64().unwrap() >= 1,
        "{}",
        r.summary(2)
    );
    // A Create keeps its last command while the cable is out (nothing can reach it); the
    // moment the port is back the first thing it hears is the stop, before any new drive.
    let t0 = r.start() + 8.0;
    let during = r.truth(2, t0 + 0.5, t1);
    let kept = during.first().map(|t| t.cmd).unwrap_or_default();
    let after = r.truth(2, t1, t1 + 3.0);
    let first_new = after
        .iter()
        .find(|t| t.cmd != kept)
        .expect("the re-plugged robot heard something");
    let stop_at = after.iter().find(|t| t.cmd == [0.0, 0.0]).map(|t| t.t);
    let replug = after[0];
    let d = (first_new.x - replug.x).hypot(first_new.y - replug.y);
    eprintln!(
        "unplug: command kept while unplugged {kept:?}; first command after the re-plug {:?} \
         {:.3} s after it, {:.1} cm driven in between",
        first_new.cmd,
        first_new.t - replug.t,
        d * 100.0
    );
    assert_eq!(first_new.cmd, [0.0, 0.0], "the stop comes first");
    assert!(stop_at.is_some_and(|s| s - replug.t <= 0.5), "{stop_at:?}");
    assert!(
        d <= 0.05,
        "{:.3} m driven between the re-plug and the stop",
        d
    );
    let moving = r.truth(2, t1, t1 + 3.0).iter().any(|t| t.v > 0.05);
    assert!(moving, "robot 2 drives again within 3 s of the re-plug");
    assert!(r.finished(), "{}", r.m);
    for id in 1..=3 {
        r.assert_logs_complete(id);
    }
}

#[test]
fn wheel_drop_pauses_that_robot_and_the_neighbours_wait() {
    let r = run(
        "wheeldrop",
        "[[fault]]\nagent = 3\nkind = \"wheeldrop\"\nfrom = 8.0\nto = 11.0\n",
        70.0,
    );
    let t0 = r.start() + 8.0;
    let during = r.truth(3, t0 + 0.5, t0 + 3.0);
    assert!(
        during.iter().all(|t| t.cmd == [0.0, 0.0] && t.mode <= 1),
        "robot 3 stopped in Passive"
    );
    for robot in [1, 2] {
        let v = mean_speed(&r, robot, t0 + 1.5, t0 + 3.0);
        assert!(v < 0.1, "robot {robot} kept driving at {v:.3} m/s");
    }
    assert!(r.log(3).contains("base_paused"), "the pause is logged");
    assert!(r.finished(), "{}", r.m);
}

/// A robot held by hand for 3 s while commanded to drive: after 0.5 s without motion it is
/// `stalled` (logged), its wheel commands go to 0, its neighbours wait, and it drives on after
/// the release.
#[test]
fn a_held_robot_is_reported_stalled_and_the_neighbours_wait() {
    let r = run(
        "held",
        "[[fault]]\nagent = 2\nkind = \"hold\"\nfrom = 8.0\nto = 11.0\n",
        70.0,
    );
    let t0 = r.start() + 8.0;
    assert!(r.log(2).contains("stalled"), "{}", r.log(2));
    // Stall after 0.5 s without motion, plus a period and the command's way to the wheels.
    let s = stopped_at(&r, 2, t0).expect("robot 2 commanded to 0");
    assert!(s - t0 <= 0.9, "robot 2 at 0 {:.3} s after the hold", s - t0);
    for robot in [1, 3] {
        let v = mean_speed(&r, robot, t0 + 1.5, t0 + 3.0);
        assert!(v < 0.1, "robot {robot} kept driving at {v:.3} m/s");
    }
    assert!(mean_speed(&r, 2, t0 + 5.0, t0 + 7.0) > 0.05, "drives on");
    assert!(r.finished(), "{}", r.m);
}

/// A bumper pressed for 2 s (the Create itself ignores it in Safe mode): spfc stops that
/// robot within a period and the sensor's report, its neighbours wait, and it drives on once
/// the bumper is released.
#[test]
fn bump_stops_that_robot_and_the_neighbours_wait() {
    let r = run(
        "bump",
        "[[fault]]\nagent = 2\nkind = \"bump\"\nfrom = 8.0\nto = 10.0\n",
        70.0,
    );
    let t0 = r.start() + 8.0;
    let s = stopped_at(&r, 2, t0).expect("robot 2 commanded to 0");
    assert!(s - t0 <= 0.3, "robot 2 at 0 {:.3} s after the bump", s - t0);
    let during = r.truth(2, s + 0.5, t0 + 2.0);
    assert!(during.iter().all(|t| t.cmd == [0.0, 0.0]), "held at 0");
    for robot in [1, 3] {
        let v = mean_speed(&r, robot, t0 + 1.0, t0 + 2.0);
        assert!(v < 0.1, "robot {robot} kept driving at {v:.3} m/s");
    }
    assert!(mean_speed(&r, 2, t0 + 4.0, t0 + 6.0) > 0.05, "drives on");
    assert!(r.finished(), "{}", r.m);
}

#[test]
fn garbage_on_the_serial_stream_gives_no_wrong_command_and_counters_rise() {
    let r = run(
        "garbage",
        "[[fault]]\nagent = 1\nkind = \"garbage\"\nfrom = 5.0\nto = 10.0\n[[fault]]\nagent = 2\nkind = \"corrupt\"\nfrom = 5.0\nto = 10.0\n",
        60.0,
    );
    let base1 = &r.summary(1)["base"];
    assert!(
        base1["skipped_bytes"].as_u64().unwrap() > 0,
        "garbage skipped and counted: {base1}"
    );
    let base2 = &r.summary(2)["base"];
    assert!(
        base2["bad_checksums"].as_u64().unwrap() + base2["skipped_bytes"].as_u64().unwrap() > 0,
        "{base2}"
    );
    // No wrong command: the robots still track within the path goal through the fault.
    let w = &r.m["worst_formed"];
    assert!(w["ey_max_m"].as_f64().unwrap() <= 0.02, "{w}");
    assert!(r.finished(), "{}", r.m);
}

#[test]
fn a_killed_neighbour_is_dropped_and_the_others_finish_degraded() {
    let r = run(
        "kill",
        "[[fault]]\nagent = 3\nkind = \"kill\"\nfrom = 8.0\nto = 9.0\n",
        60.0,
    );
    assert_eq!(r.m["killed"], serde_json::json!([3]));
    for id in [1, 2] {
        let s = r.summary(id);
        assert!(
            s["consensus"]["timeouts"].as_u64().unwrap() >= 1,
            "agent {id} dropped agent 3: {s}"
        );
        assert!(
            r.log(id).contains("consensus degraded (1 of 2"),
            "agent {id} flagged degraded"
        );
        let rows = telemetry(&r.dir.join(format!("out/agent{id}/telemetry.csv")));
        assert!(
            rows.iter()
                .any(|x| x.get("status").map(String::as_str) == Some("end_of_path")),
            "agent {id} finished"
        );
        r.assert_logs_complete(id);
    }
}

#[test]
fn an_agent_with_another_path_refuses_to_start_and_says_why() {
    let r = run_any(
        "wrongpath",
        "[[fault]]\nagent = 3\nkind = \"wrong_path\"\nfrom = 0.0\nto = 1.0\n",
        12.0,
    );
    // Nobody starts. Forming may drive a robot into its slot (agent 3 into its own path's),
    // but never farther than it was placed from it: each stays within 15 cm, the capture
    // distance, of where it was placed, and no agent ever tracks.
    for robot in 1..=3 {
        let rows = r.truth(robot, 0.0, f64::INFINITY);
        let (x0, y0) = (rows[0].x, rows[0].y);
        let went = rows
            .iter()
            .map(|t| (t.x - x0).hypot(t.y - y0))
            .fold(0.0, f64::max);
        assert!(went < 0.15, "robot {robot} went {went:.3} m");
        let tracked = telemetry(&r.dir.join(format!("out/agent{robot}/telemetry.csv")))
            .iter()
            .any(|x| x.get("status").map(String::as_str) == Some("tracking"));
        assert!(!tracked, "agent {robot} tracked");
    }
    let said = (1..=3).any(|id| r.log(id).contains("drives another path"));
    assert!(said, "a log says why: {}", r.log(1));
    // The demo does not pass this off as a run: it names the agent, shows its log's last
    // lines, exits non-zero and records the run as incomplete.
    assert_eq!(r.status.code(), Some(1), "{}", r.stderr);
    for id in 1..=3 {
        let said = format!("agent {id} never started driving");
        assert!(r.stderr.contains(&said), "{}", r.stderr);
        assert!(r.m["incomplete"].to_string().contains(&said), "{}", r.m);
    }
    assert!(r.stderr.contains("drives another path"), "{}", r.stderr);
    assert_eq!(r.m["complete"], false, "{}", r.m);
}
