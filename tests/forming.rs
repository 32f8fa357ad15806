//! Forming before the start, in `spfc sim`: robots placed by hand
//! (σ 5 cm / 10°) around the six-robot formation (not a complete graph, so the start waits on
//! the formed depth across two hops) drive into their slots, the synchronised start comes when
//! all are in, and the run starts in formation; without forming the same placement starts with
//! centimetres of error. Three seeds, each run well under a second in release.

use spfc_lab::scenario::{self, Scenario};
use spfc_lab::sim::{self, SimOptions};

fn hand_placed(forming: bool) -> Scenario {
    let mut sc = Scenario::load(&scenario::resolve("six")).expect("scenario loads");
    sc.realism.start_error_pos = 0.05;
    sc.realism.start_error_rot = 10.0;
    sc.controller
        .insert("forming".into(), toml::Value::Boolean(forming));
    sc
}

#[test]
fn hand_placed_robots_form_before_the_start_and_start_in_formation() {
    for seed in 1..=3 {
        let r = sim::run(&hand_placed(true), &SimOptions { seed }).expect("sim runs");
        let m = &r.metrics;
        eprintln!(
            "seed {seed}: forming {:.1} s, {} timed out; e_y max incl. start {:.2} cm, formation \
             after forming {:.2} cm",
            r.start_s,
            r.forming_timeouts,
            m.worst_all.ey_max_m * 100.0,
            m.worst_formed.formation_plane_max_m * 100.0
        );
        assert_eq!(
            r.forming_timeouts, 0,
            "seed {seed}: every robot reached its slot"
        );
        assert!(
            r.start_s <= 15.0,
            "seed {seed}: forming took {} s",
            r.start_s
        );
        assert!(
            m.worst_all.ey_max_m <= 0.02,
            "seed {seed}: {:?}",
            m.worst_all
        );
        assert!(
            m.worst_formed.formation_plane_max_m <= 0.02,
            "seed {seed}: {:?}",
            m.worst_formed
        );
        assert!(m.time_to_finish_s.is_some(), "seed {seed}: all finished");
        // The same placement without forming starts centimetres off the lanes.
        let off = sim::run(&hand_placed(false), &SimOptions { seed }).expect("sim runs");
        assert!(
            off.metrics.worst_all.ey_max_m > 0.04,
            "seed {seed}: {:?}",
            off.metrics.worst_all
        );
    }
}
