//! OptiTrack's own Python client (natnetsdk 4.1.1 from PyPI) runs its sample start-up against
//! the Motive emulator: NatNet 3.1 and 4.1, multicast and unicast, and in unicast the
//! `"Bitstream,M.m"` switch. The client is the best evidence we have of what
//! Motive sends; `natnetsdk_startup.py` drives it and checks what it decoded.
//!
//! The venv comes from `scripts/py-venv.sh` (run by `.ci/run`): `target/py-venv`, or the
//! interpreter in `SPFC_PYTHON`. Without it the tests say SKIPPED, except under CI, where they fail.

use lab_emu::motive::{self, Args};
use lab_emu::world::World;
use spfc_hal::natnet::{FloorPose, Version};
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The venv's interpreter, or `None` (after saying SKIPPED) outside CI when there is none.
fn python() -> Option<PathBuf> {
    let p = std::env::var_os("SPFC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/py-venv/bin/python")
        });
    let ok = Command::new(&p)
        .args(["-c", "import natnetsdk.NatNetClient"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(p);
    }
    let why = format!(
        "no Python with natnetsdk at {} (run scripts/py-venv.sh or set SPFC_PYTHON)",
        p.display()
    );
    assert!(std::env::var_os("CI").is_none(), "{why}");
    eprintln!("SKIPPED: {why}");
    None
}

use spfc_test_support::free_port;

/// Start the emulator with two still robots, run the client against it, check its verdict.
fn startup(version: Version, unicast: bool, switch: &[Version]) {
    let Some(py) = python() else { return };
    let starts = [
        (1.0, 2.0, 30f64.to_radians()),
        (-0.5, 0.25, -120f64.to_radians()),
    ];
    let world = Arc::new(World::new(&starts));
    let args = Args {
        version,
        unicast,
        command_port: free_port(),
        data_port: free_port(),
        drop_p: 0.0,
        lost_p: 0.0,
        ..Args::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let handles = motive::spawn(&args, world, stop.clone()).unwrap();
    assert_eq!(handles.len(), 2, "emulator did not start");
    // Where Motive puts each body (its own axes), by the mapping the emulator streams with.
    let bodies: Vec<String> = starts
        .iter()
        .enumerate()
        .map(|(i, &(x, y, theta))| {
            let (p, _) = args.up.from_floor(FloorPose { x, y, theta }, args.height_m);
            format!(
                r#"{{"id": {}, "name": "create{}", "position": [{}, {}, {}]}}"#,
                i + 1,
                i + 1,
                p[0],
                p[1],
                p[2]
            )
        })
        .collect();
    let switch: Vec<String> = switch
        .iter()
        .map(|v| format!("[{}, {}]", v.major, v.minor))
        .collect();
    let spec = format!(
        r#"{{"multicast": {}, "command_port": {}, "data_port": {}, "group": "{}", "rate_hz": {}, "version": [{}, {}], "bodies": [{}], "switch": [{}]}}"#,
        !unicast,
        args.command_port,
        args.data_port,
        args.group,
        args.rate_hz,
        version.major,
        version.minor,
        bodies.join(", "),
        switch.join(", ")
    );
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/natnetsdk_startup.py");
    let out = Command::new(py).arg(script).arg(&spec).output().unwrap();
    stop.store(true, Ordering::SeqCst);
    for h in handles {
        h.join().unwrap();
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "natnetsdk failed against lab-emu {version} unicast={unicast}"
    );
    assert!(stdout.contains("natnetsdk: OK"));
}

#[test]
fn natnetsdk_starts_up_on_natnet41_multicast() {
    startup(Version::V4_1, false, &[]);
}

#[test]
fn natnetsdk_starts_up_on_natnet31_multicast() {
    startup(Version::V3_1, false, &[]);
}

#[test]
fn natnetsdk_starts_up_on_natnet31_unicast() {
    startup(Version::V3_1, true, &[]);
}

/// The sample's '3' key: the stream follows the client from 4.1 to 3.1. (Not back: the client
/// starts parsing 4.1 the moment it sends the request, so a 3.1 frame already on its way raises
/// in its command thread — a race in NatNetClient.py that no server can avoid.)
#[test]
fn natnetsdk_switches_the_unicast_bitstream_from_41_to_31() {
    startup(Version::V4_1, true, &[Version::V3_1]);
}
