//! Steady-state MPC solves allocate nothing outside Clarabel: a counting global allocator
//! counts every allocation made on the test thread while solving, and attributes it to
//! Clarabel when `spfc_core::mpc::inside_clarabel()` says so. Clarabel's own count is printed
//! (`cargo test --test mpc_alloc -- --nocapture`): with the default active-set QP solver it is
//! 0 (Clarabel only takes a QP the active set fails on); with every QP on Clarabel, one
//! allocation per QP, made by its internal timers (`Timers::start_as_current` →
//! `SubTimersMap::start_subtimer`).

use spfc_core::mpc::{Mpc, MpcInput, MpcParams, QpSolver, inside_clarabel};
use spfc_test_support::{Counting, count_on, counts};
use std::f64::consts::PI;

#[global_allocator]
static ALLOCATOR: Counting = Counting::split_by(inside_clarabel);

/// κ of a Dubins-like path: left arc π/2, straight 1 m, right arc π (R = 0.5 m), straight.
fn kappa_at(s: f64) -> f64 {
    let (a1, l1, a2) = (0.25 * PI, 1.0, 0.5 * PI);
    if s < a1 {
        2.0
    } else if s < a1 + l1 {
        0.0
    } else if s < a1 + l1 + a2 {
        -2.0
    } else {
        0.0
    }
}

/// Closed loop for `periods` control periods; every 50th instance is made non-finite, so the
/// fallback path is measured too. Returns (solves, QPs) made while counting.
fn drive(mpc: &mut Mpc, kappa: &mut [f64], periods: usize, counting: bool) -> (usize, usize) {
    let ds = mpc.params().ds;
    let (mut s, mut ey, mut epsi, mut prev) = (0.0, 0.1, 0.05, (0.0, 0.0));
    let mut qps = 0;
    for n in 0..periods {
        for (i, k) in kappa.iter_mut().enumerate() {
            *k = kappa_at(s + i as f64 * ds);
        }
        let input = MpcInput {
            kappa,
            ey: if n % 50 == 49 { f64::NAN } else { ey },
            epsi,
            v_prev: prev.0,
            w_prev: prev.1,
            sdot_ref: 0.2,
            sdot_ref_profile: &[],
            ey_ref: 0.1,
        };
        count_on(counting);
        let sol = mpc.solve(&input);
        count_on(false);
        qps += sol.iterations;
        let (v, w) = (sol.v, sol.w);
        for _ in 0..100 {
            let k = kappa_at(s);
            let sdot = v * epsi.cos() / (1.0 - k * ey);
            s += 1e-3 * sdot;
            ey += 1e-3 * v * epsi.sin();
            epsi += 1e-3 * (w - k * sdot);
        }
        prev = (v, w);
    }
    (periods, qps)
}

#[test]
fn steady_state_solves_allocate_only_inside_clarabel() {
    // the counter works: an allocation on a counting thread is seen (one test function, so
    // no other test thread shares the counters)
    count_on(true);
    let probe = std::hint::black_box(vec![1u8; 64]);
    count_on(false);
    drop(probe);
    assert!(counts().ours > 0, "the counting allocator counts nothing");

    let configs = [
        ("thesis, Np = 5", MpcParams::default()),
        (
            "thesis, Np = 5, every QP on Clarabel",
            MpcParams {
                qp_solver: QpSolver::Clarabel,
                ..Default::default()
            },
        ),
        (
            "Np = 20 with wheel and rate limits",
            MpcParams {
                np: 20,
                nc: 20,
                wheel_speed_max: Some(0.5),
                accel_max: Some(0.5),
                yaw_accel_max: Some(2.0),
                ..Default::default()
            },
        ),
    ];
    for (name, params) in configs {
        let mut kappa = vec![0.0; params.np];
        let mut mpc = Mpc::new(params).unwrap();
        drive(&mut mpc, &mut kappa, 20, false); // warm-up: first solves may size lazily
        let before = counts();
        let (solves, qps) = drive(&mut mpc, &mut kappa, 300, true);
        let (ours, clarabel) = (counts().ours - before.ours, counts().split - before.split);
        println!(
            "{name}: {solves} solves, {qps} QPs; allocations outside Clarabel {ours}, inside \
             {clarabel} ({:.1} per solve, {:.1} per QP)",
            clarabel as f64 / solves as f64,
            clarabel as f64 / qps.max(1) as f64
        );
        assert_eq!(ours, 0, "{name}: the MPC allocated outside Clarabel");
        assert!(qps > solves / 2, "{name}: the loop did not solve");
    }
}
