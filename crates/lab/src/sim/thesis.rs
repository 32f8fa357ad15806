//! The thesis's numbers (docs/concepts/method.md §8) beside ours, with the scenario goals (docs/results/demo.md). Shared by
//! `spfc sim` and anything else that prints a metrics table.

use crate::metrics::Metrics;
use std::fmt::Write;

/// One row of the comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    pub what: &'static str,
    pub thesis: &'static str,
    /// Our figure, formatted, and the number it was made from (SI units).
    pub ours: String,
    pub value: f64,
    /// The goal, formatted, and whether it is met.
    pub goal: &'static str,
    pub met: bool,
}

fn cm(x: f64) -> String {
    format!("{:.2} cm", x * 100.0)
}

fn row(
    what: &'static str,
    thesis: &'static str,
    value: f64,
    ours: String,
    goal: &'static str,
    met: bool,
) -> Goal {
    Goal {
        what,
        thesis,
        ours,
        value,
        goal,
        met,
    }
}

/// The formation error the goals bound: the larger of along-the-path and in-the-plane.
fn formation(e: &crate::metrics::Errors) -> f64 {
    e.formation_path_max_m.max(e.formation_plane_max_m)
}

/// The goals of the scenario `m` is of (by name; `None` for scenarios without thesis numbers).
pub fn goals(m: &Metrics) -> Option<Vec<Goal>> {
    let f = &m.worst_formed;
    let a = &m.worst_all;
    // A lab-safe variant ("six-lab") is held to the goals of its thesis scenario.
    let g = match m.scenario.strip_suffix("-lab").unwrap_or(&m.scenario) {
        "triangle" => vec![
            row(
                "path error after forming",
                "7 cm (hardware)",
                f.ey_max_m,
                cm(f.ey_max_m),
                "≤ 2 cm",
                f.ey_max_m <= 0.02,
            ),
            row(
                "formation error after forming",
                "6.48 cm (hardware)",
                formation(f),
                cm(formation(f)),
                "≤ 2 cm",
                formation(f) <= 0.02,
            ),
        ],
        "six" => vec![
            row(
                "position error after forming",
                "1.099 cm",
                f.ey_max_m,
                cm(f.ey_max_m),
                "≤ 1 cm",
                f.ey_max_m <= 0.01,
            ),
            row(
                "heading error after forming",
                "5.3°",
                f.epsi_max_deg,
                format!("{:.2}°", f.epsi_max_deg),
                "≤ 3°",
                f.epsi_max_deg <= 3.0,
            ),
            row(
                "formation error after forming",
                "8 cm",
                formation(f),
                cm(formation(f)),
                "≤ 2 cm",
                formation(f) <= 0.02,
            ),
        ],
        "twelve" => vec![
            row(
                "path error incl. start-up",
                "14 cm",
                a.ey_max_m,
                cm(a.ey_max_m),
                "≤ 2 cm",
                a.ey_max_m <= 0.02,
            ),
            row(
                "formation error after forming",
                "19.9 cm",
                formation(f),
                cm(formation(f)),
                "≤ 3 cm",
                formation(f) <= 0.03,
            ),
            row(
                "steps with an input at a bound",
                "w saturated on curves",
                m.saturated_fraction,
                format!("{:.2} %", m.saturated_fraction * 100.0),
                "0 %",
                m.saturated_fraction == 0.0,
            ),
        ],
        "failure" => {
            let fm = m.failure?;
            let rejoin = fm.rejoin_s.unwrap_or(f64::INFINITY);
            vec![
                row(
                    "others' top speed during the hold",
                    "they slow down",
                    fm.hold_max_speed_mps,
                    format!("{:.3} m/s", fm.hold_max_speed_mps),
                    "≤ 0.05 m/s",
                    fm.hold_max_speed_mps <= 0.05,
                ),
                row(
                    "agent 3 back within 2 cm after release",
                    "\"quickly rejoins\"",
                    rejoin,
                    fm.rejoin_s.map_or("never".into(), |r| format!("{r:.2} s")),
                    "≤ 5 s",
                    rejoin <= 5.0,
                ),
            ]
        }
        _ => return None,
    };
    Some(g)
}

/// The metrics table: worst over agents, formed and including start-up, then the thesis rows.
pub fn table(m: &Metrics) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "scenario {} — {} agents, formed {:.1} s after the start",
        m.scenario, m.agents, m.formed_after_s
    );
    let _ = writeln!(
        t,
        "{:<22} {:>12} {:>12}",
        "worst over agents", "formed", "incl. start"
    );
    let (f, a) = (&m.worst_formed, &m.worst_all);
    for (k, x, y) in [
        ("e_y max (cm)", f.ey_max_m * 100.0, a.ey_max_m * 100.0),
        ("e_y rms (cm)", f.ey_rms_m * 100.0, a.ey_rms_m * 100.0),
        ("e_psi max (deg)", f.epsi_max_deg, a.epsi_max_deg),
        (
            "formation path (cm)",
            f.formation_path_max_m * 100.0,
            a.formation_path_max_m * 100.0,
        ),
        (
            "formation plane (cm)",
            f.formation_plane_max_m * 100.0,
            a.formation_plane_max_m * 100.0,
        ),
    ] {
        let _ = writeln!(t, "{k:<22} {x:>12.2} {y:>12.2}");
    }
    let _ = writeln!(
        t,
        "saturated steps {:.2} %, time to finish {}",
        m.saturated_fraction * 100.0,
        m.time_to_finish_s
            .map_or("—".into(), |s| format!("{s:.1} s"))
    );
    if let Some(g) = goals(m) {
        let _ = writeln!(
            t,
            "\n{:<40} {:>22} {:>12} {:>12}  ",
            "thesis vs spfc", "thesis", "spfc", "goal"
        );
        for r in g {
            let _ = writeln!(
                t,
                "{:<40} {:>22} {:>12} {:>12}  {}",
                r.what,
                r.thesis,
                r.ours,
                r.goal,
                if r.met { "met" } else { "MISSED" }
            );
        }
    }
    t
}
