//! `sSender` and `sSender_Server`: the payload of NAT_SERVERINFO, of the NatNetLib flavour of
//! NAT_CONNECT and of NAT_DISCOVERY (NatNetTypes.h 4.3,
//! PacketClient.cpp 4.1 `main()` for the connect options).
//!
//! ```text
//! 0    256  char[256] szName (NUL-terminated; garbage after the NUL in real captures)
//! 256  4    u8[4]     application version
//! 260  4    u8[4]     NatNet version        ← selects the frame layout
//! ≥3.0 server only (sSender_Server):
//! 264  8    u64       high-resolution clock frequency (ticks/s)
//! 272  2    u16       data port
//! 274  1    u8        is multicast
//! 275  4    u8[4]     multicast group
//! NAT_CONNECT ≥4.x clients (sConnectionOptions):
//! 264  1    u8        subscribedDataOnly
//! 265  4    u8[4]     requested bitstream version
//! ```

use super::header::{MessageId, Packet, emit_with};
use super::reader::{Reader, Writer};
use super::{Error, Version};
use std::net::Ipv4Addr;

mod field {
    use std::ops::Range;
    pub const NAME: Range<usize> = 0..256;
    pub const APP_VERSION: Range<usize> = 256..260;
    pub const NATNET_VERSION: Range<usize> = 260..264;
    pub const SENDER_LEN: usize = 264;
    pub const SERVER_LEN: usize = 279;
    pub const OPTIONS_LEN: usize = 269;
}

/// The common `sSender` part. `name` is the text before the first NUL (at most 255 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SenderRepr<'a> {
    pub name: &'a [u8],
    pub app_version: [u8; 4],
    pub natnet_version: [u8; 4],
}

impl<'a> SenderRepr<'a> {
    /// Parse a bare `sSender` payload (at least 264 bytes; extra bytes are not looked at).
    pub fn parse_payload(p: &'a [u8]) -> Result<Self, Error> {
        let raw = p.get(field::NAME).ok_or(Error::Truncated(p.len()))?;
        let name_len = raw
            .iter()
            .position(|&b| b == 0)
            .ok_or(Error::Unterminated(0))?;
        let four = |r: std::ops::Range<usize>| -> Result<[u8; 4], Error> {
            let s = p.get(r).ok_or(Error::Truncated(p.len()))?;
            Ok([s[0], s[1], s[2], s[3]])
        };
        Ok(SenderRepr {
            name: &raw[..name_len],
            app_version: four(field::APP_VERSION)?,
            natnet_version: four(field::NATNET_VERSION)?,
        })
    }

    fn emit(&self, w: &mut Writer<'_>) -> Result<(), Error> {
        if self.name.len() >= field::NAME.len() || self.name.contains(&0) {
            return Err(Error::BufferTooSmall);
        }
        w.bytes(self.name)?;
        w.zeros(field::NAME.len() - self.name.len())?;
        w.bytes(&self.app_version)?;
        w.bytes(&self.natnet_version)
    }

    /// Emit a packet of id `message` whose payload is this `sSender` (NAT_UNRECOGNIZED_REQUEST
    /// replies carry one, README C).
    pub fn emit_as(&self, message: MessageId, buf: &mut [u8]) -> Result<usize, Error> {
        emit_with(buf, message, |w| self.emit(w))
    }

    pub fn natnet(&self) -> Version {
        Version::from_bytes(self.natnet_version)
    }
}

/// What a NatNet ≥3.0 server adds after `sSender`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerFields {
    /// Ticks per second of the frame's high-resolution timestamps.
    pub clock_frequency: u64,
    pub data_port: u16,
    pub multicast: bool,
    pub multicast_group: Ipv4Addr,
}

/// NAT_SERVERINFO (id 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerInfoRepr<'a> {
    pub sender: SenderRepr<'a>,
    /// Present when the server speaks NatNet ≥3.0 and sent the 279-byte payload.
    pub server: Option<ServerFields>,
}

impl<'a> ServerInfoRepr<'a> {
    pub fn parse(packet: Packet<&'a [u8]>) -> Result<Self, Error> {
        expect(&packet, MessageId::ServerInfo)?;
        let p = packet.into_payload();
        let sender = SenderRepr::parse_payload(p)?;
        let server = match p.len() {
            field::SENDER_LEN => None,
            field::SERVER_LEN if sender.natnet().at_least(3, 0) => {
                let mut r = Reader::new(&p[field::SENDER_LEN..]);
                let clock_frequency = r.u64()?;
                let data_port = r.u16()?;
                let multicast = r.u8()? != 0;
                let g = r.take(4)?;
                Some(ServerFields {
                    clock_frequency,
                    data_port,
                    multicast,
                    multicast_group: Ipv4Addr::new(g[0], g[1], g[2], g[3]),
                })
            }
            n if n < field::SENDER_LEN => return Err(Error::Truncated(n)),
            n => return Err(Error::Trailing(n - field::SENDER_LEN)),
        };
        Ok(ServerInfoRepr { sender, server })
    }

    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, Error> {
        emit_with(buf, MessageId::ServerInfo, |w| {
            self.sender.emit(w)?;
            if let Some(s) = self.server {
                w.u64(s.clock_frequency)?;
                w.u16(s.data_port)?;
                w.u8(s.multicast as u8)?;
                w.bytes(&s.multicast_group.octets())?;
            }
            Ok(())
        })
    }
}

/// NAT_CONNECT (id 0) or NAT_DISCOVERY (id 14) as clients send them (§4.2): a bare header,
/// a NatNetLib `sSender`, or `sSender` plus connection options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectRepr<'a> {
    pub sender: Option<SenderRepr<'a>>,
    /// The bitstream version a ≥4.x client asks for (`None`: "the most current", or absent).
    pub requested: Option<Version>,
}

impl<'a> ConnectRepr<'a> {
    /// The bare 4-byte connect PacketClient 2.10–3.1 and mocap_optitrack send; every Motive answers it.
    pub const BARE: ConnectRepr<'static> = ConnectRepr {
        sender: None,
        requested: None,
    };

    /// Accepts id 0 and id 14. Payload lengths other than 0 must hold at least `sSender`.
    pub fn parse(packet: Packet<&'a [u8]>) -> Result<Self, Error> {
        let id = packet.message();
        if !matches!(id, MessageId::Connect | MessageId::Discovery) {
            return Err(Error::WrongMessage(id.into()));
        }
        let p = packet.into_payload();
        if p.is_empty() {
            return Ok(ConnectRepr::BARE);
        }
        // PyNNC-4.3 puts "Ping" with no NUL inside the 256-byte field; accept a full field.
        let sender = match SenderRepr::parse_payload(p) {
            Err(Error::Unterminated(_)) => {
                let v = p.get(256..264).ok_or(Error::Truncated(p.len()))?;
                let name = &p[..4];
                SenderRepr {
                    name: name.split(|&b| b == 0).next().unwrap_or(name),
                    app_version: [v[0], v[1], v[2], v[3]],
                    natnet_version: [v[4], v[5], v[6], v[7]],
                }
            }
            other => other?,
        };
        let requested = match p.get(264..field::OPTIONS_LEN) {
            Some(o) if o[1] != 0 => Some(Version::new(o[1], o[2])),
            _ => None,
        };
        Ok(ConnectRepr {
            sender: Some(sender),
            requested,
        })
    }

    /// Emit as `message` (Connect or Discovery).
    pub fn emit(&self, message: MessageId, buf: &mut [u8]) -> Result<usize, Error> {
        emit_with(buf, message, |w| {
            if let Some(s) = &self.sender {
                s.emit(w)?;
                if let Some(v) = self.requested {
                    w.u8(0)?;
                    w.bytes(&v.to_bytes())?;
                }
            }
            Ok(())
        })
    }
}

pub(crate) fn expect<T: AsRef<[u8]>>(packet: &Packet<T>, id: MessageId) -> Result<(), Error> {
    if packet.message() == id {
        Ok(())
    } else {
        Err(Error::WrongMessage(packet.message().into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::capture;

    #[test]
    fn serverinfo_motive21_natnet30_golden() {
        let bytes = capture("natnet3.0_serverinfo_motive2.1.bin");
        let p = Packet::new_checked(&bytes[..]).unwrap();
        assert_eq!((p.payload_len() + 4, p.trailing()), (bytes.len(), 0));
        let s = ServerInfoRepr::parse(p).unwrap();
        assert_eq!(s.sender.name, b"Motive");
        assert_eq!(s.sender.app_version, [2, 1, 0, 0]);
        assert_eq!(s.sender.natnet(), Version::V3_0);
        assert_eq!(
            s.server,
            Some(ServerFields {
                clock_frequency: 3_312_787,
                data_port: 1511,
                multicast: true,
                multicast_group: Ipv4Addr::new(239, 255, 42, 99),
            })
        );
        // Emit into a poisoned buffer: equal to the capture except the uninitialised name tail
        // (bytes 11..260 of the file), which we zero as python_natnet's serializer test does.
        let mut buf = [0xA5u8; 300];
        let n = s.emit(&mut buf).unwrap();
        assert_eq!(n, bytes.len());
        let mut zeroed = bytes.clone();
        zeroed[4 + 7..4 + 256].fill(0);
        assert_eq!(&buf[..n], &zeroed[..]);
    }

    #[test]
    fn serverinfo_motive110_natnet210_has_no_server_fields() {
        let bytes = capture("natnet2.10_serverinfo_motive1.10.bin");
        let p = Packet::new_checked(&bytes[..]).unwrap();
        assert_eq!(p.payload_len() + 4, bytes.len());
        let s = ServerInfoRepr::parse(p).unwrap();
        assert_eq!(s.sender.name, b"Motive");
        assert_eq!(&s.sender.app_version[..2], &[1, 10]);
        assert_eq!(s.sender.natnet(), Version::V2_10);
        assert_eq!(s.server, None);
    }

    #[test]
    fn connect_and_discovery_from_natnetlib_golden() {
        for (file, id, v) in [
            (
                "natnet3.0_connect_from_NatNetLib3.0.bin",
                MessageId::Connect,
                [3, 0, 0, 0],
            ),
            (
                "natnet2.10_connect_from_NatNetLib2.10.bin",
                MessageId::Connect,
                [2, 10, 0, 0],
            ),
            (
                "natnet3.0_discovery_from_NatNetLib3.0.bin",
                MessageId::Discovery,
                [3, 0, 0, 0],
            ),
        ] {
            let bytes = capture(file);
            let p = Packet::new_checked(&bytes[..]).unwrap();
            assert_eq!(p.payload_len() + 4, bytes.len(), "{file}");
            assert_eq!(p.message(), id);
            let c = ConnectRepr::parse(p).unwrap();
            let s = c.sender.unwrap();
            assert_eq!(
                (s.name, s.app_version, s.natnet_version),
                (&b"NatNetLib"[..], v, v),
                "{file}"
            );
            assert_eq!(c.requested, None);
            let mut buf = [0x5Au8; 300];
            let n = c.emit(id, &mut buf).unwrap();
            // The NatNetLib captures zero the name tail, so the emission is byte-exact.
            assert_eq!(&buf[..n], &bytes[..], "{file}");
        }
    }

    #[test]
    fn bare_connect_and_options_round_trip() {
        let mut buf = [0xFFu8; 300];
        let n = ConnectRepr::BARE
            .emit(MessageId::Connect, &mut buf)
            .unwrap();
        assert_eq!(&buf[..n], &[0, 0, 0, 0]);
        // libNatNet 4.4's 269-byte connect (AirStack SKILL.md hex), here asking for 4.1.
        let c = ConnectRepr {
            sender: Some(SenderRepr {
                name: b"NatNetLib",
                app_version: [4, 4, 0, 0],
                natnet_version: [4, 4, 0, 0],
            }),
            requested: Some(Version::V4_1),
        };
        let n = c.emit(MessageId::Connect, &mut buf).unwrap();
        assert_eq!(n, 4 + 269);
        assert_eq!(&buf[4 + 264..n], &[0, 4, 1, 0, 0]);
        let p = Packet::new_checked(&buf[..n]).unwrap();
        assert_eq!(ConnectRepr::parse(p).unwrap(), c);
    }

    #[test]
    fn unrecognized_request_reply_carries_a_sender() {
        let bytes = capture("natnet3.0_unrecognizedrequest_id100_motive2.1_from_pcap.bin");
        let p = Packet::new_checked(&bytes[..]).unwrap();
        assert_eq!(
            (p.message(), p.payload_len() + 4),
            (MessageId::UnrecognizedRequest, bytes.len())
        );
        let s = SenderRepr::parse_payload(p.payload()).unwrap();
        assert_eq!((s.name, s.natnet()), (&b"NatNetLib"[..], Version::V3_0));
        assert_eq!(p.payload().len(), field::SENDER_LEN);
    }
}
