//! The stream frame `[19][N][id₁][data₁…]…[idₙ][dataₙ…][checksum]` (Stream, opcode 148) and
//! a streaming decoder that takes bytes as they come from the port.
//!
//! N counts the bytes between the N byte and the checksum. The checksum makes the low byte of
//! the sum of **all** frame bytes, header 19 included, zero (C2 p.22, example
//! `19 5 29 2 25 13 0 163`). C1 p.14 says the header is excluded, but drivers that work on
//! real Create 1 robots include it (libcreate `src/serial_stream.cpp`, `Apocrathia/Roomba`
//! PR #3), and so does this decoder for both models.

use super::command::IdList;
use super::model::Model;
use super::packet::{self, Packet};

/// The stream frame header byte.
pub const HEADER: u8 = 19;
/// Largest possible frame: header, N = 255, checksum.
pub const MAX_FRAME: usize = 258;

mod field {
    pub const HEADER: usize = 0;
    pub const LEN: usize = 1;
    pub const PAYLOAD: usize = 2;
}

/// Why bytes are not a valid frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    #[error("frame truncated")]
    Truncated,
    #[error("first byte is not the stream header 19")]
    BadHeader,
    #[error("checksum mismatch (sum & 0xff = {0})")]
    BadChecksum(u8),
    #[error("payload is not a sequence of known packets")]
    Malformed,
    #[error("buffer too small for the frame")]
    BufferTooSmall,
}

/// Low byte of the sum of `bytes`.
pub fn sum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// Zero-copy view of one stream frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap `buffer` without checks; accessors may then panic on short buffers.
    pub const fn new_unchecked(buffer: T) -> Self {
        Frame { buffer }
    }

    /// Wrap `buffer`, checking header, length and checksum once so no accessor can panic.
    /// Bytes after the frame are allowed and ignored.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let b = buffer.as_ref();
        if b.len() < field::PAYLOAD + 1 {
            return Err(Error::Truncated);
        }
        if b[field::HEADER] != HEADER {
            return Err(Error::BadHeader);
        }
        let total = b[field::LEN] as usize + 3;
        if b.len() < total {
            return Err(Error::Truncated);
        }
        let s = sum(&b[..total]);
        if s != 0 {
            return Err(Error::BadChecksum(s));
        }
        Ok(Frame { buffer })
    }

    /// The N byte: ids plus data.
    pub fn payload_len(&self) -> usize {
        self.buffer.as_ref()[field::LEN] as usize
    }

    /// Whole frame length, header to checksum.
    pub fn total_len(&self) -> usize {
        self.payload_len() + 3
    }

    pub fn payload(&self) -> &[u8] {
        &self.buffer.as_ref()[field::PAYLOAD..field::PAYLOAD + self.payload_len()]
    }

    pub fn checksum(&self) -> u8 {
        self.buffer.as_ref()[field::PAYLOAD + self.payload_len()]
    }

    /// The frame's bytes, header to checksum.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buffer.as_ref()[..self.total_len()]
    }

    /// Check that the payload is exactly a sequence of `[id][data]` of known single packets
    /// of `model`; returns the number of packets.
    pub fn check_packets(&self, model: Model) -> Result<usize, Error> {
        let p = self.payload();
        let mut at = 0;
        let mut n = 0;
        while at < p.len() {
            let size = packet::single_size(p[at], model).ok_or(Error::Malformed)?;
            at += 1 + size;
            n += 1;
        }
        if at == p.len() && n > 0 {
            Ok(n)
        } else {
            Err(Error::Malformed)
        }
    }

    /// The packets in the frame, in order. Stops at the first unknown id (call
    /// [`Frame::check_packets`] first to know there is none).
    pub fn packets(&self, model: Model) -> Packets<'_> {
        Packets {
            payload: self.payload(),
            at: 0,
            model,
        }
    }
}

/// Iterator over the packets of a frame.
pub struct Packets<'a> {
    payload: &'a [u8],
    at: usize,
    model: Model,
}

impl<'a> Iterator for Packets<'a> {
    type Item = Packet<'a>;
    fn next(&mut self) -> Option<Packet<'a>> {
        let id = *self.payload.get(self.at)?;
        let size = packet::single_size(id, self.model)?;
        let data = self.payload.get(self.at + 1..self.at + 1 + size)?;
        self.at += 1 + size;
        Some(Packet { id, data })
    }
}

/// Builds a frame in a caller's buffer (robot side: the emulator).
pub struct FrameWriter<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl<'a> FrameWriter<'a> {
    pub fn new(buf: &'a mut [u8]) -> Result<Self, Error> {
        if buf.len() < 3 {
            return Err(Error::BufferTooSmall);
        }
        buf[0] = HEADER;
        Ok(FrameWriter { buf, at: 2 })
    }

    /// Append one packet id and its data bytes.
    pub fn push(&mut self, id: u8, data: &[u8]) -> Result<(), Error> {
        let end = self.at + 1 + data.len();
        if end + 1 > self.buf.len() || end - 2 > 255 {
            return Err(Error::BufferTooSmall);
        }
        self.buf[self.at] = id;
        self.buf[self.at + 1..end].copy_from_slice(data);
        self.at = end;
        Ok(())
    }

    /// Write N and the checksum; returns the frame length.
    pub fn finish(self) -> usize {
        self.buf[1] = (self.at - 2) as u8;
        let s = sum(&self.buf[..self.at]);
        self.buf[self.at] = 0u8.wrapping_sub(s);
        self.at + 1
    }
}

/// Decoder statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Frames that passed the checksum and structure checks.
    pub good: u64,
    /// Plausible frames (header, known first id, expected N) whose checksum failed.
    pub bad_checksum: u64,
    /// Bytes thrown away while looking for a frame (garbage, ASCII, rejected headers).
    pub skipped: u64,
}

/// Capacity of the decoder's internal buffer: room for one whole frame plus a chunk of input.
const BUF: usize = 2 * MAX_FRAME;

/// Finds stream frames in a byte stream that may contain anything else: other frames' tails,
/// unsolicited ASCII (boot banner, `bat:` lines), garbage, corrupt frames. After a bad
/// candidate it drops only the header byte and rescans, so a good frame hiding inside a bad
/// candidate is still found. Fixed memory, no allocation.
pub struct StreamDecoder {
    model: Model,
    expected: Option<IdList>,
    expected_len: Option<u8>,
    buf: [u8; BUF],
    len: usize,
    counters: Counters,
}

impl StreamDecoder {
    /// Accept any frame made of known packets of `model`.
    pub fn new(model: Model) -> Self {
        StreamDecoder {
            model,
            expected: None,
            expected_len: None,
            buf: [0; BUF],
            len: 0,
            counters: Counters::default(),
        }
    }

    /// Accept only frames carrying exactly `ids`, in order (what was asked for with Stream),
    /// as libcreate does with its expected N; this makes false frames in garbage vanishingly
    /// rare. Returns `None` if an id is unknown to `model` or the frame would not fit N.
    pub fn expecting(model: Model, ids: &[u8]) -> Option<Self> {
        let n: usize = ids
            .iter()
            .map(|&i| packet::single_size(i, model).map(|s| s + 1))
            .sum::<Option<usize>>()?;
        let mut d = StreamDecoder::new(model);
        d.expected = Some(IdList::new(ids)?);
        d.expected_len = Some(u8::try_from(n).ok()?);
        Some(d)
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Forget buffered bytes (after reopening the port); counters are kept.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Feed bytes; `on_frame` is called for every good frame, in order.
    pub fn push(&mut self, mut input: &[u8], mut on_frame: impl FnMut(Frame<&[u8]>)) {
        while !input.is_empty() {
            let take = (BUF - self.len).min(input.len());
            self.buf[self.len..self.len + take].copy_from_slice(&input[..take]);
            self.len += take;
            input = &input[take..];
            self.scan(&mut on_frame);
        }
    }

    fn scan(&mut self, on_frame: &mut impl FnMut(Frame<&[u8]>)) {
        let mut start = 0;
        loop {
            match self.buf[start..self.len].iter().position(|&b| b == HEADER) {
                None => {
                    self.counters.skipped += (self.len - start) as u64;
                    start = self.len;
                    break;
                }
                Some(p) => {
                    self.counters.skipped += p as u64;
                    start += p;
                }
            }
            let avail = self.len - start;
            if avail < 3 {
                break;
            }
            let n = self.buf[start + 1];
            let first = self.buf[start + 2];
            let plausible = match (self.expected_len, &self.expected) {
                (Some(en), Some(ids)) => n == en && ids.as_slice().first() == Some(&first),
                _ => n >= 2 && packet::single_size(first, self.model).is_some(),
            };
            if !plausible {
                self.counters.skipped += 1;
                start += 1;
                continue;
            }
            let total = n as usize + 3;
            if avail < total {
                break;
            }
            let bytes = &self.buf[start..start + total];
            if sum(bytes) != 0 {
                self.counters.bad_checksum += 1;
                self.counters.skipped += 1;
                start += 1;
                continue;
            }
            let frame = Frame::new_unchecked(bytes);
            let ok = frame.check_packets(self.model).is_ok()
                && self.expected.as_ref().is_none_or(|ids| {
                    frame
                        .packets(self.model)
                        .map(|p| p.id)
                        .eq(ids.as_slice().iter().copied())
                });
            if !ok {
                self.counters.skipped += 1;
                start += 1;
                continue;
            }
            self.counters.good += 1;
            on_frame(frame);
            start += total;
        }
        self.buf.copy_within(start..self.len, 0);
        self.len -= start;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    macro_rules! capture {
        ($f:literal) => {
            include_bytes!(concat!("../../tests/data/oi/", $f))
        };
    }

    /// The 15 ids CleanIt streams (`drivers/src/roomba/serial_stream.rs`), captures B and C.
    const CLEANIT_IDS: [u8; 15] = [13, 21, 22, 24, 25, 26, 35, 39, 40, 41, 42, 43, 44, 45, 58];

    fn frames(d: &mut StreamDecoder, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        d.push(bytes, |f| out.push(f.as_bytes().to_vec()));
        out
    }

    #[test]
    fn spec_example_frame_decodes() {
        // C2 p.22 / capture E1: 19 5 29 2 25 13 0 163 → cliff FL signal 537, virtual wall 0.
        let e1 = capture!("cleanit_E1_frame_29_13_sum256.bin");
        let f = Frame::new_checked(&e1[..]).unwrap();
        assert_eq!(f.payload_len(), 5);
        assert_eq!(f.checksum(), 163);
        assert_eq!(f.check_packets(Model::Create2), Ok(2));
        let p: Vec<_> = f
            .packets(Model::Create2)
            .map(|p| (p.id, p.value()))
            .collect();
        assert_eq!(p, [(29, 537), (13, 0)]);
    }

    #[test]
    fn capture_e2_sum_512_is_valid() {
        let e2 = capture!("cleanit_E2_frame_29_13_sum512.bin");
        let f = Frame::new_checked(&e2[..]).unwrap();
        let p: Vec<_> = f
            .packets(Model::Create2)
            .map(|p| (p.id, p.value()))
            .collect();
        assert_eq!(p, [(29, 2519), (13, 0)]);
    }

    #[test]
    fn header_excluding_checksum_of_c1_text_is_rejected() {
        // C1 p.14 prints checksum 182 (header excluded); real robots include the header.
        let c1 = [19, 5, 29, 2, 25, 13, 0, 182];
        assert_eq!(
            Frame::new_checked(&c1[..]).unwrap_err(),
            Error::BadChecksum(19)
        );
    }

    #[test]
    fn writer_emits_spec_example() {
        let mut buf = [0xa5u8; 16];
        let mut w = FrameWriter::new(&mut buf).unwrap();
        w.push(29, &537u16.to_be_bytes()).unwrap();
        w.push(13, &[0]).unwrap();
        let n = w.finish();
        assert_eq!(&buf[..n], capture!("cleanit_E1_frame_29_13_sum256.bin"));
        assert_eq!(buf[n], 0xa5);
    }

    #[test]
    fn capture_a_window_yields_the_one_whole_frame() {
        let a = capture!("cleanit_A_stream_29_13_window.bin");
        let mut d = StreamDecoder::new(Model::Create2);
        let f = frames(&mut d, a);
        assert_eq!(f, [capture!("cleanit_E1_frame_29_13_sum256.bin").to_vec()]);
        // 3 bytes of an earlier frame's tail skipped; the truncated 4 bytes kept for later.
        assert_eq!(
            d.counters(),
            Counters {
                good: 1,
                bad_checksum: 0,
                skipped: 3
            }
        );
        // The rest of that next frame arrives: 19 5 29 4 x 13 0 cks.
        let rest = [0x00, 13, 0];
        let cks = 0u8.wrapping_sub(sum(&[19, 5, 29, 4, 0, 13, 0]));
        let mut tail = rest.to_vec();
        tail.push(cks);
        let f = frames(&mut d, &tail);
        assert_eq!(f.len(), 1);
        let fr = Frame::new_checked(&f[0][..]).unwrap();
        assert_eq!(fr.packets(Model::Create2).next().unwrap().value(), 1024);
    }

    #[test]
    fn capture_b_good_stream_decodes_every_field() {
        let b = capture!("cleanit_B_stream_15pkt_good.bin");
        for mut d in [
            StreamDecoder::new(Model::Create2),
            StreamDecoder::expecting(Model::Create2, &CLEANIT_IDS).unwrap(),
        ] {
            let f = frames(&mut d, b);
            assert_eq!(f.len(), 1);
            let fr = Frame::new_checked(&f[0][..]).unwrap();
            assert_eq!(fr.payload_len(), 39);
            assert_eq!(fr.checksum(), 206);
            let v: Vec<_> = fr
                .packets(Model::Create2)
                .map(|p| (p.id, p.value()))
                .collect();
            assert_eq!(
                v,
                [
                    (13, 0),
                    (21, 0),
                    (22, 15776),
                    (24, 20),
                    (25, 1890),
                    (26, 2068),
                    (35, 3),
                    (39, 0),
                    (40, 0),
                    (41, 0),
                    (42, 0),
                    (43, 2813),
                    (44, 2409),
                    (45, 0),
                    (58, 0)
                ]
            );
            // 4 tail bytes skipped; the truncated next frame (38 bytes) is still buffered.
            assert_eq!(
                d.counters(),
                Counters {
                    good: 1,
                    bad_checksum: 0,
                    skipped: 4
                }
            );
            assert_eq!(d.len, 38);
        }
    }

    #[test]
    fn capture_c_corrupt_frame_is_rejected_and_counted() {
        let c = capture!("cleanit_C_stream_15pkt_corrupt.bin");
        let mut d = StreamDecoder::new(Model::Create2);
        assert!(frames(&mut d, c).is_empty());
        let k = d.counters();
        assert_eq!((k.good, k.bad_checksum), (0, 1));
        // Everything before the truncated frame at offset 70 (26 tail bytes, the rejected
        // header, and its 43 payload bytes rescanned as non-frame); the 14 bytes at 70 wait.
        assert_eq!(k.skipped, 70);
        assert_eq!(d.len, 14);
        // Resynchronises: a good frame after it is found.
        let b = capture!("cleanit_B_stream_15pkt_good.bin");
        assert_eq!(frames(&mut d, &b[4..46]).len(), 1);
    }

    #[test]
    fn capture_d_query_reply_is_not_taken_for_a_frame() {
        // D is a misaligned 142 100 reply, no stream: the decoder must find no frame.
        let dd = capture!("cleanit_D_query100_misaligned80.bin");
        let mut d = StreamDecoder::new(Model::Create2);
        assert!(frames(&mut d, dd).is_empty());
    }

    #[test]
    fn stream_resyncs_after_ascii_banner() {
        let mut d = StreamDecoder::new(Model::Create1);
        let mut bytes = b"bat:   min 3  sec 21  mV 15558  mA 1491  deg-C 24\r\n".to_vec();
        bytes.extend_from_slice(capture!("cleanit_E1_frame_29_13_sum256.bin"));
        bytes.extend_from_slice(b"Soft reset!\n");
        bytes.extend_from_slice(capture!("cleanit_E2_frame_29_13_sum512.bin"));
        let f = frames(&mut d, &bytes);
        assert_eq!(f.len(), 2);
    }

    fn arb_frame() -> impl Strategy<Value = Vec<u8>> {
        // A frame of 1–10 random known Create 2 packets with random data.
        proptest::collection::vec((7u8..=58, any::<[u8; 2]>()), 1..10).prop_map(|ps| {
            let mut buf = [0u8; MAX_FRAME];
            let mut w = FrameWriter::new(&mut buf).unwrap();
            for (id, data) in ps {
                let n = packet::single_size(id, Model::Create2).unwrap();
                w.push(id, &data[..n]).unwrap();
            }
            let n = w.finish();
            buf[..n].to_vec()
        })
    }

    proptest! {
        #[test]
        fn byte_soup_never_panics(soup in proptest::collection::vec(any::<u8>(), 0..2000),
                                  chunk in 1usize..600) {
            for mut d in [StreamDecoder::new(Model::Create1), StreamDecoder::new(Model::Create2)] {
                for c in soup.chunks(chunk) {
                    d.push(c, |f| { let _ = f.check_packets(Model::Create2); });
                }
                let k = d.counters();
                prop_assert!(k.skipped <= soup.len() as u64);
            }
        }

        #[test]
        fn every_frame_inserted_into_soup_is_recovered(
            soups in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 1..8),
            ids in proptest::collection::vec(7u8..=58, 1..12),
            datas in proptest::collection::vec(any::<[u8; 2]>(), 8),
            chunk in 1usize..400,
        ) {
            // The same id list in every frame (as a real stream), random data per frame, and
            // a decoder that knows the list, as the driver's does.
            let mut stream = Vec::new();
            let mut inserted = Vec::new();
            for (k, soup) in soups.iter().enumerate() {
                stream.extend_from_slice(soup);
                let mut buf = [0u8; MAX_FRAME];
                let mut w = FrameWriter::new(&mut buf).unwrap();
                for &id in &ids {
                    let n = packet::single_size(id, Model::Create2).unwrap();
                    w.push(id, &datas[k][..n]).unwrap();
                }
                let n = w.finish();
                inserted.push(buf[..n].to_vec());
                stream.extend_from_slice(&buf[..n]);
            }
            let mut d = StreamDecoder::expecting(Model::Create2, &ids).unwrap();
            let mut got = Vec::new();
            for c in stream.chunks(chunk) {
                d.push(c, |f| got.push(f.as_bytes().to_vec()));
            }
            // Each inserted frame comes out, in order (a false frame from the soup could in
            // principle be extra, so check the subsequence).
            let mut it = got.iter();
            for f in &inserted {
                prop_assert!(it.any(|g| g == f), "frame {:?} not recovered", f);
            }
        }

        #[test]
        fn back_to_back_frames_all_decode(fs in proptest::collection::vec(arb_frame(), 1..20)) {
            let stream: Vec<u8> = fs.concat();
            let mut d = StreamDecoder::new(Model::Create2);
            let mut got = Vec::new();
            d.push(&stream, |f| got.push(f.as_bytes().to_vec()));
            prop_assert_eq!(got, fs);
            prop_assert_eq!(d.counters().skipped, 0);
        }
    }
}
