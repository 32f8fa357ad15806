//! A parametric convex QP on Clarabel: the sparsity is fixed at construction, the numbers are
//! rewritten in place before every solve. Knows nothing about robots.
//!
//! ```text
//! minimise ½ zᵀ P z + qᵀ z   subject to   A_eq z = b_eq,   A_in z ≤ b_in
//! ```
//!
//! The caller describes the problem by *emitting* entries through a [`QpSink`]: once into a
//! [`PatternRecorder`] to fix the sparsity, then every cycle into [`Qp::writer`], in the same
//! order, with the numbers. Entries emitted at the same (row, col) add up. Because both passes
//! run the same code, pattern and values cannot drift apart; a writer that sees a different
//! sequence marks the data broken and [`Qp::solve`] refuses it instead of panicking.
//!
//! Clarabel is built once with presolve off and structural zeros kept, so `update_P/q/A/b`
//! are always allowed and the KKT system keeps its symbolic factorisation across solves.
//! Equilibration is off: Clarabel computes its scaling once, from the data at construction
//! (here all zeros), and re-applies it on every update.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use std::sync::atomic::{AtomicBool, Ordering};

static IN_CLARABEL: AtomicBool = AtomicBool::new(false);

/// True while some thread is inside Clarabel (its data updates and its solve). Lets a test's
/// counting allocator tell Clarabel's allocations from the MPC's own; two relaxed atomic
/// stores per QP.
pub fn inside_clarabel() -> bool {
    IN_CLARABEL.load(Ordering::Relaxed)
}

/// Receives the entries of a QP, in a fixed order.
pub trait QpSink {
    /// P[i][j] += v (either triangle; stored as the upper one).
    fn p(&mut self, i: usize, j: usize, v: f64);
    /// q[i] += v.
    fn q(&mut self, i: usize, v: f64);
    /// A[row][col] += v.
    fn a(&mut self, row: usize, col: usize, v: f64);
    /// b[row] += v.
    fn b(&mut self, row: usize, v: f64);
}

/// Records the sparsity: the positions emitted, in order; values are ignored.
#[derive(Default, Debug)]
pub struct PatternRecorder {
    p: Vec<(usize, usize)>,
    a: Vec<(usize, usize)>,
}

impl QpSink for PatternRecorder {
    fn p(&mut self, i: usize, j: usize, _: f64) {
        self.p.push((i.min(j), i.max(j)));
    }
    fn q(&mut self, _: usize, _: f64) {}
    fn a(&mut self, row: usize, col: usize, _: f64) {
        self.a.push((row, col));
    }
    fn b(&mut self, _: usize, _: f64) {}
}

/// A CSC pattern and, for every emitted entry, the index of its value in `nzval`.
#[derive(Debug)]
struct Pattern {
    entries: Vec<(usize, usize)>,
    slots: Vec<usize>,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
}

impl Pattern {
    fn new(ncols: usize, entries: Vec<(usize, usize)>) -> Self {
        // (col, row) order is CSC order
        let mut unique: Vec<(usize, usize)> = entries.iter().map(|&(r, c)| (c, r)).collect();
        unique.sort_unstable();
        unique.dedup();
        let mut colptr = vec![0; ncols + 1];
        for &(c, _) in &unique {
            colptr[c + 1] += 1;
        }
        for c in 0..ncols {
            colptr[c + 1] += colptr[c];
        }
        let rowval = unique.iter().map(|&(_, r)| r).collect();
        let slots = entries
            .iter()
            .map(|&(r, c)| unique.binary_search(&(c, r)).unwrap_or(0))
            .collect();
        Pattern {
            entries,
            slots,
            colptr,
            rowval,
        }
    }

    fn nnz(&self) -> usize {
        self.rowval.len()
    }

    fn matrix(&self, nrows: usize) -> CscMatrix<f64> {
        CscMatrix::new(
            nrows,
            self.colptr.len() - 1,
            self.colptr.clone(),
            self.rowval.clone(),
            vec![0.0; self.nnz()],
        )
    }
}

/// Solver settings the caller may tune.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSettings {
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Gap and feasibility tolerance (absolute and relative).
    pub tol: f64,
    /// Iterative refinement of every KKT solve (Clarabel's default; about a third of the
    /// solve time on these small, well-conditioned problems).
    pub refine: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        QpSettings {
            max_iter: 50,
            tol: 1e-8,
            refine: true,
        }
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpOutcome {
    /// Solved to the requested tolerance.
    Solved,
    /// Solved to Clarabel's reduced tolerance ("almost solved").
    Inaccurate,
    /// No usable solution (infeasible, iteration limit, numerical trouble, or bad data).
    Failed,
}

/// A QP whose numbers change between solves and whose structure does not.
pub struct Qp {
    solver: DefaultSolver<f64>,
    n: usize,
    p_pattern: Pattern,
    a_pattern: Pattern,
    p: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    broken: bool,
}

impl Qp {
    /// Builds the solver for `n` variables, `n_eq` equality rows followed by `n_ineq`
    /// inequality rows, and the sparsity recorded in `pattern`.
    pub fn new(
        n: usize,
        n_eq: usize,
        n_ineq: usize,
        pattern: PatternRecorder,
        settings: QpSettings,
    ) -> Result<Self, String> {
        let m = n_eq + n_ineq;
        if let Some(&(i, j)) = pattern.p.iter().find(|&&(i, j)| i >= n || j >= n) {
            return Err(format!("P entry ({i}, {j}) outside {n} variables"));
        }
        if let Some(&(r, c)) = pattern.a.iter().find(|&&(r, c)| r >= m || c >= n) {
            return Err(format!("A entry ({r}, {c}) outside {m}×{n}"));
        }
        let p_pattern = Pattern::new(n, pattern.p);
        let a_pattern = Pattern::new(n, pattern.a);
        let p_mat = p_pattern.matrix(n);
        let a_mat = a_pattern.matrix(m);
        let q = vec![0.0; n];
        let b = vec![0.0; m];
        let mut cones = Vec::new();
        if n_eq > 0 {
            cones.push(SupportedConeT::ZeroConeT(n_eq));
        }
        if n_ineq > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(n_ineq));
        }
        let s = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            equilibrate_enable: false,
            max_iter: settings.max_iter,
            direct_solve_method: "qdldl".to_string(),
            iterative_refinement_enable: settings.refine,
            tol_gap_abs: settings.tol,
            tol_gap_rel: settings.tol,
            tol_feas: settings.tol,
            ..DefaultSettings::default()
        };
        let solver =
            DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, s).map_err(|e| e.to_string())?;
        if !solver.is_data_update_allowed() {
            return Err("Clarabel does not allow data updates with these settings".into());
        }
        Ok(Qp {
            solver,
            n,
            p: vec![0.0; p_pattern.nnz()],
            a: vec![0.0; a_pattern.nnz()],
            p_pattern,
            a_pattern,
            q,
            b,
            broken: false,
        })
    }

    /// Clears the staged data and returns a sink that must receive the same entry sequence
    /// as the recorded pattern.
    pub fn writer(&mut self) -> QpWriter<'_> {
        self.p.fill(0.0);
        self.q.fill(0.0);
        self.a.fill(0.0);
        self.b.fill(0.0);
        self.broken = false;
        QpWriter {
            qp: self,
            pc: 0,
            ac: 0,
        }
    }

    /// Pushes the staged data into Clarabel and solves. Never panics.
    pub fn solve(&mut self) -> QpOutcome {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if self.broken
            || !(finite(&self.p) && finite(&self.q) && finite(&self.a) && finite(&self.b))
        {
            return QpOutcome::Failed;
        }
        let s = &mut self.solver;
        IN_CLARABEL.store(true, Ordering::Relaxed);
        let pushed = s
            .update_P(&self.p)
            .and_then(|_| s.update_q(&self.q))
            .and_then(|_| s.update_A(&self.a))
            .and_then(|_| s.update_b(&self.b));
        if pushed.is_ok() {
            s.solve();
        }
        IN_CLARABEL.store(false, Ordering::Relaxed);
        if pushed.is_err() {
            return QpOutcome::Failed;
        }
        let x_ok = s.solution.x.iter().all(|x| x.is_finite());
        match s.solution.status {
            SolverStatus::Solved if x_ok => QpOutcome::Solved,
            SolverStatus::AlmostSolved if x_ok => QpOutcome::Inaccurate,
            _ => QpOutcome::Failed,
        }
    }

    /// The primal solution of the last solve.
    pub fn x(&self) -> &[f64] {
        &self.solver.solution.x
    }

    /// Interior-point iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.solver.solution.iterations
    }

    /// qᵀ z with the staged data.
    pub fn linear_term(&self, z: &[f64]) -> f64 {
        self.q.iter().zip(z).map(|(q, z)| q * z).sum()
    }

    /// ½ zᵀ P z + qᵀ z with the staged data.
    pub fn objective(&self, z: &[f64]) -> f64 {
        let mut quad = 0.0;
        let pp = &self.p_pattern;
        for col in 0..self.n {
            for k in pp.colptr[col]..pp.colptr[col + 1] {
                let row = pp.rowval[k];
                let t = self.p[k] * z[row] * z[col];
                quad += if row == col { t } else { 2.0 * t };
            }
        }
        0.5 * quad + self.linear_term(z)
    }
}

/// Writes the numbers of one cycle; see the module doc.
pub struct QpWriter<'a> {
    qp: &'a mut Qp,
    pc: usize,
    ac: usize,
}

impl QpWriter<'_> {
    /// True when every recorded entry was written, in order.
    pub fn finish(self) -> bool {
        let ok = !self.qp.broken
            && self.pc == self.qp.p_pattern.entries.len()
            && self.ac == self.qp.a_pattern.entries.len();
        self.qp.broken = !ok;
        ok
    }
}

impl QpSink for QpWriter<'_> {
    fn p(&mut self, i: usize, j: usize, v: f64) {
        let pat = &self.qp.p_pattern;
        if pat.entries.get(self.pc) == Some(&(i.min(j), i.max(j))) {
            self.qp.p[pat.slots[self.pc]] += v;
        } else {
            debug_assert!(false, "P entry {} is ({i}, {j}), not as recorded", self.pc);
            self.qp.broken = true;
        }
        self.pc += 1;
    }
    fn q(&mut self, i: usize, v: f64) {
        match self.qp.q.get_mut(i) {
            Some(q) => *q += v,
            None => self.qp.broken = true,
        }
    }
    fn a(&mut self, row: usize, col: usize, v: f64) {
        let pat = &self.qp.a_pattern;
        if pat.entries.get(self.ac) == Some(&(row, col)) {
            self.qp.a[pat.slots[self.ac]] += v;
        } else {
            debug_assert!(
                false,
                "A entry {} is ({row}, {col}), not as recorded",
                self.ac
            );
            self.qp.broken = true;
        }
        self.ac += 1;
    }
    fn b(&mut self, row: usize, v: f64) {
        match self.qp.b.get_mut(row) {
            Some(b) => *b += v,
            None => self.qp.broken = true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// minimise ½(x² + y²) − x − y s.t. x + y = 1 (eq), x ≤ 0.2 (ineq):
    /// with x = 0.2 the equality gives y = 0.8, and the unconstrained optimum (0.5, 0.5)
    /// violates x ≤ 0.2, so (0.2, 0.8) is optimal.
    fn emit(s: &mut impl QpSink, cap: f64) {
        s.p(0, 0, 1.0);
        s.p(1, 1, 1.0);
        s.p(0, 1, 0.0); // a structural zero, kept
        s.q(0, -1.0);
        s.q(1, -1.0);
        s.a(0, 0, 1.0);
        s.a(0, 1, 1.0);
        s.b(0, 1.0);
        s.a(1, 0, 1.0);
        s.b(1, cap);
    }

    #[test]
    fn solves_and_resolves_with_new_data() {
        let mut rec = PatternRecorder::default();
        emit(&mut rec, 0.0);
        let mut qp = Qp::new(2, 1, 1, rec, QpSettings::default()).unwrap();
        for (cap, x) in [(0.2, 0.2), (0.9, 0.5), (-1.0, -1.0)] {
            let mut w = qp.writer();
            emit(&mut w, cap);
            assert!(w.finish());
            assert_eq!(qp.solve(), QpOutcome::Solved);
            assert!((qp.x()[0] - x).abs() < 1e-6, "cap {cap}: {:?}", qp.x());
            assert!((qp.x()[1] - (1.0 - x)).abs() < 1e-6);
        }
    }

    #[test]
    fn bad_data_fails_without_panic() {
        let mut rec = PatternRecorder::default();
        emit(&mut rec, 0.0);
        rec.a(2, 0, 0.0);
        let mut qp = Qp::new(2, 1, 2, rec, QpSettings::default()).unwrap();
        // x ≤ 0.2 and −x ≤ −0.5: infeasible
        let mut w = qp.writer();
        emit(&mut w, 0.2);
        w.a(2, 0, -1.0);
        w.b(2, -0.5);
        assert!(w.finish());
        assert_eq!(qp.solve(), QpOutcome::Failed);
        // non-finite data never reaches Clarabel
        let mut w = qp.writer();
        emit(&mut w, f64::NAN);
        w.a(2, 0, -1.0);
        assert!(w.finish());
        assert_eq!(qp.solve(), QpOutcome::Failed);
        // an entry out of the recorded order breaks the data (release builds: no panic)
        if !cfg!(debug_assertions) {
            let mut w = qp.writer();
            w.p(1, 1, 1.0);
            assert!(!w.finish());
            assert_eq!(qp.solve(), QpOutcome::Failed);
        }
        // and good data afterwards solves again
        let mut w = qp.writer();
        emit(&mut w, 0.2);
        w.a(2, 0, -1.0);
        w.b(2, 1.0);
        assert!(w.finish());
        assert_eq!(qp.solve(), QpOutcome::Solved);
        assert!((qp.x()[0] - 0.2).abs() < 1e-6);
    }
}
