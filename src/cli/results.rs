//! `spfc results DIR…`: the README's thesis-vs-spfc table from the `metrics.json` of demo or
//! sim runs.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folders of `spfc demo` / `spfc sim` runs (each with a metrics.json).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
}

fn cm(v: &serde_json::Value) -> String {
    v.as_f64()
        .map_or("-".into(), |x| format!("{:.2} cm", x * 100.0))
}

pub fn run(a: Args) -> ExitCode {
    println!(
        "| scenario | thesis | spfc: path error after forming / incl. start-up | heading | formation error (plane) after forming / incl. start-up | inputs at a bound | other |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut bad = false;
    for d in &a.dirs {
        let f = d.join("metrics.json");
        let m: serde_json::Value = match std::fs::read_to_string(&f)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
        {
            Ok(m) => m,
            Err(e) => {
                eprintln!("{}: {e}", f.display());
                bad = true;
                continue;
            }
        };
        if m["complete"] == serde_json::json!(false) {
            eprintln!(
                "{}: an incomplete run ({}), not a result",
                f.display(),
                m["incomplete"]
            );
            bad = true;
            continue;
        }
        let name = m["scenario"].as_str().unwrap_or("?");
        let (wf, wa) = (&m["worst_formed"], &m["worst_all"]);
        let other = match m.get("failure") {
            Some(fl) if !fl.is_null() => format!(
                "others ≤ {:.3} m/s during the hold; back within 2 cm {} after release",
                fl["hold_max_speed_mps"].as_f64().unwrap_or(f64::NAN),
                fl["rejoin_s"]
                    .as_f64()
                    .map_or("never".into(), |r| format!("{r:.1} s"))
            ),
            _ => m["time_to_finish_s"]
                .as_f64()
                .map_or(String::new(), |t| format!("finished in {t:.1} s")),
        };
        // Forming before the start, reported on its own; sim and demo both write it.
        let other = match m["forming"]["duration_s"].as_f64() {
            Some(f) => {
                // The demo lists the agents, the sim counts them.
                let late = match &m["forming"]["timed_out_agents"] {
                    serde_json::Value::Array(ids) => ids.len() as u64,
                    n => n.as_u64().unwrap_or(0),
                };
                let flag = match late {
                    0 => String::new(),
                    n => format!(", {n} not in the slot"),
                };
                format!("formed in {f:.1} s{flag}; {other}")
            }
            None => other,
        };
        println!(
            "| {name} ({} agents) | {} | {} / {} | {:.1}° | {} / {} | {:.1} % | {other} |",
            m["agents"],
            spfc_lab::demo::thesis_row(name),
            cm(&wf["ey_max_m"]),
            cm(&wa["ey_max_m"]),
            wf["epsi_max_deg"].as_f64().unwrap_or(f64::NAN),
            cm(&wf["formation_plane_max_m"]),
            cm(&wa["formation_plane_max_m"]),
            m["saturated_fraction"].as_f64().unwrap_or(f64::NAN) * 100.0,
        );
    }
    if bad {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
