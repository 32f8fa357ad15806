//! spfc-hal: the hardware side of spfc. It knows bytes and devices and nothing about control.
//!
//! - [`oi`]: the iRobot Create Open Interface (wire format, stream decoder, serial driver).
//! - [`natnet`]: the OptiTrack NatNet protocol (wire format, UDP client).
//! - [`peer`]: the formation's own authenticated consensus and path datagrams.
//! - [`base`] and [`pose`]: the two small traits the executive drives.
//! - [`rt`]: real-time threads (SCHED_FIFO, affinity, mlockall) and the one deadline loop
//!   ([`rt::Periodic`]) the executive and the tools share; [`clock`]: nanosecond clocks.

pub mod base;
pub mod clock;
pub mod natnet;
pub mod oi;
/// The formation's datagrams live in their own pure crate (the control core reads them too).
pub use spfc_wire as peer;
pub mod pose;
pub mod probe;
pub mod rt;
