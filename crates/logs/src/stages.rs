//! The names of the latency stages: the tags of the interval histograms in a `latency.hlog`.
//!
//! The executive (`spfc run`) writes ONE log per process, named [`LOG_FILE_NAME`], in the
//! HdrHistogram interval-log format (hdrhistogram's `interval_log` writer, V2 serialization),
//! with one tagged histogram per stage per interval (e.g. every second). Every value is in
//! NANOSECONDS. The probe (`latency-hist ping`) writes the same format with the last two tags.
//! Import these constants rather than spelling the strings, so writer and reader cannot drift.

/// File name of the executive's latency log, one per process.
pub const LOG_FILE_NAME: &str = "latency.hlog";

/// NatNet datagram received → pose frame parsed and validated.
pub const DATAGRAM_TO_PARSED: &str = "datagram_to_parsed";
/// Age of the newest pose (since its datagram arrived) when the control step reads it.
pub const POSE_AGE: &str = "pose_age";
/// One control step, MPC solve included.
pub const CONTROL_STEP: &str = "control_step";
/// Control step done → drive command written to the serial port.
pub const STEP_TO_SERIAL: &str = "step_to_serial";
/// End to end: NatNet datagram received → the drive command it led to written to serial.
pub const E2E: &str = "e2e";
/// Control-loop jitter: |actual wake-up − absolute deadline|.
pub const JITTER: &str = "jitter";
/// Consensus message one-way delay (neighbour's send stamp → our receive; needs synced clocks).
pub const CONSENSUS_ONEWAY: &str = "consensus_oneway";
/// Consensus round trip, measured on our own clock.
pub const CONSENSUS_RTT: &str = "consensus_rtt";
/// Probe round trip (`latency-hist ping`), on the pinger's monotonic clock.
pub const RTT: &str = "rtt";
/// Half the probe round trip: the one-way estimate the thesis reported.
pub const RTT_HALF: &str = "rtt_half";

/// A stage: its tag and a one-line description for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stage {
    pub tag: &'static str,
    pub description: &'static str,
}

/// Every known stage, in pipeline order; reports list stages in this order, unknown tags after.
pub const ALL: [Stage; 10] = [
    Stage {
        tag: DATAGRAM_TO_PARSED,
        description: "NatNet datagram → pose parsed",
    },
    Stage {
        tag: POSE_AGE,
        description: "pose age at the control step",
    },
    Stage {
        tag: CONTROL_STEP,
        description: "control step (MPC solve inside)",
    },
    Stage {
        tag: STEP_TO_SERIAL,
        description: "control step → serial write",
    },
    Stage {
        tag: E2E,
        description: "datagram → serial write (end to end)",
    },
    Stage {
        tag: JITTER,
        description: "control-loop wake-up jitter",
    },
    Stage {
        tag: CONSENSUS_ONEWAY,
        description: "consensus one-way delay",
    },
    Stage {
        tag: CONSENSUS_RTT,
        description: "consensus round trip",
    },
    Stage {
        tag: RTT,
        description: "probe round trip",
    },
    Stage {
        tag: RTT_HALF,
        description: "probe round trip / 2",
    },
];

/// Histogram settings for every stage: 3 significant digits (values are exact to 0.1 %; below
/// 2 048 ns exact to the nanosecond), auto-resizing so no value is ever refused.
pub const SIGNIFICANT_FIGURES: u8 = 3;

/// A fresh histogram with the project's settings, for writers (the executive, the probe).
pub fn new_histogram() -> hdrhistogram::Histogram<u64> {
    // Cannot fail: 3 significant figures is within hdrhistogram's 0..=5.
    hdrhistogram::Histogram::new(SIGNIFICANT_FIGURES).expect("3 significant figures is valid")
}

/// Position of a tag in report order: known stages first, in pipeline order.
pub fn order(tag: &str) -> usize {
    ALL.iter().position(|s| s.tag == tag).unwrap_or(ALL.len())
}

/// The description of a known tag, if it is one.
pub fn describe(tag: &str) -> Option<&'static str> {
    ALL.iter().find(|s| s.tag == tag).map(|s| s.description)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_are_unique_and_valid_interval_log_tags() {
        for (i, s) in ALL.iter().enumerate() {
            assert!(
                hdrhistogram::serialization::interval_log::Tag::new(s.tag).is_some(),
                "{} is not a valid tag",
                s.tag
            );
            assert_eq!(order(s.tag), i, "{} appears twice", s.tag);
        }
        assert_eq!(order("something_else"), ALL.len());
    }
}
