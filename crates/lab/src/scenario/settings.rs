//! What a run was configured with, for its `metrics.json`: the `--set` overrides as typed, the
//! preset, the seed, and the resolved configuration as one flat map of the `--set` namespace's
//! dotted keys (`controller.w_ey`, `formation_file.gain`, `scenario.realism.net_loss`), every
//! default filled in. `spfc results` and `spfc sweep` compare runs key by key on this map.

use super::Scenario;
use serde_json::{Map, Value, json};

/// Every leaf of `v` under `prefix` as (dotted key, value); arrays are leaves, nulls dropped.
pub fn flatten(prefix: &str, v: &Value, out: &mut Map<String, Value>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        Value::Null => {}
        leaf => {
            out.insert(prefix.to_string(), leaf.clone());
        }
    }
}

/// The resolved configuration of `sc`: the first member's agent file (controller, safety,
/// formation section), the formation file's parameters and the scenario's own keys.
pub fn resolved(sc: &Scenario) -> Map<String, Value> {
    let mut out = Map::new();
    if let Some(m) = sc.formation.members().first()
        && let Ok(cfg) = crate::sim::agent_config(sc, m.id)
    {
        flatten(
            "controller",
            &serde_json::to_value(&cfg.controller).unwrap_or_default(),
            &mut out,
        );
        flatten(
            "safety",
            &serde_json::to_value(&cfg.safety).unwrap_or_default(),
            &mut out,
        );
        if let Some(f) = &cfg.formation {
            let mut v = serde_json::to_value(f).unwrap_or_default();
            // Where the generated file points is not a setting.
            if let Some(o) = v.as_object_mut() {
                o.remove("file");
            }
            flatten("formation", &v, &mut out);
        }
    }
    let f = &sc.formation;
    flatten(
        "formation_file",
        &json!({
            "name": f.name,
            "agents": f.members().len(),
            "gain": f.gain,
            "sdot_form": f.sdot_form,
            "sdot_max": f.sdot_max,
            "neighbour_timeout": f.neighbour_timeout,
            "cap_lookahead": f.cap_lookahead,
            "clock_tolerance": f.clock_tolerance,
            "stop_when_isolated": f.stop_when_isolated,
        }),
        &mut out,
    );
    let p = &sc.path_spec;
    flatten(
        "scenario",
        &json!({
            "name": sc.name,
            "formed_after": sc.formed_after,
            "duration": sc.duration,
            "path": {"from": p.from, "to": p.to, "radius": p.radius},
            "realism": sc.realism,
            "faults": sc.faults.len(),
        }),
        &mut out,
    );
    out
}

/// The `"settings"` object of a run's metrics.json.
pub fn record(sc: &Scenario, seed: u64) -> Value {
    json!({
        "scenario_file": sc.file.display().to_string(),
        "preset": sc.preset,
        "set": sc.sets.iter().map(|s| s.typed.clone()).collect::<Vec<_>>(),
        "seed": seed,
        "resolved": resolved(sc),
    })
}

/// The keys whose values differ between `runs` (a key missing from one run differs), in
/// key order.
pub fn differing(runs: &[&Map<String, Value>]) -> Vec<String> {
    let mut keys: Vec<&String> = runs.iter().flat_map(|r| r.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| runs.windows(2).any(|w| w[0].get(*k) != w[1].get(*k)))
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_config::set;

    fn load(sets: &[&str]) -> Result<Scenario, spfc_config::ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scenario::load_with(
            &super::super::resolve("triangle"),
            Some("hand"),
            &set::parse_all(&sets)?,
        )
    }

    #[test]
    fn every_namespace_reaches_its_file_and_the_record_shows_it() {
        let sc = load(&[
            "controller.w_ey=300",
            "formation_file.gain=1.5",
            "scenario.realism.net_loss=0.1",
            "scenario.realism.start_error_pos=0.03",
        ])
        .unwrap();
        assert_eq!(sc.formation.gain, 1.5);
        assert_eq!(sc.realism.net_loss, 0.1);
        // The preset's start error (0.05), then the --set over it.
        assert_eq!(sc.realism.start_error_pos, 0.03);
        assert_eq!(
            sc.realism.start_error_rot, 10.0,
            "the rest of the preset stands"
        );
        let r = record(&sc, 7);
        assert_eq!(r["seed"], 7);
        assert_eq!(r["preset"], "hand");
        assert_eq!(r["set"][0], "controller.w_ey=300");
        let res = &r["resolved"];
        assert_eq!(res["controller.w_ey"], 300.0);
        assert_eq!(res["formation_file.gain"], 1.5);
        assert_eq!(res["scenario.realism.net_loss"], 0.1);
        // A default nobody set is there too, and the scenario's own [controller] key.
        assert_eq!(
            res["controller.np"].as_u64(),
            Some(spfc_core::mpc::MpcParams::default().np as u64)
        );
        assert_eq!(res["controller.wheel_speed_max"], 0.5);
    }

    #[test]
    fn a_bad_set_in_any_namespace_is_refused_naming_the_key() {
        for (kv, key, what) in [
            ("controller.w_ey=-5", "controller.w_ey", "0 ..= 1000000"),
            ("controller.w_eyy=5", "controller.w_eyy", "unknown field"),
            ("controller.np=many", "controller.np", "expected"),
            ("formation_file.gain=-1", "formation_file.gain", ""),
            (
                "formation_file.gian=1",
                "formation_file.gian",
                "unknown field",
            ),
            (
                "scenario.realism.net_loss=2",
                "scenario.realism.net_loss",
                "0 ..= 1",
            ),
            ("scenario.duration=0", "scenario.duration", "duration"),
            ("scenario.nope=1", "scenario.nope", "unknown field"),
            ("formation.latency=3", "formation.latency", ""),
        ] {
            let e = load(&[kv]).unwrap_err();
            assert_eq!(e.key, key, "{kv}: {e}");
            assert_eq!(e.file, format!("--set {kv}"), "{kv}: {e}");
            assert!(e.allowed.contains(what), "{kv}: {e}");
        }
    }

    #[test]
    fn differing_lists_the_keys_that_change_between_runs() {
        let a = load(&[]).unwrap();
        let b = load(&["controller.w_ey=300"]).unwrap();
        let (ra, rb) = (resolved(&a), resolved(&b));
        assert_eq!(differing(&[&ra, &rb]), ["controller.w_ey"]);
        assert!(differing(&[&ra, &ra]).is_empty());
    }
}
