//! Formation tables: `spfc_core::formation::Formation::parse` on arbitrary UTF-8 with the fixed key.
//! Must return a value or a `ConfigError`, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_core::formation::Formation;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Formation::parse("formation.toml", text, spfc_fuzz::key()) {
        Ok(f) => {
            for m in f.members() {
                assert!(f.member(m.id).is_some());
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
