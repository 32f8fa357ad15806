//! Classic CDR, little-endian, as rmw_zenoh puts it on the wire (through Fast-CDR): the 4-byte
//! encapsulation header `00 01 00 00` (CDR_LE), then the fields in order, each primitive aligned
//! to its own size counted from the byte after the header; a string is a `u32` length that
//! counts its terminating NUL, its bytes and the NUL; a sequence is a `u32` count, then its
//! elements. Sources: OMG CDR (CORBA 3.0 §15.3, "Common Data Representation"), rmw_zenoh
//! `docs/design.md` ("Payload"), the measured 76-byte PoseStamped in
//! shared/reference/ros2-zenoh.md §2 (the golden bytes of the tests below).
//!
//! The messages are the few the bridge speaks; the reader refuses, never panics on, whatever
//! arrives from the network (truncated, over-long, not UTF-8, trailing garbage is tolerated as
//! Fast-CDR does: a reader reads what it needs).

/// The encapsulation header of little-endian classic CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Largest string or sequence the reader takes (a `frame_id`, a goal): anything longer is
/// refused before any allocation.
const MAX_LEN: usize = 4096;

/// Builds one CDR payload.
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Writer::new()
    }
}

impl Writer {
    pub fn new() -> Writer {
        Writer::with_buffer(Vec::with_capacity(256))
    }

    /// Reuse `buf` (cleared): no allocation once it is large enough.
    pub fn with_buffer(mut buf: Vec<u8>) -> Writer {
        buf.clear();
        buf.extend_from_slice(&CDR_LE);
        Writer { buf }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A sequence's element count.
    pub fn count(&mut self, n: usize) {
        self.u32(n as u32);
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CdrError {
    /// Not `00 01 00 00` (big-endian or XCDR2 payloads are not what rmw_zenoh sends).
    Header,
    /// Ends before the field at this offset.
    Truncated(usize),
    /// A string or sequence longer than the reader takes.
    TooLong(usize),
    /// A string that is not UTF-8 or lacks its NUL.
    BadString,
}

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CdrError::Header => write!(f, "not a little-endian CDR payload (header 00 01 00 00)"),
            CdrError::Truncated(at) => write!(f, "truncated at byte {at}"),
            CdrError::TooLong(n) => write!(f, "a string or sequence of {n} (at most {MAX_LEN})"),
            CdrError::BadString => write!(f, "a string that is not NUL-terminated UTF-8"),
        }
    }
}

/// Reads one CDR payload.
pub struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(b: &'a [u8]) -> Result<Reader<'a>, CdrError> {
        // The second byte is the representation (1 = CDR_LE); the options are ignored.
        if b.len() < 4 || b[0] != 0 || b[1] != 1 {
            return Err(CdrError::Header);
        }
        Ok(Reader { b, at: 4 })
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], CdrError> {
        let pad = (align - (self.at - 4) % align) % align;
        let start = self.at + pad;
        let end = start.checked_add(n).ok_or(CdrError::Truncated(self.at))?;
        let s = self.b.get(start..end).ok_or(CdrError::Truncated(self.at))?;
        self.at = end;
        Ok(s)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, 1)?[0])
    }
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        let s = self.take(4, 4)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(self.u32()? as i32)
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        let s = self.take(8, 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(f64::from_le_bytes(a))
    }
    pub fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()? as usize;
        if n > MAX_LEN {
            return Err(CdrError::TooLong(n));
        }
        if n == 0 {
            // Some writers send an empty string as length 0.
            return Ok(String::new());
        }
        let s = self.take(n, 1)?;
        let (body, nul) = s.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::BadString);
        }
        std::str::from_utf8(body)
            .map(str::to_string)
            .map_err(|_| CdrError::BadString)
    }
    pub fn count(&mut self) -> Result<usize, CdrError> {
        let n = self.u32()? as usize;
        if n > MAX_LEN {
            return Err(CdrError::TooLong(n));
        }
        Ok(n)
    }
}

/// `std_msgs/msg/Header`: `builtin_interfaces/Time stamp` (int32 sec, uint32 nanosec), `string frame_id`.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
}

impl Header {
    /// A header stamped `unix_ns` (ns since the Unix epoch).
    pub fn at(unix_ns: u64, frame_id: &str) -> Header {
        Header {
            sec: (unix_ns / 1_000_000_000) as i32,
            nanosec: (unix_ns % 1_000_000_000) as u32,
            frame_id: frame_id.to_string(),
        }
    }
    fn write(&self, w: &mut Writer) {
        w.i32(self.sec);
        w.u32(self.nanosec);
        w.string(&self.frame_id);
    }
    fn read(r: &mut Reader) -> Result<Header, CdrError> {
        Ok(Header {
            sec: r.i32()?,
            nanosec: r.u32()?,
            frame_id: r.string()?,
        })
    }
}

/// `geometry_msgs/msg/Pose`: position (x, y, z), orientation (x, y, z, w), all float64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl Pose {
    /// A floor pose (x, y, heading θ rad) at z = 0: the rotation about +z by θ.
    pub fn planar(x: f64, y: f64, theta: f64) -> Pose {
        let (s, c) = (theta / 2.0).sin_cos();
        Pose {
            position: [x, y, 0.0],
            orientation: [0.0, 0.0, s, c],
        }
    }
    /// The heading (yaw about +z, rad) of the orientation.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
    fn write(&self, w: &mut Writer) {
        for v in self.position.iter().chain(&self.orientation) {
            w.f64(*v);
        }
    }
    fn read(r: &mut Reader) -> Result<Pose, CdrError> {
        let mut p = Pose {
            position: [0.0; 3],
            orientation: [0.0; 4],
        };
        for v in p.position.iter_mut().chain(p.orientation.iter_mut()) {
            *v = r.f64()?;
        }
        Ok(p)
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

impl PoseStamped {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.write(&mut w);
        w.finish()
    }
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        self.pose.write(w);
    }
    fn read(r: &mut Reader) -> Result<PoseStamped, CdrError> {
        Ok(PoseStamped {
            header: Header::read(r)?,
            pose: Pose::read(r)?,
        })
    }
    pub fn decode(b: &[u8]) -> Result<PoseStamped, CdrError> {
        PoseStamped::read(&mut Reader::new(b)?)
    }
}

/// `nav_msgs/msg/Odometry`: header, child_frame_id, pose with covariance (`float64[36]`), twist
/// (linear xyz, angular xyz) with covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
    pub pose_covariance: [f64; 36],
    pub linear: [f64; 3],
    pub angular: [f64; 3],
    pub twist_covariance: [f64; 36],
}

impl Odometry {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.header.write(&mut w);
        w.string(&self.child_frame_id);
        self.pose.write(&mut w);
        for v in self.pose_covariance {
            w.f64(v);
        }
        for v in self.linear.iter().chain(&self.angular) {
            w.f64(*v);
        }
        for v in self.twist_covariance {
            w.f64(v);
        }
        w.finish()
    }
}

/// One `geometry_msgs/msg/TransformStamped`: header, child_frame_id, translation, rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
}

/// `tf2_msgs/msg/TFMessage`: `TransformStamped[] transforms`.
pub fn encode_tf(transforms: &[Transform]) -> Vec<u8> {
    let mut w = Writer::new();
    w.count(transforms.len());
    for t in transforms {
        t.header.write(&mut w);
        w.string(&t.child_frame_id);
        t.pose.write(&mut w);
    }
    w.finish()
}

/// One `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// OK 0, WARN 1, ERROR 2, STALE 3.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<(String, String)>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`: header, `DiagnosticStatus[] status`.
pub fn encode_diagnostics(header: &Header, status: &[Status]) -> Vec<u8> {
    let mut w = Writer::new();
    header.write(&mut w);
    w.count(status.len());
    for s in status {
        w.u8(s.level);
        w.string(&s.name);
        w.string(&s.message);
        w.string(&s.hardware_id);
        w.count(s.values.len());
        for (k, v) in &s.values {
            w.string(k);
            w.string(v);
        }
    }
    w.finish()
}

/// `nav_msgs/msg/Path`: header, `geometry_msgs/PoseStamped[] poses`.
pub fn encode_path(header: &Header, poses: &[PoseStamped]) -> Vec<u8> {
    let mut w = Writer::new();
    header.write(&mut w);
    w.count(poses.len());
    for p in poses {
        p.write(&mut w);
    }
    w.finish()
}

/// `std_srvs/srv/Trigger` request: no fields, so rosidl adds
/// `uint8 structure_needs_at_least_one_member`: `00 01 00 00 00`.
pub fn decode_trigger_request(b: &[u8]) -> Result<(), CdrError> {
    Reader::new(b)?.u8().map(|_| ())
}

/// `std_srvs/srv/Trigger` response: `bool success`, `string message`.
pub fn encode_trigger_response(success: bool, message: &str) -> Vec<u8> {
    let mut w = Writer::new();
    w.bool(success);
    w.string(message);
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// The 76 bytes zenoh-ros2-sdk (rosbags' CDR) published for PoseStamped(sec 1700000000,
    /// nanosec 500, "map", x 1, y 2, qw 1), as sniffed on loopback (reference §2).
    const POSE_GOLDEN: &str = "00010000 00f15365 f4010000 04000000 6d617000
        000000000000f03f 0000000000000040 0000000000000000
        0000000000000000 0000000000000000 0000000000000000 000000000000f03f";

    fn golden_pose() -> PoseStamped {
        PoseStamped {
            header: Header {
                sec: 1_700_000_000,
                nanosec: 500,
                frame_id: "map".into(),
            },
            pose: Pose {
                position: [1.0, 2.0, 0.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
            },
        }
    }

    #[test]
    fn a_pose_stamped_is_the_76_bytes_another_implementation_sent() {
        let b = golden_pose().encode();
        assert_eq!(b, hex(POSE_GOLDEN));
        assert_eq!(b.len(), 76);
        assert_eq!(PoseStamped::decode(&b).unwrap(), golden_pose());
    }

    #[test]
    fn strings_that_do_not_end_on_eight_bytes_pad_before_the_next_double() {
        let mut p = golden_pose();
        p.header.frame_id = "robot1/base_link".into();
        let b = p.encode();
        // 4 header + 8 stamp + 4 length + 17 bytes = 33 → the first double at 36 + 4 = 40.
        assert_eq!(&b[16..33], b"robot1/base_link\0");
        assert_eq!(&b[33..36], [0, 0, 0]);
        assert_eq!(&b[36..44], 1.0f64.to_le_bytes());
        assert_eq!(PoseStamped::decode(&b).unwrap(), p);
    }

    #[test]
    fn a_trigger_is_one_byte_each_way() {
        assert_eq!(decode_trigger_request(&hex("00010000 00")), Ok(()));
        assert_eq!(
            encode_trigger_response(true, "ok"),
            hex("00010000 01 000000 03000000 6f6b00")
        );
    }

    #[test]
    fn a_tf_message_odometry_path_and_diagnostics_lay_out_as_cdr() {
        let h = Header::at(1_700_000_000_000_000_500, "map");
        let tf = encode_tf(&[Transform {
            header: h.clone(),
            child_frame_id: "robot1/base_link".into(),
            pose: Pose::planar(1.0, 2.0, 0.0),
        }]);
        // count 1, then the TransformStamped from the first aligned word.
        assert_eq!(&tf[..8], hex("00010000 01000000"));
        assert_eq!(&tf[8..12], 1_700_000_000i32.to_le_bytes());
        // 45 bytes to the end of the child frame (41 after the header): 7 bytes of padding.
        assert_eq!(tf.len(), 4 + 4 + 8 + 8 + 4 + 17 + 7 + 56);
        let odom = Odometry {
            header: h.clone(),
            child_frame_id: "robot1/base_link".into(),
            pose: Pose::planar(0.0, 0.0, 0.0),
            pose_covariance: [0.0; 36],
            linear: [0.5, 0.0, 0.0],
            angular: [0.0, 0.0, 0.1],
            twist_covariance: [0.0; 36],
        };
        let b = odom.encode();
        // header 20 (4+8+4+4 "map\0") + string 4+17 → 45, pad to 48 (44 after the header).
        assert_eq!(b.len(), 4 + 16 + 4 + 17 + 3 + (7 + 36 + 6 + 36) * 8);
        let d = encode_diagnostics(
            &h,
            &[Status {
                level: 1,
                name: "a".into(),
                message: "b".into(),
                hardware_id: "c".into(),
                values: vec![("k".into(), "v".into())],
            }],
        );
        assert_eq!(
            &d[20..],
            hex(
                "01000000 01 000000 02000000 6100 0000 02000000 6200 0000 02000000 6300 0000
                 01000000 02000000 6b00 0000 02000000 7600"
            )
        );
        let p = encode_path(&h, &[golden_pose(), golden_pose()]);
        assert_eq!(&p[20..24], 2u32.to_le_bytes());
        // The first PoseStamped's stamp right after the count; its doubles pad to 8 (after the
        // header: 36 → 40), so the element is laid out afresh, not copied: 76 + 96 bytes.
        assert_eq!(&p[24..28], 1_700_000_000i32.to_le_bytes());
        assert_eq!(&p[40..44], [0; 4]);
        assert_eq!(&p[44..52], 1.0f64.to_le_bytes());
        assert_eq!(p.len(), 172);
    }

    #[test]
    fn damaged_payloads_are_refused_not_panicked_on() {
        let good = golden_pose().encode();
        for n in 0..good.len() {
            assert!(PoseStamped::decode(&good[..n]).is_err(), "{n} bytes taken");
        }
        let mut big_endian = good.clone();
        big_endian[1] = 0;
        assert_eq!(PoseStamped::decode(&big_endian), Err(CdrError::Header));
        let mut huge = good.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            PoseStamped::decode(&huge),
            Err(CdrError::TooLong(u32::MAX as usize))
        );
        let mut no_nul = good.clone();
        no_nul[19] = b'x';
        assert_eq!(PoseStamped::decode(&no_nul), Err(CdrError::BadString));
        assert!(decode_trigger_request(&[0, 1, 0, 0]).is_err());
    }

    #[test]
    fn a_planar_pose_turns_about_z_and_its_yaw_comes_back() {
        for th in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let p = Pose::planar(0.0, 0.0, th);
            assert!((p.yaw() - th).abs() < 1e-12, "{th}");
        }
    }
}
