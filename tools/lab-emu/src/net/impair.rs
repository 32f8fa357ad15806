//! What `tc netem delay D J loss P` does to a link, in user space: this kernel has no netem
//! qdisc (`tc qdisc add … netem` answers "Specified qdisc kind is unknown"), so the emulated
//! network delays and drops frames itself, between two TAP devices.
//!
//! Semantics follow netem (iproute2 `man tc-netem`; Linux `net/sched/sch_netem.c`):
//! each frame is lost with probability P, otherwise held for D plus a jitter drawn uniformly
//! from [−J, J] (netem's `tabledist` without a distribution table is uniform `mu ± sigma`),
//! independently per frame, so frames may be reordered as netem's tfifo reorders them.
//! No correlation, no rate limit.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::BinaryHeap;
use std::fmt;
use std::time::Duration;

/// Delay, jitter and loss of one direction of a link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impairment {
    pub delay: Duration,
    pub jitter: Duration,
    /// Loss probability in [0, 1].
    pub loss: f64,
}

impl Impairment {
    pub const NONE: Impairment = Impairment {
        delay: Duration::ZERO,
        jitter: Duration::ZERO,
        loss: 0.0,
    };
    /// The thesis's measured Wi-Fi: about 4 ms per hop (docs/concepts/method.md §1), ± 2 ms, 2 % loss.
    pub const WIFI: Impairment = Impairment {
        delay: Duration::from_millis(4),
        jitter: Duration::from_millis(2),
        loss: 0.02,
    };

    /// Parse `DELAY_MS,JITTER_MS,LOSS_PERCENT`, e.g. `4,2,2`; `none` is `0,0,0`.
    pub fn parse(s: &str) -> Result<Impairment, String> {
        if s.trim() == "none" {
            return Ok(Impairment::NONE);
        }
        let v: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = |why: &str| {
            format!("{s:?}: {why}; allowed DELAY_MS,JITTER_MS,LOSS_PERCENT (e.g. 4,2,2) or none")
        };
        let [d, j, l] = v.as_slice() else {
            return Err(bad("expected three numbers"));
        };
        let num = |t: &str, what: &str| {
            t.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| bad(&format!("{what} {t:?} is not a number ≥ 0")))
        };
        let (d, j, l) = (num(d, "delay")?, num(j, "jitter")?, num(l, "loss")?);
        if d > 10_000.0 || j > d {
            return Err(bad("need 0 ≤ jitter ≤ delay ≤ 10000 ms"));
        }
        if l > 100.0 {
            return Err(bad("loss is a percentage, 0…100"));
        }
        Ok(Impairment {
            delay: Duration::from_secs_f64(d / 1000.0),
            jitter: Duration::from_secs_f64(j / 1000.0),
            loss: l / 100.0,
        })
    }

    pub fn is_none(&self) -> bool {
        self.delay.is_zero() && self.loss == 0.0
    }
}

impl fmt::Display for Impairment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ms ± {} ms, {} % loss",
            self.delay.as_secs_f64() * 1e3,
            self.jitter.as_secs_f64() * 1e3,
            self.loss * 100.0
        )
    }
}

/// Frames in flight on one direction of a link, released in order of their due time.
/// Buffers are recycled, so a busy link stops allocating once its pool has grown.
pub struct DelayLine {
    imp: Impairment,
    rng: StdRng,
    heap: BinaryHeap<Held>,
    pool: Vec<Vec<u8>>,
    seq: u64,
    /// Frames accepted, lost, and released.
    pub counters: Counters,
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counters {
    pub frames: u64,
    pub lost: u64,
    pub released: u64,
}

struct Held {
    due_ns: u64,
    seq: u64,
    frame: Vec<u8>,
}

impl PartialEq for Held {
    fn eq(&self, o: &Self) -> bool {
        (self.due_ns, self.seq) == (o.due_ns, o.seq)
    }
}
impl Eq for Held {}
impl PartialOrd for Held {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Held {
    // Earliest due first (BinaryHeap is a max-heap); equal times in arrival order.
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (o.due_ns, o.seq).cmp(&(self.due_ns, self.seq))
    }
}

impl DelayLine {
    pub fn new(imp: Impairment, seed: u64) -> DelayLine {
        DelayLine {
            imp,
            rng: StdRng::seed_from_u64(seed),
            heap: BinaryHeap::new(),
            pool: Vec::new(),
            seq: 0,
            counters: Counters::default(),
        }
    }

    /// A frame arrives at `now_ns`: lost, or held until its due time (returned).
    pub fn push(&mut self, now_ns: u64, frame: &[u8]) -> Option<u64> {
        self.counters.frames += 1;
        if self.imp.loss > 0.0 && self.rng.random_bool(self.imp.loss.min(1.0)) {
            self.counters.lost += 1;
            return None;
        }
        let d = self.imp.delay.as_nanos() as f64;
        let j = self.imp.jitter.as_nanos() as f64;
        let held = if j > 0.0 {
            d + self.rng.random_range(-j..=j)
        } else {
            d
        };
        let due_ns = now_ns + held.max(0.0) as u64;
        let mut buf = self.pool.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(frame);
        self.seq += 1;
        self.heap.push(Held {
            due_ns,
            seq: self.seq,
            frame: buf,
        });
        Some(due_ns)
    }

    /// When the next frame is due, if any is held.
    pub fn next_due(&self) -> Option<u64> {
        self.heap.peek().map(|h| h.due_ns)
    }

    /// Hand every frame due by `now_ns` to `out`, earliest first.
    pub fn release(&mut self, now_ns: u64, mut out: impl FnMut(&[u8])) {
        while self.heap.peek().is_some_and(|h| h.due_ns <= now_ns) {
            let Some(h) = self.heap.pop() else { break };
            out(&h.frame);
            self.counters.released += 1;
            self.pool.push(h.frame);
        }
    }

    pub fn held(&self) -> usize {
        self.heap.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_accepts_netem_like_triples_and_names_bad_values() {
        assert_eq!(Impairment::parse("4,2,2").unwrap(), Impairment::WIFI);
        assert_eq!(Impairment::parse("none").unwrap(), Impairment::NONE);
        let i = Impairment::parse("0, 0, 20").unwrap();
        assert_eq!(i.loss, 0.2);
        for (bad, says) in [
            ("4,2", "three numbers"),
            ("4,x,2", "jitter \"x\""),
            ("2,4,1", "jitter ≤ delay"),
            ("4,2,120", "percentage"),
            ("-1,0,0", "delay \"-1\""),
        ] {
            let e = Impairment::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn delays_lie_in_delay_plus_minus_jitter_with_uniform_spread() {
        let mut l = DelayLine::new(Impairment::WIFI, 7);
        let mut held = Vec::new();
        for k in 0..20_000u64 {
            let now = k * 1_000_000;
            if let Some(due) = l.push(now, &[1, 2, 3]) {
                held.push((due - now) as f64 / 1e6);
            }
        }
        let lost = l.counters.lost as f64 / l.counters.frames as f64;
        assert!((0.015..0.025).contains(&lost), "loss {lost}");
        assert!(held.iter().all(|d| (2.0..=6.0).contains(d)), "range");
        let mean = held.iter().sum::<f64>() / held.len() as f64;
        assert!((mean - 4.0).abs() < 0.05, "mean {mean}");
        // Uniform on [2, 6]: a quarter of the mass in each 1 ms band.
        let low = held.iter().filter(|d| **d < 3.0).count() as f64 / held.len() as f64;
        assert!((low - 0.25).abs() < 0.02, "P(d < 3 ms) {low}");
    }

    #[test]
    fn frames_come_out_when_due_earliest_first_with_their_bytes() {
        let imp = Impairment {
            delay: Duration::from_millis(10),
            jitter: Duration::from_millis(9),
            loss: 0.0,
        };
        let mut l = DelayLine::new(imp, 3);
        let mut due = Vec::new();
        for k in 0..200u8 {
            due.push((l.push(u64::from(k) * 100_000, &[k; 5]).unwrap(), k));
        }
        assert_eq!(l.held(), 200);
        let mut out = Vec::new();
        let mut t = 0;
        while l.held() > 0 {
            t += 250_000;
            l.release(t, |f| out.push((t, f.to_vec())));
        }
        due.sort();
        assert_eq!(out.len(), 200);
        for ((d, k), (t, f)) in due.iter().zip(&out) {
            assert_eq!(f, &vec![*k; 5]);
            assert!(*t >= *d && *t < d + 250_000, "released at {t}, due {d}");
        }
        // Jitter larger than the spacing reorders, as netem does.
        assert!(out.windows(2).any(|w| w[0].1[0] > w[1].1[0]));
        assert_eq!(l.counters.released, 200);
    }

    #[test]
    fn no_impairment_is_a_plain_wire() {
        let mut l = DelayLine::new(Impairment::NONE, 1);
        assert_eq!(l.push(5, b"abc"), Some(5));
        let mut got = Vec::new();
        l.release(5, |f| got.extend_from_slice(f));
        assert_eq!(got, b"abc");
        assert!(Impairment::NONE.is_none() && !Impairment::WIFI.is_none());
    }
}
