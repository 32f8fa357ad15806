//! docs/reference/metrics.md documents every key `spfc_lab::metrics::compute` writes (the
//! metrics.json shared by sim, demo, sweep and `spfc metrics`): a short lockstep run's metrics,
//! the failure scenario's included, serialized, and every key of every object looked up in
//! the page's table.

use spfc_lab::scenario::{Scenario, resolve};
use spfc_lab::sim::{self, SimOptions};
use std::collections::BTreeSet;

fn keys(v: &serde_json::Value, out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                out.insert(k.clone());
                keys(v, out);
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|v| keys(v, out)),
        _ => {}
    }
}

/// The keys in the first cell of each table row of the page.
fn documented() -> BTreeSet<String> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/docs/reference/metrics.md"
    ))
    .unwrap();
    text.lines()
        .filter(|l| l.starts_with("| `"))
        .flat_map(|l| {
            l.split('|')
                .nth(1)
                .unwrap_or_default()
                .split(',')
                .map(|c| c.trim().trim_matches('`').to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn every_metrics_key_is_documented() {
    let mut written = BTreeSet::new();
    for name in ["triangle", "failure"] {
        let sc = Scenario::load(&resolve(name)).unwrap();
        let r = sim::run(&sc, &SimOptions { seed: 1 }).unwrap();
        keys(&serde_json::to_value(&r.metrics).unwrap(), &mut written);
    }
    assert!(
        written.contains("hold_max_speed_mps"),
        "the failure run has its keys"
    );
    let doc = documented();
    let missing: Vec<&String> = written.difference(&doc).collect();
    assert!(
        missing.is_empty(),
        "not in docs/reference/metrics.md: {missing:?}"
    );
}
