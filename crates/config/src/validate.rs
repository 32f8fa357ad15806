//! The agent file's value checks: ranges, and the combinations that cannot work.

use crate::schema::*;

pub(crate) type Invalid = (Vec<&'static str>, String, String);

fn range(sec: &'static str, key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err((
            vec![sec, key],
            v.to_string(),
            format!("allowed {lo} ..= {hi}"),
        ))
    }
}

/// Long on purpose: a flat list of checks, one per key in docs/reference/agent-file.md's order, each
/// naming its key; split up, what an agent file must satisfy would no longer read in one place.
pub(crate) fn validate(c: &AgentConfig) -> Result<(), Invalid> {
    if c.agent.id == 0 {
        return Err((
            vec!["agent", "id"],
            "0".into(),
            "allowed 1 ..= 4294967295".into(),
        ));
    }
    if c.robot.port.is_empty() {
        return Err((
            vec!["robot", "port"],
            "\"\"".into(),
            "a serial device path".into(),
        ));
    }
    if let Some(b) = c.robot.wheel_base {
        range("robot", "wheel_base", b, 0.05, 1.0)?;
    }
    // A negative or non-finite timeout would make the port's Duration panic at start.
    range(
        "robot",
        "read_timeout_ms",
        c.robot.read_timeout_ms,
        0.001,
        20.0,
    )?;
    if let Some(m) = &c.model {
        range("model", "gain_right", m.gain_right, 0.5, 1.5)?;
        range("model", "gain_left", m.gain_left, 0.5, 1.5)?;
        range("model", "lag", m.lag, 0.0, 0.5)?;
        range("model", "accel", m.accel, 0.05, 10.0)?;
        range("model", "wheel_base", m.wheel_base, 0.05, 1.0)?;
        for (key, r) in [
            ("residual_position_m", m.residual_position_m),
            ("residual_heading_rad", m.residual_heading_rad),
        ] {
            if let Some(r) = r {
                range("model", key, r, 0.0, 1.0)?;
            }
        }
    }
    let k = &c.controller;
    range("controller", "period", k.period, 0.01, 1.0)?;
    range("controller", "np", k.np as f64, 1.0, 200.0)?;
    range("controller", "nc", k.nc as f64, 1.0, k.np as f64)?;
    range("controller", "ds", k.ds, 0.001, 1.0)?;
    for (key, w) in [
        ("w_ey", k.w_ey),
        ("w_epsi", k.w_epsi),
        ("w_sdot", k.w_sdot),
        ("w_du", k.w_du),
    ] {
        range("controller", key, w, 0.0, 1e6)?;
    }
    range("controller", "v_min", k.v_min, 0.0, 2.0)?;
    range("controller", "v_max", k.v_max, k.v_min.max(0.0) + 1e-6, 2.0)?;
    range("controller", "w_min", k.w_min, -10.0, 0.0)?;
    range("controller", "w_max", k.w_max, 0.0, 10.0)?;
    if let Some(v) = k.wheel_speed_max {
        range("controller", "wheel_speed_max", v, 0.01, 0.5)?;
    }
    if let Some(a) = k.accel_max {
        range("controller", "accel_max", a, 0.01, 10.0)?;
    }
    range("controller", "sdot_ref", k.sdot_ref, 0.0, k.v_max)?;
    range("controller", "ey_ref", k.ey_ref, -2.0, 2.0)?;
    range("controller", "actuation_delay", k.actuation_delay, 0.0, 0.5)?;
    range("controller", "bias_distance", k.bias_distance, 0.0, 10.0)?;
    range("controller", "pose_wait", k.pose_wait, 0.0, k.period / 2.0)?;
    let s = &c.safety;
    // Bounds a robot stays safe within: a pose a second old, a command latched a second, or
    // twenty shifted plans in a row already mean metres driven blind at full speed.
    range("safety", "pose_timeout", s.pose_timeout, 0.01, 1.0)?;
    range("safety", "command_latch", s.command_latch, 0.05, 1.0)?;
    range(
        "safety",
        "max_fallback_steps",
        s.max_fallback_steps as f64,
        0.0,
        20.0,
    )?;
    if c.robot.mode == OiModeSetting::Full && !c.robot.allow_full {
        return Err((
            vec!["robot", "mode"],
            "\"full\"".into(),
            "\"safe\", or \"full\" together with robot.allow_full = true (Full mode turns off \
             the robot's own cliff and wheel-drop stops)"
                .into(),
        ));
    }
    range("mocap", "max_latency", c.mocap.max_latency, 0.0, 1.0)?;
    range("safety", "stall_after", s.stall_after, 0.0, 10.0)?;
    range("safety", "v_cap", s.v_cap, 0.0, 0.5)?;
    range("safety", "w_cap", s.w_cap, 0.0, 10.0)?;
    range("mocap", "max_jump", c.mocap.max_jump, 0.001, 100.0)?;
    range(
        "mocap",
        "connect_timeout",
        c.mocap.connect_timeout,
        0.1,
        600.0,
    )?;
    let m = &c.mocap;
    let group_ok = m.multicast.is_empty()
        || m.multicast == "auto"
        || m.multicast
            .parse::<std::net::Ipv4Addr>()
            .is_ok_and(|g| g.is_multicast());
    if !group_ok {
        return Err((
            vec!["mocap", "multicast"],
            format!("{:?}", m.multicast),
            "\"auto\" (as Motive streams), an IPv4 group in 224.0.0.0/4, or \"\" (unicast)".into(),
        ));
    }
    if m.interface != "auto" && m.interface.parse::<std::net::Ipv4Addr>().is_err() {
        return Err((
            vec!["mocap", "interface"],
            format!("{:?}", m.interface),
            "\"auto\" (the address of the route to mocap.server) or an IPv4 address of this computer"
                .into(),
        ));
    }
    if m.data_port == Some(0) {
        return Err((
            vec!["mocap", "data_port"],
            "0".into(),
            "allowed 1 ..= 65535".into(),
        ));
    }
    if let Some(v) = &c.mocap.natnet_version {
        let ok = v
            .split_once('.')
            .is_some_and(|(a, b)| a.parse::<u8>().is_ok() && b.parse::<u8>().is_ok());
        if !ok {
            return Err((
                vec!["mocap", "natnet_version"],
                format!("{v:?}"),
                "\"M.m\", e.g. \"3.1\" or \"4.1\"".into(),
            ));
        }
    }
    let bad_priority = |v: String| {
        Err((
            vec!["threads", "priority"],
            v,
            "a SCHED_FIFO priority 1 ..= 99, or \"none\" (normal scheduling)".into(),
        ))
    };
    match &c.threads.priority {
        PrioritySetting::Number(n) if !(1..=99).contains(n) => return bad_priority(n.to_string()),
        PrioritySetting::Word(w) if w != "none" => return bad_priority(format!("{w:?}")),
        _ => {}
    }
    let bad_cpu = |v: String| {
        Err((
            vec!["threads", "cpu"],
            v,
            "\"auto\" (the last allowed CPU), a CPU number 0 ..= 4095, or \"none\" (any CPU)"
                .into(),
        ))
    };
    match &c.threads.cpu {
        CpuSetting::Number(n) if !(0..=4095).contains(n) => return bad_cpu(n.to_string()),
        CpuSetting::Word(w) if w != "auto" && w != "none" => return bad_cpu(format!("{w:?}")),
        _ => {}
    }
    range("log", "summary_period", c.log.summary_period, 0.1, 3600.0)?;
    let p = &c.path;
    match p.source.as_str() {
        "dubins" => {
            for (key, v) in [("from", p.from), ("to", p.to)] {
                match v {
                    None => {
                        return Err((
                            vec!["path", key],
                            "(missing)".into(),
                            "[x m, y m, heading deg] for source = \"dubins\"".into(),
                        ));
                    }
                    Some(a) if a.iter().any(|x| !x.is_finite()) => {
                        return Err((
                            vec!["path", key],
                            format!("{a:?}"),
                            "three finite numbers".into(),
                        ));
                    }
                    _ => {}
                }
            }
            match p.radius {
                None => {
                    return Err((
                        vec!["path", "radius"],
                        "(missing)".into(),
                        "a turning radius > 0 (m) for source = \"dubins\"".into(),
                    ));
                }
                Some(r) => range("path", "radius", r, 1e-3, 1e3)?,
            }
        }
        "file" => {
            if p.file.is_none() {
                return Err((
                    vec!["path", "file"],
                    "(missing)".into(),
                    "a segment file for source = \"file\"".into(),
                ));
            }
        }
        "planner" => {}
        other => {
            return Err((
                vec!["path", "source"],
                format!("{other:?}"),
                "\"dubins\", \"file\" or \"planner\"".into(),
            ));
        }
    }
    Ok(())
}
