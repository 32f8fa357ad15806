//! spfc-lab: the lab around the agents, never linked into the robot's executive.
//!
//! - [`sim`]: `spfc sim`, the formation scenarios lockstep on a virtual clock, each agent the
//!   same core [`spfc_core::agent::Agent`] a robot runs.
//! - [`scenario`], [`metrics`], [`plots`]: what a run is judged by and how it is drawn.
//! - [`demo`]: `spfc demo`, real agents on the emulated lab (`lab-emu`), with its report.
//! - [`from_logs`]: `spfc metrics`, the same metrics from the agents' own logs (real runs).
//! - [`operator`]: the station's signing key and number; sending signed commands and plans.
//! - [`station`]: `spfc station`, the operator's page in a browser.
//! - [`recording`]: `lab.mcap`, every agent and the ground truth.
//! - [`sweep`]: `spfc sweep`, two configurations over the same seeds, compared.

pub mod demo;
pub mod from_logs;
pub mod identify;
pub mod metrics;
pub mod operator;
pub mod plots;
pub mod recording;
pub mod scenario;
pub mod sim;
pub mod station;
pub mod sweep;
