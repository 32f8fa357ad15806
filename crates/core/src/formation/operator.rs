//! Which of the operator's signed datagrams an agent acts on: pure, time as an
//! argument. The signature ([`spfc_wire::sign`]) says the station made a datagram; this
//! gate says it is *new*:
//!
//! - one command number for plans, stop-all and resume, which the station only ever increases
//!   ([`next_number`]) and persists; an agent acts on a number once and never on one ≤ the
//!   last it acted on — across its own restarts too, since the executive persists
//!   [`Gate::last`] in the agent's state folder before acting;
//! - a plan's start instant must lie within [now − tolerance, now + [`MAX_START_AHEAD_S`]]:
//!   a recorded plan is useless once its start has passed, even to an agent that lost its
//!   state folder;
//! - a command must have been issued within [now − [`COMMAND_REPEAT_S`] − tolerance,
//!   now + tolerance].
//!
//! The station repeats a command (same number, same bytes) against loss; those copies are
//! [`OpRejection::Duplicate`], counted apart from replays of older numbers.

/// Longest a plan's start may lie ahead of the agent's wall clock (s).
pub const MAX_START_AHEAD_S: f64 = 120.0;
/// How long the station repeats one command (s).
pub const COMMAND_REPEAT_S: f64 = 1.0;

/// Why an authentic operator datagram is not acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpRejection {
    /// Its number is below the last acted on: a replay.
    Replay,
    /// Its number is the last acted on: the station's own repeat, or a replay of it.
    Duplicate,
    /// A plan whose start instant has passed.
    StartPassed,
    /// A plan whose start instant is more than [`MAX_START_AHEAD_S`] ahead.
    StartTooFar,
    /// A command issued outside the command window.
    Stale,
}

/// The agent's record of the operator's numbers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Gate {
    last: u64,
    tolerance_ns: u64,
}

impl Gate {
    /// A gate that has acted on numbers up to `last` (0: none yet); `clock_tolerance` (s) as
    /// in the formation file.
    pub fn new(last: u64, clock_tolerance: f64) -> Gate {
        Gate {
            last,
            tolerance_ns: (clock_tolerance.max(0.0) * 1e9) as u64,
        }
    }

    /// The newest number acted on: persist it before acting.
    pub fn last(&self) -> u64 {
        self.last
    }

    fn number(&self, n: u64) -> Result<(), OpRejection> {
        match n.cmp(&self.last) {
            core::cmp::Ordering::Greater => Ok(()),
            core::cmp::Ordering::Equal => Err(OpRejection::Duplicate),
            core::cmp::Ordering::Less => Err(OpRejection::Replay),
        }
    }

    /// May plan `plan` starting at `start_unix_ns` be taken at `now_unix_ns`? On `Ok` the
    /// number is used up.
    pub fn check_plan(
        &mut self,
        plan: u64,
        start_unix_ns: u64,
        now_unix_ns: u64,
    ) -> Result<(), OpRejection> {
        self.number(plan)?;
        if start_unix_ns.saturating_add(self.tolerance_ns) < now_unix_ns {
            return Err(OpRejection::StartPassed);
        }
        if start_unix_ns > now_unix_ns.saturating_add((MAX_START_AHEAD_S * 1e9) as u64) {
            return Err(OpRejection::StartTooFar);
        }
        self.last = plan;
        Ok(())
    }

    /// May command `number`, issued at `issued_unix_ns`, be acted on at `now_unix_ns`? On `Ok`
    /// the number is used up.
    pub fn check_command(
        &mut self,
        number: u64,
        issued_unix_ns: u64,
        now_unix_ns: u64,
    ) -> Result<(), OpRejection> {
        self.number(number)?;
        let oldest = (COMMAND_REPEAT_S * 1e9) as u64 + self.tolerance_ns;
        if issued_unix_ns.saturating_add(oldest) < now_unix_ns
            || issued_unix_ns > now_unix_ns.saturating_add(self.tolerance_ns)
        {
            return Err(OpRejection::Stale);
        }
        self.last = number;
        Ok(())
    }
}

/// The station's heartbeats (formation `station_heartbeat`). One is taken when it is signed,
/// issued within `clock_tolerance` of the receiver's clock, and issued after the last one taken:
/// a replayed heartbeat repeats an old instant, so a recording of the station cannot keep a
/// formation driving once the station is gone.
#[derive(Debug, Clone)]
pub struct HeartbeatGate {
    last_issued: u64,
    tolerance_ns: u64,
}

impl HeartbeatGate {
    pub fn new(clock_tolerance: f64) -> HeartbeatGate {
        HeartbeatGate {
            last_issued: 0,
            tolerance_ns: (clock_tolerance.max(0.0) * 1e9) as u64,
        }
    }

    /// May the heartbeat issued at `issued_unix_ns` count as the station heard at `now_unix_ns`?
    pub fn check(&mut self, issued_unix_ns: u64, now_unix_ns: u64) -> bool {
        let fresh = issued_unix_ns.saturating_add(self.tolerance_ns) >= now_unix_ns
            && issued_unix_ns <= now_unix_ns.saturating_add(self.tolerance_ns);
        if fresh && issued_unix_ns > self.last_issued {
            self.last_issued = issued_unix_ns;
            true
        } else {
            false
        }
    }
}

/// The sticky stop number of a stop-all signed by one of the formation's `stop_keys`: above
/// every number the station has had taken, and at least the stop's own instant, so a resume
/// the station signed before the stop (its numbers follow its clock, [`next_number`]) does not
/// release it. A stop key's stops are outside the station's numbers and judged by their instant
/// (a [`HeartbeatGate`] of their own): fresh, and newer than the last one taken.
pub fn stop_key_number(last_taken: u64, issued_unix_ns: u64) -> u64 {
    last_taken.saturating_add(1).max(issued_unix_ns)
}

/// The station's next command number after `last`: above it, and at least the wall clock
/// (UNIX ns), so a station that lost its counter file still moves forward while its clock is
/// right (MAVLink 2 signing does the same with its timestamp).
pub fn next_number(last: u64, now_unix_ns: u64) -> u64 {
    last.saturating_add(1).max(now_unix_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const NOW: u64 = 1_700_000_000 * S;

    #[test]
    fn a_heartbeat_counts_once_fresh_and_never_replayed() {
        let mut h = HeartbeatGate::new(0.5);
        assert!(h.check(NOW, NOW + S / 10));
        // The same one again (a replay), or an older one: not the station heard now.
        assert!(!h.check(NOW, NOW + S / 5));
        assert!(!h.check(NOW - S / 10, NOW + S / 5));
        // Older than the clock tolerance, or from the future beyond it.
        assert!(!h.check(NOW + S / 10, NOW + S));
        assert!(!h.check(NOW + 2 * S, NOW + S));
        assert!(h.check(NOW + S, NOW + S + S / 5));
    }

    #[test]
    fn a_stop_keys_stop_holds_above_the_station_numbers_taken_and_its_own_instant() {
        // The station's numbers run ahead of the clock (a counter raised faster than it).
        assert_eq!(stop_key_number(NOW + 5, NOW), NOW + 6);
        // Behind it: the stop's instant, so a resume numbered earlier cannot release it.
        assert_eq!(stop_key_number(NOW - S, NOW), NOW);
        assert!(next_number(NOW - S, NOW - S / 10) < stop_key_number(NOW - S, NOW));
        assert!(next_number(NOW - S, NOW + S / 10) >= stop_key_number(NOW - S, NOW));
        assert_eq!(stop_key_number(u64::MAX, 0), u64::MAX);
    }

    #[test]
    fn a_plan_is_taken_once_and_older_numbers_never() {
        let mut g = Gate::new(0, 0.5);
        assert_eq!(g.check_plan(10, NOW + 3 * S, NOW), Ok(()));
        assert_eq!(g.last(), 10);
        assert_eq!(
            g.check_plan(10, NOW + 3 * S, NOW),
            Err(OpRejection::Duplicate)
        );
        assert_eq!(g.check_plan(9, NOW + 3 * S, NOW), Err(OpRejection::Replay));
        // A restarted agent starts from its persisted number.
        let mut g = Gate::new(g.last(), 0.5);
        assert_eq!(
            g.check_plan(10, NOW + 3 * S, NOW),
            Err(OpRejection::Duplicate)
        );
        assert_eq!(g.check_command(11, NOW, NOW), Ok(()));
        assert_eq!(g.check_plan(10, NOW + 3 * S, NOW), Err(OpRejection::Replay));
    }

    #[test]
    fn start_must_lie_in_the_window_ahead() {
        let mut g = Gate::new(0, 0.5);
        // A plan whose start has passed must not move a parked formation.
        assert_eq!(g.check_plan(1, NOW - S, NOW), Err(OpRejection::StartPassed));
        assert_eq!(
            g.check_plan(1, NOW + 121 * S, NOW),
            Err(OpRejection::StartTooFar)
        );
        // A refused plan does not use up its number.
        assert_eq!(g.last(), 0);
        // Within the clock tolerance a just-passed start is still taken (starts at once).
        assert_eq!(g.check_plan(1, NOW - S / 4, NOW), Ok(()));
        assert_eq!(g.check_plan(2, NOW + 120 * S, NOW), Ok(()));
    }

    #[test]
    fn commands_have_a_window_covering_the_repeats() {
        let mut g = Gate::new(5, 0.5);
        // The last repeat of a stop is 1 s old: taken (by an agent that missed the first).
        assert_eq!(g.check_command(6, NOW - S, NOW), Ok(()));
        assert_eq!(
            g.check_command(7, NOW - 2 * S, NOW),
            Err(OpRejection::Stale)
        );
        assert_eq!(g.check_command(7, NOW + S, NOW), Err(OpRejection::Stale));
        assert_eq!(g.check_command(7, NOW + S / 4, NOW), Ok(()));
        assert_eq!(g.check_command(7, NOW, NOW), Err(OpRejection::Duplicate));
    }

    #[test]
    fn station_numbers_only_grow() {
        assert_eq!(next_number(0, NOW), NOW);
        assert_eq!(next_number(NOW + 5, NOW), NOW + 6);
        // A clock stepped back does not take the number back.
        assert_eq!(next_number(NOW, NOW - 10 * S), NOW + 1);
        assert_eq!(next_number(u64::MAX, NOW), u64::MAX);
    }
}
