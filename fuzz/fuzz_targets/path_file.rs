//! Path segment files: `spfc_core::path::file::parse` on arbitrary UTF-8. Must return a path or an
//! error string, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = spfc_core::path::file::parse("path.toml", text);
});
