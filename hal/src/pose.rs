//! A source of rigid-body poses, as the executive sees it.

use std::time::{Duration, Instant};

/// One pose of the tracked body, already in the executive's right-handed floor frame
/// (x, y in metres on the floor, θ in radians counter-clockwise about the up axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub body_id: i32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Mocap frame number.
    pub frame: u64,
    /// Age of the sample when its datagram arrived, as the server's timestamps say (s; 0 if unknown).
    pub latency_s: f64,
    /// Monotonic time the datagram was received (taken right after `recv`).
    pub received: Instant,
    /// Monotonic time the frame was parsed and validated.
    pub parsed: Instant,
}

/// What generic code needs to know about a pose source failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseErrorKind {
    /// Nothing arrived within the timeout; not fatal.
    Timeout,
    /// The socket failed.
    Io,
    /// Other failure (configuration, version discovery).
    Other,
}

pub trait PoseError: std::error::Error + Send + 'static {
    fn kind(&self) -> PoseErrorKind;
}

/// Blocks for at most `timeout` and returns the next valid pose of the configured body.
/// Invalid samples (tracking lost, non-finite, frame going backwards, jumps) are dropped and
/// counted by the implementation, never returned.
pub trait PoseSource {
    type Error: PoseError;
    fn next(&mut self, timeout: Duration) -> Result<PoseSample, Self::Error>;
}
