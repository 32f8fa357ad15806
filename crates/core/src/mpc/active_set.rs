//! A dense, strictly convex QP with inequality constraints, solved by the dual active-set
//! method of Goldfarb and Idnani. Knows nothing about robots.
//!
//! ```text
//! minimise ½ xᵀ H x + gᵀ x   subject to   a_iᵀ x ≤ c_i   (i = 0..m)
//! ```
//!
//! H must be positive definite. The method starts from the unconstrained minimum −H⁻¹g and adds
//! the most violated constraint, one at a time, dropping those whose multiplier would turn
//! negative; every iterate is optimal for the constraints it has taken so far, so it ends after
//! about as many iterations as constraints are active at the solution. It keeps J = L⁻ᵀ (H = LLᵀ)
//! rotated so that its first q columns span the active normals, and the upper-triangular R with
//! JᵀN = [R; 0]; Givens rotations update both when a constraint enters or leaves, so no
//! iteration refactors anything (O(n²) per iteration after the O(n³) Cholesky).
//!
//! Written from the method as published: D. Goldfarb, A. Idnani, "A numerically stable dual
//! method for solving strictly convex quadratic programs", Math. Programming 27 (1983) 1–33,
//! in the step order of its common dense implementations (the Fortran `quadprog`, L. Di
//! Gaspero's QuadProg++). Buffers are sized at construction; [`ActiveSetQp::solve`] allocates
//! nothing.

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AsOutcome {
    /// Every constraint holds to [`FEAS_TOL`] and every multiplier is ≥ 0.
    Solved,
    /// H is not positive definite (to rounding).
    NotConvex,
    /// The constraints are inconsistent, or an entering constraint depends linearly on the
    /// active ones (degenerate): no answer.
    Infeasible,
    /// The iteration bound ran out (cycling through rounding); no answer.
    IterationLimit,
}

/// A constraint holds when a·x − c ≤ this (in the constraint's units: m/s, rad/s here).
pub const FEAS_TOL: f64 = 1e-10;

/// The QP's data and every work buffer, sized for `n` variables and `m_max` constraints.
pub struct ActiveSetQp {
    n: usize,
    m_max: usize,
    /// H, n×n row-major, both triangles.
    h: Vec<f64>,
    g: Vec<f64>,
    /// Constraint normals in the method's sign, n_i = −a_i, b_i = −c_i: n_iᵀx ≥ b_i.
    normals: Vec<f64>,
    rhs: Vec<f64>,
    m: usize,
    /// A constraint did not fit in `m_max`: the staged problem is incomplete, so no answer.
    overflow: bool,
    // -- work
    /// The Cholesky factor L, then J (both n×n row-major).
    l: Vec<f64>,
    j: Vec<f64>,
    /// R, n×n row-major, upper triangular in its first q columns.
    r: Vec<f64>,
    x: Vec<f64>,
    z: Vec<f64>,
    d: Vec<f64>,
    step_r: Vec<f64>,
    /// Active constraints and their multipliers, q of each.
    active: Vec<usize>,
    mult: Vec<f64>,
    is_active: Vec<bool>,
    q: usize,
    iterations: u32,
    /// A cap on iterations below the built-in bound (tests use it to force a failure).
    max_iterations: u32,
}

impl ActiveSetQp {
    pub fn new(n: usize, m_max: usize) -> Self {
        ActiveSetQp {
            n,
            m_max,
            h: vec![0.0; n * n],
            g: vec![0.0; n],
            normals: vec![0.0; m_max * n],
            rhs: vec![0.0; m_max],
            m: 0,
            overflow: false,
            l: vec![0.0; n * n],
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            x: vec![0.0; n],
            z: vec![0.0; n],
            d: vec![0.0; n],
            step_r: vec![0.0; n],
            active: vec![0; n],
            mult: vec![0.0; n],
            is_active: vec![false; m_max],
            q: 0,
            iterations: 0,
            max_iterations: u32::MAX,
        }
    }

    /// Zeroes H, g and removes every constraint.
    pub fn clear(&mut self) {
        self.h.fill(0.0);
        self.g.fill(0.0);
        self.m = 0;
        self.overflow = false;
    }

    /// H[i][j] += v and H[j][i] += v (once for i = j).
    #[inline]
    pub fn add_h(&mut self, i: usize, j: usize, v: f64) {
        let n = self.n;
        self.h[i * n + j] += v;
        if i != j {
            self.h[j * n + i] += v;
        }
    }

    /// H += w·wᵀ·scale and g += r·w for one dense residual r + wᵀx (Gauss–Newton terms).
    pub fn add_residual(&mut self, r: f64, w: &[f64]) {
        let n = self.n;
        for (a, &wa) in w.iter().enumerate() {
            if wa == 0.0 {
                continue;
            }
            self.g[a] += r * wa;
            let row = &mut self.h[a * n..(a + 1) * n];
            for (hb, &wb) in row.iter_mut().zip(w) {
                *hb += wa * wb;
            }
        }
    }

    /// g[i] += v.
    #[inline]
    pub fn add_g(&mut self, i: usize, v: f64) {
        self.g[i] += v;
    }

    /// Adds a·x ≤ c for a given as (index, coefficient) pairs. Beyond `m_max` constraints
    /// nothing is added and the next [`ActiveSetQp::solve`] fails (`Infeasible`).
    pub fn push_le(&mut self, a: &[(usize, f64)], c: f64) {
        if self.m == self.m_max {
            self.overflow = true;
            return;
        }
        let row = &mut self.normals[self.m * self.n..(self.m + 1) * self.n];
        row.fill(0.0);
        for &(i, v) in a {
            row[i] -= v;
        }
        self.rhs[self.m] = -c;
        self.m += 1;
    }

    /// Adds a·x ≤ c for a dense a (length n); as [`ActiveSetQp::push_le`] beyond `m_max`.
    pub fn push_le_dense(&mut self, a: &[f64], c: f64) {
        if self.m == self.m_max {
            self.overflow = true;
            return;
        }
        let row = &mut self.normals[self.m * self.n..(self.m + 1) * self.n];
        for (o, &v) in row.iter_mut().zip(a) {
            *o = -v;
        }
        self.rhs[self.m] = -c;
        self.m += 1;
    }

    /// Caps the iterations of every later solve (beyond it: [`AsOutcome::IterationLimit`]).
    #[cfg(test)]
    pub fn set_max_iterations(&mut self, n: u32) {
        self.max_iterations = n;
    }

    /// The solution of the last successful solve.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Iterations of the last solve: constraints added plus dropped.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// gᵀx.
    pub fn linear_term(&self, x: &[f64]) -> f64 {
        self.g.iter().zip(x).map(|(g, x)| g * x).sum()
    }

    /// ½xᵀHx + gᵀx.
    pub fn objective(&self, x: &[f64]) -> f64 {
        let n = self.n;
        let mut quad = 0.0;
        for i in 0..n {
            let row = &self.h[i * n..(i + 1) * n];
            quad += x[i] * row.iter().zip(x).map(|(h, x)| h * x).sum::<f64>();
        }
        0.5 * quad + self.linear_term(x)
    }

    /// Solves the staged problem. Never panics; allocates nothing.
    pub fn solve(&mut self) -> AsOutcome {
        let n = self.n;
        self.iterations = 0;
        self.q = 0;
        self.is_active[..self.m].fill(false);
        if self.overflow {
            return AsOutcome::Infeasible;
        }
        if !self.factor() {
            return AsOutcome::NotConvex;
        }
        // x = −H⁻¹g = −J Jᵀ g
        for k in 0..n {
            self.d[k] = (0..n).map(|i| self.j[i * n + k] * self.g[i]).sum();
        }
        for i in 0..n {
            self.x[i] = -(0..n).map(|k| self.j[i * n + k] * self.d[k]).sum::<f64>();
        }
        let mut r_norm: f64 = 1.0;
        // each constraint enters at most a few times; far beyond any real run
        let limit = (10 * (n + self.m) as u32 + 10).min(self.max_iterations);
        loop {
            // step 1: the most violated constraint
            let mut worst = -FEAS_TOL;
            let mut p = usize::MAX;
            for i in 0..self.m {
                if self.is_active[i] {
                    continue;
                }
                let s = self.slack(i);
                if s.is_nan() {
                    return AsOutcome::Infeasible;
                }
                if s < worst {
                    worst = s;
                    p = i;
                }
            }
            if p == usize::MAX {
                return AsOutcome::Solved;
            }
            let mut s_p = worst;
            let mut u_plus = 0.0;
            // step 2: move towards satisfying constraint p
            loop {
                self.iterations += 1;
                if self.iterations > limit {
                    return AsOutcome::IterationLimit;
                }
                let q = self.q;
                // d = Jᵀ n_p; z = J₂ d₂ (primal direction); step_r = R⁻¹ d₁ (dual direction)
                {
                    let np = &self.normals[p * n..(p + 1) * n];
                    for k in 0..n {
                        self.d[k] = (0..n).map(|i| self.j[i * n + k] * np[i]).sum();
                    }
                }
                for i in 0..n {
                    self.z[i] = (q..n).map(|k| self.j[i * n + k] * self.d[k]).sum();
                }
                for k in (0..q).rev() {
                    let s: f64 = (k + 1..q).map(|c| self.r[k * n + c] * self.step_r[c]).sum();
                    self.step_r[k] = (self.d[k] - s) / self.r[k * n + k];
                }
                // partial step: the first active multiplier to reach zero
                let mut t1 = f64::INFINITY;
                let mut leave = usize::MAX;
                for k in 0..q {
                    if self.step_r[k] > 0.0 {
                        let t = self.mult[k] / self.step_r[k];
                        if t < t1 {
                            t1 = t;
                            leave = k;
                        }
                    }
                }
                // full step: constraint p satisfied with equality
                let zz: f64 = self.z.iter().map(|z| z * z).sum();
                let t2 = if zz > f64::EPSILON {
                    let np = &self.normals[p * n..(p + 1) * n];
                    let zn: f64 = self.z.iter().zip(np).map(|(z, a)| z * a).sum();
                    -s_p / zn
                } else {
                    f64::INFINITY
                };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return AsOutcome::Infeasible;
                }
                if t2.is_infinite() {
                    // a step in the dual space only
                    for k in 0..q {
                        self.mult[k] -= t * self.step_r[k];
                    }
                    u_plus += t;
                    self.drop_constraint(leave);
                    continue;
                }
                for i in 0..n {
                    self.x[i] += t * self.z[i];
                }
                for k in 0..q {
                    self.mult[k] -= t * self.step_r[k];
                }
                u_plus += t;
                if t == t2 {
                    // full step: p joins the active set with multiplier u_plus
                    if !self.add_constraint(&mut r_norm) {
                        return AsOutcome::Infeasible;
                    }
                    self.active[self.q - 1] = p;
                    self.mult[self.q - 1] = u_plus;
                    self.is_active[p] = true;
                    break;
                }
                // partial step: drop the blocking constraint and go on towards p
                self.drop_constraint(leave);
                s_p = self.slack(p);
            }
        }
    }

    /// n_iᵀx − b_i (≥ 0 when constraint i holds).
    #[inline]
    fn slack(&self, i: usize) -> f64 {
        let n = self.n;
        let row = &self.normals[i * n..(i + 1) * n];
        row.iter().zip(&self.x).map(|(a, x)| a * x).sum::<f64>() - self.rhs[i]
    }

    /// Cholesky H = LLᵀ, then J = L⁻ᵀ; false when H is not positive definite.
    fn factor(&mut self) -> bool {
        let n = self.n;
        let (h, l) = (&self.h, &mut self.l);
        l.fill(0.0);
        for i in 0..n {
            for k in 0..=i {
                let s: f64 = (0..k).map(|c| l[i * n + c] * l[k * n + c]).sum();
                if i == k {
                    let dd = h[i * n + i] - s;
                    if !(dd.is_finite() && dd > 0.0) {
                        return false;
                    }
                    l[i * n + i] = dd.sqrt();
                } else {
                    l[i * n + k] = (h[i * n + k] - s) / l[k * n + k];
                }
            }
        }
        // J = L⁻ᵀ: column c of L⁻¹ by forward substitution is row c of J
        let j = &mut self.j;
        j.fill(0.0);
        for c in 0..n {
            for i in c..n {
                let s: f64 = (c..i).map(|k| l[i * n + k] * j[c * n + k]).sum();
                let rhs = if i == c { 1.0 } else { 0.0 };
                j[c * n + i] = (rhs - s) / l[i * n + i];
            }
        }
        // that wrote L⁻¹ transposed in place: j[c][i] = (L⁻¹)[i][c] = (L⁻ᵀ)[c][i]
        true
    }

    /// Adds the constraint whose d = Jᵀn_p is in `d`: rotates J so that d has zeros below
    /// position q, then appends d₀..d_q as R's column q. False if it depends on the active ones.
    fn add_constraint(&mut self, r_norm: &mut f64) -> bool {
        let n = self.n;
        let q = self.q;
        for jj in (q + 1..n).rev() {
            let (mut cc, mut ss) = (self.d[jj - 1], self.d[jj]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            self.d[jj] = 0.0;
            ss /= h;
            cc /= h;
            if cc < 0.0 {
                cc = -cc;
                ss = -ss;
                self.d[jj - 1] = -h;
            } else {
                self.d[jj - 1] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in 0..n {
                let t1 = self.j[k * n + jj - 1];
                let t2 = self.j[k * n + jj];
                let a = t1 * cc + t2 * ss;
                self.j[k * n + jj - 1] = a;
                self.j[k * n + jj] = xny * (t1 + a) - t2;
            }
        }
        self.q = q + 1;
        for i in 0..=q {
            self.r[i * n + q] = self.d[i];
        }
        let diag = self.d[q].abs();
        if diag <= f64::EPSILON * *r_norm {
            return false;
        }
        *r_norm = r_norm.max(diag);
        true
    }

    /// Removes active constraint number `l` (its position in the active set) and restores R's
    /// triangular form with Givens rotations, applied to J's columns too.
    fn drop_constraint(&mut self, l: usize) {
        let n = self.n;
        let q = self.q;
        let c = self.active[l];
        self.is_active[c] = false;
        for i in l..q - 1 {
            self.active[i] = self.active[i + 1];
            self.mult[i] = self.mult[i + 1];
            for row in 0..n {
                self.r[row * n + i] = self.r[row * n + i + 1];
            }
        }
        for row in 0..n {
            self.r[row * n + q - 1] = 0.0;
        }
        self.q = q - 1;
        let q = self.q;
        for jj in l..q {
            let (mut cc, mut ss) = (self.r[jj * n + jj], self.r[(jj + 1) * n + jj]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            self.r[(jj + 1) * n + jj] = 0.0;
            if cc < 0.0 {
                self.r[jj * n + jj] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[jj * n + jj] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in jj + 1..q {
                let t1 = self.r[jj * n + k];
                let t2 = self.r[(jj + 1) * n + k];
                let a = t1 * cc + t2 * ss;
                self.r[jj * n + k] = a;
                self.r[(jj + 1) * n + k] = xny * (t1 + a) - t2;
            }
            for k in 0..n {
                let t1 = self.j[k * n + jj];
                let t2 = self.j[k * n + jj + 1];
                let a = t1 * cc + t2 * ss;
                self.j[k * n + jj] = a;
                self.j[k * n + jj + 1] = xny * (a + t1) - t2;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::qp::{PatternRecorder, Qp, QpOutcome, QpSettings, QpSink};
    use super::*;

    #[test]
    fn hand_checked_small_problem() {
        // minimise ½(x² + y²) − x − y s.t. x ≤ 0.2, x + y ≤ 1: the unconstrained (1, 1)
        // breaks both; with x = 0.2 the rest gives y = 1 > 0.8, so x + y ≤ 1 is active too:
        // (0.2, 0.8), multipliers from ∇: (0.2 − 1) + μ₁ + μ₂ = 0, (0.8 − 1) + μ₂ = 0 →
        // μ₂ = 0.2, μ₁ = 0.6 ≥ 0.
        let mut qp = ActiveSetQp::new(2, 4);
        qp.add_h(0, 0, 1.0);
        qp.add_h(1, 1, 1.0);
        qp.add_g(0, -1.0);
        qp.add_g(1, -1.0);
        qp.push_le(&[(0, 1.0)], 0.2);
        qp.push_le(&[(0, 1.0), (1, 1.0)], 1.0);
        assert_eq!(qp.solve(), AsOutcome::Solved);
        assert!((qp.x()[0] - 0.2).abs() < 1e-12 && (qp.x()[1] - 0.8).abs() < 1e-12);
        // infeasible: x ≤ 0.2 and −x ≤ −0.5
        qp.push_le(&[(0, -1.0)], -0.5);
        assert_eq!(qp.solve(), AsOutcome::Infeasible);
        // not convex
        qp.clear();
        qp.add_h(0, 0, 1.0);
        qp.add_h(1, 1, -1.0);
        assert_eq!(qp.solve(), AsOutcome::NotConvex);
        // four loose constraints fit; a fifth does not, and gives no answer rather than the
        // answer without it
        qp.clear();
        qp.add_h(0, 0, 1.0);
        qp.add_h(1, 1, 1.0);
        for _ in 0..4 {
            qp.push_le(&[(1, 1.0)], 5.0);
        }
        assert_eq!(qp.solve(), AsOutcome::Solved);
        qp.push_le(&[(1, 1.0)], 5.0);
        assert_eq!(qp.solve(), AsOutcome::Infeasible);
    }

    /// splitmix64
    fn rng(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    #[test]
    fn agrees_with_clarabel_on_random_problems() {
        // n = 10 with boxes and 12 random half-planes around a feasible point (x = 0 with
        // slack), so every problem is feasible; H = MᵀM + 0.1 I.
        let n = 10;
        let mut seed = 7u64;
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let mut m = vec![0.0; n * n];
            for v in m.iter_mut() {
                *v = rng(&mut seed);
            }
            let mut h = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    h[i * n + j] = (0..n).map(|k| m[k * n + i] * m[k * n + j]).sum::<f64>()
                        + if i == j { 0.1 } else { 0.0 };
                }
            }
            let g: Vec<f64> = (0..n).map(|_| 3.0 * rng(&mut seed)).collect();
            let rows: Vec<(Vec<f64>, f64)> = (0..12)
                .map(|_| {
                    let a: Vec<f64> = (0..n).map(|_| rng(&mut seed)).collect();
                    (a, 0.1 + 0.5 * rng(&mut seed).abs())
                })
                .collect();
            let bound = 0.3;
            // ours
            let mut qp = ActiveSetQp::new(n, 2 * n + rows.len());
            for i in 0..n {
                for j in i..n {
                    qp.add_h(i, j, h[i * n + j]);
                }
                qp.add_g(i, g[i]);
                qp.push_le(&[(i, 1.0)], bound);
                qp.push_le(&[(i, -1.0)], bound);
            }
            for (a, c) in &rows {
                qp.push_le_dense(a, *c);
            }
            assert_eq!(qp.solve(), AsOutcome::Solved);
            let ours = qp.objective(qp.x());
            // Clarabel on the same problem
            let emit = |s: &mut dyn FnMut(u8, usize, usize, f64)| {
                for i in 0..n {
                    for j in i..n {
                        s(0, i, j, h[i * n + j]);
                    }
                    s(1, i, 0, g[i]);
                }
                let mut row = 0;
                for i in 0..n {
                    s(2, row, i, 1.0);
                    s(3, row, 0, bound);
                    row += 1;
                    s(2, row, i, -1.0);
                    s(3, row, 0, bound);
                    row += 1;
                }
                for (a, c) in &rows {
                    for (i, &v) in a.iter().enumerate() {
                        s(2, row, i, v);
                    }
                    s(3, row, 0, *c);
                    row += 1;
                }
            };
            let mut rec = PatternRecorder::default();
            emit(&mut |k, i, j, v| match k {
                0 => rec.p(i, j, v),
                1 => rec.q(i, v),
                2 => rec.a(i, j, v),
                _ => rec.b(i, v),
            });
            let mut cl = Qp::new(n, 0, 2 * n + 12, rec, QpSettings::default()).unwrap();
            let mut w = cl.writer();
            emit(&mut |k, i, j, v| match k {
                0 => w.p(i, j, v),
                1 => w.q(i, v),
                2 => w.a(i, j, v),
                _ => w.b(i, v),
            });
            assert!(w.finish());
            assert_eq!(cl.solve(), QpOutcome::Solved);
            let theirs = cl.objective(cl.x());
            worst = worst.max((ours - theirs) / theirs.abs().max(1.0));
            // ours is feasible and no worse than Clarabel's to its 1e-8 tolerance
            for (a, c) in &rows {
                let ax: f64 = a.iter().zip(qp.x()).map(|(a, x)| a * x).sum();
                assert!(ax <= c + 1e-9);
            }
            assert!(qp.x().iter().all(|x| x.abs() <= bound + 1e-9));
            assert!(
                ours <= theirs + 1e-7 * theirs.abs().max(1.0),
                "{ours} vs {theirs}"
            );
        }
        eprintln!("worst relative excess over Clarabel {worst:.1e}");
    }
}
