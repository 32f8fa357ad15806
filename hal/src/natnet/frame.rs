//! NAT_FRAMEOFDATA (id 7) for NatNet 2.0 … 4.x, the version given by the caller
//! (PacketClient.cpp 2.5–4.1 `Unpack*`).
//!
//! [`Frame::parse`] walks the payload once, checks every count against the bytes that are left
//! and that the end-of-data tag is the last field, and keeps the section slices; the accessors
//! then decode lazily from those slices and cannot fail on data that passed. Nothing allocates.
//! In 4.1+ the sections without an iterator here (assets, force plates, devices) are skipped
//! with their byte counts without looking inside; marker sets and skeletons are still walked,
//! and must end exactly at their byte counts, so their iterators yield exactly their counts
//! (the `natnet_frame` fuzz target found a 4.1 skeleton section whose bytes did not parse);
//! the rigid-body, legacy- and labeled-marker byte counts must equal `count × element size`.
//!
//! Section order (§5): frame number, marker sets, legacy markers, rigid bodies, skeletons
//! (≥2.1), assets (≥4.1), labeled markers (≥2.3), force plates (≥2.9), devices (≥2.11),
//! suffix, end-of-data tag.

use super::header::{MessageId, Packet, emit_with};
use super::reader::{Reader, Writer};
use super::sender::expect;
use super::{Error, Version};

/// One rigid body (also a skeleton bone or an asset body) as streamed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Streaming id (bones: `skeleton_id << 16 | bone_id`).
    pub id: i32,
    /// Metres, in Motive's axes.
    pub position: [f32; 3],
    /// `qx, qy, qz, qw`, in Motive's axes.
    pub orientation: [f32; 4],
    /// Mean marker error (m); 0 before NatNet 2.0.
    pub mean_error: f32,
    /// Rigid-body params (≥2.6); bit 0 = tracking valid.
    pub params: Option<i16>,
}

impl RigidBody {
    /// Tracked in this frame (params bit 0). Streams older than 2.6 carry no flag: `true`.
    /// Motive still streams untracked bodies, with a stale pose (§6.3).
    pub fn tracking_valid(&self) -> bool {
        self.params.is_none_or(|p| p & 0x01 != 0)
    }
}

/// A labeled marker (≥2.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabeledMarker {
    /// `model_id << 16 | marker_id`.
    pub id: i32,
    pub position: [f32; 3],
    pub size: f32,
    /// ≥2.6: 0x01 occluded, 0x02 point-cloud solved, 0x04 model solved, ≥3.0: 0x08 has model,
    /// 0x10 unlabeled, 0x20 active.
    pub params: Option<i16>,
    /// ≥3.0.
    pub residual: Option<f32>,
}

impl LabeledMarker {
    pub fn model_id(&self) -> i32 {
        (self.id >> 16) & 0xFFFF
    }
    pub fn marker_id(&self) -> i32 {
        self.id & 0xFFFF
    }
}

/// The three host high-resolution tick counts of ≥3.0 frames (ServerInfo clock frequency).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HiResStamps {
    pub camera_mid_exposure: u64,
    pub camera_data_received: u64,
    pub transmit: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Section<'a> {
    count: usize,
    bytes: &'a [u8],
}

/// A validated frame of mocap data borrowing the datagram.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    version: Version,
    frame_number: i32,
    marker_sets: Section<'a>,
    legacy_markers: Section<'a>,
    rigid_bodies: Section<'a>,
    skeletons: Section<'a>,
    assets: Section<'a>,
    labeled_markers: Section<'a>,
    force_plates: Section<'a>,
    devices: Section<'a>,
    software_latency: Option<f32>,
    timecode: u32,
    timecode_subframe: u32,
    timestamp: Option<f64>,
    stamps: Option<HiResStamps>,
    precision_timestamp: Option<(u32, u32)>,
    params: Option<i16>,
    end_tag: i32,
    len: usize,
}

const VEC3: usize = 12;
const RB_3X: usize = 38;

fn check_version(v: Version) -> Result<(), Error> {
    if v.major < 2 || v.major > 4 {
        return Err(Error::Unsupported(v));
    }
    Ok(())
}

/// Smallest encoding of one rigid body element in `v` (used to bound counts).
fn rigid_body_min(v: Version) -> usize {
    match v {
        v if v.at_least(3, 0) => RB_3X,
        v if v.at_least(2, 6) => 42,
        _ => 40,
    }
}

fn labeled_marker_size(v: Version) -> usize {
    match v {
        v if v.at_least(3, 0) => 26,
        v if v.at_least(2, 6) => 22,
        _ => 20,
    }
}

/// One rigid-body element (§6.3); before 3.0 it carries a marker list, which is skipped.
fn read_rigid_body(r: &mut Reader<'_>, v: Version) -> Result<RigidBody, Error> {
    let id = r.i32()?;
    let position = r.vec3()?;
    let orientation = r.quat()?;
    if v.major < 3 {
        // i32 n; vec3 pos[n]; i32 id[n]; f32 size[n]  (ids and sizes since 2.0, PacketClient 2.10)
        let n = r.count(VEC3 + 8)?;
        r.skip(n * (VEC3 + 8))?;
    }
    let mean_error = r.f32()?;
    let params = if v.at_least(2, 6) {
        Some(r.i16()?)
    } else {
        None
    };
    Ok(RigidBody {
        id,
        position,
        orientation,
        mean_error,
        params,
    })
}

fn read_labeled_marker(r: &mut Reader<'_>, v: Version) -> Result<LabeledMarker, Error> {
    Ok(LabeledMarker {
        id: r.i32()?,
        position: r.vec3()?,
        size: r.f32()?,
        params: if v.at_least(2, 6) {
            Some(r.i16()?)
        } else {
            None
        },
        residual: if v.at_least(3, 0) {
            Some(r.f32()?)
        } else {
            None
        },
    })
}

/// In 4.1+, the i32 byte count that follows each section count (PacketClient 4.1 `UnpackDataSize`).
fn section_size(r: &mut Reader<'_>, v: Version) -> Result<Option<usize>, Error> {
    if !v.at_least(4, 1) {
        return Ok(None);
    }
    let at = r.pos();
    let n = r.i32()?;
    match usize::try_from(n) {
        Ok(s) if s <= r.remaining() => Ok(Some(s)),
        _ => Err(Error::SectionSize {
            declared: n,
            actual: r.remaining(),
            at,
        }),
    }
}

/// Read one section: its count, (4.1) its size, and its elements via `walk` unless `skip_by_size`
/// lets the 4.1 byte count jump over them. `fixed` is the element size when all are equal.
fn section<'a>(
    r: &mut Reader<'a>,
    v: Version,
    min_elem: usize,
    fixed: Option<usize>,
    skip_by_size: bool,
    mut walk: impl FnMut(&mut Reader<'a>) -> Result<(), Error>,
) -> Result<Section<'a>, Error> {
    let count = r.count(min_elem)?;
    let size_at = r.pos();
    let size = section_size(r, v)?;
    let start = r.pos();
    match (size, fixed) {
        (Some(s), Some(e)) if s != count * e => {
            return Err(Error::SectionSize {
                declared: s as i32,
                actual: count * e,
                at: size_at,
            });
        }
        (Some(s), _) if skip_by_size || fixed.is_some() => r.skip(s)?,
        (None, Some(e)) => r.skip(count * e)?,
        (size, _) => {
            for _ in 0..count {
                walk(r)?;
            }
            if let Some(s) = size {
                let walked = r.pos() - start;
                if walked != s {
                    return Err(Error::SectionSize {
                        declared: s as i32,
                        actual: walked,
                        at: size_at,
                    });
                }
            }
        }
    }
    let bytes = r.since(start);
    Ok(Section { count, bytes })
}

fn skip_channels(r: &mut Reader<'_>) -> Result<(), Error> {
    // i32 id; i32 nChannels; nChannels × (i32 nFrames; f32 values[nFrames])   (§6.7)
    r.i32()?;
    let channels = r.count(4)?;
    for _ in 0..channels {
        let frames = r.count(4)?;
        r.skip(frames * 4)?;
    }
    Ok(())
}

#[cfg(test)]
thread_local! {
    /// Frame parses on this thread, so a unit test can see one parse per datagram.
    pub(crate) static PARSES: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

impl<'a> Frame<'a> {
    /// Validate a NAT_FRAMEOFDATA packet for NatNet `version`.
    pub fn parse(packet: Packet<&'a [u8]>, version: Version) -> Result<Self, Error> {
        expect(&packet, MessageId::FrameOfData)?;
        Frame::parse_payload(packet.into_payload(), version)
    }

    /// Validate a frame payload (the bytes after the 4-byte header).
    pub fn parse_payload(payload: &'a [u8], v: Version) -> Result<Self, Error> {
        #[cfg(test)]
        PARSES.with(|n| n.set(n.get() + 1));
        check_version(v)?;
        let mut r = Reader::new(payload);
        let frame_number = r.i32()?;
        let marker_sets = section(&mut r, v, 5, None, false, |r| {
            r.cstr()?;
            let n = r.count(VEC3)?;
            r.skip(n * VEC3)
        })?;
        let legacy_markers = section(&mut r, v, VEC3, Some(VEC3), true, |r| r.skip(VEC3))?;
        let fixed_rb = v.at_least(3, 0).then_some(RB_3X);
        let rigid_bodies = section(&mut r, v, rigid_body_min(v), fixed_rb, false, |r| {
            read_rigid_body(r, v).map(|_| ())
        })?;
        let skeletons = if v.at_least(2, 1) {
            section(&mut r, v, 8, None, false, |r| {
                r.i32()?;
                let bones = r.count(rigid_body_min(v))?;
                for _ in 0..bones {
                    read_rigid_body(r, v)?;
                }
                Ok(())
            })?
        } else {
            Section::default()
        };
        let assets = if v.at_least(4, 1) {
            // Layout inside is known only from the samples (§6.5); the byte count skips it.
            section(&mut r, v, 4, None, true, |_| Ok(()))?
        } else {
            Section::default()
        };
        let labeled_markers = if v.at_least(2, 3) {
            let e = labeled_marker_size(v);
            section(&mut r, v, e, Some(e), false, |r| r.skip(e))?
        } else {
            Section::default()
        };
        let force_plates = if v.at_least(2, 9) {
            section(&mut r, v, 8, None, true, skip_channels)?
        } else {
            Section::default()
        };
        let devices = if v.at_least(2, 11) {
            section(&mut r, v, 8, None, true, skip_channels)?
        } else {
            Section::default()
        };

        // Suffix (§7).
        let software_latency = if v.major < 3 { Some(r.f32()?) } else { None };
        let timecode = r.u32()?;
        let timecode_subframe = r.u32()?;
        let timestamp = match v {
            v if v.at_least(2, 7) => Some(r.f64()?),
            v if v.at_least(2, 6) => Some(r.f32()? as f64),
            _ => None,
        };
        let stamps = if v.at_least(3, 0) {
            Some(HiResStamps {
                camera_mid_exposure: r.u64()?,
                camera_data_received: r.u64()?,
                transmit: r.u64()?,
            })
        } else {
            None
        };
        // 4.0/4.1 precision timestamp: the sources disagree (§10.1), so the remaining length
        // decides: 8 + 2 + 4 bytes with it, 2 + 4 without.
        let precision_timestamp = if v.at_least(4, 0) && r.remaining() == 14 {
            Some((r.u32()?, r.u32()?))
        } else {
            None
        };
        let params = if v.at_least(2, 6) {
            Some(r.i16()?)
        } else {
            None
        };
        let end_tag = r.i32()?;
        if r.remaining() != 0 {
            return Err(Error::Trailing(r.remaining()));
        }
        Ok(Frame {
            version: v,
            frame_number,
            marker_sets,
            legacy_markers,
            rigid_bodies,
            skeletons,
            assets,
            labeled_markers,
            force_plates,
            devices,
            software_latency,
            timecode,
            timecode_subframe,
            timestamp,
            stamps,
            precision_timestamp,
            params,
            end_tag,
            len: r.pos(),
        })
    }

    pub fn version(&self) -> Version {
        self.version
    }
    pub fn frame_number(&self) -> i32 {
        self.frame_number
    }
    /// Payload bytes consumed (always the whole payload for a parsed frame).
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn rigid_bodies(&self) -> RigidBodies<'a> {
        RigidBodies {
            r: Reader::new(self.rigid_bodies.bytes),
            left: self.rigid_bodies.count,
            version: self.version,
        }
    }
    /// The first rigid body with streaming id `id`.
    pub fn rigid_body(&self, id: i32) -> Option<RigidBody> {
        self.rigid_bodies().find(|b| b.id == id)
    }
    pub fn marker_set_count(&self) -> usize {
        self.marker_sets.count
    }
    pub fn marker_sets(&self) -> MarkerSets<'a> {
        MarkerSets {
            r: Reader::new(self.marker_sets.bytes),
            left: self.marker_sets.count,
        }
    }
    pub fn legacy_markers(&self) -> Vec3s<'a> {
        Vec3s {
            r: Reader::new(self.legacy_markers.bytes),
            left: self.legacy_markers.count,
        }
    }
    pub fn skeletons(&self) -> Skeletons<'a> {
        Skeletons {
            r: Reader::new(self.skeletons.bytes),
            left: self.skeletons.count,
            version: self.version,
        }
    }
    pub fn skeleton_count(&self) -> usize {
        self.skeletons.count
    }
    pub fn asset_count(&self) -> usize {
        self.assets.count
    }
    pub fn labeled_markers(&self) -> LabeledMarkers<'a> {
        LabeledMarkers {
            r: Reader::new(self.labeled_markers.bytes),
            left: self.labeled_markers.count,
            version: self.version,
        }
    }
    pub fn force_plate_count(&self) -> usize {
        self.force_plates.count
    }
    pub fn device_count(&self) -> usize {
        self.devices.count
    }
    /// NatNet < 3.0 only (ms, as Motive computed it).
    pub fn software_latency(&self) -> Option<f32> {
        self.software_latency
    }
    /// SMPTE timecode and subframe.
    pub fn timecode(&self) -> (u32, u32) {
        (self.timecode, self.timecode_subframe)
    }
    /// Seconds since Motive started (≥2.6).
    pub fn timestamp(&self) -> Option<f64> {
        self.timestamp
    }
    /// Camera mid-exposure, data received and transmit ticks (≥3.0).
    pub fn stamps(&self) -> Option<HiResStamps> {
        self.stamps
    }
    /// 4.1 precision timestamp (seconds, fractional) when present.
    pub fn precision_timestamp(&self) -> Option<(u32, u32)> {
        self.precision_timestamp
    }
    /// Frame params (≥2.6): 0x01 recording, 0x02 tracked models changed, 0x04 edit mode,
    /// 0x08 bitstream version changed (NatNetTypes.h 4.3).
    pub fn params(&self) -> Option<i16> {
        self.params
    }
    /// The end-of-data tag (0 in every capture).
    pub fn end_tag(&self) -> i32 {
        self.end_tag
    }
}

/// Rigid bodies of a frame (or bones of a skeleton).
#[derive(Debug, Clone)]
pub struct RigidBodies<'a> {
    r: Reader<'a>,
    left: usize,
    version: Version,
}
impl RigidBodies<'_> {
    /// Items not yet returned.
    pub fn len(&self) -> usize {
        self.left
    }
    pub fn is_empty(&self) -> bool {
        self.left == 0
    }
}
impl<'a> Iterator for RigidBodies<'a> {
    type Item = RigidBody;
    fn next(&mut self) -> Option<RigidBody> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        read_rigid_body(&mut self.r, self.version).ok()
    }
}

#[derive(Debug, Clone)]
pub struct LabeledMarkers<'a> {
    r: Reader<'a>,
    left: usize,
    version: Version,
}
impl LabeledMarkers<'_> {
    /// Items not yet returned.
    pub fn len(&self) -> usize {
        self.left
    }
    pub fn is_empty(&self) -> bool {
        self.left == 0
    }
}
impl<'a> Iterator for LabeledMarkers<'a> {
    type Item = LabeledMarker;
    fn next(&mut self) -> Option<LabeledMarker> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        read_labeled_marker(&mut self.r, self.version).ok()
    }
}

/// Marker positions (legacy markers, or the markers of one marker set).
#[derive(Debug, Clone)]
pub struct Vec3s<'a> {
    r: Reader<'a>,
    left: usize,
}
impl Vec3s<'_> {
    /// Items not yet returned.
    pub fn len(&self) -> usize {
        self.left
    }
    pub fn is_empty(&self) -> bool {
        self.left == 0
    }
}
impl<'a> Iterator for Vec3s<'a> {
    type Item = [f32; 3];
    fn next(&mut self) -> Option<[f32; 3]> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        self.r.vec3().ok()
    }
}

/// A marker set: its name and marker positions.
#[derive(Debug, Clone)]
pub struct MarkerSet<'a> {
    pub name: &'a [u8],
    pub markers: Vec3s<'a>,
}

#[derive(Debug, Clone)]
pub struct MarkerSets<'a> {
    r: Reader<'a>,
    left: usize,
}
impl<'a> Iterator for MarkerSets<'a> {
    type Item = MarkerSet<'a>;
    fn next(&mut self) -> Option<MarkerSet<'a>> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        let name = self.r.cstr().ok()?;
        let n = self.r.count(VEC3).ok()?;
        let start = self.r.pos();
        self.r.skip(n * VEC3).ok()?;
        let markers = Vec3s {
            r: Reader::new(self.r.since(start)),
            left: n,
        };
        Some(MarkerSet { name, markers })
    }
}

/// A skeleton: its id and bones (rigid-body elements with ids `id << 16 | bone`).
#[derive(Debug, Clone)]
pub struct Skeleton<'a> {
    pub id: i32,
    pub bones: RigidBodies<'a>,
}

#[derive(Debug, Clone)]
pub struct Skeletons<'a> {
    r: Reader<'a>,
    left: usize,
    version: Version,
}
impl<'a> Iterator for Skeletons<'a> {
    type Item = Skeleton<'a>;
    fn next(&mut self) -> Option<Skeleton<'a>> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        let id = self.r.i32().ok()?;
        let n = self.r.count(rigid_body_min(self.version)).ok()?;
        let start = self.r.pos();
        for _ in 0..n {
            read_rigid_body(&mut self.r, self.version).ok()?;
        }
        let bones = RigidBodies {
            r: Reader::new(self.r.since(start)),
            left: n,
            version: self.version,
        };
        Some(Skeleton { id, bones })
    }
}

/// A frame to emit: rigid bodies only, every other section empty (what the emulator streams).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRepr<'a> {
    pub frame_number: i32,
    pub rigid_bodies: &'a [RigidBody],
    /// Written as `f32` software latency for < 3.0.
    pub software_latency: f32,
    pub timecode: u32,
    pub timecode_subframe: u32,
    pub timestamp: f64,
    pub stamps: HiResStamps,
    /// Written for ≥ 4.1 when `Some`.
    pub precision_timestamp: Option<(u32, u32)>,
    pub params: i16,
}

impl FrameRepr<'_> {
    /// Emit a whole NAT_FRAMEOFDATA datagram for NatNet `v`; returns its length. Rigid bodies
    /// of < 3.0 are written with an empty marker list; a body's `params: None` is written as 0.
    pub fn emit(&self, v: Version, buf: &mut [u8]) -> Result<usize, Error> {
        check_version(v)?;
        let sized = v.at_least(4, 1);
        let empty = |w: &mut Writer<'_>| -> Result<(), Error> {
            w.i32(0)?;
            if sized {
                w.i32(0)?;
            }
            Ok(())
        };
        emit_with(buf, MessageId::FrameOfData, |w| {
            w.i32(self.frame_number)?;
            empty(w)?; // marker sets
            empty(w)?; // legacy markers
            w.i32(i32::try_from(self.rigid_bodies.len()).map_err(|_| Error::BufferTooSmall)?)?;
            let size_at = w.pos();
            if sized {
                w.i32(0)?;
            }
            let start = w.pos();
            for b in self.rigid_bodies {
                w.i32(b.id)?;
                for c in b.position.iter().chain(&b.orientation) {
                    w.f32(*c)?;
                }
                if v.major < 3 {
                    w.i32(0)?;
                }
                w.f32(b.mean_error)?;
                if v.at_least(2, 6) {
                    w.i16(b.params.unwrap_or(0))?;
                }
            }
            if sized {
                let n = w.pos() - start;
                w.patch_i32(size_at, n as i32)?;
            }
            if v.at_least(2, 1) {
                empty(w)?; // skeletons
            }
            if sized {
                empty(w)?; // assets
            }
            if v.at_least(2, 3) {
                empty(w)?; // labeled markers
            }
            if v.at_least(2, 9) {
                empty(w)?; // force plates
            }
            if v.at_least(2, 11) {
                empty(w)?; // devices
            }
            if v.major < 3 {
                w.f32(self.software_latency)?;
            }
            w.u32(self.timecode)?;
            w.u32(self.timecode_subframe)?;
            if v.at_least(2, 7) {
                w.f64(self.timestamp)?;
            } else if v.at_least(2, 6) {
                w.f32(self.timestamp as f32)?;
            }
            if v.at_least(3, 0) {
                w.u64(self.stamps.camera_mid_exposure)?;
                w.u64(self.stamps.camera_data_received)?;
                w.u64(self.stamps.transmit)?;
            }
            if let (true, Some((s, f))) = (sized, self.precision_timestamp) {
                w.u32(s)?;
                w.u32(f)?;
            }
            if v.at_least(2, 6) {
                w.i16(self.params)?;
            }
            w.i32(0) // end-of-data tag
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::capture;
    use proptest::prelude::*;

    fn frame(bytes: &[u8], v: Version) -> Frame<'_> {
        let p = Packet::new_checked(bytes).unwrap();
        assert_eq!((p.payload_len() + 4, p.trailing()), (bytes.len(), 0));
        let f = Frame::parse(p, v).unwrap();
        assert_eq!(f.len(), bytes.len() - 4, "consumed to the last byte");
        assert_eq!(f.end_tag(), 0);
        f
    }

    fn close(a: &[f32], b: &[f64], tol: f64) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (*x as f64 - y).abs() <= tol)
    }

    #[test]
    fn motive21_natnet30_one_body_six_labeled_markers_golden() {
        let bytes = capture("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin");
        let f = frame(&bytes, Version::V3_0);
        assert_eq!(f.frame_number(), 162_734);
        assert_eq!(
            (
                f.marker_set_count(),
                f.skeleton_count(),
                f.force_plate_count(),
                f.device_count()
            ),
            (0, 0, 0, 0)
        );
        let rb: Vec<_> = f.rigid_bodies().collect();
        assert_eq!(rb.len(), 1);
        let b = rb[0];
        assert_eq!(b.id, 2);
        // Full precision from python_natnet's serializer test (f32 on the wire).
        assert!(close(
            &b.position,
            &[0.17444664239883423, 1.4471313953399658, -0.7343040108680725],
            0.0
        ));
        assert!(close(
            &b.orientation,
            &[
                -0.05459423363208771,
                0.509948194026947,
                0.04370357096195221,
                -0.8573576807975769
            ],
            0.0
        ));
        assert_eq!(b.mean_error as f64, 0.0005152203375473619);
        assert_eq!(b.params, Some(1));
        assert!(b.tracking_valid());
        let lm: Vec<_> = f.labeled_markers().collect();
        // (model, marker, position, size, params, residual), full precision from the README.
        let expect = [
            (
                2,
                1,
                [0.12721621990203857, 1.5050275325775146, -0.8858283758163452],
                0.021439820528030396,
                10,
                0.00020748283714056015,
            ),
            (
                2,
                2,
                [0.20898520946502686, 1.4832806587219238, -0.7121866345405579],
                0.020884789526462555,
                10,
                0.000539067666977644,
            ),
            (
                2,
                3,
                [
                    -0.04574164003133774,
                    1.4310429096221924,
                    -0.8313022255897522,
                ],
                0.020809074863791466,
                10,
                0.000689117528963834,
            ),
            (
                2,
                4,
                [0.18133828043937683, 1.4358338117599487, -0.6535942554473877],
                0.019269507378339767,
                10,
                0.0003837273397948593,
            ),
            (
                2,
                5,
                [0.32139891386032104, 1.4146512746810913, -0.7529537677764893],
                0.021224740892648697,
                10,
                0.0006357387755997479,
            ),
            (
                0,
                50007,
                [0.17081165313720703, 1.5076590776443481, -0.840234637260437],
                0.0201573446393013,
                18,
                0.0005593782989308238,
            ),
        ];
        assert_eq!(lm.len(), expect.len());
        for (m, (model, marker, pos, size, params, residual)) in lm.iter().zip(expect) {
            assert_eq!((m.model_id(), m.marker_id()), (model, marker));
            assert!(close(&m.position, &pos, 0.0), "{:?}", m.position);
            assert_eq!(m.size as f64, size);
            assert_eq!(m.params, Some(params));
            assert_eq!(m.residual.map(f64::from), Some(residual));
        }
        assert_eq!(lm[0].id, 131_073);
        assert_eq!(f.timecode(), (0, 0));
        assert_eq!(f.timestamp(), Some(1356.1166666666666));
        assert_eq!(
            f.stamps(),
            Some(HiResStamps {
                camera_mid_exposure: 1_416_497_730_518,
                camera_data_received: 1_416_497_745_808,
                transmit: 1_416_497_748_722,
            })
        );
        assert_eq!(f.params(), Some(0));
        // The legacy list repeats the 5 model-2 marker positions (README: serializer "hack").
        let legacy: Vec<_> = f.legacy_markers().collect();
        assert_eq!(legacy.len(), 5);
        for (l, m) in legacy.iter().zip(&lm) {
            assert_eq!(*l, m.position);
        }
        assert_eq!(f.software_latency(), None);
        assert_eq!(f.precision_timestamp(), None);
    }

    #[test]
    fn motive21_occluded_frame_golden() {
        let bytes = capture("natnet3.0_frameofdata_motive2.1_occluded.bin");
        let f = frame(&bytes, Version::V3_0);
        assert_eq!(f.frame_number(), 269_007);
        let sets: Vec<_> = f.marker_sets().collect();
        assert_eq!(
            sets.iter().map(|s| s.name).collect::<Vec<_>>(),
            [&b"FakeTree"[..], b"all"]
        );
        let expect = [
            [-0.1684834212064743, 0.2831866443157196, 0.4908055067062378],
            [-0.13990189135074615, 0.4736242890357971, 0.4416866898536682],
            [-0.12027807533740997, 0.18182460963726044, 0.462637722492218],
            [-0.24141907691955566, 0.2144920825958252, 0.4675152003765106],
            [
                -0.10057533532381058,
                0.26159632205963135,
                0.49067628383636475,
            ],
        ];
        for s in &sets {
            let m: Vec<_> = s.markers.clone().collect();
            assert_eq!(m.len(), 5);
            for (a, b) in m.iter().zip(&expect) {
                assert!(close(a, b, 0.0), "{a:?} vs {b:?}");
            }
        }
        assert_eq!(f.legacy_markers().count(), 0);
        let b = f.rigid_body(7).unwrap();
        assert_eq!(b.params, Some(1));
        assert!(close(
            &b.position,
            &[
                -0.15413156151771545,
                0.28294479846954346,
                0.4706643223762512
            ],
            0.0
        ));
        assert!(close(
            &b.orientation,
            &[
                -0.0003339288814458996,
                -0.0001482127554481849,
                0.005248575937002897,
                -0.9999861717224121
            ],
            0.0
        ));
        assert!((b.mean_error - 6.2088e-9).abs() < 1e-12);
        let lm: Vec<_> = f.labeled_markers().collect();
        assert_eq!(
            lm.iter()
                .map(|m| (m.model_id(), m.marker_id()))
                .collect::<Vec<_>>(),
            [(7, 2), (7, 3), (7, 4), (7, 5)]
        );
        assert_eq!(
            lm.iter().map(|m| m.params.unwrap()).collect::<Vec<_>>(),
            [11, 10, 10, 10]
        );
        for (m, e) in lm.iter().zip(&expect[1..]) {
            assert!(close(&m.position, e, 0.0));
        }
        assert!((f.timestamp().unwrap() - 8966.9).abs() < 1e-6);
        assert_eq!(
            f.stamps(),
            Some(HiResStamps {
                camera_mid_exposure: 8_642_283_567_331,
                camera_data_received: 8_642_283_582_567,
                transmit: 8_642_283_586_925
            })
        );
        assert_eq!(f.params(), Some(0));
    }

    #[test]
    fn motive21_last_frame_of_the_session_golden() {
        let bytes = capture("natnet3.0_frameofdata_motive2.1_last_frame163251_from_pcap.bin");
        let f = frame(&bytes, Version::V3_0);
        assert_eq!(f.frame_number(), 163_251);
        let b = f.rigid_body(2).unwrap();
        assert_eq!(b.params, Some(1));
        assert!(close(
            &b.position,
            &[0.17443732917308807, 1.4471315145492554, -0.7343125939369202],
            0.0
        ));
        assert!(close(
            &b.orientation,
            &[
                -0.05455092340707779,
                0.5099740028381348,
                0.04369679465889931,
                -0.8573455214500427
            ],
            0.0
        ));
        assert!(close(&[b.mean_error], &[0.0005193784600123763], 0.0));
        let lm: Vec<_> = f.labeled_markers().collect();
        assert_eq!(lm.len(), 6);
        assert!(
            lm[..5].iter().enumerate().all(
                |(i, m)| (m.model_id(), m.marker_id(), m.params) == (2, i as i32 + 1, Some(10))
            )
        );
        assert_eq!(
            (lm[5].model_id(), lm[5].marker_id(), lm[5].params),
            (0, 50007, Some(18))
        );
        assert_eq!(f.legacy_markers().count(), 5);
        assert!((f.timestamp().unwrap() - 1360.425).abs() < 1e-9);
        assert_eq!(
            f.stamps(),
            Some(HiResStamps {
                camera_mid_exposure: 1_416_512_003_288,
                camera_data_received: 1_416_512_018_346,
                transmit: 1_416_512_020_673
            })
        );
    }

    #[test]
    fn motive110_natnet210_body_and_skeleton_golden() {
        let bytes = capture("natnet2.10_frameofdata_motive1.10_1rb_1skel.bin");
        let f = frame(&bytes, Version::V2_10);
        assert_eq!(f.frame_number(), 109_238);
        let sets: Vec<_> = f.marker_sets().collect();
        assert_eq!(
            sets.iter().map(|s| s.name).collect::<Vec<_>>(),
            [&b"RigidBody 1"[..], b"Karlie", b"all"]
        );
        assert_eq!(
            sets.iter().map(|s| s.markers.len()).collect::<Vec<_>>(),
            [3, 37, 40]
        );
        let rb: Vec<_> = f.rigid_bodies().collect();
        assert_eq!(rb.len(), 1);
        // Source tolerance 0.005 (python_natnet test_parse_mocapframe_packet_v2).
        assert_eq!(rb[0].id, 1);
        assert!(close(&rb[0].position, &[1.38, 1.21, 1.62], 0.005));
        assert!(close(
            &rb[0].orientation,
            &[-0.74, 0.51, 0.12, -0.42],
            0.005
        ));
        assert_eq!(rb[0].mean_error, 0.0);
        assert!(
            !rb[0].tracking_valid(),
            "an untracked body is still streamed"
        );
        let sk: Vec<_> = f.skeletons().collect();
        assert_eq!(sk.len(), 1);
        assert_eq!(sk[0].id, 4);
        let bones: Vec<_> = sk[0].bones.clone().collect();
        assert_eq!(bones.len(), 21);
        assert_eq!(bones[0].id, 262_145); // 4 << 16 | 1
        assert!(close(&bones[0].position, &[0.50, 0.85, 0.43], 0.005));
        assert!(close(
            &bones[0].orientation,
            &[0.02, 0.80, 0.01, 0.60],
            0.005
        ));
        assert_eq!(bones[20].id, 262_165);
        assert!(close(&bones[20].position, &[-0.00, -0.06, 0.13], 0.005));
        assert!(close(
            &bones[20].orientation,
            &[-0.00, 0.00, 0.00, -1.00],
            0.005
        ));
        let lm: Vec<_> = f.labeled_markers().collect();
        assert_eq!(lm.len(), 44);
        let flags = |m: &LabeledMarker| {
            let p = m.params.unwrap();
            (p & 1 != 0, p & 2 != 0, p & 4 != 0)
        };
        assert_eq!((lm[0].model_id(), lm[0].marker_id()), (4, 5));
        assert!(close(&lm[0].position, &[0.54, 0.93, 0.28], 0.005));
        assert!(close(&[lm[0].size], &[0.02], 0.005));
        assert_eq!(flags(&lm[0]), (false, true, false));
        assert_eq!((lm[43].model_id(), lm[43].marker_id()), (0, 7637));
        assert!(close(&lm[43].position, &[1.13, 1.48, 1.42], 0.005));
        assert!(close(&[lm[43].size], &[0.01], 0.005));
        assert_eq!(flags(&lm[43]), (false, true, false));
        assert_eq!((f.force_plate_count(), f.device_count()), (0, 0));
        assert_eq!(f.timecode(), (0, 0));
        assert_eq!(f.timestamp(), Some(910.3166666666666));
        assert_eq!(f.legacy_markers().count(), 4);
        assert_eq!(f.software_latency(), Some(1.249_049_1));
        assert_eq!(f.params(), Some(0));
        assert_eq!(f.stamps(), None);
    }

    #[test]
    fn a_frame_of_another_version_is_rejected_not_misread() {
        // The 3.0 frame read as 2.10 or 4.1 must fail cleanly (the mocap_optitrack #37/#80 bugs).
        let bytes = capture("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin");
        let p = Packet::new_checked(&bytes[..]).unwrap();
        assert!(Frame::parse(p, Version::V2_10).is_err());
        assert!(Frame::parse(p, Version::V4_1).is_err());
        assert!(matches!(
            Frame::parse(p, Version::new(1, 0)),
            Err(Error::Unsupported(_))
        ));
    }

    fn sample_bodies(n: usize) -> Vec<RigidBody> {
        (0..n)
            .map(|i| RigidBody {
                id: i as i32 + 1,
                position: [0.5 * i as f32, 0.1, -1.25],
                orientation: [0.0, 0.382_683_43, 0.0, 0.923_879_5],
                mean_error: 0.0004,
                params: Some(1),
            })
            .collect()
    }

    fn repr(bodies: &[RigidBody], precision: Option<(u32, u32)>) -> FrameRepr<'_> {
        FrameRepr {
            frame_number: 42,
            rigid_bodies: bodies,
            software_latency: 1.5,
            timecode: 7,
            timecode_subframe: 1,
            timestamp: 12.345,
            stamps: HiResStamps {
                camera_mid_exposure: 100,
                camera_data_received: 150,
                transmit: 160,
            },
            precision_timestamp: precision,
            params: 0,
        }
    }

    #[test]
    fn emitted_frames_parse_back_in_every_version() {
        let bodies = sample_bodies(3);
        for v in [
            Version::V2_5,
            Version::new(2, 6),
            Version::V2_10,
            Version::V3_0,
            Version::V3_1,
            Version::V4_0,
            Version::V4_1,
        ] {
            for precision in [None, Some((12, 345))] {
                let r = repr(&bodies, precision);
                let mut buf = [0xCCu8; 1024];
                let n = r.emit(v, &mut buf).unwrap();
                let f = frame(&buf[..n], v);
                assert_eq!(f.frame_number(), 42, "{v}");
                let got: Vec<_> = f.rigid_bodies().collect();
                let mut want = bodies.clone();
                if !v.at_least(2, 6) {
                    want.iter_mut().for_each(|b| b.params = None);
                }
                assert_eq!(got, want, "{v}");
                assert_eq!(f.timecode(), (7, 1));
                if v.at_least(2, 7) {
                    assert_eq!(f.timestamp(), Some(12.345));
                }
                assert_eq!(f.stamps().is_some(), v.at_least(3, 0));
                let want_precision = if v.at_least(4, 1) { precision } else { None };
                assert_eq!(f.precision_timestamp(), want_precision, "{v}");
            }
        }
    }

    #[test]
    fn natnet41_emission_matches_the_layout_byte_for_byte() {
        // No real 4.1 capture exists; these bytes are assembled by hand from PacketClient.cpp 4.1's layout
        // (PacketClient.cpp 4.1): every section count followed by its byte count, the asset
        // section after skeletons, the precision timestamp before the params.
        #[rustfmt::skip]
        let golden: &[u8] = &[
            0x07, 0x00, 0xa0, 0x00,                         // NAT_FRAMEOFDATA, 160 payload bytes
            0x05, 0, 0, 0,                                  // frame 5
            0, 0, 0, 0,  0, 0, 0, 0,                        // marker sets: 0, 0 bytes
            0, 0, 0, 0,  0, 0, 0, 0,                        // legacy markers: 0, 0 bytes
            0x01, 0, 0, 0,  0x26, 0, 0, 0,                  // rigid bodies: 1, 38 bytes
            0x01, 0, 0, 0,                                  //   id 1
            0, 0, 0x80, 0x3f,  0, 0, 0, 0,  0, 0, 0, 0xc0,  //   position (1, 0, −2)
            0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0x80, 0x3f, // quaternion (0, 0, 0, 1)
            0, 0, 0, 0,                                     //   mean error 0
            0x01, 0x00,                                     //   params: tracked
            0, 0, 0, 0,  0, 0, 0, 0,                        // skeletons
            0, 0, 0, 0,  0, 0, 0, 0,                        // assets
            0, 0, 0, 0,  0, 0, 0, 0,                        // labeled markers
            0, 0, 0, 0,  0, 0, 0, 0,                        // force plates
            0, 0, 0, 0,  0, 0, 0, 0,                        // devices
            0, 0, 0, 0,  0, 0, 0, 0,                        // timecode, subframe
            0, 0, 0, 0, 0, 0, 0x04, 0x40,                   // timestamp 2.5 (f64)
            0x0a, 0, 0, 0, 0, 0, 0, 0,                      // mid-exposure 10
            0x14, 0, 0, 0, 0, 0, 0, 0,                      // data received 20
            0x1e, 0, 0, 0, 0, 0, 0, 0,                      // transmit 30
            0x07, 0, 0, 0,  0x08, 0, 0, 0,                  // precision timestamp 7 s, 8
            0x00, 0x00,                                     // frame params
            0, 0, 0, 0,                                     // end-of-data tag
        ];
        let body = RigidBody {
            id: 1,
            position: [1.0, 0.0, -2.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.0,
            params: Some(1),
        };
        let r = FrameRepr {
            frame_number: 5,
            rigid_bodies: &[body],
            software_latency: 0.0,
            timecode: 0,
            timecode_subframe: 0,
            timestamp: 2.5,
            stamps: HiResStamps {
                camera_mid_exposure: 10,
                camera_data_received: 20,
                transmit: 30,
            },
            precision_timestamp: Some((7, 8)),
            params: 0,
        };
        let mut buf = [0xA5u8; 200];
        let n = r.emit(Version::V4_1, &mut buf).unwrap();
        assert_eq!(&buf[..n], golden);
        assert_eq!(buf[n], 0xA5);
        let f = frame(golden, Version::V4_1);
        assert_eq!(
            (f.rigid_body(1), f.precision_timestamp()),
            (Some(body), Some((7, 8)))
        );
    }

    #[test]
    fn natnet41_byte_counts_are_checked() {
        let bodies = sample_bodies(2);
        let mut buf = [0u8; 512];
        let n = repr(&bodies, None).emit(Version::V4_1, &mut buf).unwrap();
        // Payload: frame(4) + marker sets(4+4) + legacy(4+4) + rb count(4) → rb size at 24.
        let at = 4 + 24;
        assert_eq!(&buf[at..at + 4], &(2 * 38i32).to_le_bytes());
        buf[at] += 1;
        let p = Packet::new_checked(&buf[..n]).unwrap();
        assert!(matches!(
            Frame::parse(p, Version::V4_1),
            Err(Error::SectionSize { .. })
        ));
    }

    /// The real frames with their versions (all of them, for the mutation property).
    fn real_frames() -> Vec<(Vec<u8>, Version)> {
        vec![
            (
                capture("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin"),
                Version::V3_0,
            ),
            (
                capture("natnet3.0_frameofdata_motive2.1_occluded.bin"),
                Version::V3_0,
            ),
            (
                capture("natnet3.0_frameofdata_motive2.1_last_frame163251_from_pcap.bin"),
                Version::V3_0,
            ),
            (
                capture("natnet2.10_frameofdata_motive1.10_1rb_1skel.bin"),
                Version::V2_10,
            ),
        ]
    }

    fn exercise(bytes: &[u8], v: Version) {
        if let Ok(p) = Packet::new_checked(bytes)
            && let Ok(f) = Frame::parse(p, v)
        {
            // Accessors must not panic either, and iterate at most `count` items.
            let _ = f.rigid_bodies().count();
            let _ = f.labeled_markers().count();
            for s in f.marker_sets() {
                let _ = s.markers.count();
            }
            for s in f.skeletons() {
                let _ = s.bones.count();
            }
            let _ = f.legacy_markers().count();
        }
    }

    fn any_version() -> impl Strategy<Value = Version> {
        (0u8..6, 0u8..12).prop_map(|(a, b)| Version::new(a, b))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_bytes_never_panic(mut bytes in proptest::collection::vec(any::<u8>(), 0..600), v in any_version()) {
            // Make half the inputs plausible frames: id 7 and a matching length.
            if bytes.len() >= 4 && bytes[0] & 1 == 0 {
                let n = (bytes.len() - 4) as u16;
                bytes[0] = 7; bytes[1] = 0;
                bytes[2..4].copy_from_slice(&n.to_le_bytes());
            }
            exercise(&bytes, v);
        }

        #[test]
        fn mutated_real_frames_never_panic(
            which in 0usize..4,
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
            v in prop_oneof![Just(None), any_version().prop_map(Some)],
        ) {
            let (mut bytes, native) = real_frames().swap_remove(which);
            for (i, b) in edits {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len()));
            }
            exercise(&bytes, v.unwrap_or(native));
        }
    }
}
