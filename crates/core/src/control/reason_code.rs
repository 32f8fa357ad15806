//! Wire codes of the command's [`Reason`], for the agent's status report to the lab station
//! (`spfc_wire::report`): a byte each, 0 meaning "no step yet". Codes are never reused; a
//! new reason gets the next one (the match makes the compiler ask).

use super::Reason;

impl Reason {
    /// The reason's wire code (1 ..= 13).
    pub fn code(self) -> u8 {
        match self {
            Reason::Tracking => 1,
            Reason::Fallback => 2,
            Reason::WaitingForPose => 3,
            Reason::StalePose => 4,
            Reason::BasePaused => 5,
            Reason::SolverStop => 6,
            Reason::Aligning => 7,
            Reason::EndOfPath => 8,
            Reason::Shutdown => 9,
            Reason::WaitingForStart => 10,
            Reason::Stalled => 11,
            Reason::Isolated => 12,
            Reason::Forming => 13,
        }
    }

    /// The reason of a wire code; `None` for 0 (no step yet) or a code this build does not
    /// know.
    pub fn from_code(c: u8) -> Option<Reason> {
        Reason::ALL.into_iter().find(|r| r.code() == c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reason_has_its_own_code_and_back() {
        let mut seen = std::collections::HashSet::new();
        for r in Reason::ALL {
            let c = r.code();
            assert!(c >= 1 && seen.insert(c), "{r:?} → {c}");
            assert_eq!(Reason::from_code(c), Some(r));
        }
        assert_eq!(Reason::from_code(0), None);
        assert_eq!(Reason::from_code(14), None);
        assert_eq!(Reason::from_code(255), None);
    }
}
