//! The formation's neighbours (probe round trip against the configured latency) and the clock.

use super::Check;
use spfc_config::{self as config, AgentConfig};
use std::time::Duration;

/// Extrapolation error (m) a latency mismatch may cause before the neighbour check warns:
/// ṡ_form × |RTT/2 − configured latency| (formation/consensus.rs), a quarter of the 2 cm
/// tracking goal of the end-to-end tests.
const LATENCY_ERROR_BUDGET_M: f64 = 0.005;

pub(super) fn neighbours(cfg: &AgentConfig) -> Check {
    const C: &str = "neighbours";
    let (Some(sec), Ok(Some(f))) = (
        &cfg.formation,
        config::build_path(cfg).and_then(|p| config::load_formation(cfg, p.as_ref())),
    ) else {
        return Check::ok(C, "no [formation]: drives alone");
    };
    let Some(me) = f.member(cfg.agent.id) else {
        return Check::skip(C, "agent not in the formation");
    };
    let mut lines = Vec::new();
    let mut bad = Vec::new();
    for id in &me.neighbours {
        let Some(n) = f.member(*id) else { continue };
        let settings = latency_hist::probe::PingSettings {
            to: n.address,
            count: 20,
            rate_hz: 50.0,
            // The consensus datagram's size.
            size: spfc_wire::message::LEN,
            wait: Duration::from_millis(300),
            interval: Duration::from_secs(1),
            log: None,
        };
        let stop = std::sync::atomic::AtomicBool::new(false);
        match latency_hist::probe::ping(&settings, &stop) {
            Ok(o) if o.received > 0 => {
                let half = o.rtt_half.value_at_quantile(0.5) as f64 / 1e9;
                let err = f.sdot_form * (half - sec.latency).abs();
                lines.push(format!(
                    "agent {id} {}: RTT/2 {:.2} ms ({}/{} answered)",
                    n.address,
                    half * 1e3,
                    o.received,
                    o.sent
                ));
                if err > LATENCY_ERROR_BUDGET_M {
                    bad.push(format!(
                        "agent {id}: one-way {:.1} ms vs formation.latency {:.1} ms ({:.0} mm error)",
                        half * 1e3,
                        sec.latency * 1e3,
                        err * 1e3
                    ));
                }
            }
            Ok(_) | Err(_) => bad.push(format!(
                "agent {id} {}: no answer (its agent not running yet?)",
                n.address
            )),
        }
    }
    if bad.is_empty() {
        Check::ok(C, lines.join("; "))
    } else {
        Check::fail(
            C,
            bad.join("; "),
            "start the neighbours' agents (they answer probes on their consensus socket); set \
             [formation] latency to the measured one-way time",
        )
    }
}

pub(super) fn clock() -> Check {
    const C: &str = "clock";
    // SAFETY: modes = 0 only reads the kernel's NTP state.
    let (state, est_us) = unsafe {
        let mut t: libc::timex = std::mem::zeroed();
        let s = libc::adjtimex(&mut t);
        (s, t.esterror)
    };
    // Consensus never compares clocks of two agents (formation/consensus.rs, "Clocks"), so an
    // offset costs nothing in control; it only misaligns logs of different robots.
    if state == libc::TIME_ERROR {
        Check::fail(
            C,
            "system clock not synchronised (logs of different robots will not line up; \
             control does not use it)",
            "enable NTP: timedatectl set-ntp true (or chrony against the lab's server)",
        )
    } else {
        Check::ok(
            C,
            format!("synchronised (estimated error {est_us} µs); control does not use it"),
        )
    }
}
