//! Scenario files: `spfc_lab::scenario::Scenario::load` on arbitrary UTF-8. `load` takes a file
//! (it resolves the formation relative to it), so each input is written to
//! `$SPFC_FUZZ_TMP/spfc-fuzz-scenario-<pid>/scenarios/fuzz.toml` (default: the system temp
//! dir; `scripts/fuzz.sh` points it into `fuzz/target/` and removes it afterwards) beside a copy of the triangle
//! formation, laid out as in `config/` so the real scenarios' `../triangle/formation.toml`
//! resolves. Must return a scenario or a `ConfigError`, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_lab::scenario::Scenario;
use std::path::PathBuf;
use std::sync::OnceLock;

fn scenario_file() -> &'static PathBuf {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        let base = std::env::var_os("SPFC_FUZZ_TMP").map_or_else(std::env::temp_dir, PathBuf::from);
        let dir = base.join(format!("spfc-fuzz-scenario-{}", std::process::id()));
        let tri = dir.join("triangle");
        std::fs::create_dir_all(&tri).expect("temp dir");
        std::fs::create_dir_all(dir.join("scenarios")).expect("temp dir");
        std::fs::write(
            tri.join("formation.toml"),
            include_str!("../../config/triangle/formation.toml"),
        )
        .expect("write formation");
        std::fs::write(
            tri.join("formation.key"),
            include_str!("../../config/triangle/formation.key"),
        )
        .expect("write key");
        // The formation names ../test-station.pub (the shipped test station key).
        std::fs::write(
            dir.join("test-station.pub"),
            include_str!("../../config/test-station.pub"),
        )
        .expect("write station key");
        dir.join("scenarios").join("fuzz.toml")
    })
}

fuzz_target!(|data: &[u8]| {
    if std::str::from_utf8(data).is_err() {
        return;
    }
    let file = scenario_file();
    std::fs::write(file, data).expect("write scenario");
    if let Err(e) = Scenario::load(file) {
        let _ = e.to_string();
    }
});
