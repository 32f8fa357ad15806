//! The agent's log line that marks the synchronised start, with its Unix time: the demo reads
//! it to learn when the formation actually started (forming before the start may delay it
//! past the planner's instant), and counts the run and its scripted faults from there.

/// Written by the agent's log at the start, followed by the Unix time in ns.
pub const MARKER: &str = "synchronised start at unix_ns=";
/// Added to the start line when the agent started out of its slot (forming timed out).
pub const NOT_IN_SLOT: &str = "NOT in the slot: forming timed out";

/// The start's Unix time (ns) in a log text, if the start line is there.
pub fn find(log: &str) -> Option<u64> {
    log.lines().find_map(|l| {
        let rest = &l[l.find(MARKER)? + MARKER.len()..];
        let digits = rest.split(|c: char| !c.is_ascii_digit()).next()?;
        digits.parse().ok()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_start_after_other_lines() {
        let log = format!(
            "agent 2: ready\nagent 2: t=3.10s {MARKER}1734567890123456789; all 2 neighbours ready\n"
        );
        assert_eq!(find(&log), Some(1_734_567_890_123_456_789));
        assert_eq!(find("agent 2: ready\n"), None);
        assert_eq!(find(&format!("{MARKER}\n")), None, "no digits");
    }
}
