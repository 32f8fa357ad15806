//! Agent config files: `spfc_config::parse` on arbitrary UTF-8 (non-UTF-8 input is what
//! `config::load` refuses before parsing). Must return a value or a `ConfigError`, never panic;
//! an error's line, when given, lies inside the text. A config whose path is Dubins also
//! builds that path (`config::build_path`, pure math on the fuzzed pose and radius); a
//! `source = "file"` path is not built, as that reads a file named by the input.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match spfc_config::parse("fuzz.toml", text) {
        Ok(cfg) if cfg.path.source == "dubins" => {
            let _ = spfc_config::build_path(&cfg);
        }
        Ok(_) => {}
        Err(e) => {
            if let Some(line) = e.line {
                assert!(
                    line >= 1 && line <= text.lines().count().max(1) + 1,
                    "line {line}"
                );
            }
            let _ = e.to_string();
        }
    }
});
