//! The formation layer (docs/concepts/method.md §6, §8, §9): what turns N single-robot controllers into a
//! formation. Pure, like the rest of the control core: values in, values out, time as an
//! argument, no sockets, threads or clocks, and no allocation after construction.
//!
//! - [`table`]: the formation file (every agent's Δs, e_y,ref, address and neighbours, the
//!   consensus settings) and its validation as a whole.
//! - [`neighbours`]: latest-value slots for the neighbours' consensus messages, with rejection
//!   counters and timeouts.
//! - [`consensus`]: the consensus reference speed ṡ_ref,i.
//! - [`cap`]: the curvature-aware cap on the formation speed.
//! - [`footprint`]: how close two robots' slots come along a path and while forming.
//!
//! Per control period the executive computes
//! `ṡ_ref = min(consensus::reference_speed(..).sdot_ref, cap.cap(path, Δs_i, s_i))` and hands
//! it to the control step as `StepInput::sdot_ref`.

pub mod cap;
pub mod consensus;
pub mod footprint;
pub mod neighbours;
pub mod operator;
pub mod table;

pub use cap::{CapLimits, SpeedCap};
pub use consensus::{
    ConsensusSettings, Reference, ReferenceBasis, reference_profile, reference_speed,
};
pub use neighbours::{Counters, NeighbourState, NeighbourTable, Rejection};
pub use table::{BodyRef, Formation, FormationSection, Member};

use crate::path::{Path, PathError, Pose2};
use spfc_wire::{self as peer, path_msg};

/// The path hash of `path` (hal's [`peer::path_hash`] over its start pose and segments): the
/// `path_hash` every consensus message carries. Zero-length pieces never reach a [`Path`], so
/// the hash names the geometry, not how it was written down.
pub fn path_hash(path: &Path) -> u64 {
    let p = path.start_pose();
    peer::path_hash(
        [p.x, p.y, p.theta],
        path.segments().iter().map(|s| (s.length, s.kappa)),
    )
}

/// The operator's plan for `path`: `plan` is the station's command number
/// ([`operator::next_number`]), `start_unix_ns` the common start instant in UNIX time ns.
pub fn path_message(
    path: &Path,
    plan: u64,
    start_unix_ns: u64,
) -> Result<path_msg::Repr, peer::Error> {
    let p = path.start_pose();
    let mut pieces = [(0.0, 0.0); path_msg::MAX_SEGMENTS];
    let n = path.segments().len();
    if n > path_msg::MAX_SEGMENTS {
        return Err(peer::Error::TooManySegments {
            count: n,
            max: path_msg::MAX_SEGMENTS,
        });
    }
    for (o, s) in pieces.iter_mut().zip(path.segments()) {
        *o = (s.length, s.kappa);
    }
    path_msg::Repr::new(plan, start_unix_ns, [p.x, p.y, p.theta], &pieces[..n])
}

/// The path a received path message describes. Its [`path_hash`] equals the message's hash
/// unless the message holds zero-length pieces ([`path_message`] never writes any; `Path` drops
/// them), so a receiver should compare `path_hash(&path)` with its peers, not the message hash.
pub fn path_from_message(msg: &path_msg::Repr) -> Result<Path, PathError> {
    let [x, y, theta] = msg.start;
    Path::from_pieces(Pose2::new(x, y, theta), msg.pieces())
}

#[cfg(test)]
mod tests;
