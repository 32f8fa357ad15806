//! What a lab does to one agent that a shared virtual clock hides: its own clock
//! (offset and drift), its own control-period phase, mocap frames whose delay varies while
//! their stamps report the nominal latency, and commands that reach the wheels only after the
//! step's solve time. Every draw comes from the run's seed, on a stream of its own, so a
//! scenario without these keys runs exactly as before.

use super::robot::{Observation, Robot};
use crate::scenario::{Realism, Scenario};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::collections::VecDeque;

/// Mixed into the run's seed for the realism stream (the other streams are unchanged by it).
const STREAM: u64 = 0x7265_616c_6973_6d31;

/// The per-agent draws of one run, in formation order.
pub fn draw(r: &Realism, seed: u64, agents: usize) -> Vec<AgentLab> {
    let mut rng = StdRng::seed_from_u64(seed ^ STREAM);
    let offset = r.clock_offset_ms.max(0.0) / 1000.0;
    (0..agents)
        .map(|_| {
            let u = rng.random_range(-1.0..=1.0);
            let d = rng.random_range(-1.0..=1.0);
            AgentLab {
                // Shifted by the bound so no local clock reads below zero (UNIX-like stamps).
                epoch: offset,
                offset: u * offset,
                rate: 1.0 + d * r.clock_drift_ppm.max(0.0) * 1e-6,
                next_ms: 0.0,
                period_ms: 0.0,
                step_at: 0.0,
                reported: r.mocap_latency_ms.max(0.0) / 1000.0,
                jitter: r.mocap_jitter_ms.max(0.0) / 1000.0,
                rng: StdRng::seed_from_u64(rng.random()),
                solve: r.solve_delay_ms.fixed_s(),
                pending: VecDeque::new(),
            }
        })
        .collect()
}

/// Where each robot is placed (x, y, θ) around its slot (N(0, start_error_pos) per axis,
/// N(0, start_error_rot) in heading), in formation order, with the seed of its robot: the
/// run's first draws from `rng` (`spfc check` repeats them to check the forming motion).
pub fn placement(sc: &Scenario, rng: &mut StdRng) -> Vec<((f64, f64, f64), u64)> {
    let r = &sc.realism;
    let sigma = |s: f64| {
        Normal::new(0.0, s.max(0.0)).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("σ 0"))
    };
    let (pos, rot) = (
        sigma(r.start_error_pos),
        sigma(r.start_error_rot.to_radians()),
    );
    sc.slots()
        .into_iter()
        .map(|(_, slot)| {
            let pose = (
                slot.x + pos.sample(rng),
                slot.y + pos.sample(rng),
                spfc_core::path::wrap_angle(slot.theta + rot.sample(rng)),
            );
            (pose, rng.random())
        })
        .collect()
}

/// [`placement`] for `seed`, as `spfc sim --seed` places them.
pub fn placement_for_seed(sc: &Scenario, seed: u64) -> Vec<(f64, f64, f64)> {
    let mut rng = StdRng::seed_from_u64(seed);
    placement(sc, &mut rng)
        .into_iter()
        .map(|(p, _)| p)
        .collect()
}

/// One agent's clock, deadlines, mocap link and command path.
pub struct AgentLab {
    /// Local clock: `epoch + offset + t · rate` for true time `t` (s).
    epoch: f64,
    offset: f64,
    rate: f64,
    /// Next control deadline and the period, in true ms.
    next_ms: f64,
    period_ms: f64,
    /// True time (s) of the deadline being served.
    step_at: f64,
    /// Latency the frames' stamps report (s), and the ± spread of the real one (s).
    reported: f64,
    jitter: f64,
    rng: StdRng,
    /// Fixed command delay (s), or `None`: the step's measured wall-clock time.
    solve: Option<f64>,
    /// Commands on their way to the wheels: (true time due, v, w).
    pending: VecDeque<(f64, f64, f64)>,
}

impl Default for AgentLab {
    /// An ideal lab: the shared clock, no jitter, commands at once.
    fn default() -> Self {
        draw(&Realism::default(), 0, 1)
            .pop()
            .expect("one agent drawn")
    }
}

impl AgentLab {
    /// First deadline at `phase_ms`, then every `period_ms` of this agent's clock.
    pub fn start(&mut self, phase_ms: u64, period_ms: u64) {
        self.next_ms = phase_ms as f64;
        self.period_ms = period_ms as f64 / self.rate;
    }

    /// Whether a deadline falls on the 1 ms tick `t_ms` (true time); if so it is served now.
    pub fn due(&mut self, t_ms: u64) -> bool {
        if (t_ms as f64) + 1e-6 < self.next_ms {
            return false;
        }
        self.next_ms += self.period_ms.max(1.0);
        self.step_at = t_ms as f64 / 1000.0;
        true
    }

    /// This agent's clock reading at true time `t` (s).
    pub fn local(&self, t: f64) -> f64 {
        self.epoch + self.offset + t * self.rate
    }

    fn ideal_clock(&self) -> bool {
        self.epoch == 0.0 && self.offset == 0.0 && self.rate == 1.0
    }

    /// A frame on its way: it arrives its latency ± the jitter after exposure.
    pub fn arrive(&mut self, mut o: Observation) -> Observation {
        if self.jitter > 0.0 {
            let j = self.rng.random_range(-self.jitter..=self.jitter);
            o.received_at = (o.received_at + j).max(o.measured_at);
        }
        o
    }

    /// What the executive makes of a frame: its arrival on this agent's clock, less the
    /// latency the frame reports (`executive` takes `received − latency_s`).
    pub fn believed(&self, o: Observation) -> Observation {
        if self.ideal_clock() && self.jitter == 0.0 {
            return o;
        }
        let received_at = self.local(o.received_at);
        Observation {
            received_at,
            measured_at: received_at - self.reported,
            ..o
        }
    }

    /// The command of the step being served; it reaches the wheels after the solve delay
    /// (`solve_s`, the step's wall-clock time, when the delay is "measured").
    pub fn command(&mut self, v: f64, w: f64, solve_s: f64) {
        let delay = self.solve.unwrap_or(solve_s).max(0.0);
        self.pending.push_back((self.step_at + delay, v, w));
    }

    /// Hand every command due by true time `now` (s) to the robot, oldest first.
    pub fn apply(&mut self, now: f64, robot: &mut Robot) {
        while let Some(&(due, v, w)) = self.pending.front() {
            if due > now + 1e-9 {
                break;
            }
            self.pending.pop_front();
            robot.drive(v, w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::SolveDelay;

    fn lab() -> Realism {
        Realism {
            clock_offset_ms: 20.0,
            clock_drift_ppm: 50.0,
            mocap_latency_ms: 12.0,
            mocap_jitter_ms: 4.0,
            ..Realism::default()
        }
    }

    #[test]
    fn draws_are_seeded_and_within_their_bounds() {
        let a = draw(&lab(), 7, 200);
        let b = draw(&lab(), 7, 200);
        let c = draw(&lab(), 8, 200);
        let key =
            |v: &[AgentLab]| -> Vec<(f64, f64)> { v.iter().map(|l| (l.offset, l.rate)).collect() };
        assert_eq!(key(&a), key(&b), "same seed, same clocks");
        assert_ne!(key(&a), key(&c));
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for l in &a {
            assert!(l.offset.abs() <= 0.020 && (l.rate - 1.0).abs() <= 50e-6 + 1e-15);
            assert!(l.local(0.0) >= 0.0, "no clock below zero");
            lo = lo.min(l.offset);
            hi = hi.max(l.offset);
        }
        // Uniform over ±20 ms: 200 draws reach both ends.
        assert!(lo < -0.018 && hi > 0.018, "{lo} {hi}");
        let mean = a.iter().map(|l| l.offset).sum::<f64>() / 200.0;
        assert!(mean.abs() < 0.004, "{mean}");
    }

    #[test]
    fn frames_arrive_with_jitter_but_report_the_nominal_latency() {
        let mut l = draw(&lab(), 3, 1).pop().unwrap();
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for k in 0..2000 {
            let t = k as f64 / 120.0;
            let o = l.arrive(Observation {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                measured_at: t,
                received_at: t + 0.012,
            });
            let lat = o.received_at - t;
            assert!((0.008 - 1e-9..=0.016 + 1e-9).contains(&lat), "{lat}");
            (lo, hi) = (lo.min(lat), hi.max(lat));
            let b = l.believed(o);
            assert!((b.received_at - b.measured_at - 0.012).abs() < 1e-12);
            assert!((b.received_at - l.local(o.received_at)).abs() < 1e-12);
        }
        assert!(lo < 0.0085 && hi > 0.0155, "{lo} {hi}");
        // The ideal lab changes nothing.
        let i = AgentLab::default();
        let o = Observation {
            x: 1.0,
            y: 2.0,
            theta: 0.3,
            measured_at: 1.0,
            received_at: 1.005,
        };
        assert_eq!(i.believed(o), o);
        assert_eq!(i.local(3.25), 3.25);
    }

    #[test]
    fn placement_is_where_the_run_starts_its_robots() {
        let f = crate::scenario::scenarios_dir().join("triangle.toml");
        let mut sc = Scenario::load(&f).unwrap();
        sc.duration = 0.5;
        sc.realism.start_error_pos = 0.05;
        // Where they are placed, not where forming takes them: start at once.
        sc.controller.insert("forming".into(), false.into());
        let r = crate::sim::run(&sc, &crate::sim::SimOptions { seed: 4 }).unwrap();
        let placed = placement_for_seed(&sc, 4);
        let slots = sc.slots();
        for ((t, p), (_, slot)) in r.traces.iter().zip(&placed).zip(&slots) {
            let s = t.samples[0];
            assert_eq!((s.x, s.y, s.theta), *p);
            assert!((s.x - slot.x).hypot(s.y - slot.y) < 0.25, "near its slot");
        }
        assert_ne!(placed, placement_for_seed(&sc, 5));
    }

    #[test]
    fn drifting_deadlines_and_delayed_commands() {
        let r = Realism {
            solve_delay_ms: SolveDelay::Fixed(7.0),
            ..Realism::default()
        };
        let mut l = draw(&r, 1, 1).pop().unwrap();
        l.rate = 1.001;
        l.start(30, 100);
        let due: Vec<u64> = (0..100_000).filter(|&t| l.due(t)).collect();
        assert_eq!(due[0], 30);
        // 1000 deadlines of 100 ms on a clock 1000 ppm off: 100 ms further or closer.
        let expect = 30.0 + 999.0 * 100.0 / l.rate;
        assert!(
            (due[999] as f64 - expect).abs() <= 1.0,
            "{} {expect}",
            due[999]
        );
        assert!((due[999] as f64 - 99_930.0).abs() > 5.0, "the drift shows");
        let mut robot = Robot::new((0.0, 0.0, 0.0), 0.235, &Realism::default(), 1);
        let mut l = draw(&r, 1, 1).pop().unwrap();
        l.start(0, 100);
        assert!(l.due(0));
        l.command(0.2, 0.0, 0.0);
        l.apply(0.005, &mut robot);
        for _ in 0..20 {
            robot.tick(false);
        }
        assert_eq!(robot.v, 0.0, "not yet at 5 ms");
        l.apply(0.010, &mut robot);
        for _ in 0..20 {
            robot.tick(false);
        }
        assert!(robot.v > 0.0, "driving from 10 ms");
    }
}
