//! `spfc results DIR…`: the README's thesis-vs-spfc table from the `metrics.json` of demo or
//! sim runs. Runs of one scenario are labelled by their folder and the settings that differ
//! between them, then those differences key by key; runs of different scenarios by scenario.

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

/// The run's resolved settings (empty for a run recorded before settings were).
fn resolved(m: &serde_json::Value) -> serde_json::Map<String, serde_json::Value> {
    m["settings"]["resolved"]
        .as_object()
        .cloned()
        .unwrap_or_default()
}

/// A setting's value as written on the command line (`300`, `true`, `"aligned"` as aligned);
/// `-` when the run does not have it.
fn shown(v: Option<&serde_json::Value>) -> String {
    match v {
        None => "-".into(),
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(v) => v.to_string(),
    }
}

pub fn run(a: Args) -> ExitCode {
    let loaded: Vec<Option<serde_json::Value>> = a
        .dirs
        .iter()
        .map(|d| {
            std::fs::read_to_string(d.join("metrics.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
        })
        .collect();
    let settings: Vec<_> = loaded.iter().flatten().map(resolved).collect();
    let refs: Vec<&serde_json::Map<String, serde_json::Value>> = settings.iter().collect();
    // Runs of different scenarios (the results page: one row each) are told apart by their
    // scenario; only runs that share one need their folder and the settings that differ.
    let names: Vec<&str> = loaded
        .iter()
        .flatten()
        .map(|m| m["scenario"].as_str().unwrap_or("?"))
        .collect();
    let shared = names
        .iter()
        .enumerate()
        .any(|(i, n)| names[..i].contains(n));
    let differ = if shared {
        spfc_lab::scenario::settings::differing(&refs)
    } else {
        Vec::new()
    };
    let label = |d: &std::path::Path, m: &serde_json::Value| {
        if !shared {
            return String::new();
        }
        let r = resolved(m);
        let mut parts = vec![d.display().to_string()];
        // The seed is part of the label when it differs, as any setting.
        let seeds: Vec<_> = loaded
            .iter()
            .flatten()
            .map(|m| &m["settings"]["seed"])
            .collect();
        if seeds.windows(2).any(|w| w[0] != w[1]) {
            parts.push(format!("seed={}", m["settings"]["seed"]));
        }
        parts.extend(differ.iter().map(|k| format!("{k}={}", shown(r.get(k)))));
        parts.join(", ")
    };
    let bad = table(&a.dirs, &loaded, label);
    if !differ.is_empty() {
        println!();
        print!("| setting |");
        for d in &a.dirs {
            print!(" {} |", d.display());
        }
        println!();
        println!("|---|{}", "---|".repeat(a.dirs.len()));
        for k in &differ {
            print!("| {k} |");
            for m in &loaded {
                let v = m.as_ref().map(resolved);
                print!(" {} |", shown(v.as_ref().and_then(|r| r.get(k))));
            }
            println!();
        }
    }
    if bad {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// The thesis-vs-spfc table, one row per run; true if a run could not be shown.
fn table(
    dirs: &[PathBuf],
    loaded: &[Option<serde_json::Value>],
    label: impl Fn(&std::path::Path, &serde_json::Value) -> String,
) -> bool {
    println!(
        "| scenario | thesis | spfc: path error after forming / incl. start-up | heading | formation error (plane) after forming / incl. start-up | inputs at a bound | other |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut bad = false;
    for (d, m) in dirs.iter().zip(loaded) {
        let f = d.join("metrics.json");
        let Some(m) = m else {
            eprintln!("{}: missing or not JSON", f.display());
            bad = true;
            continue;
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
        let label = label(d, m);
        let sep = if label.is_empty() { "" } else { ": " };
        println!(
            "| {name} ({} agents){sep}{label} | {} | {} / {} | {:.1}° | {} / {} | {:.1} % | {other} |",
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
    bad
}
