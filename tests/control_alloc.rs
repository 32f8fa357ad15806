//! The control step allocates nothing in steady state (after warm-up) outside Clarabel. A
//! counting global allocator counts allocations made by this thread while `Controller::step`
//! runs, split by `spfc_core::mpc::inside_clarabel()`; Clarabel's own count is reported.

use spfc_core::control::predict::arc;
use spfc_core::control::{Controller, ControllerSettings, PoseObs, StepInput};
use spfc_core::formation::ReferenceBasis;
use spfc_core::mpc::{MpcParams, inside_clarabel};
use spfc_core::path::{Pose2, dubins};
use spfc_test_support::{Counting, counted};

#[global_allocator]
static A: Counting = Counting::split_by(inside_clarabel);

#[test]
fn control_step_allocates_nothing_after_warm_up() {
    steady_state(false);
}

/// The same with the consensus law evaluated along the horizon (`predict_neighbours`): a
/// reference that falls from 0.23 m/s as the agent catches up with neighbours at 0.2 m/s.
#[test]
fn the_reference_profile_allocates_nothing_either() {
    steady_state(true);
}

fn steady_state(predict: bool) {
    let plan = dubins::shortest(
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(4.0, 3.0, std::f64::consts::FRAC_PI_2),
        0.5,
    )
    .unwrap();
    let params = MpcParams {
        wheel_speed_max: Some(0.5),
        ..MpcParams::default()
    };
    let mut settings = ControllerSettings::new(params);
    settings.predict_neighbours = predict;
    let mut c = Controller::new(settings, plan.path.clone()).unwrap();
    let basis = ReferenceBasis {
        raw: 0.23,
        rate: 2.0 * 0.2,
        gain: 2.0,
        max: 0.5,
    };
    // Closed loop on a unicycle plant starting 5 cm off the path, so the MPC really works.
    let mut p = Pose2::new(0.0, -0.05, 0.1);
    let mut per_step = Vec::new();
    let mut t = 0.0;
    let mut clarabel = 0;
    for k in 0..250 {
        let input = StepInput {
            now: t,
            pose: Some(PoseObs {
                pose: p,
                measured_at: t - 0.005,
                received_at: t,
            }),
            base_ready: true,
            sdot_ref: if predict { 0.23 } else { 0.2 },
            profile: predict.then_some(basis),
            shutdown: false,
            hold: false,
            form: false,
            isolated: false,
        };
        let (out, n) = counted(|| c.step(&input));
        if k >= 20 {
            per_step.push(n.ours);
            clarabel += n.split;
        }
        p = arc(p, out.v, out.w, 0.1);
        t += 0.1;
    }
    let total: u64 = per_step.iter().sum();
    eprintln!(
        "allocations over {} steady-state control steps: {total} outside Clarabel, {clarabel} inside (its timers)",
        per_step.len()
    );
    assert_eq!(total, 0, "per-step allocation counts: {per_step:?}");
    // the MPC was given the profile (Np = 5 values)
    if predict {
        assert!(c.mpc().last_input().0.sdot_ref_profile.len() == 5);
    }
}
