//! Ground truth shared by the emulated Creates (who move the robots) and the emulated Motive
//! (who observes them). A mutex per robot is fine here: the emulator is not the product's
//! real-time path, and contention is two threads per robot.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// True pose of one robot in the floor frame (x, y in m, θ in rad CCW), and its body velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub w: f64,
}

pub struct Robot {
    /// Name used for the pty symlink and the rigid body: `create1`, `create2`, …
    pub name: String,
    /// 1-based id, also the NatNet rigid body id.
    pub id: i32,
    pub truth: Mutex<Truth>,
}

pub struct World {
    pub robots: Vec<Robot>,
    /// Emulator start; all scripted fault times are seconds since this instant.
    pub epoch: Instant,
    /// The same instant as Unix nanoseconds, so recordings can put truth beside the agents'.
    pub epoch_unix_ns: u64,
    /// Where scripted fault times count from (s since `epoch`, f64 bits): 0, or with
    /// `--faults-after-start` infinity until the controlling process announces the start.
    fault_zero: AtomicU64,
}

impl World {
    pub fn new(starts: &[(f64, f64, f64)]) -> Self {
        let robots = starts
            .iter()
            .enumerate()
            .map(|(i, &(x, y, theta))| Robot {
                name: format!("create{}", i + 1),
                id: i as i32 + 1,
                truth: Mutex::new(Truth {
                    x,
                    y,
                    theta,
                    v: 0.0,
                    w: 0.0,
                }),
            })
            .collect();
        let epoch = Instant::now();
        let epoch_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        World {
            robots,
            epoch,
            epoch_unix_ns,
            fault_zero: AtomicU64::new(0f64.to_bits()),
        }
    }

    pub fn truth(&self, i: usize) -> Truth {
        *self.robots[i]
            .truth
            .lock()
            .unwrap_or_else(|e| e.into_inner())
    }

    pub fn set_truth(&self, i: usize, t: Truth) {
        *self.robots[i]
            .truth
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = t;
    }

    /// Seconds since the emulator started.
    pub fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The time scripted faults and hides see: seconds since the fault clock's zero (negative,
    /// or −∞, before it).
    pub fn fault_t(&self) -> f64 {
        self.now() - f64::from_bits(self.fault_zero.load(Ordering::Relaxed))
    }

    /// Scripted faults count from `secs` after the emulator's start (infinity: not yet).
    pub fn set_fault_zero(&self, secs: f64) {
        self.fault_zero.store(secs.to_bits(), Ordering::Relaxed);
    }

    /// Scripted faults count from the Unix time `unix_ns` (the formation's start).
    pub fn set_fault_zero_unix(&self, unix_ns: u64) {
        self.set_fault_zero((unix_ns as f64 - self.epoch_unix_ns as f64) / 1e9);
    }
}
