//! The emulated lab network for real: namespaces, a bridge, TAP links with delay and loss,
//! datagrams and NatNet-style multicast crossing it, and nothing left behind. Needs root;
//! without it each test says so and passes (CI runs as root, `.ci/run` checks).

use lab_emu::net::{self, Impairment, NetLab, Spec, ns};
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

fn root() -> bool {
    // SAFETY: geteuid(2) cannot fail.
    let r = unsafe { libc::geteuid() } == 0;
    if !r {
        eprintln!("SKIPPED: network namespaces need root");
    }
    r
}

fn ours(lab_prefix: &str) -> Vec<String> {
    ns::list()
        .into_iter()
        .filter(|n| n.starts_with(&format!("{lab_prefix}-")))
        .collect()
}

/// A socket bound inside a namespace (it stays there whatever thread uses it).
fn udp_in(host: &net::Host, port: u16) -> UdpSocket {
    let addr = SocketAddrV4::new(host.addr, port);
    ns::within(&host.ns, move || UdpSocket::bind(addr)).unwrap()
}

#[test]
fn robot_to_robot_datagrams_see_the_configured_delay_and_loss() {
    if !root() {
        return;
    }
    let mut lab = NetLab::create(Spec {
        agents: 2,
        egress: Impairment::WIFI,
        ingress: Impairment::NONE,
        seed: 11,
    })
    .unwrap();
    assert_eq!(ours(&lab.prefix).len(), 4, "bridge, emulator, two robots");
    let a = udp_in(&lab.agents[0], 6000);
    let b = udp_in(&lab.agents[1], 6000);
    b.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let to = SocketAddrV4::new(lab.agents[1].addr, 6000);
    // Warm up ARP (its frames are impaired too), then 2000 stamped datagrams at 500 Hz.
    let t0 = Instant::now();
    let mut buf = [0u8; 64];
    for _ in 0..20 {
        a.send_to(&[0xff; 8], to).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    while b.recv_from(&mut buf).is_ok() {}
    let n = 2000u32;
    let recv = std::thread::spawn(move || {
        let mut delays = Vec::new();
        let mut buf = [0u8; 64];
        while let Ok((k, _)) = b.recv_from(&mut buf) {
            if k == 12 {
                let sent = u64::from_le_bytes(buf[4..12].try_into().unwrap());
                delays.push((t0.elapsed().as_nanos() as u64 - sent) as f64 / 1e6);
            }
        }
        delays
    });
    for i in 0..n {
        let mut m = [0u8; 12];
        m[..4].copy_from_slice(&i.to_le_bytes());
        m[4..].copy_from_slice(&(t0.elapsed().as_nanos() as u64).to_le_bytes());
        a.send_to(&m, to).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut d = recv.join().unwrap();
    d.sort_by(f64::total_cmp);
    let lost = 1.0 - d.len() as f64 / f64::from(n);
    let median = d[d.len() / 2];
    eprintln!(
        "{} of {n} received, loss {:.2} %, one-way delay p1 {:.2} / median {:.2} / p99 {:.2} ms",
        d.len(),
        lost * 100.0,
        d[d.len() / 100],
        median,
        d[d.len() * 99 / 100]
    );
    // 2 % of 2000 is 40 ± 6.3 (1σ); the bounds are ±3σ and then some.
    assert!((0.008..0.035).contains(&lost), "loss {lost}");
    assert!((3.7..5.0).contains(&median), "median {median} ms");
    assert!(d[d.len() / 100] >= 1.9, "nothing faster than 4 − 2 ms");
    let stats = lab.finish();
    assert_eq!(stats.len(), 2);
    assert!(stats[0].egress.frames >= u64::from(n));
    assert_eq!(stats[1].egress.lost, 0, "robot 2 sent only ARP replies");
    let prefix = lab.prefix.clone();
    drop(lab);
    assert!(ours(&prefix).is_empty(), "left behind: {:?}", ours(&prefix));
}

#[test]
fn multicast_from_the_emulator_reaches_every_robot() {
    if !root() {
        return;
    }
    let lab = NetLab::create(Spec {
        agents: 3,
        egress: Impairment::NONE,
        ingress: Impairment::parse("1,0,0").unwrap(),
        seed: 1,
    })
    .unwrap();
    let group = Ipv4Addr::new(239, 255, 42, 99);
    let rx: Vec<UdpSocket> = lab
        .agents
        .iter()
        .map(|h| {
            let iface = h.addr;
            ns::within(&h.ns, move || {
                let s = UdpSocket::bind(SocketAddrV4::new(group, 1511))?;
                s.join_multicast_v4(&group, &iface)?;
                s.set_read_timeout(Some(Duration::from_millis(100)))?;
                Ok(s)
            })
            .unwrap()
        })
        .collect();
    let emu = lab.emu.addr;
    let tx = ns::within(&lab.emu.ns, move || {
        let s = UdpSocket::bind(SocketAddrV4::new(emu, 0))?;
        s.set_multicast_ttl_v4(1)?;
        Ok(s)
    })
    .unwrap();
    let mut got = vec![0; rx.len()];
    for _ in 0..50 {
        tx.send_to(b"frame", SocketAddrV4::new(group, 1511))
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
        for (g, s) in got.iter_mut().zip(&rx) {
            let mut b = [0u8; 16];
            while let Ok(n) = s.recv(&mut b) {
                *g += usize::from(&b[..n] == b"frame");
                s.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
            }
        }
    }
    assert!(got.iter().all(|g| *g >= 45), "frames per robot {got:?}");
}

#[test]
fn an_error_or_panic_half_way_leaves_no_namespace() {
    if !root() {
        return;
    }
    let prefix = std::panic::catch_unwind(|| {
        let lab = NetLab::create(Spec {
            agents: 1,
            egress: Impairment::WIFI,
            ingress: Impairment::NONE,
            seed: 1,
        })
        .unwrap();
        let p = lab.prefix.clone();
        assert_eq!(ours(&p).len(), 3);
        std::panic::panic_any(p);
    })
    .unwrap_err()
    .downcast::<String>()
    .unwrap();
    assert!(ours(&prefix).is_empty(), "left behind: {:?}", ours(&prefix));
    // A lab of a process that no longer exists (SIGKILLed) is removed by the next one.
    let stale = "spfc4000000x0-br";
    ns::ip(&["netns", "add", stale]).unwrap();
    let lab = NetLab::create(Spec {
        agents: 1,
        egress: Impairment::NONE,
        ingress: Impairment::NONE,
        seed: 1,
    })
    .unwrap();
    assert!(!ns::list().iter().any(|n| n == stale));
    drop(lab);
}
