//! The clock offset to every neighbour and to the station, by a timestamped probe exchange as
//! NTP makes it ([`spfc_wire::clock`]: t1 here, t2 and t3 there, t4 here again), against the
//! formation's `clock_tolerance`: state messages are taken only within that window of the
//! receiver's wall clock, so a neighbour whose clock is off by more hears nobody and is heard
//! by nobody.

use super::{Check, Status};
use spfc_config::{self as config, AgentConfig};
use spfc_hal::clock::unix_ns;
use spfc_wire::clock::{self, Repr, offset_and_delay};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Probes sent to each peer; the one with the shortest round trip is kept (NTP's clock
/// filter, RFC 5905 §10: the least-delayed sample has the least asymmetry error).
const PROBES: usize = 8;
/// How long one probe waits for its answer.
const PROBE_WAIT: Duration = Duration::from_millis(250);

/// One peer's measured offset (its clock minus ours) and round trip, seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub offset: f64,
    pub delay: f64,
    pub answered: usize,
}

/// Probe `to` [`PROBES`] times with the formation's key; `None` if nothing answered.
/// `answerer` is the id the answer must carry (0: the station).
pub fn measure(
    to: SocketAddr,
    key: &spfc_wire::Key,
    answerer: u32,
) -> std::io::Result<Option<Measured>> {
    let sock = UdpSocket::bind(if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" })?;
    let mut best: Option<Measured> = None;
    let mut answered = 0;
    let mut buf = [0u8; 2 * clock::LEN];
    let base = unix_ns() ^ (u64::from(std::process::id()) << 32);
    for k in 0..PROBES as u64 {
        let nonce = base.wrapping_add(k);
        let n = Repr::request(nonce, unix_ns())
            .emit(&mut buf, key)
            .map_err(std::io::Error::other)?;
        // t1 is in the datagram: send right after stamping it.
        sock.send_to(&buf[..n], to)?;
        let until = Instant::now() + PROBE_WAIT;
        while let Some(left) = until
            .checked_duration_since(Instant::now())
            .filter(|d| !d.is_zero())
        {
            sock.set_read_timeout(Some(left))?;
            let Ok((len, from)) = sock.recv_from(&mut buf) else {
                break;
            };
            let t4 = unix_ns();
            let Ok(r) = Repr::parse_bytes(&buf[..len], key) else {
                continue;
            };
            if from != to || !r.answer || r.nonce != nonce || r.answerer != answerer {
                continue;
            }
            answered += 1;
            let (offset, delay) = offset_and_delay(&r, t4);
            if best.is_none_or(|b| delay < b.delay) {
                best = Some(Measured {
                    offset,
                    delay,
                    answered: 0,
                });
            }
            break;
        }
    }
    Ok(best.map(|b| Measured { answered, ..b }))
}

/// Whether a measured offset leaves the replay window room: state messages arrive
/// `delay / 2` after they were stamped and are judged on the receiver's clock.
pub fn judge(m: &Measured, tolerance: f64) -> Status {
    let used = m.offset.abs() + m.delay / 2.0;
    if used > tolerance {
        Status::Fail
    } else if used > tolerance / 2.0 {
        Status::Warn
    } else {
        Status::Ok
    }
}

pub(super) fn offsets(cfg: &AgentConfig) -> Check {
    const C: &str = "clock offsets";
    let Ok(Some(f)) = config::build_path(cfg).and_then(|p| config::load_formation(cfg, p.as_ref()))
    else {
        return Check::ok(C, "no [formation]: no neighbour to agree with");
    };
    let Some(me) = f.member(cfg.agent.id) else {
        return Check::skip(C, "agent not in the formation");
    };
    let tol = f.clock_tolerance;
    let mut peers: Vec<(String, SocketAddr, u32)> = me
        .neighbours
        .iter()
        .filter_map(|id| {
            f.member(*id)
                .map(|n| (format!("agent {id}"), n.address, *id))
        })
        .collect();
    if let Some(st) = f.station {
        peers.push(("station".into(), st, 0));
    }
    let mut lines = Vec::new();
    let (mut fail, mut warn, mut silent) = (Vec::new(), Vec::new(), Vec::new());
    for (who, addr, id) in &peers {
        match measure(*addr, &f.key, *id) {
            Ok(Some(m)) => {
                let line = format!(
                    "{who} {addr}: offset {:+.1} ms, round trip {:.1} ms",
                    m.offset * 1e3,
                    m.delay * 1e3
                );
                match judge(&m, tol) {
                    Status::Fail => fail.push(line.clone()),
                    Status::Warn => warn.push(line.clone()),
                    _ => {}
                }
                lines.push(line);
            }
            Ok(None) => silent.push(format!("{who} {addr}: no answer")),
            Err(e) => silent.push(format!("{who} {addr}: {e}")),
        }
    }
    let detail = |extra: &[String]| {
        let mut all = lines.clone();
        all.extend(extra.iter().cloned());
        format!("{} (clock_tolerance {:.0} ms)", all.join("; "), tol * 1e3)
    };
    let fix_sync = "synchronise every netbook and the station to one NTP server on the lab network \
                    (chrony: `server LAB_SERVER iburst` in /etc/chrony/chrony.conf, then \
                    `chronyc tracking`); docs/guide/lab-bring-up.md, Clocks";
    if peers.is_empty() {
        Check::ok(C, "no neighbour and no station")
    } else if !fail.is_empty() {
        Check::fail(
            C,
            format!("beyond the replay window: {}", detail(&silent)),
            format!("{fix_sync}: their state messages are refused while the clocks differ"),
        )
    } else if !silent.is_empty() {
        Check {
            status: Status::Warn,
            fix: Some(
                "start the neighbours' agents and the station (they answer clock probes on \
                 their formation sockets), then run the doctor again"
                    .into(),
            ),
            ..Check::ok(C, detail(&silent))
        }
    } else if !warn.is_empty() {
        Check {
            status: Status::Warn,
            fix: Some(format!("{fix_sync}: more than half the window is used")),
            ..Check::ok(C, detail(&[]))
        }
    } else {
        Check::ok(C, detail(&[]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answerer(
        key: spfc_wire::Key,
        id: u32,
        skew_ns: i64,
    ) -> (SocketAddr, std::thread::JoinHandle<()>) {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = s.local_addr().unwrap();
        let h = std::thread::spawn(move || {
            s.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
            let mut b = [0u8; 256];
            for _ in 0..PROBES {
                let Ok((n, from)) = s.recv_from(&mut b) else {
                    return;
                };
                let now = || (unix_ns() as i64 + skew_ns) as u64;
                if Repr::answer_in_place(&mut b[..n], &key, id, now(), now) {
                    s.send_to(&b[..n], from).unwrap();
                }
            }
        });
        (addr, h)
    }

    #[test]
    fn a_peer_whose_clock_is_ahead_measures_ahead_and_fails_the_window() {
        let key = spfc_wire::Key::new(&[4; 32]);
        // 0.8 s ahead: beyond a 0.5 s tolerance. Loopback's round trip is well under 10 ms.
        let (addr, h) = answerer(key.clone(), 2, 800_000_000);
        let m = measure(addr, &key, 2).unwrap().expect("answered");
        h.join().unwrap();
        assert!((m.offset - 0.8).abs() < 0.01, "{m:?}");
        assert!(m.delay >= 0.0 && m.delay < 0.01, "{m:?}");
        assert_eq!(m.answered, PROBES);
        assert_eq!(judge(&m, 0.5), Status::Fail);
        assert_eq!(judge(&m, 2.0), Status::Ok);
        assert_eq!(judge(&m, 1.2), Status::Warn);
    }

    #[test]
    fn an_answer_under_another_key_or_from_another_id_is_not_taken() {
        let key = spfc_wire::Key::new(&[4; 32]);
        let (addr, h) = answerer(spfc_wire::Key::new(&[5; 32]), 2, 0);
        assert_eq!(measure(addr, &key, 2).unwrap(), None);
        h.join().unwrap();
        let (addr, h) = answerer(key.clone(), 3, 0);
        assert_eq!(measure(addr, &key, 2).unwrap(), None);
        h.join().unwrap();
    }
}
