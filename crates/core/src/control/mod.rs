//! The control step: newest pose → latency-compensated pose → spatial coordinates → reference
//! speed → MPC → command. Pure: time is an argument, nothing here reads a clock, touches a
//! socket or allocates after construction. The executive, the lockstep simulator and the tests
//! all drive this same code.

pub mod bias;
pub mod forming;
pub mod predict;
pub mod progress;
mod reason_code;
pub mod stall;
mod step;

pub use step::{Controller, ControllerSettings, PoseObs, Reason, StepInput, StepOutput};
