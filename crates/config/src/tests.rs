use super::*;
use std::path::Path as FsPath;

const GOOD: &str = r#"
[agent]
id = 1

[robot]
port = "/tmp/lab/create1"

[controller]
period = 0.1

[path]
from = [0.0, 0.0, 0.0]
to = [4.0, 3.0, 90.0]
radius = 0.5
"#;

#[test]
fn minimal_file_takes_thesis_defaults() {
    let c = parse("a.toml", GOOD).unwrap();
    assert_eq!(c.controller.np, 5);
    assert_eq!(c.controller.w_ey, 100.0);
    assert_eq!(c.robot.model, Model::Create2);
    assert_eq!(c.wheel_base(), 0.235);
    assert_eq!(c.mocap.multicast, "auto");
    assert_eq!(c.mocap.interface, "auto");
    assert_eq!(c.mocap.data_port, None);
    assert_eq!(c.safety.pose_timeout, 0.3);
}

#[test]
fn range_error_names_file_line_key_value_and_range() {
    let t = GOOD.replace("period = 0.1", "period = 7");
    let e = parse("agent1.toml", &t).unwrap_err();
    assert_eq!(e.key, "controller.period");
    assert_eq!(e.value, "7");
    assert_eq!(e.line, Some(9));
    let msg = e.to_string();
    assert!(
        msg.starts_with("agent1.toml:9: controller.period = 7: allowed 0.01 ..= 1"),
        "{msg}"
    );
}

/// GOOD with `t` as its `[threads]` section.
fn with_threads(t: &str) -> Result<AgentConfig, ConfigError> {
    parse("a.toml", &format!("{GOOD}\n[threads]\n{t}\n"))
}

/// Each `(line, value)` is refused under `key`, quoting the value and naming `allowed`.
fn assert_refused(key: &str, allowed: &str, cases: &[(&str, &str)]) {
    for (bad, value) in cases {
        let e = with_threads(bad).unwrap_err();
        assert_eq!(e.key, key, "{e}");
        assert_eq!(e.value, *value, "{e}");
        assert!(e.to_string().contains(allowed), "{e}");
    }
}

#[test]
fn real_time_is_the_default_and_none_opts_out() {
    let c = parse("a.toml", GOOD).unwrap();
    assert_eq!(c.threads.priority.top(), Some(80));
    assert!(c.threads.mlockall);
    let with = with_threads;
    assert_eq!(
        with("priority = 40").unwrap().threads.priority.top(),
        Some(40)
    );
    let none = with("priority = \"none\"\nmlockall = false").unwrap();
    assert_eq!(none.threads.priority.top(), None);
    assert!(!none.threads.mlockall);
    assert_refused(
        "threads.priority",
        "1 ..= 99, or \"none\"",
        &[
            ("priority = 0", "0"),
            ("priority = 100", "100"),
            ("priority = \"off\"", "\"off\""),
        ],
    );
}

#[test]
fn real_time_threads_share_a_cpu_by_default_and_are_free_when_asked() {
    use spfc_hal::rt::Affinity;
    let c = parse("a.toml", GOOD).unwrap();
    assert_eq!(c.threads.cpu.affinity(), Affinity::Auto);
    assert_eq!(
        with_threads("cpu = \"auto\"")
            .unwrap()
            .threads
            .cpu
            .affinity(),
        Affinity::Auto
    );
    let with = with_threads;
    assert_eq!(
        with("cpu = 1").unwrap().threads.cpu.affinity(),
        Affinity::Cpu(1)
    );
    assert_eq!(
        with("cpu = \"none\"").unwrap().threads.cpu.affinity(),
        Affinity::Free
    );
    assert_refused(
        "threads.cpu",
        "\"auto\"",
        &[
            ("cpu = -1", "-1"),
            ("cpu = 5000", "5000"),
            ("cpu = \"last\"", "\"last\""),
        ],
    );
}

#[test]
fn unknown_key_and_wrong_type_are_syntax_errors_with_line() {
    let e = parse("a.toml", &GOOD.replace("period = 0.1", "perod = 0.1")).unwrap_err();
    assert_eq!(e.line, Some(9), "{e}");
    assert!(e.to_string().contains("perod"), "{e}");
    let e = parse("a.toml", &GOOD.replace("id = 1", "id = \"one\"")).unwrap_err();
    assert_eq!(e.line, Some(3), "{e}");
    assert_eq!(e.key, "agent.id", "{e}");
    let e = parse(
        "agent1.toml",
        &GOOD.replace("period = 0.1", "period = \"fast\""),
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "agent1.toml:9: controller.period = \"fast\": expected a number"
    );
}

#[test]
fn missing_dubins_fields_and_bad_source_are_named() {
    let e = parse("a.toml", &GOOD.replace("radius = 0.5", "")).unwrap_err();
    assert_eq!(e.key, "path.radius");
    let e = parse(
        "a.toml",
        &GOOD.replace("[path]", "[path]\nsource = \"gps\""),
    )
    .unwrap_err();
    assert_eq!(e.key, "path.source");
    assert!(e.allowed.contains("planner"));
    let e = parse(
        "a.toml",
        &GOOD.replace("[controller]", "[controller]\nnc = 9"),
    )
    .unwrap_err();
    assert_eq!(e.key, "controller.nc");
}

#[test]
fn unsafe_bounds_and_full_mode_without_consent_are_refused() {
    let e = parse(
        "a.toml",
        &format!("{GOOD}[safety]\nmax_fallback_steps = 4294967295\n"),
    )
    .unwrap_err();
    assert_eq!(e.key, "safety.max_fallback_steps", "{e}");
    let e = parse("a.toml", &format!("{GOOD}[safety]\ncommand_latch = 5\n")).unwrap_err();
    assert_eq!(e.key, "safety.command_latch", "{e}");
    let full = GOOD.replace("[robot]", "[robot]\nmode = \"full\"");
    let e = parse("a.toml", &full).unwrap_err();
    assert_eq!(e.key, "robot.mode", "{e}");
    let ok = full.replace("[robot]", "[robot]\nallow_full = true");
    assert!(parse("a.toml", &ok).is_ok());
}

#[test]
fn missing_file_is_an_error_not_a_panic() {
    let e = load(FsPath::new("/nonexistent/agent.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/agent.toml"));
}

/// A serial read timeout that would make the port's Duration panic (negative, nan, inf) or
/// stall the serial thread is refused at load, naming the key.
#[test]
fn a_read_timeout_out_of_range_is_refused_at_load() {
    for bad in ["-1.0", "nan", "inf", "21.0", "0.0"] {
        let text = GOOD.replace("[robot]", &format!("[robot]\nread_timeout_ms = {bad}"));
        let e = parse("a.toml", &text).unwrap_err();
        assert_eq!(e.key, "robot.read_timeout_ms", "{bad}: {e}");
        assert!(e.to_string().contains("0.001 ..= 20"), "{e}");
    }
    let ok = GOOD.replace("[robot]", "[robot]\nread_timeout_ms = 2.5");
    assert_eq!(parse("a.toml", &ok).unwrap().robot.read_timeout_ms, 2.5);
}

#[test]
fn a_model_section_replaces_the_nominal_robot_and_is_range_checked() {
    let with = format!(
        "{GOOD}\n[model]\ngain_right = 1.02\ngain_left = 0.97\nlag = 0.08\naccel = 0.4\nwheel_base = 0.24\n"
    );
    let c = parse("a.toml", &with).unwrap();
    assert_eq!(c.wheel_gain(), [1.02, 0.97]);
    assert_eq!(c.wheel_base(), 0.24);
    assert_eq!(c.mpc_params().accel_max, Some(0.4));
    assert_eq!(c.mpc_params().wheel_base, 0.24);
    let s = c.controller_settings(None);
    assert_eq!(s.actuation_delay, c.controller.actuation_delay + 0.08);
    // Without it: the nominal robot, every setting as before.
    let n = parse("a.toml", GOOD).unwrap();
    assert_eq!(n.wheel_gain(), [1.0, 1.0]);
    assert_eq!(n.mpc_params().accel_max, None);
    assert_eq!(
        n.controller_settings(None).actuation_delay,
        n.controller.actuation_delay
    );
    // A gain outside 0.5 ..= 1.5 is refused naming the key, value and range; so is a
    // missing key.
    let bad = with.replace("gain_left = 0.97", "gain_left = 3");
    let e = parse("a.toml", &bad).unwrap_err();
    assert_eq!((e.key.as_str(), e.value.as_str()), ("model.gain_left", "3"));
    assert!(e.allowed.contains("0.5 ..= 1.5"), "{e}");
    let missing = with.replace("lag = 0.08\n", "");
    let e = parse("a.toml", &missing).unwrap_err();
    assert!(e.to_string().contains("lag"), "{e}");
}
