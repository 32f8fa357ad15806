//! Steady-state MPC solves allocate nothing outside Clarabel: a counting global allocator
//! counts every allocation made on the test thread while solving, and attributes it to
//! Clarabel when `spfc_core::mpc::inside_clarabel()` says so. Clarabel's own count is printed
//! (`cargo test --test mpc_alloc -- --nocapture`): with the default active-set QP solver it is
//! 0 (Clarabel only takes a QP the active set fails on); with every QP on Clarabel, one
//! allocation per QP, made by its internal timers (`Timers::start_as_current` →
//! `SubTimersMap::start_subtimer`).

use spfc_core::mpc::{Mpc, MpcInput, MpcParams, QpSolver, inside_clarabel};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static OURS: AtomicUsize = AtomicUsize::new(0);
static CLARABEL: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        if inside_clarabel() {
            CLARABEL.fetch_add(1, Ordering::Relaxed);
        } else {
            OURS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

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
            ey_ref: 0.1,
        };
        COUNTING.with(|c| c.set(counting));
        let sol = mpc.solve(&input);
        COUNTING.with(|c| c.set(false));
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
    COUNTING.with(|c| c.set(true));
    let probe = std::hint::black_box(vec![1u8; 64]);
    COUNTING.with(|c| c.set(false));
    drop(probe);
    assert!(
        OURS.load(Ordering::Relaxed) > 0,
        "the counting allocator counts nothing"
    );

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
        OURS.store(0, Ordering::Relaxed);
        CLARABEL.store(0, Ordering::Relaxed);
        let (solves, qps) = drive(&mut mpc, &mut kappa, 300, true);
        let ours = OURS.load(Ordering::Relaxed);
        let clarabel = CLARABEL.load(Ordering::Relaxed);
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
