//! spfc: distributed spatial predictive formation control.
//!
//! The control core (`path`, `spatial`, `mpc`) is pure: values in, values out, no clocks,
//! sockets or threads. The executive, the simulator and the tests all call the same functions.

pub mod cli;
pub mod config;
pub mod control;
pub mod demo;
pub mod executive;
pub mod formation;
pub mod metrics;
pub mod mpc;
pub mod path;
pub mod plots;
pub mod recording;
pub mod scenario;
pub mod sim;
pub mod spatial;
