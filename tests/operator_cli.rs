//! `spfc keygen`, `spfc stop`, `spfc resume` and `plan --send` as an operator runs them: real
//! processes, the datagrams caught on loopback sockets standing in for the agents and checked
//! against the formation's station key.

mod common;

use common::SPFC;
use spfc_wire::command::{self, Command as Cmd};
use spfc_wire::{OperatorKey, parse_hex32, path_msg};
use std::net::UdpSocket;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn spfc(args: &[&str]) -> std::process::Output {
    Command::new(SPFC).args(args).output().expect("spawn spfc")
}

/// A fresh folder with lab keys from `spfc keygen` and a two-agent formation whose agents are
/// the returned sockets.
fn lab(name: &str) -> (PathBuf, [UdpSocket; 2]) {
    let dir = std::env::temp_dir().join(format!("spfc-opcli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = spfc(&["keygen", "--formation", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let socks = [(); 2].map(|_| {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        s
    });
    let port = |i: usize| socks[i].local_addr().unwrap().port();
    std::fs::write(
        dir.join("formation.toml"),
        format!(
            "name = \"pair\"\nkey_file = \"formation.key\"\nstation_key = \"station.pub\"\n\
             [agents.1]\ndelta_s = 0.0\naddress = \"127.0.0.1:{}\"\nneighbours = [2]\n\
             [agents.2]\ndelta_s = -0.6\naddress = \"127.0.0.1:{}\"\nneighbours = [1]\n",
            port(0),
            port(1)
        ),
    )
    .unwrap();
    (dir, socks)
}

fn public(dir: &Path) -> OperatorKey {
    let b = parse_hex32(&std::fs::read_to_string(dir.join("station.pub")).unwrap()).unwrap();
    OperatorKey::from_bytes(&b).unwrap()
}

/// Every datagram waiting on `s`.
fn drain(s: &UdpSocket) -> Vec<Vec<u8>> {
    let mut got = Vec::new();
    let mut buf = [0u8; 2048];
    while let Ok(n) = s.recv(&mut buf) {
        got.push(buf[..n].to_vec());
    }
    got
}

#[test]
fn stop_and_resume_are_signed_repeated_for_a_second_and_numbered_upwards() {
    let (dir, socks) = lab("stop");
    let f = dir.join("formation.toml");
    let key = public(&dir);
    let mut last = 0;
    for (verb, want) in [("stop", Cmd::StopAll), ("resume", Cmd::Resume)] {
        let t0 = std::time::Instant::now();
        let out = spfc(&[verb, "--formation", f.to_str().unwrap()]);
        let took = t0.elapsed();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(took >= Duration::from_millis(1000), "{verb} took {took:?}");
        let mut numbers = Vec::new();
        for s in &socks {
            let got = drain(s);
            // Every 50 ms for 1 s: 21 copies, byte for byte the same.
            assert_eq!(got.len(), 21, "{verb}");
            assert!(got.windows(2).all(|w| w[0] == w[1]));
            let c = command::Repr::parse_bytes(&got[0], &key).unwrap();
            assert_eq!(c.command, want);
            assert!(c.number > last, "numbers only grow");
            numbers.push(c.number);
        }
        // One number for the whole formation.
        assert_eq!(numbers[0], numbers[1]);
        last = numbers[0];
    }
    // The station persisted its number.
    let n: u64 = std::fs::read_to_string(dir.join("station.number"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert_eq!(n, last);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_send_is_signed_with_the_station_key_and_numbered() {
    let (dir, socks) = lab("plan");
    let key = public(&dir);
    let mut files = Vec::new();
    for id in [1, 2] {
        let a = dir.join(format!("agent{id}.toml"));
        std::fs::write(
            &a,
            format!(
                "[agent]\nid = {id}\n[robot]\nport = \"/dev/null\"\n[path]\nsource = \"planner\"\n\
                 [formation]\nfile = \"formation.toml\"\n[log]\ndir = \"log{id}\"\n"
            ),
        )
        .unwrap();
        files.push(a.display().to_string());
    }
    let mut plans = Vec::new();
    for _ in 0..2 {
        let mut args = vec![
            "plan", "--from", "0,0,0", "--to", "3,0,0", "--radius", "1", "--send",
        ];
        args.extend(files.iter().map(String::as_str));
        let out = spfc(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got = drain(&socks[0]);
        assert_eq!(got.len(), 5, "five copies");
        plans.push(path_msg::Repr::parse_bytes(&got[0], &key).unwrap());
        assert_eq!(drain(&socks[1]).len(), 5);
    }
    assert!(plans[1].plan > plans[0].plan, "plan numbers only grow");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lab_keys_must_be_owner_only_and_test_keys_are_refused() {
    let (dir, _socks) = lab("perm");
    let f = dir.join("formation.toml");
    let secret = dir.join("station.key");
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o640)).unwrap();
    let out = spfc(&["stop", "--formation", f.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("run `chmod 600 {}`", secret.display())),
        "{err}"
    );
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o600)).unwrap();
    // The shipped test group key in a formation that does not say test_keys = true.
    std::fs::write(
        dir.join("formation.key"),
        include_str!("../config/triangle/formation.key"),
    )
    .unwrap();
    let out = spfc(&["stop", "--formation", f.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("a test group key shipped with spfc"), "{err}");
    assert!(err.contains("spfc keygen"), "{err}");
    // keygen never overwrites keys without --force.
    let out = spfc(&["keygen", "--formation", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("pass --force"));
    let _ = std::fs::remove_dir_all(&dir);
}
