//! NAT_FRAMEOFDATA for every NatNet version: header check, `Frame::parse`, every iterator, and
//! the invariant that re-emitting the parsed rigid bodies gives a frame that parses back to the
//! same values. Input: byte 0 picks the version (`spfc_fuzz::version`), the rest is the datagram.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_fuzz::{bits32, version};
use spfc_hal::natnet::{Frame, FrameRepr, Packet, RigidBody};

fn body_bits(b: &RigidBody) -> (i32, Vec<u32>, Vec<u32>, u32, Option<i16>) {
    (
        b.id,
        bits32(&b.position),
        bits32(&b.orientation),
        b.mean_error.to_bits(),
        b.params,
    )
}

fuzz_target!(|data: &[u8]| {
    let Some((&vb, datagram)) = data.split_first() else {
        return;
    };
    let v = version(vb);
    let Ok(packet) = Packet::new_checked(datagram) else {
        return;
    };
    let _ = (packet.message(), packet.payload_len(), packet.trailing());
    let Ok(frame) = Frame::parse(packet, v) else {
        return;
    };
    assert!(frame.len() <= packet.payload_len());

    let bodies: Vec<RigidBody> = frame.rigid_bodies().collect();
    assert_eq!(bodies.len(), frame.rigid_bodies().len(), "rigid-body count");
    for b in &bodies {
        let _ = b.tracking_valid();
        assert_eq!(frame.rigid_body(b.id).map(|f| f.id), Some(b.id));
    }
    for set in frame.marker_sets() {
        let n = set.markers.len();
        assert_eq!(set.markers.count(), n, "marker-set markers");
    }
    assert_eq!(frame.marker_sets().count(), frame.marker_set_count());
    let n = frame.legacy_markers().len();
    assert_eq!(frame.legacy_markers().count(), n, "legacy markers");
    for s in frame.skeletons() {
        let n = s.bones.len();
        assert_eq!(s.bones.count(), n, "skeleton bones");
    }
    assert_eq!(frame.skeletons().count(), frame.skeleton_count());
    let n = frame.labeled_markers().len();
    for m in frame.labeled_markers() {
        let _ = (m.model_id(), m.marker_id());
    }
    assert_eq!(frame.labeled_markers().count(), n, "labeled markers");
    let _ = (
        frame.version(),
        frame.frame_number(),
        frame.asset_count(),
        frame.force_plate_count(),
        frame.device_count(),
        frame.software_latency(),
        frame.timecode(),
        frame.timestamp(),
        frame.stamps(),
        frame.precision_timestamp(),
        frame.params(),
        frame.end_tag(),
        frame.is_empty(),
    );

    // Round trip of what the executive uses: rigid bodies, frame number, timing.
    let (timecode, timecode_subframe) = frame.timecode();
    let repr = FrameRepr {
        frame_number: frame.frame_number(),
        rigid_bodies: &bodies,
        software_latency: frame.software_latency().unwrap_or(0.0),
        timecode,
        timecode_subframe,
        timestamp: frame.timestamp().unwrap_or(0.0),
        stamps: frame.stamps().unwrap_or_default(),
        precision_timestamp: frame.precision_timestamp(),
        params: frame.params().unwrap_or(0),
    };
    let mut buf = vec![0u8; 70_000];
    let n = repr
        .emit(v, &mut buf)
        .expect("a parsed frame's rigid bodies re-emit");
    let again = Frame::parse(Packet::new_checked(&buf[..n]).unwrap(), v)
        .expect("a re-emitted frame parses");
    assert_eq!(again.frame_number(), frame.frame_number());
    assert_eq!(again.timecode(), frame.timecode());
    assert_eq!(
        again.timestamp().map(f64::to_bits),
        frame.timestamp().map(f64::to_bits)
    );
    assert_eq!(again.stamps(), frame.stamps());
    // The decoder accepts the "optionally present" precision stamp on 4.0 too (natnet.md §10.1,
    // by the remaining length); the emitter writes it only for ≥ 4.1, as PC-4.1 reads it.
    let sent_stamp = frame.precision_timestamp().filter(|_| v.at_least(4, 1));
    assert_eq!(again.precision_timestamp(), sent_stamp);
    assert_eq!(again.params(), frame.params());
    let a: Vec<_> = again.rigid_bodies().map(|b| body_bits(&b)).collect();
    let b: Vec<_> = bodies.iter().map(body_bits).collect();
    assert_eq!(a, b, "rigid bodies round-trip");
});
