//! Helpers shared by the fuzz targets in `fuzz_targets/` (one target per decoder of outside
//! bytes; see `docs/fuzz.md`).

use spfc_hal::natnet::Version;
use spfc_hal::peer::{KEY_LEN, Key, OperatorKey, StationKey};

/// The NatNet versions the decoders know, in the order the first input byte selects them.
pub const VERSIONS: [Version; 6] = [
    Version::V2_5,
    Version::V2_10,
    Version::V3_0,
    Version::V3_1,
    Version::V4_0,
    Version::V4_1,
];

/// A NatNet version from one input byte: mostly a known one, and for the top 16 values an
/// arbitrary `major.minor`, so the "unsupported version" path is fuzzed too.
pub fn version(b: u8) -> Version {
    if b >= 0xf0 {
        Version::new(b & 0x07, (b >> 3) & 0x01)
    } else {
        VERSIONS[usize::from(b) % VERSIONS.len()]
    }
}

/// The fixed formation key every peer target uses.
pub const KEY_BYTES: [u8; KEY_LEN] = *b"spfc-fuzz-formation-key-32-bytes";

pub fn key() -> Key {
    Key::new(&KEY_BYTES)
}

/// The fixed station key the operator-datagram targets sign with.
pub fn station() -> StationKey {
    StationKey::from_seed(b"spfc-fuzz-station-seed-32-bytes!")
}

pub fn operator() -> OperatorKey {
    station().public()
}

/// `f32`s compared bit for bit (so a NaN round-trips as itself).
pub fn bits32(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}
