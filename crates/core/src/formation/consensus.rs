//! The consensus reference speed (docs/concepts/method.md §6):
//!
//! ```text
//!     ṡ_ref,i = clip( ṡ_form − (g / |N_i|) Σ_{j∈N_i} [ (Δs_j − Δs_i) − (s_j − s_i) ], 0, ṡ_max )
//! ```
//!
//! over the *active* neighbours N_i (those heard within the timeout). An agent ahead of its slot
//! slows down, one behind speeds up; a stopped agent makes its neighbours wait. With no active
//! neighbour the agent drives at ṡ_form on its own (and its table reports degraded).
//!
//! **Clocks.** A neighbour's s is a few milliseconds old when used. It is extrapolated to `now`
//! as s_j + ṡ_j · age with age = (now − received_at) + latency: the arrival time on *our* clock
//! plus an assumed one-way latency. The sender's own timestamp is not used for this, because
//! the agents' monotonic clocks are on different machines and share no epoch; so no clock offset
//! has to be estimated, at the price of the latency being a configured constant (2 ms default;
//! the thesis measured ~4 ms per Wi-Fi hop, 73 ms worst case). The error this leaves is
//! ṡ_j × (true latency − assumed), 0.2 m/s × 10 ms = 2 mm.

use super::neighbours::NeighbourState;
use spfc_wire::message::Status;

/// Settings of the consensus law, from the formation table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsensusSettings {
    /// Consensus gain g (1/s). Default 0.3 (thesis).
    pub gain: f64,
    /// Formation speed ṡ_form (m/s). Default 0.2 (thesis).
    pub sdot_form: f64,
    /// Upper clip ṡ_max (m/s).
    pub sdot_max: f64,
    /// Assumed one-way message latency (s), added to every message's age.
    pub latency: f64,
    /// Stop while no neighbour is heard (the formation's `on_isolated`).
    pub stop_when_isolated: bool,
}

impl ConsensusSettings {
    /// The formation's settings with the agent's assumed latency.
    pub fn new(formation: &super::Formation, latency: f64) -> ConsensusSettings {
        ConsensusSettings {
            gain: formation.gain,
            sdot_form: formation.sdot_form,
            sdot_max: formation.sdot_max,
            latency,
            stop_when_isolated: formation.stop_when_isolated,
        }
    }
}

/// The reference speed and what it was made from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// ṡ_ref,i (m/s), clipped to [0, ṡ_max].
    pub sdot_ref: f64,
    /// max over active neighbours of |(Δs_j − Δs_i) − (s_j − s_i)| (m); 0 with none. The
    /// formation error along the path, for telemetry.
    pub formation_error: f64,
    /// Active neighbours used.
    pub neighbours: usize,
    /// The same law along the MPC horizon ([`ReferenceBasis::at`]).
    pub basis: ReferenceBasis,
}

/// The consensus law evaluated ahead of `now`, in closed form. With every running neighbour
/// predicted at its last reported ṡ_j (one not running stays put) and this agent advanced by
/// `d` metres in `τ` seconds, the bracket of neighbour j changes by (d − ṡ_j τ), so
///
/// ```text
///     ṡ_ref(τ, d) = clip( raw_now + g·mean_j(ṡ_j)·τ − g·d, 0, max )
/// ```
///
/// where raw_now is the unclipped law at `now` (with no neighbour: ṡ_form, and g counts as 0).
/// Equal to [`reference_profile`] up to rounding; small and `Copy`, so a decision can carry it
/// to the controller, which knows its own plan's timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceBasis {
    /// The unclipped law at `now` (m/s).
    pub raw: f64,
    /// g · mean over the active neighbours of their predicted ṡ_j (m/s²).
    pub rate: f64,
    /// g with neighbours, 0 without (1/s).
    pub gain: f64,
    /// Upper clip (m/s): ṡ_max, lowered by whatever cap the caller applies ([`Self::capped`]).
    pub max: f64,
}

impl ReferenceBasis {
    /// ṡ_ref `tau` s after `now`, this agent having advanced `d` m meanwhile; NaN gives 0.
    #[inline]
    pub fn at(&self, tau: f64, d: f64) -> f64 {
        let raw = self.raw + self.rate * tau - self.gain * d;
        if raw.is_nan() {
            0.0
        } else {
            // not clamp(): a negative cap must not panic
            raw.min(self.max).max(0.0)
        }
    }

    /// The same basis with its upper clip lowered to `cap` (a curvature cap).
    pub fn capped(self, cap: f64) -> ReferenceBasis {
        ReferenceBasis {
            max: self.max.min(cap),
            ..self
        }
    }
}

/// Longest age (s) a neighbour's s is extrapolated over: three control periods. A message
/// older than that (losses in a row) is carried no further: its ṡ is a measurement from then,
/// and a neighbour that stopped meanwhile would otherwise run away in our estimate.
pub const MAX_EXTRAPOLATION_S: f64 = 0.3;

/// Neighbour j's progress extrapolated to `now` (module doc: age from our arrival time plus the
/// assumed latency; a negative age, from a message stamped after `now`, counts as 0; capped at
/// [`MAX_EXTRAPOLATION_S`]). A neighbour that is not running (stopped, stalled, not started)
/// stays where it said it is.
pub fn extrapolate(n: &NeighbourState, now: f64, latency: f64) -> f64 {
    extrapolate_ahead(n, now, latency, 0.0)
}

/// [`extrapolate`], then `ahead` seconds further (a prediction along the MPC horizon, not
/// capped: only the message's age is).
fn extrapolate_ahead(n: &NeighbourState, now: f64, latency: f64, ahead: f64) -> f64 {
    if !n.status.contains(Status::RUNNING) || n.status.contains(Status::STOPPED) {
        return n.s;
    }
    let age = (now - n.received_at + latency).clamp(0.0, MAX_EXTRAPOLATION_S);
    n.s + n.sdot * (age + ahead)
}

/// ṡ_ref,i for the agent with offset `delta_s` at progress `s`, at time `now`, from its active
/// neighbours (e.g. `table.active()`). Never allocates.
pub fn reference_speed<'a>(
    settings: &ConsensusSettings,
    delta_s: f64,
    s: f64,
    now: f64,
    neighbours: impl IntoIterator<Item = &'a NeighbourState>,
) -> Reference {
    reference_ahead(settings, delta_s, s, now, 0.0, neighbours)
}

/// The speed neighbour `n` is predicted to keep: its last reported ṡ while running, 0 when it
/// is not ([`extrapolate_ahead`] holds such a neighbour where it is).
fn predicted_speed(n: &NeighbourState) -> f64 {
    if !n.status.contains(Status::RUNNING) || n.status.contains(Status::STOPPED) {
        0.0
    } else {
        n.sdot
    }
}

/// [`reference_speed`] with the neighbours predicted `ahead` seconds past `now`.
fn reference_ahead<'a>(
    settings: &ConsensusSettings,
    delta_s: f64,
    s: f64,
    now: f64,
    ahead: f64,
    neighbours: impl IntoIterator<Item = &'a NeighbourState>,
) -> Reference {
    let mut sum = 0.0;
    let mut sdot_sum = 0.0;
    let mut count = 0usize;
    let mut worst: f64 = 0.0;
    for n in neighbours {
        let sj = extrapolate_ahead(n, now, settings.latency, ahead);
        let e = (n.delta_s - delta_s) - (sj - s);
        sum += e;
        sdot_sum += predicted_speed(n);
        worst = worst.max(e.abs());
        count += 1;
    }
    let (raw, rate, gain) = if count == 0 {
        (settings.sdot_form, 0.0, 0.0)
    } else {
        let k = settings.gain / count as f64;
        (settings.sdot_form - k * sum, k * sdot_sum, settings.gain)
    };
    Reference {
        sdot_ref: if raw.is_nan() {
            0.0
        } else {
            raw.clamp(0.0, settings.sdot_max)
        },
        formation_error: worst,
        neighbours: count,
        basis: ReferenceBasis {
            raw,
            rate,
            gain,
            max: settings.sdot_max,
        },
    }
}

/// The thesis's recommendation (docs/concepts/method.md §9.3): instead of holding ṡ_ref constant over the
/// MPC horizon, evaluate the law at each horizon point. `points[k] = (τ_k, s_k)`: the agent's
/// own predicted progress s_k at τ_k seconds from `now` (e.g. from its previous plan);
/// neighbours are extrapolated to `now + τ_k` at their reported ṡ. Writes ṡ_ref,k into
/// `out[k]` for k < min(points, out); never allocates.
pub fn reference_profile<'a, I>(
    settings: &ConsensusSettings,
    delta_s: f64,
    now: f64,
    points: &[(f64, f64)],
    neighbours: I,
    out: &mut [f64],
) where
    I: IntoIterator<Item = &'a NeighbourState>,
    I::IntoIter: Clone,
{
    let neighbours = neighbours.into_iter();
    for (o, &(tau, s)) in out.iter_mut().zip(points) {
        *o = reference_ahead(settings, delta_s, s, now, tau.max(0.0), neighbours.clone()).sdot_ref;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> ConsensusSettings {
        ConsensusSettings {
            gain: 0.3,
            sdot_form: 0.2,
            sdot_max: 0.5,
            latency: 0.0,
            stop_when_isolated: true,
        }
    }

    fn n(id: u32, delta_s: f64, s: f64, sdot: f64, received_at: f64) -> NeighbourState {
        NeighbourState {
            id,
            delta_s,
            s,
            sdot,
            ey: 0.0,
            status: Status::RUNNING,
            sequence: 1,
            sent_ns: 0,
            received_at,
        }
    }

    #[test]
    fn in_formation_means_formation_speed() {
        // Agent 2 (Δs −0.6) at s = 1.4; agent 1 (Δs 0) at 2.0, agent 3 (Δs −0.6) at 1.4.
        let ns = [n(1, 0.0, 2.0, 0.0, 5.0), n(3, -0.6, 1.4, 0.0, 5.0)];
        let r = reference_speed(&settings(), -0.6, 1.4, 5.0, &ns);
        assert!((r.sdot_ref - 0.2).abs() < 1e-15 && r.formation_error < 1e-15);
        assert_eq!(r.neighbours, 2);
    }

    #[test]
    fn behind_speeds_up_ahead_slows_down_by_the_law() {
        // Agent 2 (Δs −0.6) at 1.3 is 0.1 m behind its slot relative to agent 1 (Δs 0, at 2.0)
        // and level with agent 3 (Δs −0.6, at 1.3): Σ = [0.6 − 0.7] + [0 − 0] = −0.1, so
        // ṡ_ref = 0.2 − (0.3/2)·(−0.1) = 0.215.
        let ns = [n(1, 0.0, 2.0, 0.0, 0.0), n(3, -0.6, 1.3, 0.0, 0.0)];
        let r = reference_speed(&settings(), -0.6, 1.3, 0.0, &ns);
        assert!((r.sdot_ref - 0.215).abs() < 1e-12, "{r:?}");
        assert!((r.formation_error - 0.1).abs() < 1e-12);
        // 0.1 m ahead of agent 1's slot: 0.2 − 0.15·0.1 = 0.185.
        let ns = [n(1, 0.0, 2.0, 0.0, 0.0), n(3, -0.6, 1.5, 0.0, 0.0)];
        let r = reference_speed(&settings(), -0.6, 1.5, 0.0, &ns);
        assert!((r.sdot_ref - 0.185).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn clipped_to_zero_and_the_maximum() {
        // 5 m ahead of the only neighbour: 0.2 − 0.3·5 < 0 → 0. 5 m behind: 1.7 → 0.5.
        let r = reference_speed(&settings(), 0.0, 5.0, 0.0, &[n(1, 0.0, 0.0, 0.0, 0.0)]);
        assert_eq!(r.sdot_ref, 0.0);
        let r = reference_speed(&settings(), 0.0, 0.0, 0.0, &[n(1, 0.0, 5.0, 0.0, 0.0)]);
        assert_eq!(r.sdot_ref, 0.5);
        // Alone: ṡ_form.
        let r = reference_speed(&settings(), 0.0, 0.0, 0.0, &[]);
        assert_eq!((r.sdot_ref, r.neighbours), (0.2, 0));
    }

    #[test]
    fn profile_predicts_the_gap_closing_over_the_horizon() {
        // Agent 2 is 0.1 m behind its slot relative to agent 1 (Δs 0, moving 0.2 m/s); over
        // the horizon it plans 0.25 m/s, so the gap closes by 0.05 m/s: at τ = 1 s the bracket
        // is −0.05 and ṡ_ref = 0.2 + 0.3·0.05 = 0.215; at τ = 0 it is 0.2 + 0.3·0.1 = 0.23.
        let ns = [n(1, 0.0, 2.0, 0.2, 0.0)];
        let points = [(0.0, 1.3), (1.0, 1.55), (2.0, 1.8)];
        let mut out = [f64::NAN; 4];
        reference_profile(&settings(), -0.6, 0.0, &points, &ns, &mut out);
        assert!((out[0] - 0.23).abs() < 1e-12, "{out:?}");
        assert!((out[1] - 0.215).abs() < 1e-12, "{out:?}");
        assert!((out[2] - 0.2).abs() < 1e-12, "{out:?}");
        assert!(out[3].is_nan(), "only as many as points");
    }

    #[test]
    fn the_closed_form_basis_is_the_profile() {
        // Two neighbours, one running at 0.25 m/s, one stopped (held where it is), heard
        // 50 ms ago: the basis evaluated at (τ, d) equals the law evaluated point by point.
        let stopped = NeighbourState {
            status: Status::RUNNING | Status::STOPPED,
            ..n(3, -0.6, 1.2, 0.3, 4.95)
        };
        let ns = [n(1, 0.0, 2.0, 0.25, 4.95), stopped];
        let s = ConsensusSettings {
            latency: 0.004,
            ..settings()
        };
        let points = [(0.0, 1.3), (0.4, 1.35), (1.3, 1.5), (4.0, 1.9), (2.0, 3.0)];
        let mut out = [0.0; 5];
        reference_profile(&s, -0.6, 5.0, &points, &ns, &mut out);
        let b = reference_speed(&s, -0.6, 1.3, 5.0, &ns).basis;
        for (&(tau, sk), o) in points.iter().zip(out) {
            let at = b.at(tau, sk - 1.3);
            assert!((at - o).abs() < 1e-12, "τ {tau}: basis {at} law {o}");
        }
        // the clip is exercised: 1.7 m ahead in 2 s the law is negative, so 0
        assert_eq!(out[4], 0.0, "{out:?}");
        // Alone: ṡ_form whatever τ and d.
        let b = reference_speed(&s, 0.0, 1.0, 0.0, &[]).basis;
        assert_eq!((b.at(0.0, 0.0), b.at(3.0, 1.0)), (0.2, 0.2));
        // A cap lowers the clip; a negative one gives 0, not a panic.
        assert_eq!(b.capped(0.1).at(0.0, 0.0), 0.1);
        assert_eq!(b.capped(-1.0).at(0.0, 0.0), 0.0);
    }

    #[test]
    fn neighbours_are_extrapolated_by_age_and_latency() {
        // Received 0.2 s ago at s = 1.0 moving 0.2 m/s, latency 10 ms: now at 1.0 + 0.2·0.21.
        let s = ConsensusSettings {
            latency: 0.01,
            stop_when_isolated: true,
            ..settings()
        };
        let m = n(1, 0.0, 1.0, 0.2, 2.0);
        assert!((extrapolate(&m, 2.2, 0.01) - 1.042).abs() < 1e-12);
        // So an agent at 1.042 with the same Δs is exactly in formation.
        let r = reference_speed(&s, 0.0, 1.042, 2.2, &[m]);
        assert!((r.sdot_ref - 0.2).abs() < 1e-12, "{r:?}");
        // A message from the future (clock jitter) is not extrapolated backwards.
        assert_eq!(extrapolate(&m, 1.0, 0.0), 1.0);
    }

    #[test]
    fn extrapolation_is_capped_in_time_and_stopped_neighbours_stay_put() {
        // Heard 2 s ago at 0.2 m/s: carried 0.3 s at most, not 2 s (0.4 m).
        let m = n(1, 0.0, 1.0, 0.2, 0.0);
        assert!((extrapolate(&m, 2.0, 0.002) - 1.06).abs() < 1e-12);
        // Stalled (STOPPED) or not started (READY only): no extrapolation at all, whatever ṡ
        // it last reported.
        for status in [Status::RUNNING | Status::STOPPED, Status::READY] {
            let m = NeighbourState { status, ..m };
            assert_eq!(extrapolate(&m, 0.1, 0.002), 1.0, "{status:?}");
        }
    }
}
