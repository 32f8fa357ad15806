//! What spfc writes for people and tools, shared by the robot's executive (which writes it)
//! and the lab (which reads it back):
//!
//! - [`say!`]: operator messages from any thread, through one writer thread, never blocking.
//! - [`stages`]: the tag of every latency stage and the HdrHistogram log's file name
//!   (`latency-hist` reads what the executive writes).
//! - [`recording`]: MCAP files with Foxglove schemas (`run.mcap`, `lab.mcap`).
//! - [`start`]: the log line that marks the synchronised start (the demo reads it).

pub mod recording;
pub mod say;
pub mod stages;
pub mod start;
