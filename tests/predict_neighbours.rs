//! `[formation] predict_neighbours`: with it the MPC tracks the consensus law evaluated along
//! its horizon (docs/concepts/formation.md, "The reference along the horizon"), so the commands
//! change; without it (false, or the key absent) the MPC is given no profile and every command
//! is the constant reference's, bit for bit. In-process lockstep runs of the shipped triangle
//! under hand placement (σ 5 cm / 10°, so the formation has gaps to close).

use spfc_config::set;
use spfc_lab::scenario::{Scenario, resolve};
use spfc_lab::sim::{self, SimOptions, SimResult};

fn run(sets: &[&str], seed: u64) -> SimResult {
    let sets: Vec<set::Setting> = sets.iter().map(|s| set::parse(s).unwrap()).collect();
    let sc = Scenario::load_with(&resolve("triangle"), Some("hand"), &sets).expect("loads");
    sim::run(&sc, &SimOptions { seed }).expect("runs")
}

/// Every agent's (t, v, w) per control step, as bits.
fn commands(r: &SimResult) -> Vec<(u32, Vec<[u64; 3]>)> {
    r.series
        .iter()
        .map(|s| {
            let c = s
                .points
                .iter()
                .map(|p| [p.t.to_bits(), p.v.to_bits(), p.w.to_bits()])
                .collect();
            (s.id, c)
        })
        .collect()
}

#[test]
fn false_is_the_constant_reference_bit_for_bit_and_true_changes_the_commands() {
    let absent = run(&[], 2);
    let off = run(&["formation.predict_neighbours=false"], 2);
    let on = run(&["formation.predict_neighbours=true"], 2);
    let (a, f, o) = (commands(&absent), commands(&off), commands(&on));
    assert!(a.iter().all(|(_, c)| c.len() > 100), "the agents drove");
    assert_eq!(
        a, f,
        "false must be the constant reference's commands, bit for bit"
    );
    // True: the same agents, but other commands, and not by rounding: a difference of at least
    // 1 mm/s in v somewhere (the consensus closes the placement's gaps along the horizon).
    assert_ne!(a, o);
    let largest = a
        .iter()
        .zip(&o)
        .flat_map(|((_, x), (_, y))| x.iter().zip(y))
        .map(|(x, y)| (f64::from_bits(x[1]) - f64::from_bits(y[1])).abs())
        .fold(0.0, f64::max);
    assert!(largest > 1e-3, "largest change of v {largest} m/s");
    // Both still finish in formation.
    for r in [&absent, &on] {
        assert!(r.metrics.time_to_finish_s.is_some(), "{:?}", r.metrics);
        assert!(r.metrics.worst_formed.formation_path_max_m < 0.05);
    }
    // The chatter metric is measured on both.
    let (ca, co) = (absent.metrics.chatter.unwrap(), on.metrics.chatter.unwrap());
    assert!(ca.v_rms_mps > 0.0 && co.v_rms_mps > 0.0, "{ca:?} {co:?}");
}
