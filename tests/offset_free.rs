//! Offset-free tracking: a Create with one wheel 2 % fast, driven by the pure
//! controller along a long straight, a quarter circle and another straight, keeps its steady
//! lateral error within 2 mm with the turning-bias estimator, and does not without it.
//! Closed loop on the simulator's wheel model (acceleration limit, lag, per-wheel bias), exact
//! poses at 10 Hz; bounded: ~1 000 control steps per run.

use spfc_core::control::{Controller, ControllerSettings, PoseObs, StepInput};
use spfc_core::mpc::MpcParams;
use spfc_core::path::{Path, Pose2};
use spfc_core::spatial::Tracker;
use spfc_lab::scenario::Realism;
use spfc_lab::sim::robot::{Robot, TICK_S};

/// Steady |e_y| (m) on each part, judged over its second half (after the transient): the first
/// straight, the arc, the last straight.
fn steady_errors(bias: [f64; 2], bias_distance: f64) -> [f64; 3] {
    let (l1, r, l2) = (4.0, 1.0, 4.0);
    let arc = std::f64::consts::FRAC_PI_2 * r;
    let path =
        Path::from_pieces(Pose2::default(), &[(l1, 0.0), (arc, 1.0 / r), (l2, 0.0)]).expect("path");
    let mut settings = ControllerSettings::new(MpcParams::default());
    settings.bias.distance = bias_distance;
    let mut c = Controller::new(settings, path.clone()).expect("controller");
    let realism = Realism {
        wheel_spread: 0.0,
        ..Realism::default()
    };
    let mut robot = Robot::new((0.0, 0.0, 0.0), 0.235, &realism, 1);
    robot.params.bias = bias;
    let mut truth = Tracker::new(Default::default());
    // Windows in s: second half of each part.
    let windows = [
        (l1 / 2.0, l1),
        (l1 + arc / 2.0, l1 + arc),
        (l1 + arc + l2 / 2.0, l1 + arc + l2 - 0.3),
    ];
    let mut worst = [0.0f64; 3];
    let ticks_per_step = (0.1 / TICK_S).round() as usize;
    for k in 0..1200 {
        let now = k as f64 * 0.1;
        let (x, y, th) = robot.pose;
        let pose = Pose2::new(x, y, th);
        let out = c.step(&StepInput {
            now,
            pose: Some(PoseObs {
                pose,
                measured_at: now,
                received_at: now,
            }),
            base_ready: true,
            sdot_ref: 0.2,
            profile: None,
            shutdown: false,
            hold: false,
            form: false,
            isolated: false,
        });
        let sp = truth.update(&path, pose).expect("fix");
        for (w, &(lo, hi)) in worst.iter_mut().zip(&windows) {
            if sp.s >= lo && sp.s <= hi {
                *w = w.max(sp.ey.abs());
            }
        }
        if sp.s > l1 + arc + l2 - 0.3 {
            break;
        }
        robot.drive(out.v, out.w);
        for _ in 0..ticks_per_step {
            robot.tick(false);
        }
    }
    worst
}

#[test]
fn two_percent_wheel_bias_leaves_at_most_2_mm_with_the_estimator() {
    for bias in [[0.02, 0.0], [0.0, 0.02], [0.02, -0.02]] {
        let with = steady_errors(bias, 0.5);
        let without = steady_errors(bias, 0.0);
        eprintln!(
            "bias {bias:?}: steady |e_y| straight/arc/straight with estimator {:.2?} mm, \
             without {:.2?} mm",
            with.map(|e| e * 1e3),
            without.map(|e| e * 1e3)
        );
        assert!(with.iter().all(|&e| e <= 0.002), "{bias:?}: {with:?}");
        // Without it the bias shows: the test can tell the two apart.
        assert!(without.iter().any(|&e| e > 0.003), "{bias:?}: {without:?}");
    }
}
