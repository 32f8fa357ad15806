//! The small command-channel messages (NatNetTypes.h message ids; PacketClient.cpp):
//! NAT_REQUEST (a NUL-terminated command string), NAT_RESPONSE (a 4-byte value or a string),
//! NAT_REQUEST_MODELDEF and NAT_KEEPALIVE (empty), NAT_ECHOREQUEST (u64 client stamp) and
//! NAT_ECHORESPONSE (u64 echoed stamp, u64 server tick count).

use super::Error;
use super::header::{MessageId, Packet, emit_with};
use super::reader::Reader;
use super::sender::expect;

/// A request with an empty payload: NAT_REQUEST_MODELDEF, NAT_KEEPALIVE,
/// NAT_REQUEST_FRAMEOFDATA or NAT_DISCONNECT. PacketClient 4.1 sends the keep-alive as exactly
/// 4 bytes; so do we.
pub fn emit_empty(message: MessageId, buf: &mut [u8]) -> Result<usize, Error> {
    emit_with(buf, message, |_| Ok(()))
}

/// NAT_REQUEST with `command` (e.g. `"FrameRate"`, `"Bitstream,4.1"`), NUL included in nDataBytes.
pub fn emit_request(command: &str, buf: &mut [u8]) -> Result<usize, Error> {
    if command.as_bytes().contains(&0) {
        return Err(Error::Unterminated(0));
    }
    emit_with(buf, MessageId::Request, |w| w.cstr(command.as_bytes()))
}

/// The command string of a NAT_REQUEST: the bytes before the first NUL (NatNetLib's
/// `"service20,-1,"` carries opaque bytes before its NUL; they are returned as they are).
pub fn parse_request(packet: Packet<&[u8]>) -> Result<&[u8], Error> {
    expect(&packet, MessageId::Request)?;
    Reader::new(packet.into_payload()).cstr()
}

/// NAT_RESPONSE: a 4-byte payload is a value (int or f32 by context), anything else a string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Response<'a> {
    Value([u8; 4]),
    Text(&'a [u8]),
}

impl<'a> Response<'a> {
    pub fn parse(packet: Packet<&'a [u8]>) -> Result<Self, Error> {
        expect(&packet, MessageId::Response)?;
        let p = packet.into_payload();
        match p {
            [a, b, c, d] => Ok(Response::Value([*a, *b, *c, *d])),
            _ => Ok(Response::Text(p.split(|&b| b == 0).next().unwrap_or(p))),
        }
    }

    pub fn as_f32(&self) -> Option<f32> {
        match self {
            Response::Value(b) => Some(f32::from_le_bytes(*b)),
            Response::Text(_) => None,
        }
    }

    pub fn as_i32(&self) -> Option<i32> {
        match self {
            Response::Value(b) => Some(i32::from_le_bytes(*b)),
            Response::Text(_) => None,
        }
    }

    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, Error> {
        emit_with(buf, MessageId::Response, |w| match self {
            Response::Value(b) => w.bytes(b),
            Response::Text(t) => w.cstr(t),
        })
    }
}

/// NAT_RESPONSE carrying `text` with no terminating NUL: the form OptiTrack's NatNetClient.py
/// (natnetsdk 4.1.1, `__unpack_bitstream_info`) parses for the `"Bitstream"` reply, since it
/// int-parses everything after the last `.` (a NUL there raises). [`Response::parse`] reads
/// both forms. `text` must not be 4 bytes long (that length means a value).
pub fn emit_bare_text_response(text: &[u8], buf: &mut [u8]) -> Result<usize, Error> {
    if text.len() == 4 || text.contains(&0) {
        return Err(Error::Unterminated(0));
    }
    emit_with(buf, MessageId::Response, |w| w.bytes(text))
}

/// NAT_ECHOREQUEST: the client's timestamp, echoed back by the server.
pub fn emit_echo_request(client_stamp: u64, buf: &mut [u8]) -> Result<usize, Error> {
    emit_with(buf, MessageId::EchoRequest, |w| w.u64(client_stamp))
}

pub fn parse_echo_request(packet: Packet<&[u8]>) -> Result<u64, Error> {
    expect(&packet, MessageId::EchoRequest)?;
    let mut r = Reader::new(packet.into_payload());
    let v = r.u64()?;
    done(&r)?;
    Ok(v)
}

/// NAT_ECHORESPONSE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EchoResponse {
    /// The client stamp from the request.
    pub request_stamp: u64,
    /// The server's high-resolution tick count when it answered.
    pub server_ticks: u64,
}

impl EchoResponse {
    pub fn parse(packet: Packet<&[u8]>) -> Result<Self, Error> {
        expect(&packet, MessageId::EchoResponse)?;
        let mut r = Reader::new(packet.into_payload());
        let e = EchoResponse {
            request_stamp: r.u64()?,
            server_ticks: r.u64()?,
        };
        done(&r)?;
        Ok(e)
    }

    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, Error> {
        emit_with(buf, MessageId::EchoResponse, |w| {
            w.u64(self.request_stamp)?;
            w.u64(self.server_ticks)
        })
    }
}

fn done(r: &Reader<'_>) -> Result<(), Error> {
    match r.remaining() {
        0 => Ok(()),
        n => Err(Error::Trailing(n)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::capture;

    fn packet(b: &[u8]) -> Packet<&[u8]> {
        let p = Packet::new_checked(b).unwrap();
        assert_eq!(
            (p.payload_len() + 4, p.trailing()),
            (b.len(), 0),
            "consumed to the last byte"
        );
        p
    }

    #[test]
    fn bare_text_response_has_no_nul_and_parses_as_text() {
        let mut buf = [0xAAu8; 32];
        let n = emit_bare_text_response(b"Bitstream,3.1.0.0", &mut buf).unwrap();
        assert_eq!(&buf[..4], [3, 0, 17, 0]);
        assert_eq!(&buf[4..n], b"Bitstream,3.1.0.0");
        assert_eq!(
            Response::parse(packet(&buf[..n])).unwrap(),
            Response::Text(b"Bitstream,3.1.0.0")
        );
        // Four bytes would read back as a value; a NUL inside cannot be sent bare.
        assert!(emit_bare_text_response(b"abcd", &mut buf).is_err());
        assert!(emit_bare_text_response(b"a\0bcde", &mut buf).is_err());
    }

    #[test]
    fn echo_request_and_response_golden() {
        let req = capture("natnet3.0_echorequest.bin");
        assert_eq!(parse_echo_request(packet(&req)), Ok(278_554_190));
        let mut buf = [0xEEu8; 32];
        let n = emit_echo_request(278_554_190, &mut buf).unwrap();
        assert_eq!(&buf[..n], &req[..]);

        let resp = capture("natnet3.0_echoresponse_motive2.1.bin");
        let e = EchoResponse::parse(packet(&resp)).unwrap();
        assert_eq!(
            e,
            EchoResponse {
                request_stamp: 278_554_190,
                server_ticks: 1_416_498_545_924
            }
        );
        let n = e.emit(&mut buf).unwrap();
        assert_eq!(&buf[..n], &resp[..]);
    }

    #[test]
    fn request_modeldef_golden() {
        let mut buf = [0xEEu8; 8];
        let n = emit_empty(MessageId::RequestModelDef, &mut buf).unwrap();
        for f in [
            "natnet3.0_requestmodeldef.bin",
            "natnet2.10_requestmodeldef.bin",
        ] {
            let golden = capture(f);
            assert_eq!(packet(&golden).message(), MessageId::RequestModelDef);
            assert_eq!(&buf[..n], &golden[..], "{f}");
        }
        let n = emit_empty(MessageId::KeepAlive, &mut buf).unwrap();
        assert_eq!(&buf[..n], &[10, 0, 0, 0]);
    }

    #[test]
    fn requests_from_the_session_golden() {
        let mut buf = [0xEEu8; 64];
        for (file, text) in [
            ("natnet3.0_request_FrameRate_from_pcap.bin", "FrameRate"),
            (
                "natnet3.0_request_AnalogSamplesPerMocapFrame_from_pcap.bin",
                "AnalogSamplesPerMocapFrame",
            ),
            ("natnet3.0_request_TestRequest_from_pcap.bin", "TestRequest"),
        ] {
            let golden = capture(file);
            assert_eq!(
                parse_request(packet(&golden)),
                Ok(text.as_bytes()),
                "{file}"
            );
            let n = emit_request(text, &mut buf).unwrap();
            assert_eq!(&buf[..n], &golden[..], "{file}");
        }
        let s20 = capture("natnet3.0_request_service20_from_pcap.bin");
        // NatNetLib's "service20,-1," is followed by 8 opaque bytes and the NUL (README C).
        let text = parse_request(packet(&s20)).unwrap();
        assert!(text.starts_with(b"service20,-1,") && text.len() == 13 + 8);
    }

    #[test]
    fn responses_from_the_session_golden() {
        let fr = capture("natnet3.0_response_FrameRate_motive2.1_from_pcap.bin");
        let r = Response::parse(packet(&fr)).unwrap();
        assert_eq!(r.as_f32(), Some(120.0));
        let mut buf = [0xEEu8; 32];
        let n = r.emit(&mut buf).unwrap();
        assert_eq!(&buf[..n], &fr[..]);
        let an = capture("natnet3.0_response_AnalogSamplesPerMocapFrame_motive2.1_from_pcap.bin");
        assert_eq!(Response::parse(packet(&an)).unwrap().as_i32(), Some(0));
        let s20 = capture("natnet3.0_response_service20_motive2.1_from_pcap.bin");
        let r = Response::parse(packet(&s20)).unwrap();
        // 9 opaque bytes starting with 0: not a value, an empty "string" (meaning unknown, README C).
        assert_eq!(r, Response::Text(b""));
    }
}
