//! Larger formations for scale runs (`spfc sim --agents N`): rows of three behind each other
//! (lanes e_y = 0, +0.25, −0.25 m; rows 0.6 m apart: the triangle's spacing), on a C-S-C path
//! long enough for the whole formation to start on it and drive ≥ 6 m.
//!
//! Graph: the ring 1-2-…-N-1 plus cross-row links i ↔ i+3 (each agent to the one right behind
//! it in its lane): connected, undirected, at most 4 neighbours each.

use crate::scenario::{PathSpec, Scenario};
use spfc_config::ConfigError;
use spfc_core::formation::Formation;
use spfc_core::path::{Pose2, dubins};
use std::fmt::Write;

pub const LANES: [f64; 3] = [0.0, 0.25, -0.25];
pub const ROW_SPACING: f64 = 0.6;

/// The neighbours of agent `i` (1-based) among `n`.
pub fn neighbours(i: usize, n: usize) -> Vec<usize> {
    let mut v = Vec::new();
    if n >= 2 {
        v.push(if i == 1 { n } else { i - 1 });
        v.push(if i == n { 1 } else { i + 1 });
    }
    if i + 3 <= n {
        v.push(i + 3);
    }
    if i > 3 {
        v.push(i - 3);
    }
    v.retain(|&j| j != i);
    v.sort_unstable();
    v.dedup();
    v
}

/// The formation table text for `n` agents (loopback addresses 127.0.0.1:(20000+i), unused by
/// the simulator but required by the table).
pub fn formation_text(n: usize, base: &Formation) -> String {
    let mut t = format!(
        "name = \"generated-{n}\"\nkey_file = \"unused\"\ngain = {}\nsdot_form = {}\n\
         sdot_max = {}\nneighbour_timeout = {}\ncap_lookahead = {}\n",
        base.gain, base.sdot_form, base.sdot_max, base.neighbour_timeout, base.cap_lookahead
    );
    for i in 1..=n {
        let row = (i - 1) / 3;
        let lane = LANES[(i - 1) % 3];
        let nb: Vec<String> = neighbours(i, n).iter().map(|j| j.to_string()).collect();
        let _ = write!(
            t,
            "\n[agents.{i}]\ndelta_s = {}\ney_ref = {lane}\naddress = \"127.0.0.1:{}\"\n\
             neighbours = [{}]\n",
            -(row as f64) * ROW_SPACING,
            20000 + i,
            nb.join(", ")
        );
    }
    t
}

/// `base` with its formation replaced by `n` agents in rows of three and its path lengthened so
/// the leader drives as far as in `base` after the whole formation fits on the path.
pub fn scale(base: &Scenario, n: usize) -> Result<Scenario, ConfigError> {
    if !(1..=1000).contains(&n) {
        return Err(ConfigError {
            file: base.file.display().to_string(),
            line: None,
            key: "--agents".into(),
            value: n.to_string(),
            allowed: "1 ..= 1000".into(),
        });
    }
    let text = formation_text(n, &base.formation);
    let formation = Formation::parse(&format!("generated-{n}"), &text, base.formation.key.clone())?;
    let depth = ((n - 1) / 3) as f64 * ROW_SPACING;
    let mut spec: PathSpec = base.path_spec.clone();
    spec.to[0] += depth;
    let pose = |a: [f64; 3]| Pose2::new(a[0], a[1], a[2].to_radians());
    let path = dubins::shortest(pose(spec.from), pose(spec.to), spec.radius)
        .map_err(|e| ConfigError {
            file: base.file.display().to_string(),
            line: None,
            key: "path".into(),
            value: format!("{spec:?}"),
            allowed: e.to_string(),
        })?
        .path;
    let mut s = base.clone();
    s.name = format!("{}-{n}", base.name);
    s.formation = formation;
    s.path_spec = spec;
    s.path = path;
    s.faults.clear();
    // The leader starts `depth` further along; the drive takes about as long as the base's.
    s.duration = base.duration + depth / base.formation.sdot_form.max(0.05);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graph_is_undirected_and_connected() {
        for n in [1, 2, 3, 4, 7, 50] {
            for i in 1..=n {
                for j in neighbours(i, n) {
                    assert!(neighbours(j, n).contains(&i), "{i}-{j} of {n}");
                }
            }
            let mut seen = vec![false; n + 1];
            let mut stack = vec![1];
            while let Some(i) = stack.pop() {
                if !std::mem::replace(&mut seen[i], true) {
                    stack.extend(neighbours(i, n));
                }
            }
            assert!(seen[1..].iter().all(|&s| s), "{n} connected");
        }
    }
}
