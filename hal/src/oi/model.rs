//! The two robots the driver knows: Create 1 (2006 OI v2) and Create 2 (Roomba 600 OI, 2016).
//!
//! Figures from the specs (C1, C2; see the `oi` module):
//! Create 1 57600 baud, wheel base 0.258 m (libcreate `src/types.cpp` `CREATE_1`), no encoder
//! packets, integer-degree angle; Create 2 115200 baud, wheel base 0.235 m, 72 mm wheels,
//! 508.8 counts/rev (C2 p.5, p.31; libcreate `include/create/util.h`).

use std::f64::consts::PI;

/// Which Open Interface the robot speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Model {
    /// Original iRobot Create (OI v2, 2006).
    Create1,
    /// iRobot Create 2 / Roomba 600 series (OI spec of August 2016).
    #[default]
    Create2,
}

impl Model {
    /// Default baud rate of the serial port (C1 p.5, C2 p.4).
    pub const fn baud(self) -> u32 {
        match self {
            Model::Create1 => 57_600,
            Model::Create2 => 115_200,
        }
    }

    /// Distance between the wheel contact points (m).
    pub const fn wheel_base_m(self) -> f64 {
        match self {
            Model::Create1 => 0.258,
            Model::Create2 => 0.235,
        }
    }

    /// Whether packets 43/44 (cumulative wheel encoder counts) exist.
    pub const fn has_encoders(self) -> bool {
        matches!(self, Model::Create2)
    }

    /// Wheel diameter (m); only meaningful with encoders.
    pub const fn wheel_diameter_m(self) -> f64 {
        0.072
    }

    /// Encoder counts per wheel revolution (C2 p.5).
    pub const fn counts_per_rev(self) -> f64 {
        508.8
    }

    /// Metres of wheel travel per encoder count: π·72 mm / 508.8 = 0.444565 mm (C2 p.31).
    pub fn metres_per_count(self) -> f64 {
        PI * self.wheel_diameter_m() / self.counts_per_rev()
    }

    /// Largest stream frame (bytes, header and checksum included) the robot sends reliably in
    /// one 15 ms slot: 86 B at 57600, 172 B at 115200 (C1 p.14, C2 p.22).
    pub const fn stream_budget_bytes(self) -> usize {
        match self {
            Model::Create1 => 86,
            Model::Create2 => 172,
        }
    }

    /// Body velocity (`v` m/s forward, `w` rad/s CCW) to Drive Direct wheel speeds
    /// `(right, left)` in mm/s: v ± w·b/2, rounded, each clamped to ±500 (C1 p.9, C2 p.14).
    /// Non-finite inputs give 0 rather than garbage on the wire.
    pub fn wheel_speeds_mm_s(self, v: f64, w: f64) -> (i16, i16) {
        wheel_speeds_mm_s(self.wheel_base_m(), v, w)
    }
}

/// [`Model::wheel_speeds_mm_s`] for a measured wheel base `b` (m) instead of the model's.
pub fn wheel_speeds_mm_s(b: f64, v: f64, w: f64) -> (i16, i16) {
    wheel_speeds_with_gain(b, [1.0; 2], v, w)
}

/// [`wheel_speeds_mm_s`] for wheels that do `gain` `[right, left]` per unit commanded (an
/// identified model): each wheel's speed is divided by its gain before rounding.
pub fn wheel_speeds_with_gain(b: f64, gain: [f64; 2], v: f64, w: f64) -> (i16, i16) {
    let half = b / 2.0;
    let to_mm = |mps: f64| -> i16 {
        if !mps.is_finite() {
            return 0;
        }
        (mps * 1000.0).round().clamp(-500.0, 500.0) as i16
    };
    (
        to_mm((v + w * half) / gain[0]),
        to_mm((v - w * half) / gain[1]),
    )
}

impl std::str::FromStr for Model {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "create1" | "1" => Ok(Model::Create1),
            "create2" | "2" => Ok(Model::Create2),
            _ => Err(format!("unknown model {s:?}; allowed: create1, create2")),
        }
    }
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Model::Create1 => "create1",
            Model::Create2 => "create2",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn create2_count_is_0_444565_mm() {
        // C2 p.31: N counts * (π * 72.0 / 508.8) = mm.
        assert!((Model::Create2.metres_per_count() * 1000.0 - 0.444565).abs() < 1e-6);
    }

    #[test]
    fn wheel_speeds_right_first_rounded_and_clamped() {
        // 0.2 m/s, 1 rad/s on b = 0.235: 200 ± 117.5 → right 318 (317.5 rounds away), left 83.
        assert_eq!(Model::Create2.wheel_speeds_mm_s(0.2, 1.0), (318, 83));
        assert_eq!(Model::Create1.wheel_speeds_mm_s(0.0, 1.0), (129, -129));
        assert_eq!(Model::Create2.wheel_speeds_mm_s(2.0, 0.0), (500, 500));
        assert_eq!(Model::Create2.wheel_speeds_mm_s(-2.0, 0.0), (-500, -500));
        assert_eq!(Model::Create2.wheel_speeds_mm_s(f64::NAN, 0.0), (0, 0));
        // A measured wheel base: 1 rad/s · 0.30 m / 2 = 150 mm/s per wheel.
        assert_eq!(wheel_speeds_mm_s(0.30, 0.0, 1.0), (150, -150));
        // Identified gains: a right wheel 2 % fast is asked 2 % less, a left one 4 % slow
        // 4 % more: 0.2 m/s → 200/1.02 = 196.08 → 196, 200/0.96 = 208.3 → 208.
        assert_eq!(
            wheel_speeds_with_gain(0.235, [1.02, 0.96], 0.2, 0.0),
            (196, 208)
        );
        // a zero gain gives a non-finite speed: 0 on the wire, not garbage
        assert_eq!(
            wheel_speeds_with_gain(0.235, [0.0, 1.0], 0.2, 0.0),
            (0, 200)
        );
    }

    #[test]
    fn model_parses_from_cli_names() {
        assert_eq!("create1".parse::<Model>(), Ok(Model::Create1));
        assert!("roomba".parse::<Model>().is_err());
    }
}
