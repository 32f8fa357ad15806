//! rmw_zenoh's wire contract, the parts a ROS 2 node needs (rmw_zenoh `docs/design.md`, and
//! `rmw_zenoh_cpp/src/detail/liveliness_utils.cpp`, `attachment_helpers.cpp`; the releases
//! built on Zenoh 1.x: Jazzy 0.2.x, Kilted, Rolling): data key expressions, liveliness token
//! strings, the QoS field of a token and the 33-byte attachment of every sample.
//!
//! Humble is not supported: its rmw_zenoh writes `TypeHashNotSupported` where the RIHS01
//! hash goes, so Humble and newer distros see each other's nodes but no data flows.

/// A ROS 2 interface the bridge speaks: its ROS name, DDS name and RIHS01 type hash (REP-2016;
/// the Jazzy .msg/.srv texts; tests/type_hashes.rs checks each against rosbags' `hash_rihs01`,
/// and Trigger, which rosbags lacks, against zenoh-ros2-sdk's own computation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    pub ros: &'static str,
    pub dds: &'static str,
    pub hash: &'static str,
}

pub const POSE_STAMPED: RosType = RosType {
    ros: "geometry_msgs/msg/PoseStamped",
    dds: "geometry_msgs::msg::dds_::PoseStamped_",
    hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};
pub const ODOMETRY: RosType = RosType {
    ros: "nav_msgs/msg/Odometry",
    dds: "nav_msgs::msg::dds_::Odometry_",
    hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};
pub const TF_MESSAGE: RosType = RosType {
    ros: "tf2_msgs/msg/TFMessage",
    dds: "tf2_msgs::msg::dds_::TFMessage_",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};
pub const DIAGNOSTIC_ARRAY: RosType = RosType {
    ros: "diagnostic_msgs/msg/DiagnosticArray",
    dds: "diagnostic_msgs::msg::dds_::DiagnosticArray_",
    hash: "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
};
pub const PATH: RosType = RosType {
    ros: "nav_msgs/msg/Path",
    dds: "nav_msgs::msg::dds_::Path_",
    hash: "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
};
pub const TRIGGER: RosType = RosType {
    ros: "std_srvs/srv/Trigger",
    dds: "std_srvs::srv::dds_::Trigger_",
    hash: "RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f",
};

/// Every type the bridge declares (for the hash test and `--types`).
pub const TYPES: [RosType; 6] = [
    POSE_STAMPED,
    ODOMETRY,
    TF_MESSAGE,
    DIAGNOSTIC_ARRAY,
    PATH,
    TRIGGER,
];

/// `<domain>/<name without its leading and trailing />/<dds type>/<hash>` (design.md, "Topic
/// and Service name mapping to Zenoh key expressions"; no `%` mangling in data keys).
pub fn data_key(domain: u32, name: &str, t: &RosType) -> String {
    format!("{domain}/{}/{}/{}", name.trim_matches('/'), t.dds, t.hash)
}

/// Liveliness name mangling: every `/` becomes `%`; an empty name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// An endpoint's kind in its liveliness token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Publisher,
    Subscription,
    ServiceServer,
}

impl Kind {
    fn code(self) -> &'static str {
        match self {
            Kind::Publisher => "MP",
            Kind::Subscription => "MS",
            Kind::ServiceServer => "SS",
        }
    }
}

/// The QoS a token advertises (`qos_to_keyexpr`): only what differs from rmw_zenoh's default
/// (reliable, volatile, keep-last 42, infinite deadline and lifespan, automatic liveliness) is
/// written; enum values as rmw's (reliability 2 = best effort).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub best_effort: bool,
    pub depth: u32,
}

impl Qos {
    /// SensorDataQoS: best effort, keep last 5.
    pub const SENSOR: Qos = Qos {
        best_effort: true,
        depth: 5,
    };
    /// Reliable, volatile, keep last 10 (rclcpp's default profile).
    pub const DEFAULT: Qos = Qos {
        best_effort: false,
        depth: 10,
    };
    /// tf2's broadcaster: reliable, keep last 100.
    pub const TF: Qos = Qos {
        best_effort: false,
        depth: 100,
    };
    /// Services (rmw_qos_profile_services_default): reliable, keep last 10.
    pub const SERVICE: Qos = Qos::DEFAULT;

    /// `R:D:H,depth:DLs,DLns:LSs,LSns:L,LLs,LLns`.
    pub fn keyexpr(&self) -> String {
        let r = if self.best_effort { "2" } else { "" };
        let d = if self.depth == 42 {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{r}::,{d}:,:,:,,")
    }
}

/// The node's identity in its tokens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    pub domain: u32,
    /// The session's Zenoh id, 32 lowercase hex digits.
    pub zid: String,
    pub id: u32,
    /// `/` for the root namespace.
    pub namespace: String,
    pub name: String,
}

impl Node {
    /// `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<name>` (enclave empty: `%`).
    pub fn token(&self) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{}/NN/%/{}/{}",
            self.domain,
            self.zid,
            self.id,
            self.id,
            self.ns_mangled(),
            mangle(&self.name)
        )
    }

    fn ns_mangled(&self) -> String {
        // The root namespace "/" mangles to "%", as an empty one.
        mangle(&self.namespace)
    }

    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<KIND>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>`.
    pub fn endpoint_token(
        &self,
        eid: u32,
        kind: Kind,
        topic: &str,
        t: &RosType,
        qos: &Qos,
    ) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{eid}/{}/%/{}/{}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.id,
            kind.code(),
            self.ns_mangled(),
            mangle(&self.name),
            mangle(topic),
            t.dds,
            t.hash,
            qos.keyexpr()
        )
    }
}

/// The attachment of every put, query and reply (zenoh-ext's serialisation of
/// `(i64 sequence_number, i64 source_timestamp_ns, [u8; 16] gid)`: the array's length prefix
/// is the one byte `0x10`): 33 bytes.
pub const ATTACHMENT_LEN: usize = 33;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    pub fn decode(b: &[u8]) -> Option<Attachment> {
        if b.len() != ATTACHMENT_LEN || b[16] != 16 {
            return None;
        }
        let i = |r: std::ops::Range<usize>| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[r]);
            i64::from_le_bytes(a)
        };
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..]);
        Some(Attachment {
            sequence: i(0..8),
            source_timestamp_ns: i(8..16),
            gid,
        })
    }
}

/// A 16-byte GID for an endpoint: rmw_zenoh hashes the endpoint's token (XXH3-128); nothing
/// checks it, so the bridge takes FNV-1a-128 of the same string: stable for a given token,
/// distinct across endpoints and sessions (the token holds the session id).
pub fn gid_of(token: &str) -> [u8; 16] {
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    for b in token.bytes() {
        h ^= b as u128;
        h = h.wrapping_mul(0x0000000001000000000000000000013B);
    }
    h.to_le_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> Node {
        Node {
            domain: 0,
            zid: "1f97aa00000000000000000000005667".into(),
            id: 0,
            namespace: "/robot1".into(),
            name: "sdk_talker".into(),
        }
    }

    #[test]
    fn keys_and_tokens_are_the_strings_rmw_zenoh_and_the_sdk_wrote() {
        // The data key and tokens zenoh-ros2-sdk declared on loopback (reference §2).
        assert_eq!(
            data_key(0, "/robot1/pose", &POSE_STAMPED),
            "0/robot1/pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
        assert_eq!(
            node().token(),
            "@ros2_lv/0/1f97aa00000000000000000000005667/0/0/NN/%/%robot1/sdk_talker"
        );
        assert_eq!(
            node().endpoint_token(
                0,
                Kind::Publisher,
                "/robot1/pose",
                &POSE_STAMPED,
                &Qos::DEFAULT
            ),
            "@ros2_lv/0/1f97aa00000000000000000000005667/0/0/MP/%/%robot1/sdk_talker/\
             %robot1%pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8/::,10:,:,:,,"
        );
        let root = Node {
            namespace: "/".into(),
            name: "formation_bridge".into(),
            ..node()
        };
        assert!(
            root.token().ends_with("/NN/%/%/formation_bridge"),
            "{}",
            root.token()
        );
        // design.md's QoS examples.
        assert_eq!(Qos::SENSOR.keyexpr(), "2::,5:,:,:,,");
        assert_eq!(
            Qos {
                best_effort: false,
                depth: 42
            }
            .keyexpr(),
            "::,:,:,:,,"
        );
    }

    #[test]
    fn the_attachment_is_33_bytes_with_the_gid_length_byte() {
        let a = Attachment {
            sequence: 1,
            source_timestamp_ns: 1_700_000_000_000_000_500,
            gid: [7; 16],
        };
        let b = a.encode();
        assert_eq!(&b[..8], [1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(b[16], 0x10);
        assert_eq!(Attachment::decode(&b), Some(a));
        assert_eq!(Attachment::decode(&b[..32]), None);
        let mut bad = b;
        bad[16] = 15;
        assert_eq!(Attachment::decode(&bad), None);
        assert_ne!(gid_of("a"), gid_of("b"));
    }
}
