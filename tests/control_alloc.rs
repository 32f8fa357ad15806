//! The control step allocates nothing in steady state (after warm-up). A counting global
//! allocator counts allocations made by this thread while `Controller::step` runs.

use spfc::control::predict::arc;
use spfc::control::{Controller, ControllerSettings, PoseObs, StepInput};
use spfc::mpc::MpcParams;
use spfc::path::{Pose2, dubins};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted<T>(f: impl FnOnce() -> T) -> (T, u64) {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    let r = f();
    ON.with(|o| o.set(false));
    (r, COUNT.with(|c| c.get()))
}

#[test]
fn control_step_allocates_nothing_after_warm_up() {
    let plan =
        dubins::shortest(Pose2::new(0.0, 0.0, 0.0), Pose2::new(4.0, 3.0, 1.5708), 0.5).unwrap();
    let mut params = MpcParams::default();
    params.wheel_speed_max = Some(0.5);
    let mut c = Controller::new(ControllerSettings::new(params), plan.path.clone()).unwrap();
    // Closed loop on a unicycle plant starting 5 cm off the path, so the MPC really works.
    let mut p = Pose2::new(0.0, -0.05, 0.1);
    let mut per_step = Vec::new();
    let mut t = 0.0;
    for k in 0..250 {
        let input = StepInput {
            now: t,
            pose: Some(PoseObs {
                pose: p,
                measured_at: t - 0.005,
                received_at: t,
            }),
            base_ready: true,
            sdot_ref: 0.2,
            shutdown: false,
            hold: false,
        };
        let (out, n) = counted(|| c.step(&input));
        if k >= 20 {
            per_step.push(n);
        }
        p = arc(p, out.v, out.w, 0.1);
        t += 0.1;
    }
    let total: u64 = per_step.iter().sum();
    eprintln!(
        "allocations over {} steady-state control steps: {total}",
        per_step.len()
    );
    assert_eq!(total, 0, "per-step allocation counts: {per_step:?}");
}
