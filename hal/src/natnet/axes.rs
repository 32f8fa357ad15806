//! Motive's axes → the executive's floor frame. This file is the only place the mapping lives;
//! the emulator uses [`UpAxis::from_floor`], the exact inverse.
//!
//! The floor frame: right-handed, x and y on the floor (m), z up, θ counter-clockwise about z
//! (rad), measured from +x to the heading of the body's own +x axis.
//!
//! **Y-up** (Motive's default since 1.7: "right-handed Y-up", v21.wiki.optitrack.com
//! `Template:Coordinate_System`): the floor is Motive's x–z plane. We use the same map as
//! mocap_optitrack (`src/rigid_body_publisher.cpp`, `getRosPose`, Motive ≥ 2.0), a +90° rotation
//! about x:
//!
//! ```text
//!   floor x = Motive x,   floor y = −Motive z,   floor z (up) = Motive y
//! ```
//!
//! so a rotation about Motive +Y by φ is a CCW rotation θ = φ on the floor.
//!
//! **Z-up** (the "Up Axis: Z Up" streaming option): Motive's x, y, z are the floor's x, y, z.
//!
//! θ is the heading of the body's +x axis projected on the floor: with R(q) the rotation of
//! the quaternion, R·e_x = (1 − 2(qy² + qz²), 2(qx·qy + qw·qz), 2(qx·qz − qw·qy)) in Motive axes;
//! mapped to the floor this gives the two `atan2` formulas below. Projecting the axis (rather
//! than taking an Euler angle) stays right for a body that is slightly tilted.

/// Which Motive axis points up (configuration: nothing in the stream says which one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// Motive's default.
    #[default]
    Y,
    Z,
}

/// A floor pose: x, y (m) and θ (rad, CCW, in (−π, π]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorPose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl UpAxis {
    /// The floor pose of a Motive position (m) and orientation (`qx, qy, qz, qw`).
    pub fn to_floor(self, p: [f64; 3], q: [f64; 4]) -> FloorPose {
        let [qx, qy, qz, qw] = q;
        // Body +x axis in Motive axes.
        let ex = [
            1.0 - 2.0 * (qy * qy + qz * qz),
            2.0 * (qx * qy + qw * qz),
            2.0 * (qx * qz - qw * qy),
        ];
        match self {
            UpAxis::Y => FloorPose {
                x: p[0],
                y: -p[2],
                theta: (-ex[2]).atan2(ex[0]),
            },
            UpAxis::Z => FloorPose {
                x: p[0],
                y: p[1],
                theta: ex[1].atan2(ex[0]),
            },
        }
    }

    /// Yaw (rad) about the up axis of a Motive orientation; the θ of [`UpAxis::to_floor`].
    pub fn yaw(self, q: [f64; 4]) -> f64 {
        self.to_floor([0.0; 3], q).theta
    }

    /// The Motive position and orientation of a body standing level at `pose`, its origin
    /// `height` m above the floor. Exact inverse of [`UpAxis::to_floor`].
    pub fn from_floor(self, pose: FloorPose, height: f64) -> ([f64; 3], [f64; 4]) {
        let (s, c) = (pose.theta / 2.0).sin_cos();
        match self {
            // Rotation by θ about Motive +Y.
            UpAxis::Y => ([pose.x, height, -pose.y], [0.0, s, 0.0, c]),
            // Rotation by θ about Motive +Z.
            UpAxis::Z => ([pose.x, pose.y, height], [0.0, 0.0, s, c]),
        }
    }
}

impl std::str::FromStr for UpAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "y" | "Y" => Ok(UpAxis::Y),
            "z" | "Z" => Ok(UpAxis::Z),
            _ => Err(format!("expected y or z, got {s:?}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

    const EPS: f64 = 1e-12;

    fn near(a: FloorPose, x: f64, y: f64, theta: f64) -> bool {
        (a.x - x).abs() < EPS && (a.y - y).abs() < EPS && (a.theta - theta).abs() < EPS
    }

    #[test]
    fn y_up_known_poses() {
        let h = FRAC_1_SQRT_2;
        // Identity: body x along Motive +x = floor +x.
        assert!(near(
            UpAxis::Y.to_floor([1.0, 0.3, 2.0], [0.0, 0.0, 0.0, 1.0]),
            1.0,
            -2.0,
            0.0
        ));
        // +90° about Motive +Y turns body x from +x to Motive −z, which is floor +y: θ = +π/2.
        assert!(near(
            UpAxis::Y.to_floor([0.0; 3], [0.0, h, 0.0, h]),
            0.0,
            0.0,
            FRAC_PI_2
        ));
        // −90° about +Y: body x along Motive +z = floor −y.
        assert!(near(
            UpAxis::Y.to_floor([0.0; 3], [0.0, -h, 0.0, h]),
            0.0,
            0.0,
            -FRAC_PI_2
        ));
        // 180°, and the same rotation written with −q (a quaternion and its negation agree).
        assert!((UpAxis::Y.yaw([0.0, 1.0, 0.0, 0.0]).abs() - PI).abs() < EPS);
        assert!((UpAxis::Y.yaw([0.0, -h, 0.0, -h]) - FRAC_PI_2).abs() < EPS);
    }

    #[test]
    fn z_up_known_poses() {
        let h = FRAC_1_SQRT_2;
        assert!(near(
            UpAxis::Z.to_floor([1.0, 2.0, 0.3], [0.0, 0.0, h, h]),
            1.0,
            2.0,
            FRAC_PI_2
        ));
        // A rotation about Motive +Y is a tilt when Z is up: heading unchanged.
        assert!(UpAxis::Z.yaw([0.0, 0.1, 0.0, (1.0f64 - 0.01).sqrt()]).abs() < EPS);
    }

    #[test]
    fn heading_survives_a_small_tilt() {
        // 30° about up, then 5° roll about the body's x axis: heading stays 30°.
        let (yaw, roll) = (30f64.to_radians(), 5f64.to_radians());
        let qy = [0.0, (yaw / 2.0).sin(), 0.0, (yaw / 2.0).cos()];
        let qr = [(roll / 2.0).sin(), 0.0, 0.0, (roll / 2.0).cos()];
        // Hamilton product qy ⊗ qr (x, y, z, w).
        let q = [
            qy[3] * qr[0] + qy[0] * qr[3] + qy[1] * qr[2] - qy[2] * qr[1],
            qy[3] * qr[1] - qy[0] * qr[2] + qy[1] * qr[3] + qy[2] * qr[0],
            qy[3] * qr[2] + qy[0] * qr[1] - qy[1] * qr[0] + qy[2] * qr[3],
            qy[3] * qr[3] - qy[0] * qr[0] - qy[1] * qr[1] - qy[2] * qr[2],
        ];
        assert!((UpAxis::Y.yaw(q) - yaw).abs() < 1e-12);
    }

    #[test]
    fn the_real_racequad_heading() {
        // Motive 2.1 capture frame 162734, body 2: q = (−0.0546, 0.5099, 0.0437, −0.8574).
        // Hand calculation: ex = (1 − 2(0.2600 + 0.0019), 2(−0.0278 − 0.0375), 2(−0.0024 + 0.4372))
        //                      = (0.4762, −0.1306, 0.8696)  → θ = atan2(−0.8696, 0.4762) ≈ −61.3°.
        let q = [
            -0.05459423363208771,
            0.509948194026947,
            0.04370357096195221,
            -0.8573576807975769,
        ];
        assert!(
            (UpAxis::Y.yaw(q).to_degrees() - (-61.29)).abs() < 0.05,
            "{}",
            UpAxis::Y.yaw(q).to_degrees()
        );
    }

    #[test]
    fn from_floor_is_the_inverse() {
        for up in [UpAxis::Y, UpAxis::Z] {
            for i in -7..=8 {
                let pose = FloorPose {
                    x: 0.3 * i as f64,
                    y: -1.1 + 0.2 * i as f64,
                    theta: i as f64 * PI / 8.0,
                };
                let (p, q) = up.from_floor(pose, 0.12);
                let back = up.to_floor(p, q);
                let dth = (back.theta - pose.theta + PI).rem_euclid(2.0 * PI) - PI;
                assert!(
                    (back.x - pose.x).abs() < EPS
                        && (back.y - pose.y).abs() < EPS
                        && dth.abs() < 1e-9,
                    "{up:?} {pose:?} {back:?}"
                );
            }
        }
    }
}
