//! The agent's status report to the lab station ([`spfc_wire::report`]).
//!
//! The control loop publishes what it knows after each step into a [`Board`] of atomics
//! (relaxed stores: no lock, no allocation, no I/O); the latency monitor publishes the
//! control-step p99 of its last interval. A normal-priority `spfc-status` thread reads both
//! five times a second and sends one authenticated report to the formation's `station`
//! address only. Fields may come from neighbouring steps (each one is whole); the station
//! shows a snapshot, not a step.

use spfc_core::control::Reason;
use spfc_core::formation::Counters;
use spfc_hal::base::{BaseState, OiMode};
use spfc_hal::clock::unix_ns;
use spfc_wire::{Key, report};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// Reports per second.
pub const RATE_HZ: f64 = 5.0;

/// The driver's OI mode as the report carries it.
fn wire_mode(m: OiMode) -> report::OiMode {
    match m {
        OiMode::Unknown => report::OiMode::Unknown,
        OiMode::Off => report::OiMode::Off,
        OiMode::Passive => report::OiMode::Passive,
        OiMode::Safe => report::OiMode::Safe,
        OiMode::Full => report::OiMode::Full,
    }
}

/// The latest values, written by the control loop, read by the sender.
#[derive(Debug)]
pub struct Board {
    voltage: AtomicU64,
    charge: AtomicU64,
    capacity: AtomicU64,
    accepted: AtomicU64,
    lost: AtomicU64,
    /// mode code | reason << 8 | heard << 16 | total << 24 | flags << 32.
    packed: AtomicU64,
}

/// What one step tells the board.
#[derive(Debug, Clone, Copy)]
pub struct StepFacts {
    pub reason: Reason,
    pub stalled: bool,
    pub degraded: bool,
    pub neighbours_heard: usize,
    pub neighbours_total: usize,
    pub consensus: Option<Counters>,
}

impl Default for Board {
    /// Nothing known yet: the battery is NaN (not 0 V), the reason 0 (no step).
    fn default() -> Board {
        let nan = || AtomicU64::new(f64::NAN.to_bits());
        Board {
            voltage: nan(),
            charge: nan(),
            capacity: nan(),
            accepted: AtomicU64::new(0),
            lost: AtomicU64::new(0),
            packed: AtomicU64::new(0),
        }
    }
}

impl Board {
    /// Called by the control loop after each step: relaxed atomic stores only.
    pub fn publish(&self, f: &StepFacts, base: &BaseState) {
        let r = Ordering::Relaxed;
        // Before the robot's first decoded frame its battery is not known (not 0 V).
        let known = |x: f64| if base.frames_good > 0 { x } else { f64::NAN };
        self.voltage.store(known(base.voltage_v).to_bits(), r);
        self.charge.store(known(base.charge_ah).to_bits(), r);
        self.capacity.store(known(base.capacity_ah).to_bits(), r);
        if let Some(c) = f.consensus {
            self.accepted.store(c.accepted, r);
            self.lost.store(c.lost, r);
        }
        let flags =
            u64::from(f.degraded) | u64::from(f.stalled) << 1 | u64::from(base.connected) << 2;
        let byte = |n: usize| n.min(255) as u64;
        self.packed.store(
            u64::from(report::mode_code(wire_mode(base.mode)))
                | u64::from(f.reason.code()) << 8
                | byte(f.neighbours_heard) << 16
                | byte(f.neighbours_total) << 24
                | flags << 32,
            r,
        );
    }

    /// The report the board holds now (sequence and times filled by the caller).
    pub fn snapshot(&self, agent: u32, step_p99_ns: u64) -> report::Repr {
        let r = Ordering::Relaxed;
        let f = |a: &AtomicU64| f64::from_bits(a.load(r));
        let p = self.packed.load(r);
        let flags = (p >> 32) as u8;
        report::Repr {
            agent,
            epoch: 0,
            sequence: 0,
            sent_ns: 0,
            degraded: flags & 1 != 0,
            stalled: flags & 2 != 0,
            base_connected: flags & 4 != 0,
            mode: report::mode_from_code(p as u8).unwrap_or_default(),
            voltage_v: f(&self.voltage),
            charge_ah: f(&self.charge),
            capacity_ah: f(&self.capacity),
            step_p99_us: if step_p99_ns == 0 {
                f64::NAN
            } else {
                step_p99_ns as f64 / 1e3
            },
            accepted: self.accepted.load(r),
            lost: self.lost.load(r),
            reason: (p >> 8) as u8,
            neighbours_heard: (p >> 16) as u8,
            neighbours_total: (p >> 24) as u8,
        }
    }
}

/// Body of the `spfc-status` thread: a report to `station` every 1/[`RATE_HZ`] s until
/// `stop`. Send errors are counted and said once (the station may not be up yet).
#[allow(clippy::too_many_arguments)]
pub fn run(
    sock: UdpSocket,
    station: SocketAddr,
    key: Key,
    agent: u32,
    board: Arc<Board>,
    step_p99: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    prefix: String,
) -> u64 {
    let epoch = unix_ns();
    let mut buf = [0u8; report::LEN];
    let (mut sequence, mut errors) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        sequence += 1;
        let r = report::Repr {
            epoch,
            sequence,
            sent_ns: unix_ns(),
            ..board.snapshot(agent, step_p99.load(Ordering::Relaxed))
        };
        let sent = r
            .emit(&mut buf, &key)
            .map_err(|e| e.to_string())
            .and_then(|n| sock.send_to(&buf[..n], station).map_err(|e| e.to_string()));
        if let Err(e) = sent {
            if errors == 0 {
                spfc_logs::say!("{prefix}: status report to the station {station}: {e}");
            }
            errors += 1;
        }
        std::thread::sleep(Duration::from_secs_f64(1.0 / RATE_HZ));
    }
    errors
}

/// The board and the running `spfc-status` thread (its result: send errors).
pub type Started = (Arc<Board>, std::thread::JoinHandle<Option<u64>>);

/// Start the `spfc-status` thread if the formation names a station; its socket is bound on
/// the agent's consensus IP. Returns the board for the control loop.
pub fn start(
    formation: &spfc_core::formation::Formation,
    local_ip: std::net::IpAddr,
    agent: u32,
    step_p99: &Arc<AtomicU64>,
    (fault, stop): (&Arc<AtomicBool>, &Arc<AtomicBool>),
    prefix: &str,
) -> Result<Option<Started>, String> {
    let Some(station) = formation.station else {
        return Ok(None);
    };
    let sock = UdpSocket::bind((local_ip, 0))
        .map_err(|e| format!("status report socket {local_ip}:0: {e}"))?;
    let board = Arc::new(Board::default());
    let (b, p, s, k) = (
        board.clone(),
        step_p99.clone(),
        stop.clone(),
        formation.key.clone(),
    );
    let prefix = prefix.to_string();
    let t = crate::spawn("spfc-status", fault, stop, move || {
        run(sock, station, k, agent, b, p, s, prefix)
    });
    Ok(Some((board, t)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The board over a real loopback socket: what the control loop published is what the
    /// station parses, at about [`RATE_HZ`].
    #[test]
    fn the_sender_reports_the_board_to_the_station_at_its_rate() {
        let station = UdpSocket::bind("127.0.0.1:0").unwrap();
        station
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let key = Key::new(&[3; 32]);
        let board = Arc::new(Board::default());
        let board_new = Board::default().snapshot(2, 0);
        assert!(board_new.voltage_v.is_nan() && board_new.reason == 0);
        let base = BaseState {
            connected: true,
            frames_good: 10,
            mode: OiMode::Full,
            voltage_v: 14.8,
            charge_ah: 2.0,
            capacity_ah: 3.0,
            ..BaseState::default()
        };
        let consensus = Counters {
            accepted: 40,
            lost: 2,
            ..Counters::default()
        };
        board.publish(
            &StepFacts {
                reason: Reason::Stalled,
                stalled: true,
                degraded: true,
                neighbours_heard: 1,
                neighbours_total: 2,
                consensus: Some(consensus),
            },
            &base,
        );
        let p99 = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let to = station.local_addr().unwrap();
        let t = {
            let (b, p, s, k) = (board.clone(), p99.clone(), stop.clone(), key.clone());
            let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
            std::thread::spawn(move || run(sock, to, k, 2, b, p, s, "t".into()))
        };
        let mut buf = [0u8; 256];
        let mut got = Vec::new();
        let t0 = std::time::Instant::now();
        while got.len() < 4 {
            let n = station.recv(&mut buf).unwrap();
            got.push(report::Repr::parse_bytes(&buf[..n], &key).unwrap());
            if got.len() == 1 {
                p99.store(750_000, Ordering::Relaxed);
            }
        }
        let el = t0.elapsed().as_secs_f64();
        stop.store(true, Ordering::Relaxed);
        assert_eq!(t.join().unwrap(), 0);
        let r = got[0];
        assert_eq!((r.agent, r.sequence), (2, 1));
        assert_eq!(
            (r.voltage_v, r.charge_ah, r.capacity_ah, r.mode),
            (14.8, 2.0, 3.0, report::OiMode::Full)
        );
        assert!(r.degraded && r.stalled && r.base_connected);
        assert_eq!(Reason::from_code(r.reason), Some(Reason::Stalled));
        assert_eq!((r.neighbours_heard, r.neighbours_total), (1, 2));
        assert_eq!((r.accepted, r.lost), (40, 2));
        assert!(r.step_p99_us.is_nan(), "no interval yet");
        assert_eq!(got[3].step_p99_us, 750.0);
        assert_eq!(got[3].sequence, 4);
        assert!(got.iter().all(|g| g.epoch == r.epoch));
        // Three periods between the first and the fourth report.
        assert!(el > 2.5 / RATE_HZ && el < 6.0 / RATE_HZ, "{el:.3} s");
    }
}
