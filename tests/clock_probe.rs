//! The clock probe end to end: running agents (their consensus threads) and the station
//! answer `spfc_wire::clock` requests under the group key with their wall-clock times, ignore
//! one under another key, and `spfc doctor` reports the offset to every neighbour and to the
//! station against the formation's `clock_tolerance`.

mod common;
#[path = "common/station.rs"]
mod station;

use spfc_wire::clock::{self, Repr, offset_and_delay};
use station::{Demo, wait_for};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// One probe to `to`: its answer and the (offset, round trip) it gives, or `None`.
fn probe(to: SocketAddr, key: &spfc_wire::Key) -> Option<(Repr, (f64, f64))> {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let mut b = [0u8; 256];
    for nonce in 0..5u64 {
        let n = Repr::request(nonce, spfc_hal::clock::unix_ns())
            .emit(&mut b, key)
            .unwrap();
        s.send_to(&b[..n], to).unwrap();
        while let Ok((len, from)) = s.recv_from(&mut b) {
            let t4 = spfc_hal::clock::unix_ns();
            if let Ok(r) = Repr::parse_bytes(&b[..len], key)
                && from == to
                && r.answer
                && r.nonce == nonce
            {
                return Some((r, offset_and_delay(&r, t4)));
            }
        }
    }
    None
}

#[test]
fn agents_and_the_station_answer_clock_probes_and_the_doctor_reports_the_offsets() {
    let _one = common::one_demo_at_a_time();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/clock-probe");
    let d = Demo::start(
        &dir,
        "name = \"clock\"\nformation = FORMATION\nformed_after = 3.0\nduration = 30.0\n\
         [path]\nfrom = [0.0, 0.0, 0.0]\nto = [1.0, 0.0, 0.0]\nradius = 1.0\n",
    );
    let f = spfc_config::read_formation(&d.out.join("formation.toml")).unwrap();
    wait_for(
        Duration::from_secs(30),
        "every agent heard by the station",
        || {
            let s = d.state();
            s["agents"]
                .as_array()
                .is_some_and(|a| a.iter().all(|a| a["status"] != "silent"))
        },
    );
    let station = f.station.expect("the demo's formation names its station");
    let mut peers: Vec<(SocketAddr, u32)> = f.members().iter().map(|m| (m.address, m.id)).collect();
    peers.push((station, 0));
    for (addr, id) in peers {
        let (r, (offset, delay)) =
            probe(addr, &f.key).unwrap_or_else(|| panic!("{addr} did not answer"));
        // One computer, one clock: the offset is within the round trip's asymmetry.
        assert_eq!(r.answerer, id, "{addr}");
        assert!(r.t1 <= r.t2 && r.t2 <= r.t3, "{r:?}");
        assert!(
            offset.abs() < 0.005 && (0.0..0.05).contains(&delay),
            "{addr}: offset {offset}, delay {delay}"
        );
        // Under another key: no answer.
        assert!(
            probe(addr, &spfc_wire::Key::new(&[0x5a; 32])).is_none(),
            "{addr} answered a forged probe"
        );
    }
    assert_eq!(clock::LEN, 76);
    // The doctor on agent 1's file: its robot is held by the running agent, but the clock
    // offsets to agents 2 and 3 and to the station are measured and within the tolerance.
    let out = std::process::Command::new(common::SPFC)
        .args(["doctor", "--json", "--wait", "0.5", "--config"])
        .arg(d.out.join("agent1.toml"))
        .output()
        .unwrap();
    let j: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let c = j["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["check"] == "clock offsets")
        .cloned()
        .unwrap_or_else(|| panic!("no clock offsets check: {j}"));
    let detail = c["detail"].as_str().unwrap();
    assert_eq!(c["status"], "ok", "{c}");
    for who in ["agent 2", "agent 3", "station"] {
        assert!(
            detail.contains(&format!("{who} ")),
            "{who} missing: {detail}"
        );
    }
    assert!(
        detail.contains("offset") && detail.contains("clock_tolerance 500 ms"),
        "{detail}"
    );
}
