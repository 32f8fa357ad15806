//! Set-up mistakes a lab makes in Motive, streamed on purpose so `spfc doctor --drive-check`
//! can be shown to catch them (`--mocap-body BODY:KIND[:ARG]`, BODY a name or id):
//!
//! | spec | what Motive streams |
//! |---|---|
//! | `B:rotated:DEG` | the body's +x turned DEG (counter-clockwise) from the robot's front: the heading is off by DEG, the position is right |
//! | `B:mirrored` | Motive's ground plane upside down (its up axis points into the floor): the world turned 180° about Motive's x, so floor y and the heading change sign |
//! | `B:swap:OTHER` | the two bodies' streaming ids exchanged: B's pose under OTHER's id and OTHER's under B's |
//!
//! A wrong up axis needs no entry here: `--mocap-up z` against an agent that reads Y-up.

use crate::world::World;

#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    Rotated(f64),
    Mirrored,
    Swap(String),
}

/// One `--mocap-body` value, unresolved (bodies are named before the world exists).
#[derive(Debug, Clone, PartialEq)]
pub struct Mistake {
    pub body: String,
    pub kind: Kind,
}

pub fn parse(s: &str) -> Result<Mistake, String> {
    let err = |why: &str| {
        format!(
            "bad --mocap-body {s:?}: {why}; expected BODY:rotated:DEG, BODY:mirrored or BODY:swap:OTHER (BODY a name or id)"
        )
    };
    let parts: Vec<&str> = s.split(':').collect();
    let kind = match parts.as_slice() {
        [b, "rotated", deg] if !b.is_empty() => Kind::Rotated(
            deg.parse::<f64>()
                .ok()
                .filter(|d| d.is_finite() && d.abs() <= 360.0)
                .ok_or_else(|| err("DEG must be a number of degrees in -360 ..= 360"))?,
        ),
        [b, "mirrored"] if !b.is_empty() => Kind::Mirrored,
        [b, "swap", other] if !b.is_empty() && !other.is_empty() => Kind::Swap(other.to_string()),
        _ => return Err(err("unknown form")),
    };
    Ok(Mistake {
        body: parts[0].to_string(),
        kind,
    })
}

/// The mistakes resolved against the world: per robot index, the heading offset (rad), whether
/// the frame is mirrored, and the id it is streamed under.
#[derive(Debug, Clone, PartialEq)]
pub struct Mistakes {
    pub yaw_offset: Vec<f64>,
    pub mirrored: Vec<bool>,
    pub id: Vec<i32>,
}

fn index(world: &World, body: &str) -> Option<usize> {
    world
        .robots
        .iter()
        .position(|r| r.name == body || r.id.to_string() == body)
}

impl Mistakes {
    pub fn resolve(list: &[Mistake], world: &World) -> Result<Mistakes, String> {
        let n = world.robots.len();
        let mut m = Mistakes {
            yaw_offset: vec![0.0; n],
            mirrored: vec![false; n],
            id: world.robots.iter().map(|r| r.id).collect(),
        };
        for x in list {
            let i = index(world, &x.body)
                .ok_or_else(|| format!("--mocap-body {}: no such body", x.body))?;
            match &x.kind {
                Kind::Rotated(d) => m.yaw_offset[i] += d.to_radians(),
                Kind::Mirrored => m.mirrored[i] = true,
                Kind::Swap(o) => {
                    let j = index(world, o)
                        .ok_or_else(|| format!("--mocap-body {}:swap:{o}: no such body", x.body))?;
                    m.id.swap(i, j);
                }
            }
        }
        Ok(m)
    }

    /// Motive's world turned 180° about its x axis: (x, y, z) → (x, −y, −z), and the
    /// orientation q → (1, 0, 0, 0) ⊗ q (quaternions as [qx, qy, qz, qw]).
    pub fn mirror(p: [f64; 3], q: [f64; 4]) -> ([f64; 3], [f64; 4]) {
        let [x, y, z, w] = q;
        // (1,0,0,0) ⊗ (x,y,z,w): vector part w·i + i×v = (w, −z, y), scalar −x.
        ([p[0], -p[1], -p[2]], [w, -z, y, -x])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_hal::natnet::{FloorPose, UpAxis};

    #[test]
    fn specs_parse_strictly() {
        assert_eq!(
            parse("create1:rotated:90"),
            Ok(Mistake {
                body: "create1".into(),
                kind: Kind::Rotated(90.0)
            })
        );
        assert_eq!(parse("2:mirrored").unwrap().kind, Kind::Mirrored);
        assert_eq!(parse("1:swap:2").unwrap().kind, Kind::Swap("2".into()));
        for bad in [
            "1:rotated",
            "1:rotated:x",
            "1:rotated:400",
            ":mirrored",
            "1:swap",
            "1:upside",
        ] {
            assert!(parse(bad).unwrap_err().contains("--mocap-body"), "{bad}");
        }
    }

    #[test]
    fn a_mirrored_world_reads_as_floor_y_and_heading_negated() {
        for up in [UpAxis::Y, UpAxis::Z] {
            let truth = FloorPose {
                x: 1.0,
                y: 2.0,
                theta: 0.7,
            };
            let (p, q) = up.from_floor(truth, 0.08);
            let (p, q) = Mistakes::mirror(p, q);
            let seen = up.to_floor(p, q);
            assert!((seen.x - 1.0).abs() < 1e-9, "{up:?} {seen:?}");
            assert!((seen.y + 2.0).abs() < 1e-9, "{up:?} {seen:?}");
            assert!((seen.theta + 0.7).abs() < 1e-9, "{up:?} {seen:?}");
        }
    }

    #[test]
    fn swaps_and_offsets_resolve_by_name_or_id() {
        let w = World::new(&[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]);
        let m = Mistakes::resolve(
            &[
                parse("create1:swap:3").unwrap(),
                parse("2:rotated:-30").unwrap(),
            ],
            &w,
        )
        .unwrap();
        assert_eq!(m.id, [3, 2, 1]);
        assert!((m.yaw_offset[1] + 30f64.to_radians()).abs() < 1e-12);
        assert!(Mistakes::resolve(&[parse("9:mirrored").unwrap()], &w).is_err());
    }
}
