//! Scripted faults: `ROBOT:KIND:START[:ARG]`, times in seconds since the emulator started.
//!
//! | spec | effect |
//! |---|---|
//! | `R:hold:T0:T1` | wheels blocked (robot held still) from T0 to T1 |
//! | `R:wheeldrop:T0[:T1]` | both wheel drops from T0 (to T1, default forever) |
//! | `R:cliff:T0[:T1]` | front-left cliff from T0 (to T1, default forever) |
//! | `R:bump:T0[:T1]` | both bumpers pressed from T0 (to T1, default forever); Safe mode ignores it |
//! | `R:garbage:T0[:T1]` | random bytes and a `bat:` line between frames, T0..T1 (default 1 s) |
//! | `R:corrupt:T0[:T1]` | one byte flipped in every write to the host, T0..T1 (default 1 s) |
//! | `R:drop:T0[:T1]` | one byte dropped from every write to the host, T0..T1 (default 1 s) |
//! | `R:unplug:T0:SECS` | pty closed and its symlink removed at T0, a new one after SECS |

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    Hold,
    WheelDrop,
    Cliff,
    Bump,
    Garbage,
    Corrupt,
    Drop,
    Unplug,
}

/// One fault window for one robot (index 0-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub robot: usize,
    pub kind: Kind,
    pub from: f64,
    pub until: f64,
}

impl Fault {
    pub fn active(&self, t: f64) -> bool {
        t >= self.from && t < self.until
    }
}

/// Parse one `--fault` value.
pub fn parse(s: &str) -> Result<Fault, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let err = |why: &str| {
        format!(
            "bad --fault {s:?}: {why}; expected ROBOT:KIND:START[:ARG], KIND one of hold, wheeldrop, cliff, bump, garbage, corrupt, drop, unplug"
        )
    };
    if parts.len() < 3 || parts.len() > 4 {
        return Err(err("wrong number of fields"));
    }
    let robot: usize = parts[0]
        .parse()
        .map_err(|_| err("ROBOT must be a number ≥ 1"))?;
    if robot == 0 {
        return Err(err("ROBOT must be a number ≥ 1"));
    }
    let num = |p: &str| -> Result<f64, String> {
        p.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| err("times must be finite seconds ≥ 0"))
    };
    let from = num(parts[2])?;
    let arg = parts.get(3).map(|p| num(p)).transpose()?;
    let (kind, until) = match parts[1] {
        "hold" => (
            Kind::Hold,
            arg.ok_or_else(|| err("hold needs an end time"))?,
        ),
        "wheeldrop" => (Kind::WheelDrop, arg.unwrap_or(f64::INFINITY)),
        "cliff" => (Kind::Cliff, arg.unwrap_or(f64::INFINITY)),
        "bump" => (Kind::Bump, arg.unwrap_or(f64::INFINITY)),
        "garbage" => (Kind::Garbage, arg.unwrap_or(from + 1.0)),
        "corrupt" => (Kind::Corrupt, arg.unwrap_or(from + 1.0)),
        "drop" => (Kind::Drop, arg.unwrap_or(from + 1.0)),
        "unplug" => (
            Kind::Unplug,
            from + arg.ok_or_else(|| err("unplug needs SECS"))?,
        ),
        _ => return Err(err("unknown KIND")),
    };
    if until < from {
        return Err(err("end before start"));
    }
    Ok(Fault {
        robot: robot - 1,
        kind,
        from,
        until,
    })
}

/// xorshift64*: a tiny deterministic generator for garbage bytes (no need for a crate here).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind() {
        assert_eq!(
            parse("3:hold:14:22"),
            Ok(Fault {
                robot: 2,
                kind: Kind::Hold,
                from: 14.0,
                until: 22.0
            })
        );
        let w = parse("1:wheeldrop:5").unwrap();
        assert!(w.active(5.0) && w.active(1e9) && !w.active(4.9));
        assert_eq!(parse("2:unplug:4:3").unwrap().until, 7.0);
        assert_eq!(parse("1:garbage:2").unwrap().until, 3.0);
        assert_eq!(parse("1:drop:2:2.5").unwrap().kind, Kind::Drop);
        assert_eq!(parse("1:corrupt:2").unwrap().kind, Kind::Corrupt);
        assert_eq!(parse("1:cliff:2:3").unwrap().kind, Kind::Cliff);
    }

    #[test]
    fn rejects_bad_specs_with_a_reason() {
        for bad in [
            "0:hold:1:2",
            "1:hold:1",
            "1:fly:1",
            "x:drop:1",
            "1:drop:-1",
            "1:drop:5:2",
            "1",
            "1:unplug:2",
        ] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains("--fault"), "{bad}: {e}");
        }
    }
}
