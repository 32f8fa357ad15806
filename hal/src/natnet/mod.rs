//! OptiTrack NatNet: wire format (views and values, zero-copy, panic-free on any input) and the
//! UDP client the executive uses.
//!
//! Byte layouts follow OptiTrack's own `PacketClient.cpp` (NatNet SDK 2.5–4.3) and
//! `NatNetTypes.h`; each file names the functions or versions it follows.
//!
//! - [`header`]: the 4-byte packet header and the message ids.
//! - [`version`]: the NatNet version that selects every layout switch.
//! - [`sender`]: NAT_SERVERINFO / NAT_CONNECT / NAT_DISCOVERY payloads (`sSender`).
//! - [`command`]: the small command-channel messages (request, echo, keep-alive, response).
//! - [`frame`]: NAT_FRAMEOFDATA for NatNet 2.5 … 4.1, and its emitter.
//! - [`modeldef`]: NAT_MODELDEF, enough to map rigid-body names to ids, and its emitter.
//! - [`axes`]: Motive axes → the executive's floor frame, in one place.
//! - [`client`]: the socket2 UDP client implementing [`crate::pose::PoseSource`].

pub mod axes;
pub mod client;
pub mod command;
pub mod frame;
pub mod header;
pub mod modeldef;
mod reader;
pub mod sender;
pub mod version;

pub use axes::{FloorPose, UpAxis};
pub use client::{Announced, Client, ClientError, ClientSettings, Counters, Transport, route_to};
pub use frame::{Frame, FrameRepr, RigidBody};
pub use header::{MessageId, Packet};
pub use modeldef::ModelDef;
pub use version::Version;

/// Default command port of a NatNet server (`NATNET_DEFAULT_PORT_COMMAND`, NatNetTypes.h 4.3).
pub const DEFAULT_COMMAND_PORT: u16 = 1510;
/// Default data port (`NATNET_DEFAULT_PORT_DATA`, NatNetTypes.h 4.3).
pub const DEFAULT_DATA_PORT: u16 = 1511;
/// Default multicast group (`NATNET_DEFAULT_MULTICAST_ADDRESS`, NatNetTypes.h 4.3).
pub const DEFAULT_MULTICAST_GROUP: std::net::Ipv4Addr = std::net::Ipv4Addr::new(239, 255, 42, 99);
/// Largest datagram a server sends (`MAX_PACKETSIZE`, NatNetTypes.h 4.3); `nDataBytes` is a u16.
pub const MAX_PACKET_SIZE: usize = 65_503;

/// Why bytes could not be decoded (or a value not emitted). Never a panic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// The bytes end before the field at this payload offset.
    #[error("truncated at byte {0}")]
    Truncated(usize),
    /// The header's `nDataBytes` disagrees with the datagram length.
    #[error("header says {declared} payload bytes, datagram holds {actual}")]
    Length { declared: usize, actual: usize },
    /// A count field is negative or cannot fit in the remaining bytes.
    #[error("bad count {count} at byte {at}")]
    Count { count: i32, at: usize },
    /// A 4.1 section byte count disagrees with its elements.
    #[error("section size {declared} at byte {at} disagrees with its contents ({actual})")]
    SectionSize {
        declared: i32,
        actual: usize,
        at: usize,
    },
    /// A NUL-terminated string has no NUL.
    #[error("unterminated string at byte {0}")]
    Unterminated(usize),
    /// Bytes left over after the last field.
    #[error("{0} unexpected bytes after the last field")]
    Trailing(usize),
    /// The packet is not of the expected message type.
    #[error("unexpected message id {0}")]
    WrongMessage(u16),
    /// A model description of a type this version cannot skip.
    #[error("model description type {0} cannot be decoded")]
    UnknownDescription(i32),
    /// The version is outside what this decoder knows (2.0 … 4.x).
    #[error("unsupported NatNet version {0}")]
    Unsupported(Version),
    /// The caller's buffer is too small for the emitted packet.
    #[error("buffer too small")]
    BufferTooSmall,
}

/// A real capture from `hal/tests/data/natnet/` (provenance in its README), for golden tests.
#[cfg(test)]
pub(crate) fn capture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/data/natnet/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}
