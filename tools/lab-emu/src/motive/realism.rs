//! What a real Flex 13 lab adds to the truth: noise, dropped frames, tracking-lost frames and
//! scripted hidden intervals. Seeded, so a run is reproducible.

use super::Args;
use super::mistake::Mistakes;
use crate::world::{Truth, World};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use spfc_hal::natnet::{FloorPose, RigidBody};

/// `--mocap-hide BODY:T0:T1`: body (name or id) not tracked from T0 to T1 s after start.
#[derive(Debug, Clone, PartialEq)]
pub struct Hide {
    pub body: String,
    pub from_s: f64,
    pub to_s: f64,
}

impl Hide {
    /// The robot index this names, if any.
    pub fn resolve(&self, world: &World) -> Option<usize> {
        world
            .robots
            .iter()
            .position(|r| r.name == self.body || r.id.to_string() == self.body)
    }
}

pub fn parse_hide(s: &str) -> Result<Hide, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let err =
        || format!("expected BODY:T0:T1 (name or id, seconds from start, T0 ≤ T1), got {s:?}");
    let [body, a, b] = parts.as_slice() else {
        return Err(err());
    };
    let (from_s, to_s) = (
        a.parse::<f64>().map_err(|_| err())?,
        b.parse::<f64>().map_err(|_| err())?,
    );
    if body.is_empty() || !from_s.is_finite() || !to_s.is_finite() || from_s > to_s {
        return Err(err());
    }
    Ok(Hide {
        body: body.to_string(),
        from_s,
        to_s,
    })
}

pub(crate) struct Realism {
    rng: StdRng,
    pos: Normal<f64>,
    rot: Normal<f64>,
    drop_p: f64,
    lost_p: f64,
    /// ± spread of each frame's real latency around the stamped one (s).
    jitter_s: f64,
    /// (robot index, from, to).
    hides: Vec<(usize, f64, f64)>,
    /// Last pose each body was seen at (streamed while untracked, as Motive does).
    last_seen: Vec<Option<([f32; 3], [f32; 4])>>,
    /// `--mocap-body` set-up mistakes (validated by `spawn`).
    pub mistakes: Mistakes,
}

impl Realism {
    pub fn new(args: &Args, world: &World) -> Self {
        Realism {
            rng: StdRng::seed_from_u64(args.seed),
            // σ were validated finite and ≥ 0.
            pos: Normal::new(0.0, args.noise_pos_m)
                .unwrap_or(Normal::new(0.0, 0.0).expect("σ 0 is valid")),
            rot: Normal::new(0.0, args.noise_rot_deg.to_radians())
                .unwrap_or(Normal::new(0.0, 0.0).expect("σ 0 is valid")),
            drop_p: args.drop_p,
            lost_p: args.lost_p,
            jitter_s: args.jitter_ms / 1000.0,
            hides: args
                .hide
                .iter()
                .filter_map(|h| Some((h.resolve(world)?, h.from_s, h.to_s)))
                .collect(),
            last_seen: vec![None; world.robots.len()],
            mistakes: Mistakes::resolve(&args.mistakes, world)
                .or_else(|_| Mistakes::resolve(&[], world))
                .expect("no mistakes always resolve"),
        }
    }

    /// How much older (s, may be negative) this frame's poses are than its stamps say: uniform
    /// in ±`--mocap-jitter-ms`. No draw without jitter, so such runs stay as they were.
    pub fn latency_error(&mut self) -> f64 {
        match self.jitter_s > 0.0 {
            true => self.rng.random_range(-self.jitter_s..=self.jitter_s),
            false => 0.0,
        }
    }

    /// Whether this frame is lost on the way (not sent at all).
    pub fn drop_frame(&mut self) -> bool {
        self.drop_p > 0.0 && self.rng.random_bool(self.drop_p)
    }

    /// What Motive streams for robot `i` whose truth at mid-exposure is `t`, at `now_s` seconds
    /// after start: a noisy pose with params bit 0 set, or the last seen pose with params 0.
    pub fn observe(&mut self, args: &Args, i: usize, id: i32, t: Truth, now_s: f64) -> RigidBody {
        let hidden = self
            .hides
            .iter()
            .any(|&(j, a, b)| j == i && (a..=b).contains(&now_s));
        let lost = hidden || (self.lost_p > 0.0 && self.rng.random_bool(self.lost_p));
        if lost {
            let (position, orientation) =
                self.last_seen[i].unwrap_or(([0.0; 3], [0.0, 0.0, 0.0, 1.0]));
            return RigidBody {
                id,
                position,
                orientation,
                mean_error: 0.0,
                params: Some(0),
            };
        }
        let floor = FloorPose {
            x: t.x,
            y: t.y,
            theta: t.theta + self.mistakes.yaw_offset[i],
        };
        let (mut p, mut q) = args.up.from_floor(floor, args.height_m);
        if self.mistakes.mirrored[i] {
            (p, q) = Mistakes::mirror(p, q);
        }
        let position = p.map(|c| (c + self.pos.sample(&mut self.rng)) as f32);
        // Small-angle noise: q ⊗ (δ/2, 1), renormalised.
        let d = [
            self.rot.sample(&mut self.rng) / 2.0,
            self.rot.sample(&mut self.rng) / 2.0,
            self.rot.sample(&mut self.rng) / 2.0,
        ];
        let [x, y, z, w] = q;
        let mut n = [
            w * d[0] + x + y * d[2] - z * d[1],
            w * d[1] - x * d[2] + y + z * d[0],
            w * d[2] + x * d[1] - y * d[0] + z,
            w - x * d[0] - y * d[1] - z * d[2],
        ];
        let norm = n.iter().map(|c| c * c).sum::<f64>().sqrt();
        n.iter_mut().for_each(|c| *c /= norm);
        let orientation = n.map(|c| c as f32);
        self.last_seen[i] = Some((position, orientation));
        // Mean marker error of a well-calibrated Flex 13 system (≈ 0.3–0.6 mm).
        let mean_error = (0.0004 + self.pos.sample(&mut self.rng).abs() * 0.2) as f32;
        RigidBody {
            id,
            position,
            orientation,
            mean_error,
            params: Some(1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hide_flags_parse_strictly() {
        assert_eq!(
            parse_hide("create2:1.5:3"),
            Ok(Hide {
                body: "create2".into(),
                from_s: 1.5,
                to_s: 3.0
            })
        );
        assert!(parse_hide("create2:3:1").is_err());
        assert!(parse_hide("create2:1").is_err());
        assert!(parse_hide(":1:2").is_err());
        assert!(parse_hide("1:x:2").is_err());
    }

    #[test]
    fn hidden_bodies_are_streamed_untracked_at_their_last_pose() {
        let world = World::new(&[(1.0, 2.0, 0.5)]);
        let args = Args {
            hide: vec![parse_hide("1:1:2").unwrap()],
            lost_p: 0.0,
            ..Args::default()
        };
        let mut r = Realism::new(&args, &world);
        let t = world.truth(0);
        let seen = r.observe(&args, 0, 1, t, 0.5);
        assert_eq!(seen.params, Some(1));
        let hidden = r.observe(&args, 0, 1, Truth { x: 5.0, ..t }, 1.5);
        assert_eq!(
            (hidden.params, hidden.position, hidden.orientation),
            (Some(0), seen.position, seen.orientation)
        );
        assert_eq!(r.observe(&args, 0, 1, t, 2.5).params, Some(1));
    }

    #[test]
    fn noise_has_the_configured_spread() {
        // 4000 samples of σ = 0.5 mm: the sample σ is within 5 % of it (χ² bound, ≈ 4.5 σ_σ).
        let world = World::new(&[(0.0, 0.0, 0.0)]);
        let args = Args {
            lost_p: 0.0,
            ..Args::default()
        };
        let mut r = Realism::new(&args, &world);
        let t = world.truth(0);
        let xs: Vec<f64> = (0..4000)
            .map(|_| r.observe(&args, 0, 1, t, 0.0).position[0] as f64)
            .collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd =
            (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt();
        assert!((sd / 0.0005 - 1.0).abs() < 0.05, "σ = {sd}");
        assert!(
            mean.abs() < 5.0 * 0.0005 / (xs.len() as f64).sqrt() + 1e-7,
            "mean = {mean}"
        );
    }

    #[test]
    fn latency_error_spans_the_jitter_and_is_off_without_it() {
        let world = World::new(&[(0.0, 0.0, 0.0)]);
        let mut r = Realism::new(&Args::default(), &world);
        assert!((0..100).all(|_| r.latency_error() == 0.0));
        let args = Args {
            latency_ms: 12.0,
            jitter_ms: 4.0,
            ..Args::default()
        };
        let mut r = Realism::new(&args, &world);
        let e: Vec<f64> = (0..4000).map(|_| r.latency_error()).collect();
        assert!(e.iter().all(|x| x.abs() <= 0.004));
        let (lo, hi) = e
            .iter()
            .fold((0.0f64, 0.0f64), |(a, b), x| (a.min(*x), b.max(*x)));
        assert!(lo < -0.0038 && hi > 0.0038, "spread {lo}..{hi}");
    }
}
