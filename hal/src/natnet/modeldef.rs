//! NAT_MODELDEF (id 5): data descriptions, decoded enough to map rigid-body names to ids
//! (PacketClient.cpp 4.1 `UnpackDescription` and friends).
//!
//! ```text
//! i32 nDatasets
//! repeat: i32 type; [≥4.1] i32 sizeInBytes; body
//!   0 marker set : cstr name; i32 n; cstr markerName[n]
//!   1 rigid body : [≥2.0] cstr name; i32 id; i32 parentId; vec3 offset; [≥4.2] quat offsetOri;
//!                  [≥3.0] i32 n; vec3 markerPos[n]; i32 requiredActiveLabel[n]; [≥4.0] cstr markerName[n]
//!   2 skeleton   : cstr name; i32 id; i32 nBones; nBones × rigid-body description
//!   5 camera     : cstr name; vec3 position; quat orientation
//!   3, 4, 6 …    : skipped by sizeInBytes in ≥4.1; undecodable (an error) before
//! ```

use super::header::{MessageId, Packet, emit_with};
use super::reader::Reader;
use super::sender::expect;
use super::{Error, Version};

const MARKER_SET: i32 = 0;
const RIGID_BODY: i32 = 1;
const SKELETON: i32 = 2;
const CAMERA: i32 = 5;

/// A rigid-body (or bone) description.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyDescription<'a> {
    pub name: &'a [u8],
    pub id: i32,
    /// −1: no parent.
    pub parent_id: i32,
    pub offset: [f32; 3],
    markers: &'a [u8],
    marker_count: usize,
}

impl<'a> RigidBodyDescription<'a> {
    /// Marker positions in the body frame (≥3.0; empty before).
    pub fn marker_positions(&self) -> impl Iterator<Item = [f32; 3]> + 'a {
        let mut r = Reader::new(self.markers);
        (0..self.marker_count).map_while(move |_| r.vec3().ok())
    }
    /// Required active labels (≥3.0).
    pub fn required_active_labels(&self) -> impl Iterator<Item = i32> + 'a {
        let mut r = Reader::new(self.markers.get(self.marker_count * 12..).unwrap_or(&[]));
        (0..self.marker_count).map_while(move |_| r.i32().ok())
    }
    pub fn marker_count(&self) -> usize {
        self.marker_count
    }
}

/// One data description.
#[derive(Debug, Clone)]
pub enum Description<'a> {
    MarkerSet {
        name: &'a [u8],
        marker_names: CStrs<'a>,
    },
    RigidBody(RigidBodyDescription<'a>),
    Skeleton {
        name: &'a [u8],
        id: i32,
        bones: Bones<'a>,
    },
    Camera {
        name: &'a [u8],
        position: [f32; 3],
        orientation: [f32; 4],
    },
    /// A type this decoder does not look into (4.1+, skipped by its size).
    Other {
        kind: i32,
    },
}

/// A run of NUL-terminated strings.
#[derive(Debug, Clone)]
pub struct CStrs<'a> {
    r: Reader<'a>,
    left: usize,
}
impl<'a> Iterator for CStrs<'a> {
    type Item = &'a [u8];
    fn next(&mut self) -> Option<&'a [u8]> {
        self.left = self.left.checked_sub(1)?;
        self.r.cstr().ok()
    }
}

/// The bone descriptions of a skeleton.
#[derive(Debug, Clone)]
pub struct Bones<'a> {
    r: Reader<'a>,
    left: usize,
    version: Version,
}
impl<'a> Iterator for Bones<'a> {
    type Item = RigidBodyDescription<'a>;
    fn next(&mut self) -> Option<RigidBodyDescription<'a>> {
        self.left = self.left.checked_sub(1)?;
        read_rigid_body(&mut self.r, self.version).ok()
    }
}

fn read_rigid_body<'a>(r: &mut Reader<'a>, v: Version) -> Result<RigidBodyDescription<'a>, Error> {
    let name = if v.major >= 2 { r.cstr()? } else { &[] };
    let id = r.i32()?;
    let parent_id = r.i32()?;
    let offset = r.vec3()?;
    if v.at_least(4, 2) {
        r.quat()?;
    }
    let (markers, marker_count) = if v.major >= 3 {
        let n = r.count(16)?;
        let start = r.pos();
        r.skip(n * 16)?;
        let markers = r.since(start);
        if v.major >= 4 {
            for _ in 0..n {
                r.cstr()?;
            }
        }
        (markers, n)
    } else {
        (&[][..], 0)
    };
    Ok(RigidBodyDescription {
        name,
        id,
        parent_id,
        offset,
        markers,
        marker_count,
    })
}

fn read_description<'a>(r: &mut Reader<'a>, v: Version) -> Result<Description<'a>, Error> {
    let kind = r.i32()?;
    let size = if v.at_least(4, 1) {
        let at = r.pos();
        let n = r.i32()?;
        match usize::try_from(n) {
            Ok(s) if s <= r.remaining() => Some(s),
            _ => {
                return Err(Error::SectionSize {
                    declared: n,
                    actual: r.remaining(),
                    at,
                });
            }
        }
    } else {
        None
    };
    let start = r.pos();
    let d = match kind {
        MARKER_SET => {
            let name = r.cstr()?;
            let n = r.count(1)?;
            let names_start = r.pos();
            for _ in 0..n {
                r.cstr()?;
            }
            Description::MarkerSet {
                name,
                marker_names: CStrs {
                    r: Reader::new(r.since(names_start)),
                    left: n,
                },
            }
        }
        RIGID_BODY => Description::RigidBody(read_rigid_body(r, v)?),
        SKELETON => {
            let name = r.cstr()?;
            let id = r.i32()?;
            let n = r.count(20)?;
            let bones_start = r.pos();
            for _ in 0..n {
                read_rigid_body(r, v)?;
            }
            Description::Skeleton {
                name,
                id,
                bones: Bones {
                    r: Reader::new(r.since(bones_start)),
                    left: n,
                    version: v,
                },
            }
        }
        CAMERA => Description::Camera {
            name: r.cstr()?,
            position: r.vec3()?,
            orientation: r.quat()?,
        },
        other => match size {
            Some(s) => {
                r.skip(s)?;
                Description::Other { kind: other }
            }
            None => return Err(Error::UnknownDescription(other)),
        },
    };
    if let Some(s) = size {
        let walked = r.pos() - start;
        if walked != s {
            return Err(Error::SectionSize {
                declared: s as i32,
                actual: walked,
                at: start - 4,
            });
        }
    }
    Ok(d)
}

/// A validated NAT_MODELDEF borrowing the datagram.
#[derive(Debug, Clone, Copy)]
pub struct ModelDef<'a> {
    version: Version,
    count: usize,
    bytes: &'a [u8],
}

impl<'a> ModelDef<'a> {
    pub fn parse(packet: Packet<&'a [u8]>, version: Version) -> Result<Self, Error> {
        expect(&packet, MessageId::ModelDef)?;
        let bytes = packet.into_payload();
        let mut r = Reader::new(bytes);
        let count = r.count(4)?;
        for _ in 0..count {
            read_description(&mut r, version)?;
        }
        if r.remaining() != 0 {
            return Err(Error::Trailing(r.remaining()));
        }
        Ok(ModelDef {
            version,
            count,
            bytes,
        })
    }

    pub fn len(&self) -> usize {
        self.count
    }
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    pub fn descriptions(&self) -> impl Iterator<Item = Description<'a>> + 'a {
        let mut r = Reader::new(self.bytes);
        let v = self.version;
        let n = r.count(4).unwrap_or(0);
        (0..n).map_while(move |_| read_description(&mut r, v).ok())
    }

    pub fn rigid_bodies(&self) -> impl Iterator<Item = RigidBodyDescription<'a>> + 'a {
        self.descriptions().filter_map(|d| match d {
            Description::RigidBody(b) => Some(b),
            _ => None,
        })
    }

    /// The streaming id of the rigid body named `name`.
    pub fn rigid_body_id(&self, name: &str) -> Option<i32> {
        self.rigid_bodies()
            .find(|b| b.name == name.as_bytes())
            .map(|b| b.id)
    }

    /// The name of the rigid body with streaming id `id`.
    pub fn rigid_body_name(&self, id: i32) -> Option<&'a [u8]> {
        self.rigid_bodies().find(|b| b.id == id).map(|b| b.name)
    }
}

/// Emit a NAT_MODELDEF holding one rigid-body description (no markers, no parent, zero offset)
/// per `(name, id)`, as the emulator answers NAT_REQUEST_MODELDEF.
pub fn emit_rigid_bodies(
    v: Version,
    bodies: &[(&str, i32)],
    buf: &mut [u8],
) -> Result<usize, Error> {
    emit_with(buf, MessageId::ModelDef, |w| {
        w.i32(i32::try_from(bodies.len()).map_err(|_| Error::BufferTooSmall)?)?;
        for (name, id) in bodies {
            if name.as_bytes().contains(&0) {
                return Err(Error::Unterminated(0));
            }
            w.i32(RIGID_BODY)?;
            let size_at = w.pos();
            if v.at_least(4, 1) {
                w.i32(0)?;
            }
            let start = w.pos();
            if v.major >= 2 {
                w.cstr(name.as_bytes())?;
            }
            w.i32(*id)?;
            w.i32(-1)?;
            w.zeros(12)?;
            if v.at_least(4, 2) {
                for c in [0.0f32, 0.0, 0.0, 1.0] {
                    w.f32(c)?;
                }
            }
            if v.major >= 3 {
                w.i32(0)?;
            }
            if v.at_least(4, 1) {
                let n = w.pos() - start;
                w.patch_i32(size_at, n as i32)?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::capture;
    use proptest::prelude::*;

    fn modeldef(bytes: &[u8], v: Version) -> ModelDef<'_> {
        let p = Packet::new_checked(bytes).unwrap();
        assert_eq!(
            (p.payload_len() + 4, p.trailing()),
            (bytes.len(), 0),
            "consumed to the last byte"
        );
        ModelDef::parse(p, v).unwrap()
    }

    fn names(it: CStrs<'_>) -> Vec<String> {
        it.map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    }

    const BONES: [&str; 21] = [
        "Hip",
        "Ab",
        "Chest",
        "Neck",
        "Head",
        "LShoulder",
        "LUArm",
        "LFArm",
        "LHand",
        "RShoulder",
        "RUArm",
        "RFArm",
        "RHand",
        "LThigh",
        "LShin",
        "LFoot",
        "RThigh",
        "RShin",
        "RFoot",
        "LToe",
        "RToe",
    ];
    const MARKERS: [&str; 37] = [
        "WaistLFront",
        "WaistRFront",
        "WaistLBack",
        "WaistRBack",
        "BackTop",
        "Chest",
        "BackLeft",
        "BackRight",
        "HeadTop",
        "HeadFront",
        "HeadSide",
        "LShoulderBack",
        "LShoulderTop",
        "LElbowOut",
        "LUArmHigh",
        "LHandOut",
        "LWristOut",
        "LWristIn",
        "RShoulderBack",
        "RShoulderTop",
        "RElbowOut",
        "RUArmHigh",
        "RHandOut",
        "RWristOut",
        "RWristIn",
        "LKneeOut",
        "LThigh",
        "LAnkleOut",
        "LShin",
        "LToeOut",
        "LToeIn",
        "RKneeOut",
        "RThigh",
        "RAnkleOut",
        "RShin",
        "RToeOut",
        "RToeIn",
    ];

    #[test]
    fn racequad_golden() {
        let bytes = capture("natnet3.0_modeldef_motive2.1_racequad.bin");
        let m = modeldef(&bytes, Version::V3_0);
        let d: Vec<_> = m.descriptions().collect();
        assert_eq!(d.len(), 3);
        let Description::RigidBody(b) = &d[0] else {
            panic!("{:?}", d[0])
        };
        assert_eq!(
            (b.name, b.id, b.parent_id, b.offset),
            (&b"RaceQuad"[..], 2, -1, [0.0; 3])
        );
        let want = [
            [
                0.1611589938402176,
                0.03505159914493561,
                -0.03218130022287369,
            ],
            [
                -0.0308190006762743,
                0.03978189826011658,
                -0.021990099921822548,
            ],
            [0.1875309944152832, -0.03338329866528511, 0.1480810046195984],
            [
                -0.0748715028166771,
                6.686070264549926e-05,
                0.03292329981923103,
            ],
            [
                -0.05803820118308067,
                -0.03194189816713333,
                -0.13680699467658997,
            ],
        ];
        let got: Vec<_> = b.marker_positions().collect();
        assert_eq!(got.len(), 5);
        for (g, w) in got.iter().zip(want) {
            assert_eq!(g.map(f64::from), w);
        }
        assert_eq!(b.required_active_labels().collect::<Vec<_>>(), [0; 5]);
        let Description::MarkerSet { name, marker_names } = d[1].clone() else {
            panic!()
        };
        assert_eq!(name, b"RaceQuad");
        assert_eq!(
            names(marker_names),
            (1..=5).map(|i| format!("Marker{i}")).collect::<Vec<_>>()
        );
        let Description::MarkerSet { name, marker_names } = d[2].clone() else {
            panic!()
        };
        assert_eq!(name, b"all");
        assert_eq!(
            names(marker_names),
            (1..=5).map(|i| format!("RaceQuad_{i}")).collect::<Vec<_>>()
        );
        assert_eq!(m.rigid_body_id("RaceQuad"), Some(2));
        assert_eq!(m.rigid_body_name(2), Some(&b"RaceQuad"[..]));
        assert_eq!(m.rigid_body_id("all"), None);
    }

    #[test]
    fn cameras_golden() {
        let bytes = capture("natnet3.0_modeldef_motive2.1_with_cameras.bin");
        let m = modeldef(&bytes, Version::V3_0);
        let d: Vec<_> = m.descriptions().collect();
        assert_eq!(d.len(), 7);
        let Description::RigidBody(b) = &d[0] else {
            panic!()
        };
        assert_eq!(
            (b.name, b.id, b.parent_id, b.marker_count()),
            (&b"crossbow"[..], 54, -1, 7)
        );
        assert!(matches!(
            d[1],
            Description::MarkerSet {
                name: b"crossbow",
                ..
            }
        ));
        assert!(matches!(d[2], Description::MarkerSet { name: b"all", .. }));
        let cams: Vec<_> = d[3..]
            .iter()
            .map(|c| match c {
                Description::Camera {
                    name,
                    position,
                    orientation,
                } => (*name, *position, *orientation),
                other => panic!("{other:?}"),
            })
            .collect();
        let cam_names: Vec<_> = cams.iter().map(|c| c.0).collect();
        assert_eq!(
            cam_names,
            [
                &b"Prime 13 #28108"[..],
                b"Prime 13 #28107",
                b"Prime 13 #28105",
                b"Prime 13 #28106"
            ]
        );
        assert_eq!(
            cams[0].1.map(f64::from),
            [-1.6858006715774536, 2.5821356773376465, -3.4731357097625732]
        );
        assert_eq!(
            cams[0].2.map(f64::from),
            [
                0.07031159847974777,
                0.9203402400016785,
                0.22347111999988556,
                -0.31319448351860046
            ]
        );
        assert_eq!(m.rigid_body_id("crossbow"), Some(54));
    }

    #[test]
    fn skeleton_motive211_golden() {
        let bytes = capture("natnet3.0_modeldef_motive2.1.1_skeleton.bin");
        let m = modeldef(&bytes, Version::V3_0);
        let d: Vec<_> = m.descriptions().collect();
        assert_eq!(d.len(), 3);
        let Description::Skeleton { name, id, bones } = d[0].clone() else {
            panic!()
        };
        assert_eq!((name, id), (&b"Skeleton 002"[..], 3));
        let bones: Vec<_> = bones.collect();
        let bone_names: Vec<_> = bones
            .iter()
            .map(|b| String::from_utf8_lossy(b.name).into_owned())
            .collect();
        assert_eq!(bone_names, BONES.map(|b| format!("Skeleton 002_{b}")));
        assert!(bones.iter().all(|b| b.marker_count() == 0));
        // README: hip offset (−0.0, 0.8175, 0.0), printed to 4 decimals.
        assert!((bones[0].offset[1] - 0.8175).abs() < 5e-5 && bones[0].offset[0] == 0.0);
        let Description::MarkerSet { name, marker_names } = d[1].clone() else {
            panic!()
        };
        assert_eq!(
            (name, names(marker_names)),
            (&b"Skeleton 002"[..], MARKERS.map(String::from).to_vec())
        );
        let Description::MarkerSet { name, marker_names } = d[2].clone() else {
            panic!()
        };
        assert_eq!(
            (name, names(marker_names)),
            (&b"all"[..], MARKERS.map(String::from).to_vec())
        );
    }

    #[test]
    fn skeleton_motive110_natnet210_golden() {
        let bytes = capture("natnet2.10_modeldef_motive1.10_skeleton.bin");
        let m = modeldef(&bytes, Version::V2_10);
        let d: Vec<_> = m.descriptions().collect();
        assert_eq!(d.len(), 5);
        let Description::RigidBody(b) = &d[0] else {
            panic!()
        };
        assert_eq!(
            (b.name, b.id, b.parent_id, b.offset),
            (&b"RigidBody 1"[..], 1, -1, [0.0; 3])
        );
        let Description::MarkerSet { name, marker_names } = d[1].clone() else {
            panic!()
        };
        assert_eq!(
            (name, names(marker_names)),
            (
                &b"RigidBody 1"[..],
                vec!["Marker1".into(), "Marker2".into(), "Marker3".into()]
            )
        );
        let Description::Skeleton { name, id, bones } = d[2].clone() else {
            panic!()
        };
        assert_eq!((name, id), (&b"Karlie"[..], 4));
        let bone_names: Vec<_> = bones
            .map(|b| String::from_utf8_lossy(b.name).into_owned())
            .collect();
        assert_eq!(bone_names, BONES.map(|b| format!("Karlie_{b}")));
        let karlie: Vec<String> = MARKERS.iter().map(|m| format!("Karlie_{m}")).collect();
        let Description::MarkerSet { name, marker_names } = d[3].clone() else {
            panic!()
        };
        assert_eq!(
            (name, names(marker_names)),
            (&b"Karlie"[..], karlie.clone())
        );
        let Description::MarkerSet { name, marker_names } = d[4].clone() else {
            panic!()
        };
        let mut all: Vec<String> = (1..=3).map(|i| format!("RigidBody 1_{i}")).collect();
        all.extend(karlie);
        assert_eq!((name, names(marker_names)), (&b"all"[..], all));
        // The same bytes are not a 3.0 model definition.
        let p = Packet::new_checked(&bytes[..]).unwrap();
        assert!(ModelDef::parse(p, Version::V3_0).is_err());
    }

    #[test]
    fn emitted_rigid_bodies_round_trip() {
        for v in [
            Version::V2_10,
            Version::V3_1,
            Version::V4_0,
            Version::V4_1,
            Version::new(4, 2),
        ] {
            let mut buf = [0xBBu8; 512];
            let n = emit_rigid_bodies(v, &[("create1", 1), ("create2", 2)], &mut buf).unwrap();
            let m = modeldef(&buf[..n], v);
            assert_eq!(m.len(), 2);
            assert_eq!(
                (m.rigid_body_id("create2"), m.rigid_body_name(1)),
                (Some(2), Some(&b"create1"[..])),
                "{v}"
            );
        }
    }

    #[test]
    fn natnet41_skips_unknown_descriptions_by_size() {
        // type 4 (device) with a 3-byte body, then a rigid body; sizes per §8.
        let mut buf = [0u8; 256];
        let n = emit_rigid_bodies(Version::V4_1, &[("a", 9)], &mut buf).unwrap();
        let mut p = Vec::from(&buf[4..n]);
        p[0] = 2; // two descriptions
        p.splice(4..4, [4, 0, 0, 0, 3, 0, 0, 0, 1, 2, 3]);
        let mut pkt = vec![5, 0];
        pkt.extend((p.len() as u16).to_le_bytes());
        pkt.extend(p);
        let m = modeldef(&pkt, Version::V4_1);
        assert!(matches!(
            m.descriptions().next(),
            Some(Description::Other { kind: 4 })
        ));
        assert_eq!(m.rigid_body_id("a"), Some(9));
        // Before 4.1 the same type cannot be skipped.
        let p = Packet::new_checked(&pkt[..]).unwrap();
        assert!(ModelDef::parse(p, Version::V4_0).is_err());
    }

    proptest! {
        #[test]
        fn mutated_modeldefs_never_panic(
            which in 0usize..4,
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            v in (2u8..5, 0u8..3),
        ) {
            let files = [
                "natnet3.0_modeldef_motive2.1_racequad.bin",
                "natnet3.0_modeldef_motive2.1_with_cameras.bin",
                "natnet3.0_modeldef_motive2.1.1_skeleton.bin",
                "natnet2.10_modeldef_motive1.10_skeleton.bin",
            ];
            let mut bytes = capture(files[which]);
            for (i, b) in edits {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
            if let Ok(p) = Packet::new_checked(&bytes[..])
                && let Ok(m) = ModelDef::parse(p, Version::new(v.0, v.1))
            {
                for d in m.descriptions() {
                    if let Description::Skeleton { bones, .. } = d {
                        let _ = bones.count();
                    }
                }
            }
        }
    }
}
