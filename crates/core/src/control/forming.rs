//! Forming before the start: a robot placed by hand near its slot drives
//! slowly into it while the formation waits for the synchronised start.
//!
//! The manoeuvre is the Lyapunov pose stabiliser of Aicardi, Casalino, Bicchi and Balestrino
//! ("Closed loop steering of unicycle-like vehicles via Lyapunov techniques", IEEE Robotics &
//! Automation Magazine 2(1), 1995). In the slot's frame, with e the distance to the slot, θ the
//! bearing from the robot to the slot and α = θ − φ the robot's heading error to that bearing:
//!
//! ```text
//!     v = γ e cos α
//!     ω = k α + γ (cos α sin α / α) (α + h θ)
//! ```
//!
//! gives ė = −γ e cos²α ≤ 0: the distance to the slot never grows, so a robot never leaves
//! the disc it was placed in and cannot cross into a neighbour's slot farther away than that.
//! When the slot lies behind the robot (|α| > π/2) the same law steers the robot reversed, in
//! the slot frame turned by π, so a robot placed ahead of its slot backs into it instead of
//! turning round. (v, ω) are scaled down together to the forming speed limits, which keeps the
//! direction of motion and so ė ≤ 0.
//!
//! The law is singular at the slot (the bearing θ is undefined there, and mocap noise would
//! spin the robot), so within `aim_dist` the robot only turns in place to the slot's heading.
//! A robot is *formed* when it holds still within `done_dist` / `done_angle` of its slot
//! (measured pose): placed there, it does not move at all; driving in, it stops inside the
//! tighter `aim_*` tolerance, and starts again only when it leaves 1.5 × the done tolerance (so
//! mocap noise does not make it twitch). A robot outside the capture region
//! (`capture_dist` / `capture_angle`) is not moved: that is a placement for the operator to fix.
//! Once inside, the manoeuvre may turn it past the capture angle on its way in.
//! After `timeout` seconds of forming the robot reports formed anyway, flagged, so the start
//! goes ahead with what it has.

use crate::path::{Pose2, wrap_angle};

/// Settings of forming.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormingSettings {
    /// The slot's arc length on the path (m), where this robot starts; `None`: no forming (the
    /// robot holds still before the start and counts as formed).
    pub slot_s: Option<f64>,
    /// Robots farther than this (m) or turned more than this (rad) from their slot are not moved.
    pub capture_dist: f64,
    pub capture_angle: f64,
    /// Within this (m, rad) the robot is formed.
    pub done_dist: f64,
    pub done_angle: f64,
    /// Within this (m, rad) it stops driving.
    pub aim_dist: f64,
    pub aim_angle: f64,
    /// Speed limits while forming (m/s, rad/s).
    pub v_max: f64,
    pub w_max: f64,
    /// Gains γ (1/s), k (1/s), h (–) of the law. With the speed limits they set the forming
    /// time: 8 cm straight sideways, the slowest case, takes 9 s (unit test).
    pub gamma: f64,
    pub k: f64,
    pub h: f64,
    /// Forming longer than this (s) reports formed anyway (flagged).
    pub timeout: f64,
}

impl Default for FormingSettings {
    fn default() -> Self {
        FormingSettings {
            slot_s: None,
            capture_dist: 0.15,
            capture_angle: 30f64.to_radians(),
            done_dist: 0.02,
            done_angle: 3f64.to_radians(),
            aim_dist: 0.008,
            aim_angle: 1.5f64.to_radians(),
            v_max: 0.05,
            w_max: 0.5,
            gamma: 2.0,
            k: 4.0,
            h: 1.5,
            timeout: 15.0,
        }
    }
}

/// A settled robot drives again only beyond this many times the done tolerance.
const LEAVE: f64 = 1.5;

/// The robot's pose in the slot's frame: (x along the slot heading, y to its left, heading).
pub fn in_slot_frame(slot: Pose2, pose: Pose2) -> (f64, f64, f64) {
    let (dx, dy) = (pose.x - slot.x, pose.y - slot.y);
    let (s, c) = slot.theta.sin_cos();
    (
        c * dx + s * dy,
        -s * dx + c * dy,
        wrap_angle(pose.theta - slot.theta),
    )
}

/// The stabilising law for a robot at (x, y, φ) in the slot frame, forwards or (`reverse`)
/// backwards; returns (v, ω, α) unscaled.
fn law(s: &FormingSettings, x: f64, y: f64, phi: f64, reverse: bool) -> (f64, f64, f64) {
    let (x, y) = if reverse { (-x, -y) } else { (x, y) };
    let e = x.hypot(y);
    let theta = (-y).atan2(-x);
    let alpha = wrap_angle(theta - phi);
    let sinc = if alpha.abs() < 1e-9 {
        1.0
    } else {
        alpha.sin() / alpha
    };
    let v = s.gamma * e * alpha.cos();
    let w = s.k * alpha + s.gamma * alpha.cos() * sinc * (alpha + s.h * theta);
    (if reverse { -v } else { v }, w, alpha)
}

/// Where forming stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FormingState {
    /// Within the done tolerance, or timed out.
    pub formed: bool,
    /// Formed only by the timeout.
    pub timed_out: bool,
    /// The command to drive (None: hold still).
    pub command: Option<(f64, f64)>,
}

/// Forming's memory between steps.
#[derive(Debug, Clone, Default)]
pub struct Forming {
    since: Option<f64>,
    settled: bool,
    reverse: bool,
    /// Was within the capture region once.
    engaged: bool,
    /// Close enough that only the heading is corrected.
    on_spot: bool,
}

impl Forming {
    pub fn reset(&mut self) {
        *self = Forming::default();
    }

    /// One step before the start: `measured` judges where the robot is, `predicted` (the
    /// latency-compensated pose) is what the command is computed from.
    pub fn step(
        &mut self,
        s: &FormingSettings,
        now: f64,
        slot: Pose2,
        measured: Pose2,
        predicted: Pose2,
    ) -> FormingState {
        let (x, y, phi) = in_slot_frame(slot, measured);
        let dist = x.hypot(y);
        let done = dist <= s.done_dist && phi.abs() <= s.done_angle;
        // Placed within the tolerance: it stays where it is.
        let since = *self.since.get_or_insert_with(|| {
            self.settled = done;
            now
        });
        // On the spot once within aim_dist, until pushed out of the done tolerance: near the
        // boundary the noise would otherwise switch between the two laws every period.
        if dist <= s.aim_dist {
            self.on_spot = true;
        } else if dist > s.done_dist {
            self.on_spot = false;
        }
        // Settled, it starts again only when pushed out of LEAVE × the done tolerance: mocap
        // noise must not start a manoeuvre for a robot that stands near the boundary (twelve,
        // seed 11: one placed 1.91 cm off did, 6 s on, and forming ran into its timeout).
        let inside = dist <= LEAVE * s.done_dist && phi.abs() <= LEAVE * s.done_angle;
        if self.on_spot && phi.abs() <= s.aim_angle {
            self.settled = true;
        } else if !inside {
            self.settled = false;
        }
        // Formed while holding still within the tolerance: a robot on its way in counts only
        // once it has settled, so the start never catches it mid-manoeuvre.
        let timed_out = !self.settled && now - since > s.timeout;
        let formed = self.settled || timed_out;
        // Captured once, the manoeuvre may turn the robot past the capture angle on its way.
        self.engaged |= dist <= s.capture_dist && phi.abs() <= s.capture_angle;
        if self.settled || !self.engaged {
            return FormingState {
                formed,
                timed_out,
                command: None,
            };
        }
        let (x, y, phi) = in_slot_frame(slot, predicted);
        if self.on_spot {
            // On the spot: the bearing to the slot is noise now, so only the heading is
            // corrected, turning in place (a Create is round: turning sweeps no extra floor).
            let w = (-s.k * phi).clamp(-s.w_max, s.w_max);
            return FormingState {
                formed,
                timed_out,
                command: Some((0.0, w)),
            };
        }
        // Forwards or backwards, whichever faces the slot; switch with a margin only.
        let (_, _, a) = law(s, x, y, phi, self.reverse);
        if a.abs() > std::f64::consts::FRAC_PI_2 + 0.2 {
            self.reverse = !self.reverse;
        }
        let (v, w, _) = law(s, x, y, phi, self.reverse);
        let scale = (s.v_max / v.abs().max(1e-12))
            .min(s.w_max / w.abs().max(1e-12))
            .min(1.0);
        FormingState {
            formed,
            timed_out,
            command: Some((v * scale, w * scale)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::predict::arc;

    /// Drive a unicycle from `start` (slot frame, slot at the origin facing +x) at 10 Hz;
    /// returns (time to formed, largest distance from the slot on the way, final pose).
    fn form(start: Pose2) -> (Option<f64>, f64, Pose2) {
        form_with(&FormingSettings::default(), start)
    }

    fn form_with(s: &FormingSettings, start: Pose2) -> (Option<f64>, f64, Pose2) {
        let s = *s;
        let mut f = Forming::default();
        let mut p = start;
        let mut far: f64 = 0.0;
        let mut formed_at = None;
        for k in 0..300 {
            let t = 0.1 * k as f64;
            let st = f.step(&s, t, Pose2::default(), p, p);
            if st.formed && !st.timed_out && formed_at.is_none() {
                formed_at = Some(t);
            }
            let (v, w) = st.command.unwrap_or((0.0, 0.0));
            p = arc(p, v, w, 0.1);
            far = far.max(p.x.hypot(p.y));
        }
        (formed_at, far, p)
    }

    #[test]
    fn hand_placed_robots_drive_into_their_slot_without_leaving_their_disc() {
        let deg = 1f64.to_radians();
        for start in [
            Pose2::new(-0.10, 0.05, 20.0 * deg),
            Pose2::new(0.10, -0.05, -20.0 * deg),
            Pose2::new(0.0, 0.08, 0.0),
            Pose2::new(0.12, 0.0, 25.0 * deg),
            Pose2::new(-0.05, -0.10, -28.0 * deg),
            Pose2::new(0.01, 0.0, 10.0 * deg),
        ] {
            let (t, far, end) = form(start);
            let e0 = start.x.hypot(start.y);
            let t = t.unwrap_or_else(|| panic!("{start:?} never formed: ends at {end:?}"));
            assert!(t <= 15.0, "{start:?}: {t} s");
            assert!(
                far <= e0 + 1e-6,
                "{start:?}: went {far} m from the slot (start {e0})"
            );
            assert!(
                end.x.hypot(end.y) <= 0.02 && end.theta.abs() <= 3.0 * deg,
                "{start:?}: {end:?}"
            );
        }
    }

    #[test]
    fn outside_the_capture_region_it_holds_and_times_out_flagged() {
        let s = FormingSettings::default();
        let mut f = Forming::default();
        let far = Pose2::new(0.3, 0.0, 0.0);
        let st = f.step(&s, 0.0, Pose2::default(), far, far);
        assert_eq!(st.command, None);
        assert!(!st.formed);
        let st = f.step(&s, 15.1, Pose2::default(), far, far);
        assert!(st.formed && st.timed_out, "{st:?}");
    }

    #[test]
    fn a_robot_placed_near_the_tolerance_stays_put_through_the_noise() {
        // Placed 1.9 cm off; the measurements wander ±2 mm around that (past 2 cm) for 14 s:
        // formed all along, never a command. Pushed out to 3.5 cm, it drives in again.
        let s = FormingSettings::default();
        let mut f = Forming::default();
        for k in 0..140 {
            let noise = 0.002 * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
            let p = Pose2::new(0.0, 0.019 + noise, 0.0);
            let st = f.step(&s, 0.1 * k as f64, Pose2::default(), p, p);
            assert!(st.formed && st.command.is_none(), "step {k}: {st:?}");
        }
        let pushed = Pose2::new(0.0, 0.035, 0.0);
        let st = f.step(&s, 14.0, Pose2::default(), pushed, pushed);
        assert!(!st.formed && st.command.is_some(), "{st:?}");
    }
}
