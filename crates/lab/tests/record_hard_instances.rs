//! Draws the MPC's shipped hard-instance set (`spfc_core::mpc::hard`) from simulator runs.

#[test]
#[ignore = "rewrites crates/core/src/mpc/hard_instances.jsonl from simulator runs (minutes in release)"]
fn record_hard_instances() {
    use spfc_core::mpc::hard::{polish, replay};
    use spfc_core::mpc::{Episode, Instance, Mpc, MpcParams, QpSolver};
    use spfc_lab::scenario::Scenario;
    use spfc_lab::sim::{self, SimOptions, agent::MpcRecord};
    use std::collections::BTreeSet;

    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // (scenario, seeds, start errors (m, deg) to stress the start-up with, a tighter turning
    // radius (m) to saturate w on the curves, as the thesis's twelve agents did)
    type Run<'a> = (&'a str, &'a [u64], Option<(f64, f64)>, Option<f64>);
    let runs: [Run; 8] = [
        ("triangle", &[1, 2], None, None),
        ("failure", &[1, 2], None, None),
        ("twelve", &[1], None, None),
        ("six", &[1], None, None),
        ("triangle", &[3, 4, 5, 6, 7, 8], Some((0.15, 50.0)), None),
        ("twelve", &[3, 4], Some((0.1, 50.0)), None),
        ("twelve", &[2], None, Some(0.5)),
        ("failure", &[3], None, Some(0.5)),
    ];
    struct Met {
        run: usize,
        index: usize,
        labels: Vec<&'static str>,
        iterations: usize,
    }
    let mut logs: Vec<(String, MpcParams, Vec<MpcRecord>)> = Vec::new();
    let mut met: Vec<Met> = Vec::new();
    for (name, seeds, stress, radius) in runs {
        let mut sc = Scenario::load(&root.join(format!("config/scenarios/{name}.toml"))).unwrap();
        if let Some((pos, rot)) = stress {
            sc.realism.start_error_pos = pos;
            sc.realism.start_error_rot = rot;
        }
        if let Some(r) = radius {
            let ps = &sc.path_spec;
            let pose = |a: [f64; 3]| spfc_core::path::Pose2::new(a[0], a[1], a[2].to_radians());
            sc.path = spfc_core::path::dubins::shortest(pose(ps.from), pose(ps.to), r)
                .unwrap()
                .path;
            sc.name = format!("{}-r{r}", sc.name);
        }
        let params = sim::agent_config(&sc, 1).unwrap().mpc_params();
        for &seed in seeds {
            let (r, mut log) = sim::run_recording(&sc, &SimOptions { seed }).unwrap();
            log.sort_by(|a, b| (a.agent, a.t).partial_cmp(&(b.agent, b.t)).unwrap());
            let hold = sc.faults.iter().find(|f| f.kind == "hold");
            let run = logs.len();
            for (index, rec) in log.iter().enumerate() {
                let i = &rec.instance;
                let finite = i
                    .kappa
                    .iter()
                    .chain([&i.ey, &i.epsi, &i.v_prev, &i.w_prev])
                    .chain([&i.sdot_ref, &i.ey_ref])
                    .all(|x| x.is_finite());
                if !finite {
                    continue;
                }
                let mut labels = Vec::new();
                let hb = 0.5 * params.wheel_base;
                let wheel = params.wheel_speed_max.unwrap_or(f64::INFINITY);
                if i.w_prev >= params.w_max - 1e-3 || i.w_prev <= params.w_min + 1e-3 {
                    labels.push("w_saturated");
                }
                if i.v_prev.abs() + (i.w_prev * hb).abs() >= wheel - 1e-3 {
                    labels.push("wheel_saturated");
                }
                if hold.is_some_and(|f| {
                    f.agent == rec.agent && rec.t >= r.start_s + f.from && rec.t <= r.start_s + f.to
                }) {
                    labels.push("hold");
                }
                if i.epsi.abs() >= 0.8 {
                    labels.push("heading");
                }
                let kmax = i.kappa.iter().fold(0.0f64, |m, k| m.max(k.abs()));
                if kmax >= 0.99 && i.kappa.iter().any(|&k| (k - i.kappa[0]).abs() > 1e-6) {
                    labels.push("curvature");
                }
                if !labels.is_empty() {
                    met.push(Met {
                        run,
                        index,
                        labels,
                        iterations: rec.iterations,
                    });
                }
            }
            logs.push((format!("{}/{seed}", sc.name), params.clone(), log));
        }
    }
    // per label the 25 costliest (SQP iterations in the closed loop), each instance once
    let mut chosen: BTreeSet<(usize, usize)> = BTreeSet::new();
    let mut picked: Vec<&Met> = Vec::new();
    for label in [
        "w_saturated",
        "wheel_saturated",
        "hold",
        "heading",
        "curvature",
    ] {
        let mut with: Vec<&Met> = met.iter().filter(|m| m.labels.contains(&label)).collect();
        with.sort_by_key(|m| std::cmp::Reverse(m.iterations));
        let mut n = 0;
        for m in with {
            if n == 25 {
                break;
            }
            if chosen.insert((m.run, m.index)) {
                picked.push(m);
                n += 1;
            }
        }
        eprintln!(
            "{label}: {n} picked of {}",
            met.iter().filter(|m| m.labels.contains(&label)).count()
        );
    }
    let mut lines = String::new();
    for m in picked {
        let (name, params, log) = &logs[m.run];
        let rec = &log[m.index];
        // back to the last reset, at most 5 solves before the hard one, same agent
        let mut first = m.index;
        while first > 0
            && m.index - first < 5
            && log[first].warm
            && log[first - 1].agent == rec.agent
        {
            first -= 1;
        }
        let steps: Vec<Instance> = log[first..=m.index]
            .iter()
            .map(|r| r.instance.clone())
            .collect();
        let mut e = Episode {
            name: format!("{name}/{}/{:.1}", rec.agent, rec.t),
            labels: m.labels.iter().map(|s| s.to_string()).collect(),
            params: params.clone(),
            steps,
            best_objective: f64::INFINITY,
            best_inputs: Vec::new(),
        };
        // candidates: the default solve, tight solves on both QP solvers, cold solves; each
        // polished by compass search
        let hard = e.hard().clone();
        let mut best = (f64::INFINITY, Vec::new());
        for solver in [QpSolver::ActiveSet, QpSolver::Clarabel] {
            for tight in [false, true] {
                let mut p = MpcParams {
                    qp_solver: solver,
                    ..params.clone()
                };
                if tight {
                    p.tolerance = 1e-10;
                    p.max_iterations = 300;
                }
                let mut mpc = Mpc::new(p).unwrap();
                let (mut u, _) = replay(&mut mpc, &e);
                let j = polish(params, &hard.input(), &mut u);
                if j < best.0 {
                    best = (j, u);
                }
                mpc.reset();
                let mut u = mpc.solve(&hard.input()).inputs.clone();
                let j = polish(params, &hard.input(), &mut u);
                if j < best.0 {
                    best = (j, u);
                }
            }
        }
        assert!(best.0.is_finite(), "{}: no feasible plan", e.name);
        (e.best_objective, e.best_inputs) = best;
        lines.push_str(&serde_json::to_string(&e).unwrap());
        lines.push('\n');
    }
    std::fs::write(root.join("crates/core/src/mpc/hard_instances.jsonl"), lines).unwrap();
}
