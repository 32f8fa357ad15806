//! latency-hist: reports and plots of spfc's HdrHistogram latency logs, and a round-trip probe.
//!
//! - [`stages`]: the tag of every stage (import these in writers), the log's file name.
//! - [`log`]: reading logs (clear errors for missing, truncated, foreign files) and writing them.
//! - [`report`]: percentiles, cyclictest-style buckets, text and JSON reports.
//! - [`plot`]: PNG/SVG histogram panels and the percentile distribution.
//! - [`probe`]: `ping` and `echo`, the bounce test, logging in the same format.
//! - [`cli`]: the command line of the `latency-hist` binary.

pub mod cli;
pub mod log;
pub mod plot;
pub mod probe;
pub mod report;
/// Stage tags are defined where the executive writes them.
pub use spfc_logs::stages;
