//! The SQP's Gauss–Newton QP in the input deviations alone (the states eliminated), for the
//! dense active-set solver.
//!
//! With δx_0 = 0 the linearised dynamics give every state deviation as a linear function of
//! δu: δx_{k+1} = F_x,k δx_k + F_u,k δu_{j(k)}, so δx_k = S_k δu with S_{k+1} = F_x,k S_k +
//! F_u,k E_{j(k)} (E_j picks δu_j). Substituting S_k into the residuals and the ṡ guard of
//! `sqp.rs` gives the same QP in 2·Nc variables instead of 2·Nc + 2·Np, with a dense Hessian
//! (10×10 for the thesis's horizons): the same minimiser, the same predicted decrease.
//! Boxes are bounds on δu; the wheel polytope, the rate limits and the guard are general rows.

use super::active_set::ActiveSetQp;
use super::limits::{HalfPlane, MAX_PLANES};
use super::sqp::{Data, INPUT_DAMPING};

/// Sensitivities, one residual row, and the QP, sized once.
pub(super) struct Condensed {
    n: usize,
    /// S_k for k = 0..=Np: 2 rows of n each, row-major.
    sens: Vec<f64>,
    row: Vec<f64>,
    pub(super) qp: ActiveSetQp,
}

impl Condensed {
    /// Sizes for Np steps and Nc inputs with `planes_per_input` general half-planes on each
    /// input (wheel and rate rows, boxes excluded).
    pub(super) fn new(np: usize, nc: usize, planes_per_input: usize) -> Self {
        let n = 2 * nc;
        let m_max = 2 * n + nc * planes_per_input + np;
        Condensed {
            n,
            sens: vec![0.0; (np + 1) * 2 * n],
            row: vec![0.0; n],
            qp: ActiveSetQp::new(n, m_max),
        }
    }

    /// Writes the QP along the linearisation in `d` (which must hold an input).
    ///
    /// Long on purpose: the condensed Hessian, gradient and constraint rows are written in
    /// one pass in the order of docs/concepts/mpc.md's derivation, without temporaries (no allocation).
    pub(super) fn build(&mut self, d: &Data) {
        let p = d.p;
        let (np, nc, n) = (p.np, p.nc, self.n);
        let Some(input) = d.input else { return };
        let qp = &mut self.qp;
        qp.clear();
        // -- sensitivities S_k
        self.sens[..2 * n].fill(0.0);
        for k in 0..np {
            let l = &d.lin[k];
            let j = k.min(nc - 1);
            let (cur, next) = self.sens.split_at_mut((k + 1) * 2 * n);
            let s = &cur[k * 2 * n..];
            let (sy, sp) = s.split_at(n);
            let (ny, npsi) = next[..2 * n].split_at_mut(n);
            let fx = &l.dnext_dx;
            for c in 0..n {
                ny[c] = fx[(0, 0)] * sy[c] + fx[(0, 1)] * sp[c];
                npsi[c] = fx[(1, 0)] * sy[c] + fx[(1, 1)] * sp[c];
            }
            // the first row of F_u is zero: e_y' does not depend on the input
            npsi[2 * j] += l.dnext_du[(1, 0)];
            npsi[2 * j + 1] += l.dnext_du[(1, 1)];
        }
        let (sy, sp, ss, su) = (
            p.w_ey.sqrt(),
            p.w_epsi.sqrt(),
            p.w_sdot.sqrt(),
            p.w_du.sqrt(),
        );
        // -- state residuals
        for k in 1..=np {
            let x = d.xs[k];
            let s = &self.sens[k * 2 * n..(k + 1) * 2 * n];
            for (o, &v) in self.row.iter_mut().zip(&s[..n]) {
                *o = sy * v;
            }
            qp.add_residual(sy * (x[0] - input.ey_ref), &self.row);
            for (o, &v) in self.row.iter_mut().zip(&s[n..]) {
                *o = sp * v;
            }
            qp.add_residual(sp * x[1], &self.row);
        }
        // -- ṡ residuals and the guard rows share ∇ṡ_i = ∂ṡ/∂x S_i + ∂ṡ/∂v e_v,j(i)
        let guard = p.sdot_min > 0.0;
        for i in 0..np {
            let l = &d.lin[i];
            self.sdot_gradient(i, l.dsdot_dx[0], l.dsdot_dx[1], l.dsdot_dv, nc);
            if guard {
                // −∇ṡ_i·δu ≤ ṡ̄_i − min(floor_i, ṡ̄_i)
                for v in self.row.iter_mut() {
                    *v = -*v;
                }
                self.qp
                    .push_le_dense(&self.row, l.sdot - d.floor[i].min(l.sdot));
                for v in self.row.iter_mut() {
                    *v = -*v;
                }
            }
            for v in self.row.iter_mut() {
                *v *= ss;
            }
            self.qp
                .add_residual(ss * (l.sdot - input.sdot_ref_at(i)), &self.row);
        }
        let qp = &mut self.qp;
        // -- input changes: residuals su·(u_k − u_{k−1}) on the two inputs they join
        for k in 0..nc {
            let (v, w) = d.u[k];
            let before = if k == 0 {
                (input.v_prev, input.w_prev)
            } else {
                d.u[k - 1]
            };
            for (c, r) in [(0, v - before.0), (1, w - before.1)] {
                let a = 2 * k + c;
                qp.add_g(a, su * su * r);
                qp.add_h(a, a, su * su);
                if k > 0 {
                    let b = 2 * (k - 1) + c;
                    qp.add_g(b, -su * su * r);
                    qp.add_h(b, b, su * su);
                    qp.add_h(a, b, -su * su);
                }
            }
            qp.add_h(2 * k, 2 * k, INPUT_DAMPING);
            qp.add_h(2 * k + 1, 2 * k + 1, INPUT_DAMPING);
        }
        // -- limits on ū_k + δu_k
        let mut planes = [HalfPlane {
            a: [0.0; 2],
            c: 0.0,
        }; MAX_PLANES];
        let n_static = d.limits.planes(None, &mut planes);
        let lim = d.limits;
        for k in 0..nc {
            let (v, w) = d.u[k];
            let (iv, iw) = (2 * k, 2 * k + 1);
            qp.push_le(&[(iv, 1.0)], lim.v_max - v);
            qp.push_le(&[(iv, -1.0)], v - lim.v_min);
            qp.push_le(&[(iw, 1.0)], lim.w_max - w);
            qp.push_le(&[(iw, -1.0)], w - lim.w_min);
            // planes() lists the 4 box rows first
            for h in &planes[4..n_static] {
                qp.push_le(&[(iv, h.a[0]), (iw, h.a[1])], h.c - h.a[0] * v - h.a[1] * w);
            }
            let before = if k == 0 { d.anchor } else { d.u[k - 1] };
            for (c, rate, cur, was) in [(0, lim.dv, v, before.0), (1, lim.dw, w, before.1)] {
                if let Some(r) = rate {
                    for sign in [1.0, -1.0] {
                        let rhs = r - sign * (cur - was);
                        if k > 0 {
                            qp.push_le(&[(2 * k + c, sign), (2 * (k - 1) + c, -sign)], rhs);
                        } else {
                            qp.push_le(&[(c, sign)], rhs);
                        }
                    }
                }
            }
        }
    }

    /// `row` ← ∇ṡ_i as a function of δu.
    fn sdot_gradient(&mut self, i: usize, dy: f64, dpsi: f64, dv: f64, nc: usize) {
        let n = self.n;
        let s = &self.sens[i * 2 * n..(i + 1) * 2 * n];
        for c in 0..n {
            self.row[c] = dy * s[c] + dpsi * s[n + c];
        }
        self.row[2 * i.min(nc - 1)] += dv;
    }
}
