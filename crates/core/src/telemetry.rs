//! The telemetry row: one per control period, what `telemetry.csv` holds. Its header, writer
//! and parser live together so the columns are named in one place; the demo and tools read
//! rows with [`Row::parse`], never by column number.

use crate::agent::Decision;
use crate::control::{Reason, StepInput, StepOutput};
use crate::mpc::MpcStatus;
use std::io::Write;

/// One control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub s: f64,
    pub ey: f64,
    pub epsi: f64,
    pub v: f64,
    pub w: f64,
    pub sdot_ref: f64,
    /// Active neighbours, whether some are missing, and the consensus's largest slot error (m).
    pub neighbours: u32,
    pub degraded: bool,
    pub formation_error: f64,
    pub solve_us: f64,
    pub pose_age_ms: f64,
    pub reason: Reason,
    pub mpc: Option<MpcStatus>,
    /// Measured progress rate ṡ (m/s) from the mocap poses (what the neighbours are told),
    /// and the turning-bias estimate β̂ (rad/m) the command was corrected by.
    pub sdot: f64,
    pub beta: f64,
}

/// The CSV header, column names in [`Row`]'s field order (`status` is the reason).
pub const HEADER: &str = "t,x,y,theta,s,ey,epsi,v,w,sdot_ref,neighbours,degraded,formation_error,solve_us,pose_age_ms,status,mpc_status,sdot,beta";

/// One CSV line for `r`.
pub fn write_row(out: &mut impl Write, r: &Row) -> std::io::Result<()> {
    writeln!(
        out,
        "{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{},{:.4},{:.1},{:.2},{},{},{:.4},{:.5}",
        r.t,
        r.x,
        r.y,
        r.theta,
        r.s,
        r.ey,
        r.epsi,
        r.v,
        r.w,
        r.sdot_ref,
        r.neighbours,
        u8::from(r.degraded),
        r.formation_error,
        r.solve_us,
        r.pose_age_ms,
        r.reason.as_str(),
        r.mpc.map_or("", MpcStatus::as_str),
        r.sdot,
        r.beta
    )
}

/// Columns of [`HEADER`].
pub const COLUMNS: usize = 19;
/// Columns of the rows written before `sdot` and `beta` (parsed with those NaN).
pub const COLUMNS_BEFORE_BIAS: usize = 17;

impl Row {
    /// The row of one period; `solve_us` is NaN (the caller has the clock).
    pub fn of(input: &StepInput, out: &StepOutput, d: Option<&Decision>) -> Row {
        let (x, y, theta) = out
            .pose
            .map_or((f64::NAN, f64::NAN, f64::NAN), |p| (p.x, p.y, p.theta));
        let sp = out.spatial;
        Row {
            t: input.now,
            x,
            y,
            theta,
            s: sp.map_or(f64::NAN, |s| s.s),
            ey: sp.map_or(f64::NAN, |s| s.ey),
            epsi: sp.map_or(f64::NAN, |s| s.epsi),
            v: out.v,
            w: out.w,
            sdot_ref: input.sdot_ref,
            neighbours: d.map_or(0, |d| d.active_neighbours as u32),
            degraded: d.is_some_and(|d| d.degraded),
            formation_error: d.map_or(f64::NAN, |d| d.formation_error),
            solve_us: f64::NAN,
            pose_age_ms: out.pose_age * 1e3,
            reason: out.reason,
            mpc: out.mpc_status,
            sdot: out.progress.map_or(f64::NAN, |p| p.1),
            beta: out.beta,
        }
    }

    /// Parse one CSV line written by [`write_row`] (`NaN` columns stay NaN).
    pub fn parse(line: &str) -> Result<Row, String> {
        let f: Vec<&str> = line.trim_end().split(',').collect();
        if f.len() != COLUMNS && f.len() != COLUMNS_BEFORE_BIAS {
            return Err(format!(
                "{} columns, expected {COLUMNS} ({HEADER}; {COLUMNS_BEFORE_BIAS} without sdot, beta)",
                f.len()
            ));
        }
        let num = |i: usize| -> Result<f64, String> {
            f[i].parse::<f64>()
                .map_err(|_| format!("column {}: {:?} is not a number", name(i), f[i]))
        };
        let reason = Reason::parse(f[15])
            .ok_or_else(|| format!("column status: {:?} is not a reason", f[15]))?;
        let mpc = match f[16] {
            "" => None,
            m => Some(
                MpcStatus::parse(m)
                    .ok_or_else(|| format!("column mpc_status: {m:?} is not a status"))?,
            ),
        };
        Ok(Row {
            t: num(0)?,
            x: num(1)?,
            y: num(2)?,
            theta: num(3)?,
            s: num(4)?,
            ey: num(5)?,
            epsi: num(6)?,
            v: num(7)?,
            w: num(8)?,
            sdot_ref: num(9)?,
            neighbours: f[10]
                .parse()
                .map_err(|_| format!("column neighbours: {:?} is not a count", f[10]))?,
            degraded: f[11] == "1",
            formation_error: num(12)?,
            solve_us: num(13)?,
            pose_age_ms: num(14)?,
            reason,
            mpc,
            sdot: if f.len() > 17 { num(17)? } else { f64::NAN },
            beta: if f.len() > 18 { num(18)? } else { f64::NAN },
        })
    }
}

fn name(i: usize) -> &'static str {
    HEADER.split(',').nth(i).unwrap_or("?")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_row_parses_back() {
        let r = Row {
            t: 1.25,
            x: 0.5,
            y: -0.25,
            theta: 0.125,
            s: 2.0,
            ey: 0.01,
            epsi: -0.02,
            v: 0.2,
            w: -0.5,
            sdot_ref: 0.2,
            neighbours: 2,
            degraded: true,
            formation_error: f64::NAN,
            solve_us: 80.0,
            pose_age_ms: 1.5,
            reason: Reason::Tracking,
            mpc: Some(MpcStatus::Solved),
            sdot: 0.1875,
            beta: -0.03125,
        };
        let mut line = Vec::new();
        write_row(&mut line, &r).unwrap();
        let back = Row::parse(std::str::from_utf8(&line).unwrap()).unwrap();
        assert_eq!(back.reason, Reason::Tracking);
        assert_eq!(back.mpc, Some(MpcStatus::Solved));
        assert!(back.formation_error.is_nan() && back.degraded);
        assert_eq!((back.sdot, back.beta), (0.1875, -0.03125));
        assert_eq!(
            (back.t, back.x, back.v, back.neighbours),
            (1.25, 0.5, 0.2, 2)
        );
        let mut r2 = r;
        r2.mpc = None;
        r2.reason = Reason::WaitingForStart;
        let mut line = Vec::new();
        write_row(&mut line, &r2).unwrap();
        let back = Row::parse(std::str::from_utf8(&line).unwrap()).unwrap();
        assert_eq!((back.reason, back.mpc), (Reason::WaitingForStart, None));
        assert_eq!(HEADER.split(',').count(), COLUMNS);
    }

    #[test]
    fn a_bad_line_names_its_column() {
        let e = Row::parse("1,2,3").unwrap_err();
        assert!(e.contains("3 columns"), "{e}");
        let line = "x,0,0,0,0,0,0,0,0,0,0,0,0,0,0,tracking,,0,0";
        assert!(Row::parse(line).unwrap_err().contains("column t"));
        let line = "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,dancing,,0,0";
        assert!(Row::parse(line).unwrap_err().contains("column status"));
        let line = "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,tracking,,0,fast";
        assert!(Row::parse(line).unwrap_err().contains("column beta"));
        // A row from before the two columns still reads, without them.
        let old = Row::parse("0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,tracking,").unwrap();
        assert!(old.sdot.is_nan() && old.beta.is_nan());
    }
}
