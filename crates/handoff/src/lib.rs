//! Wait-free hand-offs between the executive's real-time threads.
//!
//! Under SCHED_FIFO on one CPU a thread preempted in the middle of a queue operation does not
//! run again while a higher-priority thread is runnable, so a higher thread that waits for the
//! lower one to finish (a lock, a Condvar, or a "lock-free" queue whose slot stamp is written
//! after its index moved, such as crossbeam-channel's bounded channel) spins for ever. Every
//! operation here finishes in a bounded number of its own steps whatever the other side is
//! doing, and a wait sleeps in the kernel (futex), so it never spins on a peer:
//!
//! - [`Event`]: "something new" with a timed wait, for a thread that sleeps until the next
//!   frame or command.
//! - [`mod@latest`]: a latest-value slot (a triple buffer) with an [`Event`], closed when its
//!   sender is dropped: the control loop's commands to the serial thread.
//! - [`Ring`]: a bounded single-producer single-consumer ring of `Copy` records.
//!
//! [`freeze`] stops a thread at an arbitrary instruction, so the tests can show that the other
//! side's operation still returns (and that a crossbeam channel's does not).

pub mod event;
pub mod freeze;
pub mod latest;
pub mod ring;

pub use event::Event;
pub use latest::{Latest, LatestRx, LatestTx, Recv, latest};
pub use ring::Ring;
