//! Where one agent stands between the operator's plans, as one state machine: every new path
//! is formed into before it starts, and a hold never forms.
//!
//! ```text
//!                 Plan              Start               EndOfPath
//!     NoPath ───────────▶ Forming ───────────▶ Running ───────────▶ Parked
//!                           ▲  ▲                  │                    │
//!                           │  └──────── Plan ────┘ (stopped only)     │
//!                           └────────────────── Plan ──────────────────┘
//!
//!     StopAll / Resume latch / release `stopped` in every phase; a Plan releases it too.
//! ```
//!
//! What the robot does follows from the phase and the latch alone ([`Phases::motion`]):
//! forming drives into the new path's start slot, running drives the path, and everything
//! else (no path, parked, stopped by the operator in any phase) stands still. A plan is the
//! only way into `Forming`, and every plan goes there, whatever the phase before: the first
//! plan, one after the end of a path, one after a stop-all. Whether a plan may be taken at
//! all (not while the formation drives) is [`super::Team`]'s policy, decided before the event.

/// The phase of one agent's path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No path yet (waiting for the planner's).
    NoPath,
    /// A path taken, its synchronised start not come: driving into the path's start slot,
    /// then standing in it.
    Forming,
    /// Started: driving the path at the consensus speed (0 while a neighbour is held).
    Running,
    /// At the end of the path, until the next plan.
    Parked,
}

/// What happens to an agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A new path is taken (the agent's own at start-up, or the operator's plan).
    Plan,
    /// The formation's synchronised start.
    Start,
    /// The controller reached the end of the path.
    EndOfPath,
    /// The operator's stop-all.
    StopAll,
    /// The operator's resume.
    Resume,
}

/// What the robot does in a phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    StandStill,
    /// Drive into the start slot of the path (forming).
    Form,
    /// Drive the path.
    Drive,
}

/// The state machine: the phase and the operator's stop-all latch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phases {
    phase: Phase,
    stopped: bool,
}

impl Phases {
    /// An agent with a path of its own forms into it at once; one without waits for a plan.
    pub fn new(have_path: bool) -> Phases {
        Phases {
            phase: if have_path {
                Phase::Forming
            } else {
                Phase::NoPath
            },
            stopped: false,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Held by the operator's stop-all.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// This path's start has come (running or parked at its end).
    pub fn started(&self) -> bool {
        matches!(self.phase, Phase::Running | Phase::Parked)
    }

    /// Apply `e`; returns whether the phase or the latch changed.
    pub fn on(&mut self, e: Event) -> bool {
        let before = *self;
        match e {
            Event::Plan => {
                self.phase = Phase::Forming;
                self.stopped = false;
            }
            Event::Start if self.phase == Phase::Forming => self.phase = Phase::Running,
            Event::EndOfPath if self.phase == Phase::Running => self.phase = Phase::Parked,
            Event::StopAll => self.stopped = true,
            Event::Resume => self.stopped = false,
            Event::Start | Event::EndOfPath => {}
        }
        *self != before
    }

    pub fn motion(&self) -> Motion {
        match (self.phase, self.stopped) {
            (_, true) | (Phase::NoPath | Phase::Parked, _) => Motion::StandStill,
            (Phase::Forming, false) => Motion::Form,
            (Phase::Running, false) => Motion::Drive,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Event::*;

    /// The machine after `events` from `new(have_path)`.
    fn after(have_path: bool, events: &[Event]) -> Phases {
        let mut p = Phases::new(have_path);
        for e in events {
            p.on(*e);
        }
        p
    }

    #[test]
    fn the_first_plan_forms_and_the_start_drives() {
        let p = after(false, &[]);
        assert_eq!((p.phase(), p.motion()), (Phase::NoPath, Motion::StandStill));
        let p = after(false, &[Plan]);
        assert_eq!((p.phase(), p.motion()), (Phase::Forming, Motion::Form));
        assert_eq!(after(true, &[]), p, "a path of its own is a first plan");
        let p = after(false, &[Plan, Start]);
        assert_eq!((p.phase(), p.motion()), (Phase::Running, Motion::Drive));
        assert!(p.started());
    }

    #[test]
    fn a_start_or_an_end_out_of_turn_changes_nothing() {
        for (events, e) in [
            (&[][..], Start),
            (&[][..], EndOfPath),
            (&[Plan][..], EndOfPath),
            (&[Plan, Start, EndOfPath][..], Start),
        ] {
            let mut p = after(false, events);
            let before = p;
            assert!(!p.on(e), "{events:?} then {e:?}");
            assert_eq!(p, before);
        }
    }

    #[test]
    fn the_end_of_the_path_parks_and_the_next_plan_forms_again() {
        let p = after(false, &[Plan, Start, EndOfPath]);
        assert_eq!((p.phase(), p.motion()), (Phase::Parked, Motion::StandStill));
        let p = after(false, &[Plan, Start, EndOfPath, Plan]);
        assert_eq!((p.phase(), p.motion()), (Phase::Forming, Motion::Form));
        assert!(!p.started());
    }

    #[test]
    fn a_stop_all_stands_still_in_every_phase_and_a_resume_goes_on_where_it_was() {
        for (events, phase, resumed) in [
            (&[][..], Phase::NoPath, Motion::StandStill),
            (&[Plan][..], Phase::Forming, Motion::Form),
            (&[Plan, Start][..], Phase::Running, Motion::Drive),
            (
                &[Plan, Start, EndOfPath][..],
                Phase::Parked,
                Motion::StandStill,
            ),
        ] {
            let mut p = after(false, events);
            assert!(p.on(StopAll), "{events:?}");
            assert_eq!((p.phase(), p.motion()), (phase, Motion::StandStill));
            assert!(!p.on(StopAll), "latched once");
            assert!(p.on(Resume));
            assert_eq!((p.phase(), p.motion()), (phase, resumed), "{events:?}");
            assert!(!p.on(Resume), "released once");
        }
    }

    #[test]
    fn a_plan_after_a_stop_all_releases_it_and_forms_never_driving_back_first() {
        // Stopped mid-path: still Running, standing still; it never forms back to the old slot.
        let p = after(false, &[Plan, Start, StopAll]);
        assert_eq!(
            (p.phase(), p.motion()),
            (Phase::Running, Motion::StandStill)
        );
        // Stopped while forming: stands still where it is.
        let p = after(false, &[Plan, StopAll]);
        assert_eq!(
            (p.phase(), p.motion()),
            (Phase::Forming, Motion::StandStill)
        );
        // A new plan: forming into the new path's slot, the stop released.
        for events in [
            &[Plan, Start, StopAll, Plan][..],
            &[Plan, StopAll, Plan][..],
        ] {
            let p = after(false, events);
            assert_eq!((p.phase(), p.motion()), (Phase::Forming, Motion::Form));
            assert!(!p.stopped(), "{events:?}");
        }
    }
}
