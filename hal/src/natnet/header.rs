//! The 4-byte header every NatNet datagram starts with (PacketClient.cpp 4.1
//! `UnpackPacketHeader`): `u16 iMessage`, `u16 nDataBytes`, then `nDataBytes` of payload.

use super::Error;
use super::reader::Writer;

mod field {
    use std::ops::Range;
    pub const MESSAGE: Range<usize> = 0..2;
    pub const LENGTH: Range<usize> = 2..4;
    pub const PAYLOAD: usize = 4;
}

/// Message ids 0–14 and 100 (NatNetTypes.h 3.1 and 4.3; 100 as captured on the wire, §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageId {
    Connect,
    ServerInfo,
    Request,
    Response,
    RequestModelDef,
    ModelDef,
    RequestFrameOfData,
    FrameOfData,
    MessageString,
    Disconnect,
    KeepAlive,
    DisconnectByTimeout,
    EchoRequest,
    EchoResponse,
    Discovery,
    UnrecognizedRequest,
    Unknown(u16),
}

impl From<u16> for MessageId {
    fn from(v: u16) -> Self {
        use MessageId::*;
        match v {
            0 => Connect,
            1 => ServerInfo,
            2 => Request,
            3 => Response,
            4 => RequestModelDef,
            5 => ModelDef,
            6 => RequestFrameOfData,
            7 => FrameOfData,
            8 => MessageString,
            9 => Disconnect,
            10 => KeepAlive,
            11 => DisconnectByTimeout,
            12 => EchoRequest,
            13 => EchoResponse,
            14 => Discovery,
            100 => UnrecognizedRequest,
            other => Unknown(other),
        }
    }
}

impl From<MessageId> for u16 {
    fn from(m: MessageId) -> u16 {
        use MessageId::*;
        match m {
            Connect => 0,
            ServerInfo => 1,
            Request => 2,
            Response => 3,
            RequestModelDef => 4,
            ModelDef => 5,
            RequestFrameOfData => 6,
            FrameOfData => 7,
            MessageString => 8,
            Disconnect => 9,
            KeepAlive => 10,
            DisconnectByTimeout => 11,
            EchoRequest => 12,
            EchoResponse => 13,
            Discovery => 14,
            UnrecognizedRequest => 100,
            Unknown(v) => v,
        }
    }
}

/// A zero-copy view of one datagram. After [`Packet::new_checked`] the payload slice is in
/// bounds. Bytes after `4 + nDataBytes` are tolerated and reported by [`Packet::trailing`]
/// (NatNet's Python sample appends a NUL to every request, §2 quirk).
#[derive(Debug, Clone, Copy)]
pub struct Packet<T: AsRef<[u8]>> {
    buf: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    pub fn new_checked(buf: T) -> Result<Self, Error> {
        let b = buf.as_ref();
        if b.len() < field::PAYLOAD {
            return Err(Error::Truncated(b.len()));
        }
        let declared = u16::from_le_bytes([b[2], b[3]]) as usize;
        let actual = b.len() - field::PAYLOAD;
        if declared > actual {
            return Err(Error::Length { declared, actual });
        }
        Ok(Packet { buf })
    }

    pub fn message(&self) -> MessageId {
        let b = &self.buf.as_ref()[field::MESSAGE];
        MessageId::from(u16::from_le_bytes([b[0], b[1]]))
    }

    /// `nDataBytes`.
    pub fn payload_len(&self) -> usize {
        let b = &self.buf.as_ref()[field::LENGTH];
        u16::from_le_bytes([b[0], b[1]]) as usize
    }

    pub fn payload(&self) -> &[u8] {
        &self.buf.as_ref()[field::PAYLOAD..field::PAYLOAD + self.payload_len()]
    }

    /// Bytes after the declared payload (0 for every real capture).
    pub fn trailing(&self) -> usize {
        self.buf.as_ref().len() - field::PAYLOAD - self.payload_len()
    }
}

impl<'a> Packet<&'a [u8]> {
    /// The payload, borrowed for as long as the underlying bytes.
    pub fn into_payload(self) -> &'a [u8] {
        let n = self.payload_len();
        &self.buf[field::PAYLOAD..field::PAYLOAD + n]
    }
}

/// Emit a whole packet whose payload is written by `body` into the buffer after the header;
/// `nDataBytes` is patched in afterwards. Returns the datagram length.
pub(crate) fn emit_with(
    buf: &mut [u8],
    message: MessageId,
    body: impl FnOnce(&mut Writer<'_>) -> Result<(), Error>,
) -> Result<usize, Error> {
    let mut w = Writer::new(buf);
    w.u16(message.into())?;
    w.u16(0)?;
    body(&mut w)?;
    let len = w.pos();
    let n = u16::try_from(len - field::PAYLOAD).map_err(|_| Error::BufferTooSmall)?;
    buf[field::LENGTH].copy_from_slice(&n.to_le_bytes());
    Ok(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_id_round_trips() {
        for v in (0..=14).chain([100, 55]) {
            assert_eq!(u16::from(MessageId::from(v)), v);
        }
        assert_eq!(MessageId::from(100), MessageId::UnrecognizedRequest);
        assert_eq!(MessageId::from(0x100), MessageId::Unknown(256));
    }

    #[test]
    fn header_length_is_checked_once() {
        assert!(matches!(
            Packet::new_checked(&[7u8, 0, 1][..]),
            Err(Error::Truncated(3))
        ));
        assert!(matches!(
            Packet::new_checked(&[7u8, 0, 2, 0, 9][..]),
            Err(Error::Length {
                declared: 2,
                actual: 1
            })
        ));
        // The Python sample's 5-byte keep-alive: nDataBytes 0 plus a NUL.
        let p = Packet::new_checked(&[10u8, 0, 0, 0, 0][..]).unwrap();
        assert_eq!(p.message(), MessageId::KeepAlive);
        assert_eq!((p.payload(), p.trailing()), (&[][..], 1));
    }

    #[test]
    fn emit_patches_the_length() {
        let mut buf = [0xAAu8; 16];
        let n = emit_with(&mut buf, MessageId::Request, |w| w.cstr(b"FrameRate")).unwrap();
        // Golden: natnet3.0_request_FrameRate_from_pcap.bin.
        let golden = crate::natnet::capture("natnet3.0_request_FrameRate_from_pcap.bin");
        assert_eq!(&buf[..n], &golden[..]);
        assert_eq!(buf[n], 0xAA);
    }
}
