//! The MCAP recordings of a real-time demo, read back by an independent reader (the PyPI
//! `mcap` package, in the venv of `scripts/py-venv.sh`): `lab.mcap` and every agent's
//! `run.mcap` are finished (summary, indexes, zstd chunks), carry the Foxglove schemas, a pose
//! track per robot at the mocap rate and telemetry at the control rate, in time order, and the
//! agents' poses lie within 2 cm of the emulator's ground truth at the poses' own timestamps.
//! `mcap_readback.py` holds the checks. Without the venv: SKIPPED, except under CI.

mod common;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

/// One run at a time: a lockstep run's CPU load beside a real-time demo would disturb it.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn python() -> Option<PathBuf> {
    let p = std::env::var_os("SPFC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/py-venv/bin/python")
        });
    let ok = Command::new(&p)
        .args(["-c", "import mcap.reader"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(p);
    }
    let why = format!(
        "no Python with the mcap reader at {} (run scripts/py-venv.sh or set SPFC_PYTHON)",
        p.display()
    );
    assert!(std::env::var_os("CI").is_none(), "{why}");
    eprintln!("SKIPPED: {why}");
    None
}

fn read_back(py: &std::path::Path, args: &[&std::ffi::OsStr]) -> bool {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_readback.py");
    let r = Command::new(py).arg(script).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&r.stderr));
    r.status.success() && stdout.contains("mcap: OK")
}

/// `spfc sim` writes `lab.mcap` too: the simulated truth at the lockstep's 50 Hz truth clock,
/// each agent's series at the control rate.
#[test]
fn a_lockstep_run_leaves_a_lab_recording() {
    let Some(py) = python() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("spfc-mcap-sim-{}", std::process::id()));
    let mut child = Command::new(common::SPFC)
        .args(["sim", "--scenario", "triangle", "--no-plots", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = common::wait_bounded(&mut child, Duration::from_secs(120), "spfc sim");
    assert!(st.success(), "spfc sim: {st:?}");
    let ok = read_back(
        &py,
        &[
            "--sim".as_ref(),
            out.as_os_str(),
            "1,2,3".as_ref(),
            "50".as_ref(),
            "10".as_ref(),
        ],
    );
    if ok {
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(ok, "the mcap reader refused {}", out.display());
}

#[test]
fn a_demo_leaves_recordings_an_independent_reader_decodes() {
    let Some(py) = python() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("spfc-mcap-{}", std::process::id()));
    let mut child = Command::new(common::SPFC)
        .args(["demo", "--quiet", "--scenario", "triangle", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let st = common::wait_bounded(&mut child, Duration::from_secs(150), "spfc demo");
    assert!(st.success(), "spfc demo: {st:?}");
    // The triangle: agents 1–3; NatNet at the emulator's 120 Hz; the control period 0.1 s
    // (the agent files' default).
    let ok = read_back(
        &py,
        &[
            out.as_os_str(),
            "1,2,3".as_ref(),
            "120".as_ref(),
            "10".as_ref(),
        ],
    );
    if ok {
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(
        ok,
        "the mcap reader refused the recordings of {}",
        out.display()
    );
}
