//! The experiment commands end to end through the binary: a bad `--set` refused before
//! anything runs, a paired `spfc sweep` with its table, JSON and plot, and `spfc results`
//! labelling its rows by what differs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SPFC: &str = env!("CARGO_BIN_EXE_spfc");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spfc-exp-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn spfc(cwd: &Path, args: &[&str]) -> Output {
    Command::new(SPFC)
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run spfc")
}

#[test]
fn a_bad_set_is_refused_naming_the_key_and_nothing_runs() {
    let d = scratch("bad-set");
    for (kv, named) in [
        ("controller.w_eyy=3", "controller.w_eyy = (unknown key)"),
        (
            "controller.w_ey=abc",
            "controller.w_ey = \"abc\": expected a number",
        ),
        (
            "controller.w_ey=-3",
            "controller.w_ey = -3: allowed 0 ..= 1000000",
        ),
        (
            "scenario.realism.net_loss=2",
            "scenario.realism.net_loss = 2: allowed 0 ..= 1",
        ),
    ] {
        for cmd in ["sim", "sweep"] {
            let o = spfc(&d, &[cmd, "--set", kv]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{cmd} --set {kv}: {err}");
            assert!(err.contains(&format!("--set {kv}")), "{err}");
            assert!(err.contains(named), "{cmd} --set {kv}: {err}");
        }
    }
    // `spfc run` reads no scenario: a scenario key is refused, not ignored.
    let o = spfc(
        &d,
        &["run", "--config", "x.toml", "--set", "scenario.duration=3"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("reads no scenario file"));
    let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
    assert!(left.is_empty(), "nothing ran, nothing written: {left:?}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_sweep_pairs_the_seeds_and_results_labels_what_differs() {
    let d = scratch("sweep");
    let o = spfc(
        &d,
        &[
            "sweep",
            "--seeds",
            "1-3",
            "--set",
            "scenario.realism.net_loss=0.05",
            "--vs",
            "controller.w_ey=300",
            "--out",
            "sw",
            "--jobs",
            "2",
        ],
    );
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{table}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // One row per metric, each with its wins adding up to the seeds.
    let rows: Vec<&str> = table
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(" | ") && !l.starts_with("| metric"))
        .collect();
    assert_eq!(rows.len(), 9, "{table}");
    for r in &rows {
        let c: Vec<&str> = r.split('|').map(str::trim).collect();
        let (a, b, t): (usize, usize, usize) = (
            c[7].parse().unwrap(),
            c[8].parse().unwrap(),
            c[9].parse().unwrap(),
        );
        assert_eq!(a + b + t, 3, "{r}");
    }
    let sw = d.join("sw");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sw.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(j["runs"].as_array().unwrap().len(), 6);
    assert_eq!(j["interrupted"], false);
    assert_eq!(j["table"].as_array().unwrap().len(), 9);
    assert!(std::fs::metadata(sw.join("sweep.png")).unwrap().len() > 10_000);
    // Both sides ran the same seeds: the same start, so the same forming time on seed 1
    // would be a coincidence only if w_ey did nothing; the settings say which is which.
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sw.join("b/seed-1/metrics.json")).unwrap())
            .unwrap();
    assert_eq!(m["settings"]["resolved"]["controller.w_ey"], 300.0);
    assert_eq!(m["settings"]["set"][0], "scenario.realism.net_loss=0.05");
    assert_eq!(m["settings"]["set"][1], "controller.w_ey=300");
    let o = spfc(&sw, &["results", "a/seed-1", "b/seed-2"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}");
    assert!(
        out.contains("a/seed-1, seed=1, controller.w_ey=100"),
        "{out}"
    );
    assert!(
        out.contains("b/seed-2, seed=2, controller.w_ey=300"),
        "{out}"
    );
    assert!(out.contains("| controller.w_ey | 100.0 | 300.0 |"), "{out}");
    // An explicit --out that spfc made is cleared and reused; a user's folder is refused.
    std::fs::create_dir_all(d.join("mine")).unwrap();
    std::fs::write(d.join("mine/notes.txt"), "keep").unwrap();
    let o = spfc(&d, &["sweep", "--seeds", "1", "--out", "mine"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read_to_string(d.join("mine/notes.txt")).unwrap(),
        "keep"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn default_output_folders_never_clobber_an_earlier_run() {
    let d = scratch("fresh");
    let args = ["sim", "--no-plots", "--set", "controller.w_ey=200"];
    assert!(spfc(&d, &args).status.success());
    assert!(spfc(&d, &args).status.success());
    let runs: Vec<String> = std::fs::read_dir(d.join("sim-out"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(runs.len(), 2, "{runs:?}");
    assert!(runs.iter().all(|r| r.starts_with("triangle-2")), "{runs:?}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn ctrl_c_keeps_the_finished_runs_of_a_sweep() {
    let d = scratch("ctrl-c");
    // Twelve robots on 200 seeds: far longer than the second this test waits.
    let mut child = Command::new(SPFC)
        .args([
            "sweep",
            "--scenario",
            "twelve",
            "--seeds",
            "1-200",
            "--jobs",
            "2",
            "--out",
            "sw",
        ])
        .current_dir(&d)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let json = d.join("sw/sweep.json");
    // Wait for the first run to be written, then interrupt.
    let t0 = std::time::Instant::now();
    while !d.join("sw/a").is_dir() && t0.elapsed() < std::time::Duration::from_secs(30) {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let t1 = std::time::Instant::now();
    let st = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(
            t1.elapsed() < std::time::Duration::from_secs(30),
            "the sweep did not stop after SIGINT"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert_eq!(st.code(), Some(130));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["interrupted"], true);
    let runs = j["runs"].as_array().unwrap().len();
    assert!((1..200).contains(&runs), "{runs} runs kept");
    // Every run kept has its metrics.json.
    let written = std::fs::read_dir(d.join("sw/a")).unwrap().count();
    assert_eq!(written, runs);
    let _ = std::fs::remove_dir_all(&d);
}
