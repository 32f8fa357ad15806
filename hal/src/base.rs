//! The mobile base as the executive sees it: body velocities in, robot state out.

/// What generic code needs to know about a base failure, without knowing the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaseErrorKind {
    /// The port vanished (USB unplug, EOF); the driver retries with back-off.
    Disconnected,
    /// The robot did not answer in time (start-up, mode check).
    Timeout,
    /// The robot answered something the protocol does not allow.
    Protocol,
    /// Anything else (bad configuration, OS error).
    Other,
}

/// Error type of a [`Base`] implementation.
pub trait BaseError: std::error::Error + Send + 'static {
    fn kind(&self) -> BaseErrorKind;
}

/// Operating mode as the robot reports it (OI packet 35).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OiMode {
    #[default]
    Unknown,
    Off,
    Passive,
    Safe,
    Full,
}

/// Latest known robot state. Odometry is cumulative since the driver started, in the body frame
/// convention of the executive (metres forward, radians counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseState {
    pub connected: bool,
    pub mode: OiMode,
    pub bump_left: bool,
    pub bump_right: bool,
    pub wheel_drop: bool,
    pub cliff: bool,
    /// Cumulative distance travelled (m).
    pub distance_m: f64,
    /// Cumulative rotation (rad, CCW positive).
    pub angle_rad: f64,
    /// Raw encoder counts (Create 2 only; 0 otherwise).
    pub encoder_left: u16,
    pub encoder_right: u16,
    pub voltage_v: f64,
    pub current_a: f64,
    pub charge_ah: f64,
    pub capacity_ah: f64,
    /// Wheel speeds the robot reports as requested (m/s).
    pub requested_right_mps: f64,
    pub requested_left_mps: f64,
    /// Stream decoder counters.
    pub frames_good: u64,
    pub bad_checksums: u64,
    pub skipped_bytes: u64,
    /// How many times the port was reopened after a disconnect.
    pub reconnects: u64,
}

/// A differential-drive base. `drive` and `poll` never block for longer than one short serial
/// write or read timeout, so the serial driver thread can call them at a fixed rate.
pub trait Base {
    type Error: BaseError;
    /// Command body velocity: `v` m/s forward, `w` rad/s counter-clockwise.
    fn drive(&mut self, v: f64, w: f64) -> Result<(), Self::Error>;
    /// Stop the wheels now (Drive Direct 0, 0).
    fn stop(&mut self) -> Result<(), Self::Error>;
    /// Consume what the robot has sent, apply the driver's own safety rules (command latch,
    /// Passive, wheel drop, reconnect) and return the latest state.
    fn poll(&mut self) -> Result<BaseState, Self::Error>;
    /// Stop the wheels and leave Safe/Full so the robot is not left driving.
    fn shutdown(&mut self) -> Result<(), Self::Error>;
}
