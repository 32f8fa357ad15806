//! `spfc plan`: the shortest Dubins path between two poses, for humans or as JSON.

use spfc_core::path::{Pose2, dubins};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Start pose X,Y,HEADING_DEG (m, m, degrees CCW from +x).
    #[arg(long, allow_hyphen_values = true)]
    pub from: String,
    /// Goal pose X,Y,HEADING_DEG.
    #[arg(long, allow_hyphen_values = true)]
    pub to: String,
    /// Minimum turning radius R (m), > 0.
    #[arg(long, allow_hyphen_values = true)]
    pub radius: f64,
    /// Print exactly one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also print samples [s, x, y, ψ, κ] every DS metres.
    #[arg(long, value_name = "DS", allow_hyphen_values = true)]
    pub step: Option<f64>,
    /// Send the path to every agent named by these agent files (the thesis's central planner),
    /// signed with their formation's station key.
    #[arg(long, value_name = "AGENT.toml", num_args = 1..)]
    pub send: Vec<std::path::PathBuf>,
    /// With --send: the station's secret key. Default: the formation's station_key file with
    /// the extension `.key`.
    #[arg(long, value_name = "FILE")]
    pub station_key: Option<std::path::PathBuf>,
    /// With --send: the common start instant, this many seconds from now.
    #[arg(long, default_value_t = 3.0)]
    pub start_in: f64,
}

/// Parse "X,Y,HEADING_DEG" into a pose (heading in radians); `arg` names the flag in errors.
pub fn parse_pose(arg: &str, s: &str) -> Result<Pose2, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!(
            "--{arg} {s:?}: expected X,Y,HEADING_DEG (three numbers)"
        ));
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite())
            .ok_or_else(|| format!("--{arg} {s:?}: {p:?} is not a finite number"))?;
    }
    Ok(Pose2::new(v[0], v[1], v[2].to_radians()))
}

pub fn run(a: Args) -> ExitCode {
    let from = match parse_pose("from", &a.from) {
        Ok(p) => p,
        Err(e) => return super::usage_error(e),
    };
    let to = match parse_pose("to", &a.to) {
        Ok(p) => p,
        Err(e) => return super::usage_error(e),
    };
    if !(a.radius.is_finite() && a.radius > 0.0) {
        return super::usage_error(format!(
            "--radius {}: must be a finite number > 0",
            a.radius
        ));
    }
    if let Some(ds) = a.step
        && !(ds.is_finite() && ds > 0.0)
    {
        return super::usage_error(format!("--step {ds}: must be a finite number > 0"));
    }
    let plan = match dubins::shortest(from, to, a.radius) {
        Ok(p) => p,
        Err(e) => return super::usage_error(e),
    };
    if !a.send.is_empty() {
        return match spfc_lab::operator::send_path(
            &plan.path,
            &a.send,
            a.start_in,
            a.station_key.as_deref(),
        ) {
            Ok(sent) => {
                for (id, addr) in sent {
                    eprintln!(
                        "sent {} path ({:.3} m) to agent {id} at {addr}",
                        plan.word.as_str(),
                        plan.length()
                    );
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(1)
            }
        };
    }
    let word = plan.word.as_str();
    if a.json {
        let segments: Vec<serde_json::Value> = word
            .chars()
            .zip(plan.lengths)
            .map(|(k, l)| serde_json::json!({"kind": k.to_string(), "length": l}))
            .collect();
        let mut obj =
            serde_json::json!({"word": word, "length": plan.length(), "segments": segments});
        if let Some(ds) = a.step {
            let samples: Vec<[f64; 5]> = plan
                .path
                .sample(ds)
                .into_iter()
                .map(|(s, q, k)| [s, q.x, q.y, q.theta, k])
                .collect();
            obj["samples"] = serde_json::json!(samples);
        }
        println!("{obj}");
    } else {
        println!("word    {word}");
        for (k, l) in word.chars().zip(plan.lengths) {
            println!("  {k}     {l:.4} m");
        }
        println!("length  {:.4} m", plan.length());
        if let Some(ds) = a.step {
            println!(
                "{:>9} {:>9} {:>9} {:>9} {:>8}",
                "s", "x", "y", "psi_deg", "kappa"
            );
            for (s, q, k) in plan.path.sample(ds) {
                println!(
                    "{s:9.4} {:9.4} {:9.4} {:9.3} {k:8.4}",
                    q.x,
                    q.y,
                    q.theta.to_degrees()
                );
            }
        }
    }
    ExitCode::SUCCESS
}
