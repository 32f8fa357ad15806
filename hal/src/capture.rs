//! UDP datagrams out of captured link-layer frames: the packet data of a pcap or pcapng record,
//! unwrapped down to the UDP payload so a recorded NatNet session can be replayed
//! (`spfc mocap --replay`). Reading the capture file itself is the caller's business.
//!
//! Layouts, each kept as named ranges in its own `mod`:
//! - link layer, by the capture's link type (tcpdump.org "Link-layer header types"):
//!   `LINKTYPE_NULL` (0, BSD loopback: a 4-byte address family, then the packet),
//!   `LINKTYPE_ETHERNET` (1, IEEE 802.3 Ethernet II header: destination, source, EtherType;
//!   any IEEE 802.1Q / 802.1ad VLAN tags, TPID 0x8100 / 0x88A8, are skipped),
//!   `LINKTYPE_RAW` (101) and `LINKTYPE_IPV4` (228, the packet itself), and
//!   `LINKTYPE_LINUX_SLL` (113, Linux "cooked" capture: 16 bytes, protocol type at 14..16);
//! - IPv4, RFC 791 §3.1: version/IHL, total length, flags/fragment offset, protocol, addresses;
//! - UDP, RFC 768: ports, length (header included), checksum (not checked: a capture taken on
//!   the sending host holds datagrams before the NIC fills the checksum in).
//!
//! Nothing here panics or allocates on any input; anything that is not one whole IPv4/UDP
//! datagram is an [`Error`] saying what it is. IP fragments are refused, not reassembled
//! (Motive's frames fit one datagram up to 65 503 bytes, but a fragment alone is not one).

use std::net::{Ipv4Addr, SocketAddrV4};
use std::ops::Range;

/// The link types this module unwraps (tcpdump.org `LINKTYPE_*` numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkType {
    /// `LINKTYPE_NULL` (0): BSD loopback.
    Null,
    /// `LINKTYPE_ETHERNET` (1): IEEE 802.3 Ethernet.
    Ethernet,
    /// `LINKTYPE_RAW` (101): a raw IP packet.
    Raw,
    /// `LINKTYPE_LINUX_SLL` (113): Linux cooked capture v1.
    LinuxSll,
    /// `LINKTYPE_IPV4` (228): a raw IPv4 packet.
    Ipv4,
}

impl LinkType {
    /// The link type of a capture's `LINKTYPE_*` number.
    pub fn from_number(n: u32) -> Result<LinkType, Error> {
        Ok(match n {
            0 => LinkType::Null,
            1 => LinkType::Ethernet,
            101 => LinkType::Raw,
            113 => LinkType::LinuxSll,
            228 => LinkType::Ipv4,
            n => return Err(Error::UnsupportedLink(n)),
        })
    }
}

/// Why a captured frame is not one IPv4/UDP datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    #[error(
        "link type {0} is not unwrapped (NULL 0, ETHERNET 1, RAW 101, LINUX_SLL 113, IPV4 228 are)"
    )]
    UnsupportedLink(u32),
    #[error("{layer} truncated: {have} bytes, needs {need}")]
    Truncated {
        layer: &'static str,
        need: usize,
        have: usize,
    },
    #[error("not IPv4: EtherType or protocol type 0x{0:04x} (IPv4 is 0x0800)")]
    NotIpv4Link(u16),
    #[error("not IPv4: IP version {0}")]
    IpVersion(u8),
    #[error("IPv4 header length {0} bytes: at least 20")]
    IpHeaderLength(usize),
    #[error("IPv4 total length {total} is shorter than its {header}-byte header")]
    IpTotalLength { total: usize, header: usize },
    #[error("an IPv4 fragment (offset {offset} bytes, more fragments: {more}), not reassembled")]
    Fragment { offset: usize, more: bool },
    #[error("not UDP: IP protocol {0} (UDP is 17)")]
    NotUdp(u8),
    #[error("UDP length {0}: at least its 8-byte header")]
    UdpLength(usize),
}

/// One UDP datagram found in a captured frame; `payload` borrows the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Datagram<'a> {
    pub source: SocketAddrV4,
    pub destination: SocketAddrV4,
    pub payload: &'a [u8],
}

/// IEEE 802.3 Ethernet II header and 802.1Q tags.
mod ethernet {
    use super::Range;
    /// After the destination and source addresses (6 bytes each).
    pub const ETHERTYPE: Range<usize> = 12..14;
    /// An 802.1Q / 802.1ad tag: TPID (where the EtherType was) + 2-byte TCI.
    pub const VLAN_TAG_LEN: usize = 4;
    pub const TPID_8021Q: u16 = 0x8100;
    pub const TPID_8021AD: u16 = 0x88a8;
    pub const ETHERTYPE_IPV4: u16 = 0x0800;
}

/// Linux cooked capture v1 (`LINKTYPE_LINUX_SLL`).
mod sll {
    use super::Range;
    pub const PROTOCOL: Range<usize> = 14..16;
    pub const HEADER_LEN: usize = 16;
}

/// BSD loopback (`LINKTYPE_NULL`): the address family in the capturing host's byte order.
mod null {
    pub const HEADER_LEN: usize = 4;
}

/// IPv4 header, RFC 791 §3.1.
mod ipv4 {
    use super::Range;
    pub const VERSION_IHL: usize = 0;
    pub const TOTAL_LEN: Range<usize> = 2..4;
    pub const FLAGS_FRAGMENT: Range<usize> = 6..8;
    pub const PROTOCOL: usize = 9;
    pub const SOURCE: Range<usize> = 12..16;
    pub const DESTINATION: Range<usize> = 16..20;
    pub const MIN_HEADER_LEN: usize = 20;
    /// "More fragments" flag; the low 13 bits are the offset in 8-byte units.
    pub const MORE_FRAGMENTS: u16 = 0x2000;
    pub const OFFSET_MASK: u16 = 0x1fff;
    /// Assigned Internet protocol number of UDP (RFC 768).
    pub const PROTOCOL_UDP: u8 = 17;
}

/// UDP header, RFC 768.
mod udp {
    use super::Range;
    pub const SOURCE_PORT: Range<usize> = 0..2;
    pub const DESTINATION_PORT: Range<usize> = 2..4;
    pub const LENGTH: Range<usize> = 4..6;
    pub const HEADER_LEN: usize = 8;
}

/// `bytes[..need]`, or which layer is too short.
fn need<'a>(bytes: &'a [u8], need: usize, layer: &'static str) -> Result<&'a [u8], Error> {
    bytes.get(..need).ok_or(Error::Truncated {
        layer,
        need,
        have: bytes.len(),
    })
}

/// A big-endian u16 at `at` of a slice already checked to hold it.
fn be16(b: &[u8], at: Range<usize>) -> u16 {
    let mut v = [0u8; 2];
    v.copy_from_slice(&b[at]);
    u16::from_be_bytes(v)
}

fn addr(b: &[u8], at: Range<usize>) -> Ipv4Addr {
    let mut v = [0u8; 4];
    v.copy_from_slice(&b[at]);
    Ipv4Addr::from(v)
}

/// The IPv4 packet inside a link-layer frame.
fn link_payload(link: LinkType, frame: &[u8]) -> Result<&[u8], Error> {
    match link {
        LinkType::Raw | LinkType::Ipv4 => Ok(frame),
        LinkType::Null => {
            need(frame, null::HEADER_LEN, "loopback header")?;
            Ok(&frame[null::HEADER_LEN..])
        }
        LinkType::LinuxSll => {
            let h = need(frame, sll::HEADER_LEN, "Linux cooked header")?;
            match be16(h, sll::PROTOCOL) {
                ethernet::ETHERTYPE_IPV4 => Ok(&frame[sll::HEADER_LEN..]),
                other => Err(Error::NotIpv4Link(other)),
            }
        }
        LinkType::Ethernet => {
            let mut at = ethernet::ETHERTYPE;
            loop {
                let h = need(frame, at.end, "Ethernet header")?;
                match be16(h, at.clone()) {
                    ethernet::TPID_8021Q | ethernet::TPID_8021AD => {
                        at = at.start + ethernet::VLAN_TAG_LEN..at.end + ethernet::VLAN_TAG_LEN;
                    }
                    ethernet::ETHERTYPE_IPV4 => return Ok(&frame[at.end..]),
                    other => return Err(Error::NotIpv4Link(other)),
                }
            }
        }
    }
}

/// Unwrap the UDP datagram of one captured frame of link type `link`.
pub fn udp(link: LinkType, frame: &[u8]) -> Result<Datagram<'_>, Error> {
    let packet = link_payload(link, frame)?;
    let fixed = need(packet, ipv4::MIN_HEADER_LEN, "IPv4 header")?;
    let version_ihl = fixed[ipv4::VERSION_IHL];
    if version_ihl >> 4 != 4 {
        return Err(Error::IpVersion(version_ihl >> 4));
    }
    let header_len = usize::from(version_ihl & 0x0f) * 4;
    if header_len < ipv4::MIN_HEADER_LEN {
        return Err(Error::IpHeaderLength(header_len));
    }
    let flags = be16(fixed, ipv4::FLAGS_FRAGMENT);
    if flags & (ipv4::MORE_FRAGMENTS | ipv4::OFFSET_MASK) != 0 {
        return Err(Error::Fragment {
            offset: usize::from(flags & ipv4::OFFSET_MASK) * 8,
            more: flags & ipv4::MORE_FRAGMENTS != 0,
        });
    }
    if fixed[ipv4::PROTOCOL] != ipv4::PROTOCOL_UDP {
        return Err(Error::NotUdp(fixed[ipv4::PROTOCOL]));
    }
    // The total length drops the link layer's padding (a short Ethernet frame is padded to 60).
    let total = usize::from(be16(fixed, ipv4::TOTAL_LEN));
    if total < header_len {
        return Err(Error::IpTotalLength {
            total,
            header: header_len,
        });
    }
    let packet = need(packet, total, "IPv4 packet")?;
    let segment = &packet[header_len..];
    let header = need(segment, udp::HEADER_LEN, "UDP header")?;
    let length = usize::from(be16(header, udp::LENGTH));
    if length < udp::HEADER_LEN {
        return Err(Error::UdpLength(length));
    }
    let datagram = need(segment, length, "UDP datagram")?;
    Ok(Datagram {
        source: SocketAddrV4::new(addr(packet, ipv4::SOURCE), be16(header, udp::SOURCE_PORT)),
        destination: SocketAddrV4::new(
            addr(packet, ipv4::DESTINATION),
            be16(header, udp::DESTINATION_PORT),
        ),
        payload: &datagram[udp::HEADER_LEN..],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> Vec<u8> {
        let path = format!("{}/tests/data/natnet/{name}", env!("CARGO_MANIFEST_DIR"));
        std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The session capture's packets as (link type number, frame bytes), in file order.
    fn session() -> Vec<(u32, Vec<u8>)> {
        use pcap_file::pcapng::{Block, PcapNgReader};
        let bytes = data("natnet3.0_motive2.1_session_traffic.pcapng");
        let mut r = PcapNgReader::new(&bytes[..]).unwrap();
        let (mut links, mut out) = (Vec::new(), Vec::new());
        while let Some(block) = r.next_block() {
            match block.unwrap() {
                Block::InterfaceDescription(i) => links.push(u32::from(i.linktype)),
                Block::EnhancedPacket(p) => {
                    out.push((links[p.interface_id as usize], p.data.into_owned()))
                }
                _ => {}
            }
        }
        out
    }

    /// Hand-built: Ethernet (14) + IPv4 (20, proto 17, total 32) + UDP (8, len 12) + 4 bytes.
    fn hand_built() -> Vec<u8> {
        let mut f = vec![0u8; 12];
        f.extend([0x08, 0x00]);
        f.extend([
            0x45, 0, 0, 32, 0, 0, 0x40, 0, 64, 17, 0, 0, 192, 168, 0, 106, 239, 255, 42, 99,
        ]);
        f.extend([0x05, 0xe7, 0x05, 0xe7, 0, 12, 0, 0, 7, 0, 0, 0]);
        f
    }

    #[test]
    fn udp_is_unwrapped_from_ethernet_with_named_fields() {
        let f = hand_built();
        let d = udp(LinkType::Ethernet, &f).unwrap();
        assert_eq!(d.source, "192.168.0.106:1511".parse().unwrap());
        assert_eq!(d.destination, "239.255.42.99:1511".parse().unwrap());
        assert_eq!(d.payload, &[7, 0, 0, 0]);
        // Padding after the IPv4 total length (a short frame padded to 60) is not payload.
        let mut padded = f.clone();
        padded.resize(60, 0);
        assert_eq!(udp(LinkType::Ethernet, &padded).unwrap(), d);
        // An 802.1Q tag between the source address and the EtherType is skipped.
        let mut tagged = f[..12].to_vec();
        tagged.extend([0x81, 0x00, 0x00, 0x05]);
        tagged.extend(&f[12..]);
        assert_eq!(udp(LinkType::Ethernet, &tagged).unwrap(), d);
        // The same packet behind the other link layers.
        let mut sll = vec![0u8; 14];
        sll.extend(&f[12..]);
        assert_eq!(udp(LinkType::LinuxSll, &sll).unwrap(), d);
        let mut null = 2u32.to_le_bytes().to_vec();
        null.extend(&f[14..]);
        assert_eq!(udp(LinkType::Null, &null).unwrap(), d);
        assert_eq!(udp(LinkType::Raw, &f[14..]).unwrap(), d);
        assert_eq!(udp(LinkType::Ipv4, &f[14..]).unwrap(), d);
    }

    #[test]
    fn what_is_not_one_ipv4_udp_datagram_says_what_it_is() {
        let f = hand_built();
        let with = |at: usize, v: u8| {
            let mut g = f.clone();
            g[at] = v;
            udp(LinkType::Ethernet, &g).map(|_| ())
        };
        // IPv6 EtherType; an IPv6 packet on a raw link; TCP (6); MF set; offset 8 × 185.
        let mut eth_v6 = f.clone();
        eth_v6[12..14].copy_from_slice(&[0x86, 0xdd]);
        assert_eq!(
            udp(LinkType::Ethernet, &eth_v6),
            Err(Error::NotIpv4Link(0x86dd))
        );
        let mut v6 = f[14..].to_vec();
        v6[0] = 0x60;
        assert_eq!(udp(LinkType::Raw, &v6), Err(Error::IpVersion(6)));
        assert_eq!(with(14 + 9, 6), Err(Error::NotUdp(6)));
        assert_eq!(
            with(14 + 6, 0x20),
            Err(Error::Fragment {
                offset: 0,
                more: true
            })
        );
        assert_eq!(
            with(14 + 7, 185),
            Err(Error::Fragment {
                offset: 1480,
                more: false
            })
        );
        assert_eq!(with(14, 0x44), Err(Error::IpHeaderLength(16)));
        assert_eq!(with(14 + 20 + 5, 7), Err(Error::UdpLength(7)));
        assert_eq!(LinkType::from_number(105), Err(Error::UnsupportedLink(105)));
        assert!(Error::NotUdp(6).to_string().contains("protocol 6"));
    }

    #[test]
    fn every_cut_of_a_real_frame_is_an_error_naming_its_layer() {
        let frames = session();
        let (link, f) = &frames[0];
        let link = LinkType::from_number(*link).unwrap();
        assert!(udp(link, f).is_ok());
        for n in 0..f.len() {
            let Err(e) = udp(link, &f[..n]) else {
                // Only the link layer's padding may go.
                assert!(n >= 14 + 20 + 8, "cut at {n} decoded");
                continue;
            };
            assert!(
                matches!(e, Error::Truncated { have, .. } if have <= n),
                "{n}: {e}"
            );
        }
        let e = udp(link, &f[..20]).unwrap_err().to_string();
        assert_eq!(e, "IPv4 header truncated: 6 bytes, needs 20");
    }

    #[test]
    fn the_session_capture_is_550_datagrams_with_the_cut_out_files_among_them() {
        let frames = session();
        let got: Vec<Datagram<'_>> = frames
            .iter()
            .map(|(link, f)| udp(LinkType::from_number(*link).unwrap(), f).unwrap())
            .collect();
        assert_eq!(got.len(), 550);
        // README group A: the 3.0 frame file is the capture's datagram #10 (from 0), sent from
        // Motive's data port to the default multicast group.
        let frame = data("natnet3.0_frameofdata_motive2.1_1rb_6lm.bin");
        assert_eq!(got[10].payload, &frame[..]);
        assert_eq!(got[10].source, "192.168.0.106:1511".parse().unwrap());
        assert_eq!(got[10].destination, "239.255.42.99:1511".parse().unwrap());
        // Group C: each `_from_pcap.bin` is one whole UDP payload of the capture.
        let dir = format!("{}/tests/data/natnet", env!("CARGO_MANIFEST_DIR"));
        let mut cut = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().into_string().unwrap();
            if name.ends_with("_from_pcap.bin") {
                let bytes = data(&name);
                assert!(got.iter().any(|d| d.payload == &bytes[..]), "{name}");
                cut += 1;
            }
        }
        assert!(cut >= 8, "{cut} cut-out files");
    }
}
