//! NAT_MODELDEF for every NatNet version: `ModelDef::parse`, then every description and the
//! name/id lookups. The iterators must yield exactly the count the parse validated. Input:
//! byte 0 picks the version, the rest is the datagram.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_fuzz::version;
use spfc_hal::natnet::modeldef::Description;
use spfc_hal::natnet::{ModelDef, Packet};

fuzz_target!(|data: &[u8]| {
    let Some((&vb, datagram)) = data.split_first() else {
        return;
    };
    let Ok(packet) = Packet::new_checked(datagram) else {
        return;
    };
    let Ok(def) = ModelDef::parse(packet, version(vb)) else {
        return;
    };
    let mut seen = 0;
    for d in def.descriptions() {
        seen += 1;
        match d {
            Description::MarkerSet { marker_names, .. } => {
                let _ = marker_names.count();
            }
            Description::RigidBody(b) => {
                let m = b.marker_count();
                assert_eq!(b.marker_positions().count(), m, "marker positions");
                let _ = b.required_active_labels().count();
                assert!(def.rigid_body_name(b.id).is_some());
                if let Ok(name) = std::str::from_utf8(b.name) {
                    assert!(def.rigid_body_id(name).is_some());
                }
            }
            Description::Skeleton { bones, .. } => {
                let _ = bones.count();
            }
            Description::Camera { .. } | Description::Other { .. } => {}
        }
    }
    assert_eq!(seen, def.len(), "descriptions yielded = count validated");
    assert_eq!(def.is_empty(), seen == 0);
});
