//! Sensor packet ids: size, signedness, group membership, per model, and the decoded value.
//!
//! Sizes and signedness: C1 pp.17–21, 24–25 and C2 pp.23–32, p.39 (membership table). Two-byte values are big-endian.
//! Group packets (C1 p.24, C2 p.37): 0 = 7–26, 1 = 7–16, 2 = 17–20, 3 = 21–26, 4 = 27–34,
//! 5 = 35–42, 6 = 7–42; Create 2 also 100 = 7–58, 101 = 43–58, 106 = 46–51, 107 = 54–58.

use super::model::Model;
use std::ops::RangeInclusive;

/// Packet ids the driver and the emulator refer to by name.
pub mod id {
    pub const BUMPS_WHEEL_DROPS: u8 = 7;
    pub const WALL: u8 = 8;
    pub const CLIFF_LEFT: u8 = 9;
    pub const CLIFF_FRONT_LEFT: u8 = 10;
    pub const CLIFF_FRONT_RIGHT: u8 = 11;
    pub const CLIFF_RIGHT: u8 = 12;
    pub const VIRTUAL_WALL: u8 = 13;
    pub const IR_OMNI: u8 = 17;
    pub const DISTANCE: u8 = 19;
    pub const ANGLE: u8 = 20;
    pub const CHARGING_STATE: u8 = 21;
    pub const VOLTAGE: u8 = 22;
    pub const CURRENT: u8 = 23;
    pub const TEMPERATURE: u8 = 24;
    pub const CHARGE: u8 = 25;
    pub const CAPACITY: u8 = 26;
    pub const OI_MODE: u8 = 35;
    pub const STREAM_PACKETS: u8 = 38;
    pub const REQUESTED_VELOCITY: u8 = 39;
    pub const REQUESTED_RADIUS: u8 = 40;
    pub const REQUESTED_RIGHT: u8 = 41;
    pub const REQUESTED_LEFT: u8 = 42;
    pub const ENCODER_LEFT: u8 = 43;
    pub const ENCODER_RIGHT: u8 = 44;
    pub const STASIS: u8 = 58;
}

/// Bit masks of packet 7 (C1 p.17, C2 p.23).
pub mod bumps {
    pub const BUMP_RIGHT: u8 = 0x01;
    pub const BUMP_LEFT: u8 = 0x02;
    pub const WHEEL_DROP_RIGHT: u8 = 0x04;
    pub const WHEEL_DROP_LEFT: u8 = 0x08;
    /// Create 1 only.
    pub const WHEEL_DROP_CASTER: u8 = 0x10;
}

/// Data size in bytes of a single (non-group) packet, or `None` if the model has no such id.
pub fn single_size(id: u8, model: Model) -> Option<usize> {
    let last = match model {
        Model::Create1 => 42,
        Model::Create2 => 58,
    };
    if !(7..=last).contains(&id) {
        return None;
    }
    Some(match id {
        19..=20 | 22..=23 | 25..=31 | 33 | 39..=44 | 46..=51 | 54..=57 => 2,
        _ => 1,
    })
}

/// Whether a single packet's value is two's complement (C2 p.39 "signed" column; C1 idem).
pub fn is_signed(id: u8) -> bool {
    matches!(id, 19 | 20 | 23 | 24 | 39..=44 | 54..=57)
}

/// The single packets a group id stands for, in reply order, or `None` if `id` is no group.
pub fn group_members(id: u8, model: Model) -> Option<RangeInclusive<u8>> {
    let r = match (id, model) {
        (0, _) => 7..=26,
        (1, _) => 7..=16,
        (2, _) => 17..=20,
        (3, _) => 21..=26,
        (4, _) => 27..=34,
        (5, _) => 35..=42,
        (6, _) => 7..=42,
        (100, Model::Create2) => 7..=58,
        (101, Model::Create2) => 43..=58,
        (106, Model::Create2) => 46..=51,
        (107, Model::Create2) => 54..=58,
        _ => return None,
    };
    Some(r)
}

/// Data size in bytes of any packet id (single or group), or `None` if unknown to the model.
pub fn size(id: u8, model: Model) -> Option<usize> {
    match group_members(id, model) {
        Some(members) => members
            .map(|m| single_size(m, model).unwrap_or(0))
            .sum::<usize>()
            .into(),
        None => single_size(id, model),
    }
}

/// One single packet's data inside a frame or reply: a zero-copy view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<'a> {
    pub id: u8,
    pub data: &'a [u8],
}

impl Packet<'_> {
    /// The value with the packet's signedness applied (1- or 2-byte big-endian).
    pub fn value(&self) -> i32 {
        let signed = is_signed(self.id);
        match *self.data {
            [b] if signed => b as i8 as i32,
            [b] => b as i32,
            [h, l] if signed => i16::from_be_bytes([h, l]) as i32,
            [h, l] => u16::from_be_bytes([h, l]) as i32,
            _ => 0,
        }
    }
}

/// Split a Sensors (142) or Query List (149) reply for `ids` into single packets, expanding
/// groups. Returns `None` if an id is unknown or `reply` is not exactly the expected length.
pub fn split_reply<'a>(
    ids: &[u8],
    reply: &'a [u8],
    model: Model,
    mut f: impl FnMut(Packet<'a>),
) -> Option<()> {
    let total: usize = ids.iter().map(|&i| size(i, model)).sum::<Option<usize>>()?;
    if total != reply.len() {
        return None;
    }
    let mut at = 0;
    for &i in ids {
        let mut one = |single: u8| {
            let n = single_size(single, model).unwrap_or(0);
            f(Packet {
                id: single,
                data: &reply[at..at + n],
            });
            at += n;
        };
        match group_members(i, model) {
            Some(members) => members.for_each(&mut one),
            None => one(i),
        }
    }
    Some(())
}

/// Whether a decoded value lies in its documented range (C1 pp.17–21, C2 pp.23–32). A query
/// reader uses this to notice a reply read at a shifted offset (capture D: a "cliff signal"
/// of 63743), flush and re-request, as turtlebot_create and libcreate do. Ids without a
/// narrower range always pass.
pub fn in_range(p: Packet<'_>, model: Model) -> bool {
    let v = p.value();
    let c2 = model == Model::Create2;
    match p.id {
        7 => v <= if c2 { 15 } else { 31 },
        8..=13 => v <= 1,
        21 => v <= 6,
        27 => v <= if c2 { 1023 } else { 4095 },
        28..=31 | 46..=51 => v <= 4095,
        32 if c2 => v == 0,
        33 if c2 => v == 0,
        33 => v <= 1023,
        34 => v <= 3,
        35 => v <= 4,
        37 => v <= 1,
        39 | 41 | 42 => (-500..=500).contains(&v),
        45 => v <= 63,
        58 => v <= 3,
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_sizes_match_the_specs() {
        // C1 p.24, C2 p.37.
        for (g, n) in [(0, 26), (1, 10), (2, 6), (3, 10), (4, 14), (5, 12), (6, 52)] {
            assert_eq!(size(g, Model::Create1), Some(n), "group {g}");
            assert_eq!(size(g, Model::Create2), Some(n), "group {g}");
        }
        for (g, n) in [(100, 80), (101, 28), (106, 12), (107, 9)] {
            assert_eq!(size(g, Model::Create2), Some(n), "group {g}");
            assert_eq!(size(g, Model::Create1), None);
        }
    }

    #[test]
    fn create1_has_no_encoders() {
        assert_eq!(single_size(id::ENCODER_LEFT, Model::Create1), None);
        assert_eq!(single_size(id::ENCODER_LEFT, Model::Create2), Some(2));
        assert_eq!(single_size(59, Model::Create2), None);
        assert_eq!(single_size(6, Model::Create2), None);
    }

    #[test]
    fn signedness_applies() {
        let p = Packet {
            id: id::CURRENT,
            data: &[0xff, 0x91],
        };
        assert_eq!(p.value(), -111);
        let p = Packet {
            id: id::VOLTAGE,
            data: &[0x3c, 0xf8],
        };
        assert_eq!(p.value(), 15608);
        let p = Packet {
            id: id::TEMPERATURE,
            data: &[0xfe],
        };
        assert_eq!(p.value(), -2);
    }

    /// Capture D (`hal/tests/data/oi/README.md`): bytes 14..80 are offsets 0..66 of a group
    /// 100 reply; rebuilding a full reply from them decodes to the values the README lists.
    #[test]
    fn group_100_reply_decodes_capture_d() {
        let d = include_bytes!("../../tests/data/oi/cleanit_D_query100_misaligned80.bin");
        let mut reply = [0u8; 80];
        reply[..66].copy_from_slice(&d[14..80]);
        reply[66..80].copy_from_slice(&d[..14]);
        let mut got = Vec::new();
        split_reply(&[100], &reply, Model::Create2, |p| {
            got.push((p.id, p.value()))
        })
        .unwrap();
        let v = |i: u8| got.iter().find(|(id, _)| *id == i).unwrap().1;
        assert_eq!(got.len(), 52);
        assert_eq!(v(22), 15608);
        assert_eq!(v(23), -111);
        assert_eq!(v(24), 20);
        assert_eq!(v(25), 1902);
        assert_eq!(v(26), 2068);
        assert_eq!((v(28), v(29), v(30), v(31)), (2372, 2432, 2396, 2076));
        assert_eq!(v(35), 1);
        assert_eq!((v(43), v(44)), (3, 3));
        assert_eq!((v(46), v(48)), (4, 8));
        assert_eq!((v(50), v(51)), (2, 0));
    }

    #[test]
    fn shifted_group_100_reply_fails_range_checks() {
        let d = include_bytes!("../../tests/data/oi/cleanit_D_query100_misaligned80.bin");
        let mut bad = 0;
        split_reply(&[100], d, Model::Create2, |p| {
            bad += !in_range(p, Model::Create2) as u32
        })
        .unwrap();
        // README: e.g. cliff front-right signal 63743 > 4095 and id 32 = 7.
        assert!(bad >= 2, "{bad}");
        let mut reply = [0u8; 80];
        reply[..66].copy_from_slice(&d[14..80]);
        reply[66..80].copy_from_slice(&d[..14]);
        let mut bad = 0;
        split_reply(&[100], &reply, Model::Create2, |p| {
            bad += !in_range(p, Model::Create2) as u32
        })
        .unwrap();
        assert_eq!(bad, 0);
    }

    #[test]
    fn split_reply_rejects_wrong_length() {
        assert!(split_reply(&[7, 19], &[0, 0], Model::Create2, |_| {}).is_none());
        assert!(split_reply(&[200], &[0], Model::Create2, |_| {}).is_none());
    }
}
