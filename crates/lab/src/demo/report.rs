//! The table a demo prints at its end, with the thesis's figures beside ours.

use crate::metrics::Metrics;

/// The thesis's figures per scenario (docs/concepts/method.md §8), for the table beside ours.
pub fn thesis_row(name: &str) -> &'static str {
    match name {
        "triangle" => "path error 7 cm, formation error 6.48 cm (hardware)",
        "six" => "position 1.099 cm, heading 5.3°, formation 8 cm (simulation)",
        "twelve" => "path 14 cm at start, formation 19.9 cm, w saturated on curves",
        "failure" => "others slow down, agent 3 \"quickly rejoins\"",
        _ => "-",
    }
}

/// The metrics table printed at the end of a run.
pub fn table(m: &Metrics) -> String {
    let mut t = String::new();
    let cm = |x: f64| format!("{:.2} cm", x * 100.0);
    t.push_str(&format!(
        "scenario {} ({} agents), formed after {:.0} s, duration {:.1} s\n",
        m.scenario, m.agents, m.formed_after_s, m.duration_s
    ));
    t.push_str(&format!("thesis: {}\n", thesis_row(&m.scenario)));
    t.push_str(&format!(
        "{:<26} {:>12} {:>14}\n",
        "spfc (worst agent)", "after forming", "incl. start-up"
    ));
    for (k, a, b) in [
        (
            "max |e_y − e_y,ref|",
            cm(m.worst_formed.ey_max_m),
            cm(m.worst_all.ey_max_m),
        ),
        (
            "RMS |e_y − e_y,ref|",
            cm(m.worst_formed.ey_rms_m),
            cm(m.worst_all.ey_rms_m),
        ),
        (
            "max |e_ψ|",
            format!("{:.2}°", m.worst_formed.epsi_max_deg),
            format!("{:.2}°", m.worst_all.epsi_max_deg),
        ),
        (
            "formation error (path)",
            cm(m.worst_formed.formation_path_max_m),
            cm(m.worst_all.formation_path_max_m),
        ),
        (
            "formation error (plane)",
            cm(m.worst_formed.formation_plane_max_m),
            cm(m.worst_all.formation_plane_max_m),
        ),
    ] {
        t.push_str(&format!("{k:<26} {a:>12} {b:>14}\n"));
    }
    t.push_str(&format!(
        "inputs at a bound: {:.1} % of control steps\n",
        m.saturated_fraction * 100.0
    ));
    if let Some(f) = m.time_to_finish_s {
        t.push_str(&format!("time to finish: {f:.1} s\n"));
    }
    if let Some(f) = &m.failure {
        t.push_str(&format!(
            "failure: others' fastest speed during the hold {:.3} m/s; held agent back within 2 cm {}\n",
            f.hold_max_speed_mps,
            f.rejoin_s.map_or("never".into(), |r| format!("{r:.1} s after release"))
        ));
    }
    t
}
