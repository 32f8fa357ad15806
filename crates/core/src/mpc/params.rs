//! The MPC's settings: one struct, every field with its unit and default, validated once.

/// Settings of the spatial MPC. Defaults are the thesis's values (docs/concepts/method.md §7) where the
/// thesis has one; the options it did not have (wheel, rate limits) are off by default.
/// (De)serialises field by field, absent fields taking their default (the hard-instance file).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcParams {
    /// Prediction horizon Np, in spatial steps (≥ 1). Default 5.
    pub np: usize,
    /// Control horizon Nc, in spatial steps (1..=Np); inputs are held at u_{Nc−1} after it.
    /// Default 5.
    pub nc: usize,
    /// Spatial step Δs, metres (> 0). Default 0.1.
    pub ds: f64,
    /// Weight W_ey on the lateral error (e_y,ref − e_y)², 1/m². Default 100.
    pub w_ey: f64,
    /// Weight W_eψ on the heading error e_ψ², 1/rad². Default 5.
    pub w_epsi: f64,
    /// Weight W_ṡ on the progress-speed error (ṡ − ṡ_ref)², s²/m². Default 2.
    pub w_sdot: f64,
    /// Weight W_du on input changes Δv² + Δw². Default 1.
    pub w_du: f64,
    /// Lower bound on v, m/s (> 0: the spatial model divides by v). Default 0.01.
    pub v_min: f64,
    /// Upper bound on v, m/s (> v_min). Default 1.0.
    pub v_max: f64,
    /// Lower bound on w, rad/s (≤ 0). Default −0.5.
    pub w_min: f64,
    /// Upper bound on w, rad/s (≥ 0, > w_min). Default 0.5.
    pub w_max: f64,
    /// Distance between the wheels b, metres (> 0); used only with `wheel_speed_max`.
    /// Default 0.235 (Create 2, its OI specification).
    pub wheel_base: f64,
    /// Optional limit on each wheel's speed, m/s: |v ± w·b/2| ≤ this. The Create's real limit
    /// is 0.5. Default `None` (the thesis had only the boxes).
    pub wheel_speed_max: Option<f64>,
    /// Optional linear acceleration limit a_max, m/s²: |Δv| ≤ a_max·`period` between
    /// consecutive inputs (and between the last applied input and u_0). Default `None`.
    pub accel_max: Option<f64>,
    /// Optional angular acceleration limit α_max, rad/s²: |Δw| ≤ α_max·`period`. Default `None`.
    pub yaw_accel_max: Option<f64>,
    /// Control period T, seconds (> 0): scales the rate limits and tells the warm start how
    /// far the robot moved since the last call. Default 0.1.
    pub period: f64,
    /// Lower bound on the predicted path speed ṡ, m/s (0 ≤ ṡ_min < v_max; 0 turns the guard
    /// off). Keeps the optimizer away from the thesis's spinning trap (docs/concepts/method.md §9.8): with
    /// ṡ ≥ ṡ_min one step lasts at most Δs/ṡ_min and turns the heading by at most
    /// Δs·max|w|/ṡ_min, which the default keeps below π. Default 0.02.
    pub sdot_min: f64,
    /// SQP iteration budget: QPs solved per call at most (1..=1000). Default 30.
    pub max_iterations: usize,
    /// SQP stopping tolerance (dimensionless, in (0, 1)): stop once the Gauss–Newton model
    /// predicts a decrease below `tolerance`·(1 + J) and the full step achieves at least half of
    /// it. Default 1e-5 (the optimality test finds the result within 3e-5 of a brute-force
    /// optimum with it).
    pub tolerance: f64,
    /// Which solver takes the SQP's quadratic programs. Default [`QpSolver::ActiveSet`].
    pub qp_solver: QpSolver,
}

/// The SQP's QP solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpSolver {
    /// The condensed QP in the 2·Nc input deviations, by a dense dual active-set method
    /// (Goldfarb–Idnani, `active_set.rs`); Clarabel takes over any QP it fails on.
    #[default]
    ActiveSet,
    /// The sparse QP in inputs and states, by Clarabel's interior point: the reference.
    Clarabel,
}

impl Default for MpcParams {
    fn default() -> Self {
        MpcParams {
            np: 5,
            nc: 5,
            ds: 0.1,
            w_ey: 100.0,
            w_epsi: 5.0,
            w_sdot: 2.0,
            w_du: 1.0,
            v_min: 0.01,
            v_max: 1.0,
            w_min: -0.5,
            w_max: 0.5,
            wheel_base: 0.235,
            wheel_speed_max: None,
            accel_max: None,
            yaw_accel_max: None,
            period: 0.1,
            sdot_min: 0.02,
            max_iterations: 30,
            tolerance: 1e-5,
            qp_solver: QpSolver::ActiveSet,
        }
    }
}

/// Why the MPC could not be built.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
pub enum MpcError {
    /// A parameter is outside its allowed range.
    #[error("{field} = {value}: must be {allowed}")]
    InvalidParam {
        /// The `MpcParams` field name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// The QP solver refused the problem at set-up (a bug, not a user error).
    #[error("QP solver set-up failed: {0}")]
    Solver(String),
}

/// Largest horizon accepted; far beyond any useful value, it bounds the set-up size.
pub const MAX_HORIZON: usize = 1000;

impl MpcParams {
    /// Checks every field; the error names the first bad field, its value and what is allowed.
    pub fn validate(&self) -> Result<(), MpcError> {
        fn bad(field: &'static str, value: f64, allowed: &'static str) -> Result<(), MpcError> {
            Err(MpcError::InvalidParam {
                field,
                value,
                allowed,
            })
        }
        let pos = |f: &'static str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                bad(f, x, "finite and > 0")
            }
        };
        let nonneg = |f: &'static str, x: f64| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                bad(f, x, "finite and >= 0")
            }
        };
        if !(1..=MAX_HORIZON).contains(&self.np) {
            bad("np", self.np as f64, "an integer in 1..=1000")?;
        }
        if !(1..=self.np).contains(&self.nc) {
            bad("nc", self.nc as f64, "an integer in 1..=np")?;
        }
        pos("ds", self.ds)?;
        nonneg("w_ey", self.w_ey)?;
        nonneg("w_epsi", self.w_epsi)?;
        nonneg("w_sdot", self.w_sdot)?;
        nonneg("w_du", self.w_du)?;
        pos("v_min", self.v_min)?;
        if !(self.v_max.is_finite() && self.v_max > self.v_min) {
            bad("v_max", self.v_max, "finite and > v_min")?;
        }
        if !(self.w_min.is_finite() && self.w_min <= 0.0) {
            bad("w_min", self.w_min, "finite and <= 0")?;
        }
        if !(self.w_max.is_finite() && self.w_max >= 0.0 && self.w_max > self.w_min) {
            bad("w_max", self.w_max, "finite, >= 0 and > w_min")?;
        }
        pos("wheel_base", self.wheel_base)?;
        if let Some(vw) = self.wheel_speed_max
            && !(vw.is_finite() && vw > self.v_min)
        {
            bad("wheel_speed_max", vw, "finite and > v_min")?;
        }
        if let Some(a) = self.accel_max {
            pos("accel_max", a)?;
        }
        if let Some(a) = self.yaw_accel_max {
            pos("yaw_accel_max", a)?;
        }
        pos("period", self.period)?;
        if !(self.sdot_min.is_finite() && self.sdot_min >= 0.0 && self.sdot_min < self.v_max) {
            bad("sdot_min", self.sdot_min, "finite, >= 0 and < v_max")?;
        }
        if !(1..=1000).contains(&self.max_iterations) {
            bad(
                "max_iterations",
                self.max_iterations as f64,
                "an integer in 1..=1000",
            )?;
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            bad("tolerance", self.tolerance, "finite and in (0, 1)")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_thesis_values_and_valid() {
        let p = MpcParams::default();
        assert_eq!((p.np, p.nc, p.ds), (5, 5, 0.1));
        assert_eq!((p.w_ey, p.w_epsi, p.w_sdot, p.w_du), (100.0, 5.0, 2.0, 1.0));
        assert_eq!((p.v_min, p.v_max, p.w_min, p.w_max), (0.01, 1.0, -0.5, 0.5));
        p.validate().unwrap();
    }

    #[test]
    fn validate_names_the_bad_field() {
        let cases: [(MpcParams, &str); 8] = [
            (
                MpcParams {
                    nc: 6,
                    ..Default::default()
                },
                "nc",
            ),
            (
                MpcParams {
                    np: 0,
                    ..Default::default()
                },
                "np",
            ),
            (
                MpcParams {
                    ds: f64::NAN,
                    ..Default::default()
                },
                "ds",
            ),
            (
                MpcParams {
                    w_ey: -1.0,
                    ..Default::default()
                },
                "w_ey",
            ),
            (
                MpcParams {
                    v_min: 0.0,
                    ..Default::default()
                },
                "v_min",
            ),
            (
                MpcParams {
                    w_max: -0.1,
                    ..Default::default()
                },
                "w_max",
            ),
            (
                MpcParams {
                    wheel_speed_max: Some(0.0),
                    ..Default::default()
                },
                "wheel_speed_max",
            ),
            (
                MpcParams {
                    sdot_min: 1.0,
                    ..Default::default()
                },
                "sdot_min",
            ),
        ];
        for (p, name) in cases {
            match p.validate() {
                Err(MpcError::InvalidParam { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        let msg = MpcParams {
            ds: -0.1,
            ..Default::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert_eq!(msg, "ds = -0.1: must be finite and > 0");
    }
}
