//! The 550-datagram Motive 2.1 session (hal/tests/data/natnet/…session_traffic.pcapng):
//! every datagram decodes completely with the parser its message id calls for, and the rigid
//! body poses `spfc mocap --replay` prints match the NatNet SDK SampleClient's printout of the
//! same session to its printed precision (2 decimals).

use spfc::cli::mocap::read_datagrams;
use spfc_hal::natnet::command::{EchoResponse, Response, parse_echo_request, parse_request};
use spfc_hal::natnet::modeldef::ModelDef;
use spfc_hal::natnet::sender::{ConnectRepr, SenderRepr, ServerInfoRepr};
use spfc_hal::natnet::{Frame, MessageId, Packet, Version};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

fn capture(name: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/hal/tests/data/natnet"
    ))
    .join(name)
}

const PCAP: &str = "natnet3.0_motive2.1_session_traffic.pcapng";

#[test]
fn every_datagram_of_the_session_decodes_to_its_last_byte() {
    let (datagrams, skipped) = read_datagrams(&capture(PCAP)).unwrap();
    assert_eq!((datagrams.len(), skipped), (550, 0));
    let mut by_id: BTreeMap<u16, usize> = BTreeMap::new();
    let mut frames = Vec::new();
    for (i, d) in datagrams.iter().enumerate() {
        let p = Packet::new_checked(&d.payload[..]).unwrap_or_else(|e| panic!("#{i}: {e}"));
        assert_eq!(
            (p.payload_len() + 4, p.trailing()),
            (d.payload.len(), 0),
            "#{i} length"
        );
        *by_id.entry(p.message().into()).or_default() += 1;
        let ok = match p.message() {
            MessageId::FrameOfData => {
                let f = Frame::parse(p, Version::V3_0).unwrap_or_else(|e| panic!("#{i}: {e}"));
                assert_eq!(f.len(), d.payload.len() - 4);
                assert_eq!(d.payload.len(), 336, "#{i}");
                assert_eq!(d.src.to_string(), "192.168.0.106:1511");
                assert_eq!(d.dst.to_string(), "239.255.42.99:1511");
                let b = f.rigid_body(2).unwrap();
                assert!(b.tracking_valid(), "#{i}");
                frames.push(f.frame_number());
                true
            }
            MessageId::ServerInfo => {
                let s = ServerInfoRepr::parse(p).unwrap();
                s.sender.name == b"Motive"
                    && s.sender.natnet() == Version::V3_0
                    && s.server.unwrap().clock_frequency == 3_312_787
            }
            MessageId::Connect | MessageId::Discovery => {
                ConnectRepr::parse(p).unwrap().sender.unwrap().natnet() == Version::V3_0
            }
            MessageId::ModelDef => {
                let m = ModelDef::parse(p, Version::V3_0).unwrap();
                m.rigid_body_id("RaceQuad") == Some(2)
            }
            MessageId::RequestModelDef => p.payload().is_empty(),
            MessageId::Request => parse_request(p).is_ok(),
            MessageId::Response => Response::parse(p).is_ok(),
            MessageId::EchoRequest => parse_echo_request(p).is_ok(),
            MessageId::EchoResponse => EchoResponse::parse(p).is_ok(),
            MessageId::UnrecognizedRequest => SenderRepr::parse_payload(p.payload()).is_ok(),
            other => panic!("#{i}: unexpected {other:?}"),
        };
        assert!(ok, "#{i} {:?}", p.message());
    }
    // README: 518 frames 162734 … 163251 contiguous; discovery + connect with their server
    // infos; 9 echo pairs; one model definition exchange; one unrecognized request.
    assert_eq!(frames.len(), 518);
    assert!(frames.windows(2).all(|w| w[1] == w[0] + 1));
    assert_eq!((frames[0], frames[517]), (162_734, 163_251));
    for (id, n) in [
        (0, 1),
        (1, 2),
        (4, 1),
        (5, 1),
        (7, 518),
        (12, 9),
        (13, 9),
        (14, 1),
        (100, 1),
    ] {
        assert_eq!(by_id.get(&id), Some(&n), "message {id}: {by_id:?}");
    }
    assert_eq!(by_id.values().sum::<usize>(), 550);
    assert!(
        by_id[&2] >= 4 && by_id[&3] >= 3,
        "requests and responses: {by_id:?}"
    );
}

/// Run `cmd` to completion with its output captured, killing it after `limit`.
fn output_within(mut cmd: Command, limit: Duration) -> std::process::Output {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(child.wait_with_output()));
    match rx.recv_timeout(limit) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            let _ = Command::new("kill").arg(pid.to_string()).status();
            panic!("{cmd:?} did not finish within {limit:?}");
        }
    }
}

/// (frame id, timestamp, [x y z qx qy qz qw]) for each frame the SampleClient printed.
fn sample_client_printout() -> Vec<(i64, f64, [f64; 7])> {
    let text = std::fs::read_to_string(capture(
        "natnet3.0_motive2.1_session_SampleClient_output.txt",
    ))
    .unwrap();
    let mut out = Vec::new();
    let (mut frame, mut ts) = (None, None);
    let mut lines = text.lines();
    while let Some(l) = lines.next() {
        if let Some(v) = l.strip_prefix("FrameID : ") {
            frame = v.trim().parse().ok();
        } else if let Some(v) = l.strip_prefix("Timestamp : ") {
            ts = v.trim().parse().ok();
        } else if l.starts_with("Rigid Body [ID=2") {
            assert!(l.contains("Valid=1"), "{l}");
            let header = lines.next().unwrap();
            assert_eq!(
                header.split_whitespace().collect::<Vec<_>>(),
                ["x", "y", "z", "qx", "qy", "qz", "qw"]
            );
            let v: Vec<f64> = lines
                .next()
                .unwrap()
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            out.push((
                frame.take().unwrap(),
                ts.take().unwrap(),
                v.try_into().unwrap(),
            ));
        }
    }
    out
}

#[test]
fn replayed_poses_match_the_sample_client_printout() {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_spfc"));
    cmd.args(["mocap", "--json", "--replay"]).arg(capture(PCAP));
    let out = output_within(cmd, Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("550 datagrams: 518 frames") && stderr.contains(" 0 malformed"),
        "{stderr}"
    );
    let ours: BTreeMap<i64, serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (v["frame"].as_i64().unwrap(), v)
        })
        .collect();
    assert_eq!(ours.len(), 518);
    let printed = sample_client_printout();
    assert_eq!(
        printed.len(),
        251,
        "README: FrameID 162734 … 162984 printed"
    );
    for (frame, ts, want) in printed {
        let v = &ours[&frame];
        // Printed with %.2f: equal after rounding, up to float ties.
        assert!(
            (v["timestamp"].as_f64().unwrap() - ts).abs() <= 0.005 + 1e-9,
            "frame {frame}"
        );
        let b = &v["bodies"][0];
        assert_eq!(
            (b["id"].as_i64(), b["valid"].as_bool()),
            (Some(2), Some(true))
        );
        for (k, w) in ["x", "y", "z", "qx", "qy", "qz", "qw"].iter().zip(want) {
            let got = b[*k].as_f64().unwrap();
            assert!(
                (got - w).abs() <= 0.005 + 1e-9,
                "frame {frame} {k}: {got} vs printed {w}"
            );
        }
    }
    // After the model definition (datagram #20) the body has its name.
    assert_eq!(ours[&163_251]["bodies"][0]["name"], "RaceQuad");
}
