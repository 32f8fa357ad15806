//! spfc: distributed spatial predictive formation control for iRobot Create teams.
//!
//! This crate is the `spfc` command line on top of the workspace's crates (see
//! `docs/concepts/architecture.md`): `spfc-core` (the pure control core and the per-period agent),
//! `spfc-agent` (the robot's executive), `spfc-lab` (simulator, emulated lab, demo, station),
//! `spfc-config`, `spfc-logs`, `spfc-wire` and `spfc-hal`.

pub mod cli;
