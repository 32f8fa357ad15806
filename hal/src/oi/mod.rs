//! iRobot Create Open Interface: wire format, stream decoder, serial driver.
//!
//! - [`model`]: Create 1 / Create 2 figures (baud, geometry, stream budget).
//! - [`command`]: host → robot commands (values with `emit` and robot-side `parse`).
//! - [`packet`]: sensor packet ids, sizes, signedness, groups.
//! - [`stream`]: the stream frame view and the resynchronising decoder.
//! - [`driver`]: [`Create`], the serial driver implementing [`crate::base::Base`].
//! - [`halt`]: stop a robot over its port without the driver (the guardian's last word).
//! - [`holders`]: the processes that have a port open.
//!
//! Page references: **C1** = *iRobot Create Open Interface* (v2, 2006); **C2** = *iRobot
//! Create 2 Open Interface (OI) Specification based on the iRobot Roomba 600* (August 2016).

pub mod command;
pub mod driver;
pub mod halt;
pub mod holders;
pub mod model;
pub mod packet;
pub mod stream;

pub use command::{Command, IdList};
pub use driver::{Create, Error, ModeRequest, Settings};
pub use model::Model;
pub use stream::{Counters, Frame, StreamDecoder};
