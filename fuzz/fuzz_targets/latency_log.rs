//! Latency logs (`latency_hist::log::Log::parse`: HdrHistogram interval logs, base64 of
//! compressed V2 histograms), as `latency-hist` reads any file it is given. Must return a log
//! or a `LogError`, never panic; arbitrary bytes, not only UTF-8 (torn and binary files have
//! their own errors).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = latency_hist::log::Log::parse(Path::new("fuzz.hlog"), data) {
        let _ = e.to_string();
    }
});
