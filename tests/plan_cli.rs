//! `spfc plan` as a user runs it: the process, its stdout and exit code.

use std::process::Command;

fn spfc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(args)
        .output()
        .expect("spawn spfc")
}

#[test]
fn plan_json_is_one_object_with_segments_and_samples() {
    let out = spfc(&[
        "plan", "--from", "0,0,0", "--to", "4,3,90", "--radius", "0.5", "--json", "--step", "0.5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    let word = v["word"].as_str().unwrap();
    let segs = v["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 3);
    let sum: f64 = segs.iter().map(|s| s["length"].as_f64().unwrap()).sum();
    assert!((sum - v["length"].as_f64().unwrap()).abs() < 1e-12);
    for (k, s) in word.chars().zip(segs) {
        assert_eq!(s["kind"].as_str().unwrap(), k.to_string());
    }
    let samples = v["samples"].as_array().unwrap();
    let last = samples.last().unwrap().as_array().unwrap();
    // The last sample is the goal: (4, 3) heading 90° = π/2 rad.
    assert!((last[1].as_f64().unwrap() - 4.0).abs() < 1e-9);
    assert!((last[2].as_f64().unwrap() - 3.0).abs() < 1e-9);
    let psi = last[3].as_f64().unwrap();
    assert!((spfc_core::path::wrap_angle(psi) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
}

#[test]
fn plan_bad_arguments_exit_2_naming_the_argument() {
    for (args, needle) in [
        (
            vec!["plan", "--from", "0,0", "--to", "1,1,0", "--radius", "1"],
            "--from",
        ),
        (
            vec!["plan", "--from", "0,0,0", "--to", "1,x,0", "--radius", "1"],
            "--to",
        ),
        (
            vec!["plan", "--from", "0,0,0", "--to", "1,1,0", "--radius", "0"],
            "--radius",
        ),
        (
            vec!["plan", "--from", "0,0,0", "--to", "1,1,0", "--radius", "-1"],
            "--radius",
        ),
        (
            vec![
                "plan", "--from", "0,0,0", "--to", "1,1,0", "--radius", "1", "--step", "0",
            ],
            "--step",
        ),
    ] {
        let out = spfc(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one-line error: {err}");
    }
}

#[test]
fn plan_negative_coordinates_are_values_not_flags() {
    let out = spfc(&[
        "plan",
        "--from",
        "-1,-2,-90",
        "--to",
        "3,-2,90",
        "--radius",
        "0.5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("length"));
}
