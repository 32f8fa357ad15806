//! The ground-truth CSV (`--truth-csv`): one row per robot per physics tick (200 Hz). The
//! Creates thread writes it; the tests, the demo's metrics and `lab.mcap` read it back with
//! [`Row::parse`], so its columns are named in one place.

use std::path::Path;

/// The header line; `cmd_*` are the commanded wheel speeds (mm/s), `right`/`left` the wheel
/// speeds the model drives (m/s), `enc_*` the encoder counts.
pub const HEADER: &str =
    "t,robot,x,y,theta,v,w,mode,cmd_right,cmd_left,right,left,enc_left,enc_right";

/// One row of the truth CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Emulator time (s since its start).
    pub t: f64,
    /// Robot number, from 1.
    pub robot: usize,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub w: f64,
    /// Open Interface mode byte (0 off, 1 passive, 2 safe, 3 full).
    pub mode: u8,
    /// Commanded wheel speeds [right, left] (m/s).
    pub cmd: [f64; 2],
    /// The wheel speeds the model drives [right, left] (m/s).
    pub wheel: [f64; 2],
}

impl Row {
    /// Parse one data line; `None` for the header, a torn last line or garbage.
    pub fn parse(line: &str) -> Option<Row> {
        let mut f = line.split(',');
        let mut num = || f.next()?.trim().parse::<f64>().ok();
        let (t, robot, x, y, theta, v, w, mode, cr, cl, wr, wl) = (
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
            num()?,
        );
        Some(Row {
            t,
            robot: robot as usize,
            x,
            y,
            theta,
            v,
            w,
            mode: mode as u8,
            cmd: [cr / 1000.0, cl / 1000.0],
            wheel: [wr, wl],
        })
    }
}

/// Every row of a truth file (none if it is missing).
pub fn read(file: &Path) -> Vec<Row> {
    std::fs::read_to_string(file)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(Row::parse)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_row_parses_and_garbage_does_not() {
        let r = Row::parse("1.2500,2,0.5,-0.25,0.1,0.2,0.01,2,200,150,0.2,0.15,10,12").unwrap();
        assert_eq!((r.t, r.robot, r.mode), (1.25, 2, 2));
        assert_eq!((r.cmd, r.wheel), ([0.2, 0.15], [0.2, 0.15]));
        assert!(Row::parse(HEADER).is_none());
        assert!(Row::parse("1.25,2,0.5").is_none());
    }
}
