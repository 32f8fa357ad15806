//! spfc-core: the pure control core of distributed spatial predictive formation control.
//!
//! Values in, values out: no sockets, threads, files, clocks or randomness (time and inputs
//! are arguments). The robot's executive, the lockstep simulator and the tests drive the same
//! code, through [`agent::Agent::tick`].
//!
//! - [`path`]: the reference path (lines and arcs, Dubins), projection.
//! - [`spatial`]: pose → path coordinates (s, e_y, e_ψ) and the tracker.
//! - [`mpc`]: the spatial MPC (SQP on an active-set or Clarabel QP).
//! - [`control`]: one control period of one robot (latency compensation, stops, stalls).
//! - [`formation`]: the formation table, neighbour table, consensus law, speed cap.
//! - [`agent`]: one agent per period: inbox → start and ṡ_ref → control step → report.
//! - [`telemetry`]: the per-period telemetry row, its CSV header and parser.
//! - [`input`]: located errors for every TOML file spfc parses.

pub mod agent;
pub mod control;
pub mod formation;
pub mod input;
pub mod mpc;
pub mod path;
pub mod spatial;
pub mod telemetry;
