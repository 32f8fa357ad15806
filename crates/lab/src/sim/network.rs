//! The in-memory network between simulated agents: every consensus message is delivered to each
//! neighbour after the scenario's one-way delay (± its jitter, uniform and per message, as
//! netem and lab-emu's `--netem` do, so messages may overtake each other), or lost with its
//! loss probability. Messages due in the same millisecond arrive in send order, so a run is
//! reproducible for a seed.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use spfc_wire::message;
use std::collections::VecDeque;

/// A message in flight.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    deliver_ms: u64,
    to: usize,
    msg: message::Repr,
}

/// Delay/loss link model shared by all agent pairs.
pub struct Network {
    delay_ms: u64,
    jitter_ms: f64,
    loss: f64,
    rng: StdRng,
    /// Sorted by delivery time, then send order.
    queue: VecDeque<InFlight>,
    pub sent: u64,
    pub lost: u64,
}

impl Network {
    /// `delay_ms` one-way delay (rounded to the 1 ms clock), `loss` ∈ [0, 1].
    pub fn new(delay_ms: f64, loss: f64, seed: u64) -> Network {
        Network {
            delay_ms: delay_ms.max(0.0).round() as u64,
            jitter_ms: 0.0,
            loss: if loss.is_finite() {
                loss.clamp(0.0, 1.0)
            } else {
                0.0
            },
            rng: StdRng::seed_from_u64(seed),
            queue: VecDeque::new(),
            sent: 0,
            lost: 0,
        }
    }

    /// Each message's delay drawn from `delay ± jitter_ms` (uniform, rounded to the 1 ms clock).
    pub fn with_jitter(mut self, jitter_ms: f64) -> Network {
        self.jitter_ms = if jitter_ms.is_finite() {
            jitter_ms.max(0.0)
        } else {
            0.0
        };
        self
    }

    /// Send `msg` at `now_ms` to every agent index in `to`.
    pub fn send(&mut self, now_ms: u64, to: &[usize], msg: message::Repr) {
        for &i in to {
            self.sent += 1;
            if self.loss > 0.0 && self.rng.random_bool(self.loss) {
                self.lost += 1;
                continue;
            }
            let mut delay = self.delay_ms;
            if self.jitter_ms > 0.0 {
                let j = self.rng.random_range(-self.jitter_ms..=self.jitter_ms);
                delay = (self.delay_ms as f64 + j).round().max(0.0) as u64;
            }
            let deliver_ms = now_ms + delay;
            // Behind everything due at or before it: send order within a millisecond.
            let at = self.queue.partition_point(|m| m.deliver_ms <= deliver_ms);
            self.queue.insert(
                at,
                InFlight {
                    deliver_ms,
                    to: i,
                    msg,
                },
            );
        }
    }

    /// Hand every message due at or before `now_ms` to `deliver(to, msg)`.
    pub fn deliver(&mut self, now_ms: u64, mut deliver: impl FnMut(usize, message::Repr)) {
        while let Some(m) = self.queue.front() {
            if m.deliver_ms > now_ms {
                break;
            }
            let m = self.queue.pop_front().expect("front exists");
            deliver(m.to, m.msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_wire::message::Status;

    fn msg(seq: u64) -> message::Repr {
        message::Repr {
            agent: 1,
            epoch: 1,
            sequence: seq,
            sent_ns: 0,
            path_hash: 7,
            s: 1.0,
            sdot: 0.2,
            ey: 0.0,
            status: Status::READY,
        }
    }

    #[test]
    fn delivers_after_the_delay_in_order() {
        let mut n = Network::new(3.0, 0.0, 1);
        n.send(10, &[0, 2], msg(1));
        n.send(11, &[0], msg(2));
        let mut got = Vec::new();
        n.deliver(12, |to, m| got.push((to, m.sequence)));
        assert!(got.is_empty(), "nothing before 13 ms");
        n.deliver(13, |to, m| got.push((to, m.sequence)));
        assert_eq!(got, vec![(0, 1), (2, 1)]);
        n.deliver(20, |to, m| got.push((to, m.sequence)));
        assert_eq!(got.last(), Some(&(0, 2)));
    }

    #[test]
    fn jitter_spreads_delays_within_bounds_and_reorders() {
        let mut n = Network::new(10.0, 0.0, 4).with_jitter(5.0);
        for k in 0..2000 {
            n.send(k, &[0], msg(k + 1));
        }
        let mut got = Vec::new();
        for t in 0..2100 {
            n.deliver(t, |_, m| got.push((t, m.sequence)));
        }
        assert_eq!(got.len(), 2000);
        let delays: Vec<u64> = got.iter().map(|&(t, s)| t - (s - 1)).collect();
        assert!(delays.iter().all(|d| (5..=15).contains(d)), "10 ± 5 ms");
        assert!(
            delays.contains(&5) && delays.contains(&15),
            "both ends reached"
        );
        let reordered = got.windows(2).filter(|w| w[1].1 < w[0].1).count();
        assert!(reordered > 100, "{reordered}");
        assert!(
            got.windows(2).all(|w| w[0].0 <= w[1].0),
            "delivered in time order"
        );
    }

    #[test]
    fn loss_drops_about_the_configured_fraction_reproducibly() {
        let count = |seed| {
            let mut n = Network::new(0.0, 0.2, seed);
            for k in 0..5000 {
                n.send(k, &[0], msg(k + 1));
            }
            let mut c = 0;
            n.deliver(u64::MAX, |_, _| c += 1);
            (c, n.lost)
        };
        let (c, lost) = count(5);
        assert_eq!(c + lost, 5000);
        assert!((800..1200).contains(&lost), "{lost}");
        assert_eq!(count(5), (c, lost), "same seed, same losses");
    }
}
