//! Recorded MPC instances: owned copies of [`MpcInput`], and the episodes of the hard set the
//! benchmark and the optimality test share (`src/mpc/hard_instances.jsonl`).
//!
//! An episode is a hard instance as the simulator met it, with the solves of the same agent
//! just before it: replayed from a reset, they give the hard instance the same warm start it
//! had in the closed loop. One JSON object per line; see [`Episode`].

use super::{MpcInput, MpcParams};
use serde::{Deserialize, Serialize};

/// An owned [`MpcInput`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instance {
    pub kappa: Vec<f64>,
    pub ey: f64,
    pub epsi: f64,
    pub v_prev: f64,
    pub w_prev: f64,
    pub sdot_ref: f64,
    /// ṡ_ref per step ([`MpcInput::sdot_ref_profile`]); absent for a constant reference.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sdot_ref_profile: Vec<f64>,
    pub ey_ref: f64,
}

impl Instance {
    /// Overwrites `self` with `input` without allocating (κ copied into the existing buffer,
    /// as much as fits; the profile up to the capacity it was made with).
    pub fn copy_from(&mut self, input: &MpcInput) {
        for (k, &v) in self.kappa.iter_mut().zip(input.kappa) {
            *k = v;
        }
        self.ey = input.ey;
        self.epsi = input.epsi;
        self.v_prev = input.v_prev;
        self.w_prev = input.w_prev;
        self.sdot_ref = input.sdot_ref;
        self.sdot_ref_profile.clear();
        let room = self.sdot_ref_profile.capacity();
        let n = input.sdot_ref_profile.len().min(room);
        self.sdot_ref_profile
            .extend_from_slice(&input.sdot_ref_profile[..n]);
        self.ey_ref = input.ey_ref;
    }

    pub fn input(&self) -> MpcInput<'_> {
        MpcInput {
            kappa: &self.kappa,
            ey: self.ey,
            epsi: self.epsi,
            v_prev: self.v_prev,
            w_prev: self.w_prev,
            sdot_ref: self.sdot_ref,
            sdot_ref_profile: &self.sdot_ref_profile,
            ey_ref: self.ey_ref,
        }
    }
}

/// One hard instance with its history.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    /// Where it was met: `scenario/seed/agent/t`.
    pub name: String,
    /// Why it is hard: any of `w_saturated` (the last w at its bound), `wheel_saturated` (a
    /// wheel at its speed limit), `hold` (the failure scenario's held agent), `heading`
    /// (|e_ψ| ≥ 0.8 rad, the align threshold being 1.2), `curvature` (κ changes within the
    /// horizon, at |κ| = 1/R).
    pub labels: Vec<String>,
    /// The controller's parameters (the scenario's `[controller]` table over the defaults).
    pub params: MpcParams,
    /// The solves to replay after a reset; the last one is the hard instance. A single step
    /// is a cold start (the controller had just reset, or had no plan).
    pub steps: Vec<Instance>,
    /// The best cost known for the hard instance (the optimizer's unwrapped objective,
    /// every limit and ṡ ≥ ṡ_min held), and the plan that has it.
    pub best_objective: f64,
    pub best_inputs: Vec<(f64, f64)>,
}

impl Episode {
    /// The hard instance.
    pub fn hard(&self) -> &Instance {
        self.steps.last().expect("an episode has a step")
    }
}

/// Parses a JSON-lines episode file; the error names the line.
pub fn parse_episodes(text: &str) -> Result<Vec<Episode>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let e: Episode = serde_json::from_str(line).map_err(|e| format!("line {}: {e}", i + 1))?;
        e.params
            .validate()
            .map_err(|err| format!("line {}: params: {err}", i + 1))?;
        if e.steps.is_empty() || e.steps.iter().any(|s| s.kappa.len() != e.params.np) {
            return Err(format!(
                "line {}: every step needs np = {} κ values, and there must be a step",
                i + 1,
                e.params.np
            ));
        }
        if e.best_inputs.len() != e.params.nc {
            return Err(format!(
                "line {}: best_inputs needs nc = {} pairs",
                i + 1,
                e.params.nc
            ));
        }
        out.push(e);
    }
    Ok(out)
}

/// The shipped hard set.
pub const HARD_INSTANCES: &str = include_str!("hard_instances.jsonl");
