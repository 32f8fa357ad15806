//! The footprint part of `spfc check`: refuse a formation whose robots would touch along the
//! path, or while they drive straight from where the scenario places them into their slots;
//! a formation marked `sim_only = true` is reported, not refused.

use super::check::Args;
use spfc_core::formation::Formation;
use spfc_core::formation::footprint::{self, Approach};
use spfc_lab::scenario::Scenario;
use spfc_lab::sim::realism::placement_for_seed;

/// `A-B` or `A` as an inclusive range of seeds.
fn seeds(spec: &str) -> Result<std::ops::RangeInclusive<u64>, String> {
    let bad = || format!("--seeds {spec:?}: allowed A-B or A (whole numbers, A ≤ B)");
    let (a, b) = spec.split_once('-').unwrap_or((spec, spec));
    let (a, b): (u64, u64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if a > b || b - a > 10_000 {
        return Err(bad());
    }
    Ok(a..=b)
}

/// The summary for the check line and the warnings, or the refusal.
pub fn report(
    fm: &Formation,
    sc: Option<Scenario>,
    a: &Args,
) -> Result<(String, Vec<String>), String> {
    let mut warnings = Vec::new();
    let mut refusals = Vec::new();
    let (path, where_) = match &sc {
        Some(s) => (
            s.path.clone(),
            format!("along scenario {:?}'s path", s.name),
        ),
        None => (
            footprint::station_course(fm).map_err(|e| format!("{}: {e}", fm.file))?,
            format!(
                "on a course of 270° turns both ways at turning_radius = {} m (pass --scenario \
                 for a scenario's path)",
                fm.turning_radius
            ),
        ),
    };
    let mut summary = String::from("single robot");
    if let Some(ap) = footprint::along_path(fm, &path) {
        let line = format!(
            "{}: footprint = {} m, margin = {} m: {where_}, {ap} at s = {:.2} m (front agent)",
            fm.file, fm.footprint, fm.margin, ap.at
        );
        if ap.touches() {
            refusals.push(line);
        }
        summary = format!(
            "closest slots {} and {}: {:.3} m at s = {:.2} m, {}",
            ap.a,
            ap.b,
            ap.distance,
            ap.at,
            if ap.touches() {
                format!("{:.3} m short", ap.shortfall())
            } else {
                format!("{:.3} m to spare", ap.distance - ap.need)
            }
        );
    }
    // Forming into slots that touch is already refused above.
    if let Some(mut sc) = sc.filter(|_| refusals.is_empty()) {
        if let Err(e) = spfc_lab::scenario::realism::apply(&mut sc, a.preset.as_deref(), &[]) {
            return Err(e.to_string());
        }
        let safe = footprint::safe_placement(fm, &path);
        let mut worst: Option<(u64, Approach)> = None;
        let mut overlaps = 0;
        for seed in seeds(&a.seeds)? {
            let starts: Vec<(f64, f64)> = placement_for_seed(&sc, seed)
                .into_iter()
                .map(|(x, y, _)| (x, y))
                .collect();
            let (ap, overlapping) = footprint::forming(fm, &path, &starts);
            overlaps += overlapping.len();
            if let Some(ap) = ap
                && worst.is_none_or(|(_, w)| ap.distance < w.distance)
            {
                worst = Some((seed, ap));
            }
        }
        let placed = format!(
            "placed σ {} m / {}°",
            sc.realism.start_error_pos, sc.realism.start_error_rot
        );
        summary +=
            &format!("; any straight-line forming safe from within {safe:.3} m of the slots");
        if let Some((seed, ap)) = worst {
            let line = format!(
                "{}: forming in straight lines from the placement of seed {seed} ({placed}, \
                 seeds {}): {ap} at {:.0} % of the motion",
                fm.file,
                a.seeds,
                ap.at * 100.0
            );
            if ap.touches() {
                refusals.push(line);
            } else {
                summary += &format!(", forming ≥ {:.3} m apart ({placed})", ap.distance);
            }
        }
        if overlaps > 0 {
            warnings.push(format!(
                "{}: {overlaps} pair(s) placed closer than footprint + margin over seeds {} \
                 ({placed}), which forming only takes apart (or on top of each other: not a \
                 placement anyone makes); left out of the forming check",
                fm.file, a.seeds
            ));
        }
    }
    if refusals.is_empty() {
        if fm.sim_only {
            warnings.push(format!(
                "{}: sim_only = true, yet no robots touch: lab-safe as far as spfc check sees",
                fm.file
            ));
        }
        return Ok((summary, warnings));
    }
    if fm.sim_only {
        for r in refusals {
            warnings.push(format!(
                "{r} (sim_only = true: a simulation-only formation)"
            ));
        }
        return Ok((format!("sim only: {summary}"), warnings));
    }
    Err(refusals.join("\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::Key;

    fn args(seeds: &str) -> Args {
        Args {
            files: Vec::new(),
            scenario: None,
            preset: None,
            seeds: seeds.into(),
        }
    }

    fn formation(extra: &str, lanes: &[f64]) -> Formation {
        let mut t = format!("name = \"t\"\nkey_file = \"k\"\nturning_radius = 1.0\n{extra}\n");
        let n = lanes.len() as u32;
        for (i, ey) in lanes.iter().enumerate() {
            let id = i as u32 + 1;
            let nb: Vec<String> = (1..=n)
                .filter(|&j| j != id)
                .map(|j| j.to_string())
                .collect();
            t += &format!(
                "[agents.{id}]\ndelta_s = 0.0\ney_ref = {ey}\naddress = \"127.0.0.1:{}\"\n\
                 neighbours = [{}]\n",
                7100 + id,
                nb.join(", ")
            );
        }
        Formation::parse("t.toml", &t, Key::new(&[7; 32])).unwrap()
    }

    #[test]
    fn touching_slots_are_refused_by_pair_place_and_shortfall_unless_sim_only() {
        let e = report(&formation("", &[0.1, -0.1]), None, &args("1-20")).unwrap_err();
        assert!(e.contains("agents 1 and 2"), "{e}");
        assert!(
            e.contains("0.190 m short of footprint + margin = 0.390 m"),
            "{e}"
        );
        assert!(
            e.contains("at s = ") && e.contains("turning_radius = 1 m"),
            "{e}"
        );
        let (line, warnings) = report(
            &formation("sim_only = true", &[0.1, -0.1]),
            None,
            &args("1"),
        )
        .unwrap();
        assert!(line.starts_with("sim only"), "{line}");
        assert!(warnings[0].contains("0.190 m short"), "{warnings:?}");
        let (line, warnings) = report(&formation("", &[0.25, -0.25]), None, &args("1")).unwrap();
        assert!(line.contains("0.110 m to spare"), "{line}");
        assert!(warnings.is_empty());
        assert!(seeds("3-1").is_err() && seeds("x").is_err());
        assert_eq!(seeds("4").unwrap(), 4..=4);
    }
}
