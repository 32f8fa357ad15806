//! spfc-hal: the hardware side of spfc. It knows bytes and devices and nothing about control.
//!
//! - [`oi`]: the iRobot Create Open Interface (wire format, stream decoder, serial driver).
//! - [`natnet`]: the OptiTrack NatNet protocol (wire format, UDP client).
//! - [`peer`]: the formation's own authenticated consensus and path datagrams.
//! - [`base`] and [`pose`]: the two small traits the executive drives.

pub mod base;
pub mod natnet;
pub mod oi;
pub mod peer;
pub mod pose;
pub mod probe;
