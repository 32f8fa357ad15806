//! `spfc doctor --drive-check`: drive a few centimetres forward and turn a little (wheels on
//! the floor, one robot, low speed), and compare what the robot's own odometry says it did
//! with what Motive saw. It catches the set-up mistakes that look fine while the robot stands
//! still:
//!
//! - the agent tracks another robot's rigid body (its body did not move, another did);
//! - Motive's up axis is not the agent file's `mocap.up_axis` (the robot turned about another
//!   Motive axis, or moved along the one the agent takes for up);
//! - a mirrored frame (Motive's ground plane upside down): Motive saw a clockwise turn where
//!   the robot, by its odometry, turned counter-clockwise;
//! - the wheels swapped: the robot turned clockwise when asked for counter-clockwise, and its
//!   odometry agrees with Motive;
//! - the rigid body rotated on the robot: the robot drove forward, but not along the body's +x.
//!
//! Every leg is stoppable like every drive: SIGINT/SIGTERM, the station's stop-all (`spfc stop
//! --formation FILE` or the page's Stop all, heard on this agent's formation address), a bump,
//! a wheel drop, a cliff, the robot leaving Safe/Full, Motive going quiet for 0.5 s or the
//! body moving farther than 0.3 m all stop the wheels at once; the robot is left stopped in Passive/Off in every case
//! (and by the driver's drop if anything panics).

use super::Check;
use spfc_config::AgentConfig;
use spfc_hal::base::{Base, BaseError as _, BaseErrorKind, BaseState, OiMode};
use spfc_hal::natnet::{Client, ClientError, UpAxis};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const C: &str = "drive check";
/// Forward leg: 0.1 m/s for 0.8 s (≈ 8 cm).
const FORWARD: (f64, f64, f64) = (0.1, 0.0, 0.8);
/// Turn on the spot, counter-clockwise: 0.5 rad/s for 1 s (≈ 29°).
const TURN: (f64, f64, f64) = (0.0, 0.5, 1.0);
/// After each leg the wheels stop and the robot settles this long before Motive is averaged.
const SETTLE: Duration = Duration::from_millis(400);
/// Frames averaged for each still pose.
const AVERAGE: Duration = Duration::from_millis(250);
/// Motive silent (for this robot's body) this long during a leg: stop.
const MOCAP_SILENCE: Duration = Duration::from_millis(500);
/// The body farther than this from where it started: stop.
const MAX_EXCURSION_M: f64 = 0.3;

/// A body's mean pose over a still interval, in Motive's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Still {
    pub p: [f64; 3],
    /// Unit quaternion `[qx, qy, qz, qw]`.
    pub q: [f64; 4],
}

/// Every tracked body's still pose by id.
pub type Snapshot = BTreeMap<i32, Still>;

/// What was done and seen, for [`judge`].
#[derive(Debug, Clone)]
pub struct Observation {
    /// Before, after the forward leg, after the turn.
    pub start: Snapshot,
    pub forward: Snapshot,
    pub turned: Snapshot,
    /// Odometry of the forward leg (m) and of the turn (rad, counter-clockwise positive).
    pub odo_forward_m: f64,
    pub odo_turn_rad: f64,
    /// What was asked: distance (m) and turn (rad, counter-clockwise positive).
    pub asked_forward_m: f64,
    pub asked_turn_rad: f64,
}

/// One mistake found, with what to do about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub what: String,
    pub fix: String,
}

/// The verdict: the mistakes found (none: the set-up is right) and the measured figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    pub findings: Vec<Finding>,
    pub figures: String,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The world-frame rotation from `a` to `b` (`b ⊗ a⁻¹`) as (unit axis, angle in 0 ..= π).
fn rotation_between(a: [f64; 4], b: [f64; 4]) -> ([f64; 3], f64) {
    let [ax, ay, az, aw] = a;
    let inv = [-ax, -ay, -az, aw];
    let [bx, by, bz, bw] = b;
    let [ix, iy, iz, iw] = inv;
    let mut d = [
        bw * ix + bx * iw + by * iz - bz * iy,
        bw * iy - bx * iz + by * iw + bz * ix,
        bw * iz + bx * iy - by * ix + bz * iw,
        bw * iw - bx * ix - by * iy - bz * iz,
    ];
    if d[3] < 0.0 {
        d = d.map(|c| -c);
    }
    let v = [d[0], d[1], d[2]];
    let s = norm(v);
    if s < 1e-12 {
        return ([0.0; 3], 0.0);
    }
    (v.map(|c| c / s), 2.0 * s.atan2(d[3]))
}

fn up_vector(up: UpAxis) -> [f64; 3] {
    match up {
        UpAxis::Y => [0.0, 1.0, 0.0],
        UpAxis::Z => [0.0, 0.0, 1.0],
    }
}

fn axis_name(v: [f64; 3]) -> &'static str {
    let i = (0..3)
        .max_by(|&i, &j| v[i].abs().total_cmp(&v[j].abs()))
        .unwrap_or(0);
    ["x", "y", "z"][i]
}

fn body_label(id: i32, names: &BTreeMap<i32, String>) -> String {
    match names.get(&id) {
        Some(n) => format!("{id} ({n:?})"),
        None => id.to_string(),
    }
}

/// Compare what the robot did with what Motive saw of `body`. Pure: the figures are arguments.
pub fn judge(
    o: &Observation,
    body: i32,
    names: &BTreeMap<i32, String>,
    up: UpAxis,
    up_key: &str,
) -> Verdict {
    let mut findings = Vec::new();
    let cm = |m: f64| m * 100.0;
    let me = body_label(body, names);
    let moved = |s: &Snapshot, e: &Snapshot, id: i32| -> Option<f64> {
        Some(norm(sub(e.get(&id)?.p, s.get(&id)?.p)))
    };
    if o.odo_forward_m < 0.5 * o.asked_forward_m {
        findings.push(Finding {
            what: format!(
                "the robot drove {:.1} cm of {:.1} cm by its odometry",
                cm(o.odo_forward_m),
                cm(o.asked_forward_m)
            ),
            fix: "put the robot on the floor with room to move (wheels touching, nothing in \
                  front), charge the battery, and check the robot check above"
                .into(),
        });
        return Verdict {
            findings,
            figures: String::new(),
        };
    }
    let d_me = moved(&o.start, &o.forward, body);
    if d_me.is_none_or(|d| d < 0.5 * o.odo_forward_m) {
        let mover = o
            .start
            .keys()
            .filter(|&&id| id != body)
            .filter_map(|&id| Some((id, moved(&o.start, &o.forward, id)?)))
            .filter(|&(_, d)| d >= 0.5 * o.odo_forward_m)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let mine = match d_me {
            Some(d) => format!("rigid body {me} moved {:.1} cm", cm(d)),
            None => format!("rigid body {me} was not tracked"),
        };
        findings.push(match mover {
            Some((other, d)) => Finding {
                what: format!(
                    "another robot's body: {mine} while this robot drove {:.1} cm; rigid body \
                     {} moved {:.1} cm",
                    cm(o.odo_forward_m),
                    body_label(other, names),
                    cm(d)
                ),
                fix: format!(
                    "this robot carries rigid body {other}: set agent.rigid_body = {} (and the \
                     formation file's rigid_body for this agent), or give this robot's body \
                     streaming id {body} in Motive",
                    match names.get(&other) {
                        Some(n) => format!("{n:?}"),
                        None => other.to_string(),
                    }
                ),
            },
            None => Finding {
                what: format!(
                    "no rigid body moved with the robot: {mine} while it drove {:.1} cm",
                    cm(o.odo_forward_m)
                ),
                fix: "check the robot stands in the capture volume with its markers seen, that \
                      its wheels touch the floor (lifted, they spin without moving it), and \
                      that its rigid body is defined and streamed in Motive"
                    .into(),
            },
        });
        return Verdict {
            findings,
            figures: String::new(),
        };
    }
    let (Some(s0), Some(s1), Some(s2)) = (
        o.start.get(&body),
        o.forward.get(&body),
        o.turned.get(&body),
    ) else {
        findings.push(Finding {
            what: format!("Motive lost body {me} in the turn"),
            fix: "keep the robot inside the capture volume with its markers seen, and run the \
                  drive check again"
                .into(),
        });
        return Verdict {
            findings,
            figures: String::new(),
        };
    };
    let up_v = up_vector(up);
    let step = sub(s1.p, s0.p);
    let dist = norm(step);
    let (axis, angle) = rotation_between(s1.q, s2.q);
    let along_up = dot(step, up_v) / dist.max(1e-9);
    let about_up = dot(axis, up_v);
    let mut figures = format!(
        "robot drove {:.1} cm and turned {:.1}° (odometry); Motive saw body {me} move {:.1} cm \
         and turn {:.1}°",
        cm(o.odo_forward_m),
        o.odo_turn_rad.to_degrees(),
        cm(dist),
        (angle * about_up.signum()).to_degrees()
    );
    if angle < 0.5 * o.odo_turn_rad.abs() {
        findings.push(Finding {
            what: format!(
                "the robot turned {:.1}° by its odometry but body {me} only {:.1}°",
                o.odo_turn_rad.to_degrees(),
                angle.to_degrees()
            ),
            fix: "fix the markers rigidly to the robot, and check the robot's wheels grip the \
                  floor"
                .into(),
        });
        return Verdict { findings, figures };
    }
    if about_up.abs() < 0.8 || along_up.abs() > 0.5 {
        let turned_about = axis_name(axis);
        let fix = match turned_about {
            "y" => {
                format!("set {up_key} = \"y\" (Motive's default), or set Motive's Up Axis to match")
            }
            "z" => format!("set {up_key} = \"z\", or set Motive's Up Axis to Y"),
            _ => "Motive's ground plane is not level with the floor (its up is Motive's x): \
                  set the ground plane again (Calibration pane → Ground Plane) with the square \
                  flat on the floor"
                .to_string(),
        };
        findings.push(Finding {
            what: format!(
                "wrong up axis: the robot turned about Motive's {turned_about} axis and drove \
                 {:.0} % along the axis the agent takes for up, but {up_key} = \"{}\"",
                along_up.abs() * 100.0,
                match up {
                    UpAxis::Y => "y",
                    UpAxis::Z => "z",
                }
            ),
            fix,
        });
        return Verdict { findings, figures };
    }
    let asked_ccw = o.asked_turn_rad > 0.0;
    let odo_ccw = o.odo_turn_rad > 0.0;
    let seen_ccw = about_up > 0.0;
    if odo_ccw != asked_ccw && seen_ccw == odo_ccw {
        findings.push(Finding {
            what: "wheels swapped: asked to turn counter-clockwise, the robot turned clockwise \
                   (its odometry and Motive agree)"
                .into(),
            fix: "the right wheel's command drives the left wheel: check the motor modules and \
                  their connectors are on their own sides, and that robot.model matches the \
                  robot"
                .into(),
        });
    } else if odo_ccw == asked_ccw && seen_ccw != odo_ccw {
        findings.push(Finding {
            what: "mirrored frame: the robot turned counter-clockwise (odometry) but Motive saw \
                   it turn clockwise about its up axis"
                .into(),
            fix: format!(
                "Motive's up axis points into the floor: set the ground plane again with the \
                 calibration square the right way up (Calibration pane → Ground Plane), and \
                 keep {up_key} as Motive's Up Axis"
            ),
        });
    } else if odo_ccw != asked_ccw {
        findings.push(Finding {
            what: "the robot's odometry and Motive both report the turn reversed from the \
                   robot's command and from each other's sense: wheels swapped and a mirrored \
                   frame at once"
                .into(),
            fix: "fix the wheels first (motor modules on their own sides), then run the drive \
                  check again"
                .into(),
        });
    }
    // The forward leg in the floor frame against the body's heading.
    let a = up.to_floor(s0.p, s0.q);
    let b = up.to_floor(s1.p, s1.q);
    let heading = a.theta + wrap(b.theta - a.theta) / 2.0;
    let offset = wrap(heading - (b.y - a.y).atan2(b.x - a.x));
    figures.push_str(&format!(
        "; the robot drove {:.1}° from the body's +x",
        // Rounded first so a tiny offset prints 0.0, not -0.0.
        (-offset.to_degrees() * 10.0).round() / 10.0 + 0.0
    ));
    if offset.abs() > 10f64.to_radians() {
        let deg = offset.to_degrees();
        findings.push(Finding {
            what: format!(
                "rigid body rotated on the robot: its +x points {:.0}° {} of the robot's front",
                deg.abs(),
                if deg > 0.0 {
                    "left (counter-clockwise)"
                } else {
                    "right (clockwise)"
                }
            ),
            fix: format!(
                "in Motive, turn the rigid body's orientation by {:.0}° about the up axis so +x \
                 points to the robot's front (Builder pane → Modify → Orientation), or create \
                 it again with the robot facing Motive's +x",
                -deg
            ),
        });
    }
    Verdict { findings, figures }
}

/// One pose of the agent's body as it arrived: (arrival, position, orientation).
pub(crate) type Tracked = (Instant, [f64; 3], [f64; 4]);

/// The latest frame's tracked bodies, shared by the mocap thread.
#[derive(Default)]
pub(crate) struct Latest {
    /// Tracked bodies of the latest frame: id → (position, orientation).
    bodies: Vec<(i32, [f64; 3], [f64; 4])>,
    frames: u64,
    /// When this agent's body was last tracked.
    body_seen: Option<Instant>,
    error: Option<String>,
    /// Every pose of this agent's body with its arrival, kept while `Some` (`spfc identify`).
    pub(crate) track: Option<Vec<Tracked>>,
}

pub(crate) struct Mocap {
    latest: Arc<Mutex<Latest>>,
    quit: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Mocap {
    pub(crate) fn start(mut client: Client) -> Mocap {
        let latest = Arc::new(Mutex::new(Latest::default()));
        let quit = Arc::new(AtomicBool::new(false));
        let body = client.settings().body_id;
        let (l, q) = (latest.clone(), quit.clone());
        let thread = std::thread::spawn(move || {
            while !q.load(Ordering::Relaxed) {
                let r = client.next_frame(Duration::from_millis(200), |r| {
                    r.frame
                        .rigid_bodies()
                        .filter(|b| b.tracking_valid())
                        .map(|b| {
                            (
                                b.id,
                                b.position.map(f64::from),
                                b.orientation.map(f64::from),
                            )
                        })
                        .filter(|(_, p, q)| p.iter().chain(q).all(|c| c.is_finite()))
                        .collect::<Vec<_>>()
                });
                let mut g = l.lock().unwrap_or_else(|e| e.into_inner());
                match r {
                    Ok(bodies) => {
                        if let Some((_, p, q)) = bodies.iter().find(|b| b.0 == body) {
                            let now = Instant::now();
                            g.body_seen = Some(now);
                            if let Some(t) = g.track.as_mut() {
                                t.push((now, *p, *q));
                            }
                        }
                        g.bodies = bodies;
                        g.frames += 1;
                    }
                    Err(ClientError::Timeout) => {}
                    Err(e) => {
                        g.error = Some(e.to_string());
                        return;
                    }
                }
            }
        });
        Mocap {
            latest,
            quit,
            thread: Some(thread),
        }
    }

    pub(crate) fn lock(&self) -> std::sync::MutexGuard<'_, Latest> {
        self.latest.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Drop for Mocap {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Why a leg was cut short (the wheels are stopped by the caller).
pub(crate) type Abort = String;

/// The station's stop-all, heard on this agent's formation address: a datagram signed with
/// the formation's station key (`spfc_wire::command`), issued within the command window
/// (`spfc_core::formation::operator`). Its number is not checked: a stop is always safe.
pub(crate) struct StopAll {
    sock: std::net::UdpSocket,
    key: spfc_wire::OperatorKey,
    window_ns: u64,
    buf: [u8; 256],
}

impl StopAll {
    /// Bound to `agent`'s address in `f`; `Err` says why it cannot be heard.
    pub(crate) fn listen(
        f: &spfc_core::formation::Formation,
        agent: u32,
    ) -> Result<StopAll, String> {
        let m = f
            .member(agent)
            .ok_or_else(|| format!("agent {agent} is not in the formation"))?;
        let sock = std::net::UdpSocket::bind(m.address)
            .and_then(|s| s.set_nonblocking(true).map(|()| s))
            .map_err(|e| format!("{}: {e}", m.address))?;
        let window = spfc_core::formation::operator::COMMAND_REPEAT_S + f.clock_tolerance;
        Ok(StopAll {
            sock,
            key: f.operator.clone(),
            window_ns: (window * 1e9) as u64,
            buf: [0; 256],
        })
    }

    /// Whether a fresh, authentic stop-all arrived since the last call.
    fn heard(&mut self) -> bool {
        let now = spfc_hal::clock::unix_ns();
        while let Ok(n) = self.sock.recv(&mut self.buf) {
            if let Ok(c) = spfc_wire::command::Repr::parse_bytes(&self.buf[..n], &self.key)
                && c.command == spfc_wire::command::Command::StopAll
                && c.issued_unix_ns.abs_diff(now) <= self.window_ns
            {
                return true;
            }
        }
        false
    }
}

pub(crate) struct Drive<'a, B: Base> {
    pub(crate) robot: &'a mut B,
    pub(crate) mocap: &'a Mocap,
    pub(crate) stop: &'a AtomicBool,
    pub(crate) stop_all: Option<&'a mut StopAll>,
    pub(crate) body: i32,
    pub(crate) origin: [f64; 3],
    pub(crate) last: BaseState,
    /// Farthest the body may go from `origin` (m) before the drive stops.
    pub(crate) limit_m: f64,
}

impl<B: Base> Drive<'_, B> {
    /// One 10 ms step at (v, w): poll, the stop conditions, the command.
    pub(crate) fn step(&mut self, v: f64, w: f64) -> Result<(), Abort> {
        if self.stop.load(Ordering::Relaxed) {
            return Err("interrupted (Ctrl-C or SIGTERM)".into());
        }
        if self.stop_all.as_mut().is_some_and(|s| s.heard()) {
            return Err("the station's stop-all (spfc stop)".into());
        }
        match self.robot.poll() {
            Ok(s) => self.last = s,
            Err(e) if e.kind() == BaseErrorKind::Timeout => {}
            Err(e) => return Err(format!("robot: {e}")),
        }
        let s = &self.last;
        if s.wheel_drop || s.cliff || s.bump_left || s.bump_right {
            return Err(format!(
                "the robot reported {}",
                [
                    (s.wheel_drop, "a wheel drop"),
                    (s.cliff, "a cliff"),
                    (s.bump_left || s.bump_right, "a bump"),
                ]
                .iter()
                .filter(|(on, _)| *on)
                .map(|(_, w)| *w)
                .collect::<Vec<_>>()
                .join(" and ")
            ));
        }
        if !matches!(s.mode, OiMode::Safe | OiMode::Full) {
            return Err(format!("the robot left Safe mode ({:?})", s.mode));
        }
        {
            let m = self.mocap.lock();
            if let Some(e) = &m.error {
                return Err(format!("mocap: {e}"));
            }
            if m.body_seen.is_none_or(|t| t.elapsed() > MOCAP_SILENCE) {
                return Err(format!(
                    "Motive did not track body {} for {} ms",
                    self.body,
                    MOCAP_SILENCE.as_millis()
                ));
            }
            if let Some((_, p, _)) = m.bodies.iter().find(|b| b.0 == self.body)
                && norm(sub(*p, self.origin)) > self.limit_m
            {
                return Err(format!(
                    "body {} moved more than {} m from its start",
                    self.body, self.limit_m
                ));
            }
        }
        let r = if v == 0.0 && w == 0.0 {
            self.robot.stop()
        } else {
            self.robot.drive(v, w)
        };
        match r {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == BaseErrorKind::Disconnected => Err(format!("robot: {e}")),
            Err(_) => Ok(()),
        }
    }

    /// Drive at (v, w) for `secs`, then stop and settle; returns the odometry afterwards.
    fn leg(&mut self, (v, w, secs): (f64, f64, f64)) -> Result<BaseState, Abort> {
        let mut timer =
            spfc_hal::rt::Periodic::new(Duration::from_millis(10), Duration::ZERO, Instant::now());
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < secs {
            self.step(v, w)?;
            timer.wait();
        }
        self.hold(SETTLE)?;
        Ok(self.last)
    }

    /// Wheels at 0 for `d`, still checking every stop condition.
    fn hold(&mut self, d: Duration) -> Result<(), Abort> {
        let mut timer =
            spfc_hal::rt::Periodic::new(Duration::from_millis(10), Duration::ZERO, Instant::now());
        let t0 = Instant::now();
        while t0.elapsed() < d {
            self.step(0.0, 0.0)?;
            timer.wait();
        }
        Ok(())
    }

    /// Average every tracked body over [`AVERAGE`] (the robot still, wheels at 0).
    fn still(&mut self) -> Result<Snapshot, Abort> {
        let mut sums: BTreeMap<i32, ([f64; 3], [f64; 4], u32)> = BTreeMap::new();
        let mut seen_frame = self.mocap.lock().frames;
        let t0 = Instant::now();
        while t0.elapsed() < AVERAGE {
            self.step(0.0, 0.0)?;
            let m = self.mocap.lock();
            if m.frames != seen_frame {
                seen_frame = m.frames;
                for (id, p, q) in &m.bodies {
                    let e = sums.entry(*id).or_insert(([0.0; 3], [0.0; 4], 0));
                    // q and −q are one rotation: add each on the side of the first.
                    let s = if e.2 > 0 && (0..4).map(|i| e.1[i] * q[i]).sum::<f64>() < 0.0 {
                        -1.0
                    } else {
                        1.0
                    };
                    (0..3).for_each(|i| e.0[i] += p[i]);
                    (0..4).for_each(|i| e.1[i] += s * q[i]);
                    e.2 += 1;
                }
            }
            drop(m);
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(sums
            .into_iter()
            .map(|(id, (p, q, n))| {
                let n = f64::from(n);
                let qn = q.iter().map(|c| c * c).sum::<f64>().sqrt().max(1e-12);
                (
                    id,
                    Still {
                        p: p.map(|c| c / n),
                        q: q.map(|c| c / qn),
                    },
                )
            })
            .collect())
    }
}

/// `--drive-check`: run only when every required check passed (the robot answers, Motive
/// tracks the body), with SIGINT/SIGTERM stopping the drive.
pub(super) fn after(file: &std::path::Path, checks: &[Check]) -> Check {
    let failed: Vec<&str> = checks
        .iter()
        .filter(|c| c.required && c.status == super::Status::Fail)
        .map(|c| c.check)
        .collect();
    if !failed.is_empty() {
        return Check::skip(C, &format!("{} failed", failed.join(", ")));
    }
    let cfg = match super::load(file) {
        Ok(c) => c,
        Err(e) => return Check::fail(C, e, "correct the file"),
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            return Check::fail(
                C,
                format!("cannot install the signal handler that stops the drive: {e}"),
                "report a bug",
            );
        }
    }
    drive_check(&cfg, &stop)
}

/// Drive the two legs and judge them. `stop` is raised by SIGINT/SIGTERM.
pub(super) fn drive_check(cfg: &AgentConfig, stop: &AtomicBool) -> Check {
    let client = match crate::cli::run::connect_mocap(cfg) {
        Ok(c) => c,
        Err(e) => return Check::fail(C, e, "see the mocap stream check"),
    };
    let body = client.settings().body_id;
    let up = client.settings().up_axis;
    let described = crate::cli::run::describe_mocap(cfg, client.settings());
    let mut names_client = client;
    let names: BTreeMap<i32, String> = names_client
        .rigid_body_names(Duration::from_secs(2))
        .map(|v| v.into_iter().collect())
        .unwrap_or_default();
    let mocap = Mocap::start(names_client);
    let mut s = crate::cli::run::base_settings(cfg);
    s.startup_timeout = Duration::from_secs(5);
    if let Some(who) = crate::cli::base::stop::exclusive_holder(&s.port) {
        return Check::fail(
            C,
            format!("{} is in use by {who}", s.port.display()),
            "stop it first (systemctl stop spfc@NAME), then run the drive check again",
        );
    }
    let mut robot = match spfc_hal::oi::Create::open(s) {
        Ok(r) => r,
        Err(e) => return Check::fail(C, format!("robot: {e}"), "see the robot check"),
    };
    // The station's stop-all is heard where the agent would hear it, when it has a formation.
    let formation = spfc_config::build_path(cfg)
        .and_then(|p| spfc_config::load_formation(cfg, p.as_ref()))
        .ok()
        .flatten();
    let mut stop_all = formation.as_ref().map(|f| StopAll::listen(f, cfg.agent.id));
    let not_heard = match &stop_all {
        Some(Err(e)) => format!("; the station's stop-all is not heard ({e})"),
        _ => String::new(),
    };
    let listener = stop_all.as_mut().and_then(|s| s.as_mut().ok());
    let result = run_legs(&mut robot, &mocap, stop, listener, body);
    // Whatever happened: wheels 0, out of Safe/Full.
    let shutdown = robot.shutdown();
    drop(mocap);
    let o = match (result, shutdown) {
        (Ok(o), Ok(())) => o,
        (Err(why), _) => {
            return Check::fail(
                C,
                format!("stopped: {why}; the wheels were stopped and the robot left in Passive"),
                "clear the cause and run the drive check again (wheels on the floor, one robot, \
                 0.3 m of free floor around it)",
            );
        }
        (Ok(_), Err(e)) => {
            return Check::fail(
                C,
                format!("could not stop the robot cleanly: {e}"),
                "press the robot's power button; check the cable",
            );
        }
    };
    let up_key = "mocap.up_axis";
    let v = judge(&o, body, &names, up, up_key);
    if v.findings.is_empty() {
        Check::ok(
            C,
            format!(
                "{}: body {body} is this robot, its +x the robot's front, the up axis and the \
                 wheels right ({described}){not_heard}",
                v.figures
            ),
        )
    } else {
        let what: Vec<&str> = v.findings.iter().map(|f| f.what.as_str()).collect();
        let fix: Vec<&str> = v.findings.iter().map(|f| f.fix.as_str()).collect();
        let figures = if v.figures.is_empty() {
            String::new()
        } else {
            format!(" ({})", v.figures)
        };
        Check::fail(C, format!("{}{figures}", what.join("; ")), fix.join("; "))
    }
}

impl<'a, B: Base> Drive<'a, B> {
    /// A drive of `robot` as Motive tracks `body`, once it does (≤ 2 s), stopped when the body
    /// gets farther than `limit_m` from where it is now.
    pub(crate) fn new(
        robot: &'a mut B,
        mocap: &'a Mocap,
        stop: &'a AtomicBool,
        stop_all: Option<&'a mut StopAll>,
        body: i32,
        limit_m: f64,
    ) -> Result<Drive<'a, B>, Abort> {
        let origin = wait_tracked(mocap, stop, body)?;
        let last = robot.poll().map_err(|e| format!("robot: {e}"))?;
        Ok(Drive {
            robot,
            mocap,
            stop,
            stop_all,
            body,
            origin,
            last,
            limit_m,
        })
    }
}

/// Wait (≤ 2 s) for Motive to track `body` before anything moves; its position.
fn wait_tracked(mocap: &Mocap, stop: &AtomicBool, body: i32) -> Result<[f64; 3], Abort> {
    let t0 = Instant::now();
    loop {
        if let Some((_, p, _)) = mocap.lock().bodies.iter().find(|b| b.0 == body) {
            return Ok(*p);
        }
        if t0.elapsed() > Duration::from_secs(2) || stop.load(Ordering::Relaxed) {
            return Err(format!("Motive does not track body {body}"));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn run_legs<B: Base>(
    robot: &mut B,
    mocap: &Mocap,
    stop: &AtomicBool,
    stop_all: Option<&mut StopAll>,
    body: i32,
) -> Result<Observation, Abort> {
    let mut d = Drive::new(robot, mocap, stop, stop_all, body, MAX_EXCURSION_M)?;
    d.hold(Duration::from_millis(100))?;
    let start = d.still()?;
    let o0 = d.last;
    let o1 = d.leg(FORWARD)?;
    let forward = d.still()?;
    let o2 = d.leg(TURN)?;
    let turned = d.still()?;
    Ok(Observation {
        start,
        forward,
        turned,
        odo_forward_m: o1.distance_m - o0.distance_m,
        odo_turn_rad: o2.angle_rad - o1.angle_rad,
        asked_forward_m: FORWARD.0 * FORWARD.2,
        asked_turn_rad: TURN.1 * TURN.2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_hal::natnet::FloorPose;

    /// Motive's view of a robot at floor pose `f` (`up`), optionally mirrored (world turned
    /// 180° about Motive's x).
    fn seen(up: UpAxis, f: FloorPose, mirrored: bool) -> Still {
        let (p, q) = up.from_floor(f, 0.08);
        if mirrored {
            let [x, y, z, w] = q;
            return Still {
                p: [p[0], -p[1], -p[2]],
                q: [w, -z, y, -x],
            };
        }
        Still { p, q }
    }

    struct Lab {
        /// Motive's up axis (the agent reads `agent_up`).
        up: UpAxis,
        mirrored: bool,
        /// Body's +x from the robot's front (rad).
        body_offset: f64,
        wheels_swapped: bool,
        /// The agent's body id is the other robot's.
        swapped_ids: bool,
    }

    const RIGHT: Lab = Lab {
        up: UpAxis::Y,
        mirrored: false,
        body_offset: 0.0,
        wheels_swapped: false,
        swapped_ids: false,
    };

    /// Robot 1 starts at (1, 2, 60°), drives 8 cm, turns 29° (clockwise if its wheels are
    /// swapped); robot 2 stands at (3, 0, 0).
    fn observe(lab: &Lab) -> Observation {
        let (d, a) = (0.08, 0.5);
        let turn = if lab.wheels_swapped { -a } else { a };
        let th = 60f64.to_radians();
        let poses = [
            FloorPose {
                x: 1.0,
                y: 2.0,
                theta: th,
            },
            FloorPose {
                x: 1.0 + d * th.cos(),
                y: 2.0 + d * th.sin(),
                theta: th,
            },
            FloorPose {
                x: 1.0 + d * th.cos(),
                y: 2.0 + d * th.sin(),
                theta: th + turn,
            },
        ];
        let other = FloorPose {
            x: 3.0,
            y: 0.0,
            theta: 0.0,
        };
        let snap = |f: FloorPose| {
            let f = FloorPose {
                theta: f.theta + lab.body_offset,
                ..f
            };
            let (me, them) = if lab.swapped_ids { (2, 1) } else { (1, 2) };
            Snapshot::from([
                (me, seen(lab.up, f, lab.mirrored)),
                (them, seen(lab.up, other, lab.mirrored)),
            ])
        };
        Observation {
            start: snap(poses[0]),
            forward: snap(poses[1]),
            turned: snap(poses[2]),
            odo_forward_m: d,
            odo_turn_rad: turn,
            asked_forward_m: d,
            asked_turn_rad: a,
        }
    }

    fn verdict(lab: &Lab) -> Verdict {
        let names = BTreeMap::from([(1, "create1".to_string()), (2, "create2".to_string())]);
        judge(&observe(lab), 1, &names, UpAxis::Y, "mocap.up_axis")
    }

    fn only(v: &Verdict, starts: &str) -> String {
        assert_eq!(v.findings.len(), 1, "{v:?}");
        let f = &v.findings[0];
        assert!(f.what.starts_with(starts), "{f:?}");
        format!("{} — {}", f.what, f.fix)
    }

    #[test]
    fn a_right_set_up_passes() {
        let v = verdict(&RIGHT);
        assert!(v.findings.is_empty(), "{v:?}");
        assert!(v.figures.contains("drove 8.0 cm and turned 28.6°"), "{v:?}");
    }

    #[test]
    fn each_mistake_is_named_with_its_fix() {
        let s = only(
            &verdict(&Lab {
                swapped_ids: true,
                ..RIGHT
            }),
            "another robot's body",
        );
        assert!(s.contains(r#"agent.rigid_body = "create2""#), "{s}");
        let s = only(
            &verdict(&Lab {
                up: UpAxis::Z,
                ..RIGHT
            }),
            "wrong up axis",
        );
        assert!(
            s.contains("turned about Motive's z axis") && s.contains("= \"z\""),
            "{s}"
        );
        let s = only(
            &verdict(&Lab {
                mirrored: true,
                ..RIGHT
            }),
            "mirrored frame",
        );
        assert!(s.contains("ground plane"), "{s}");
        let s = only(
            &verdict(&Lab {
                wheels_swapped: true,
                ..RIGHT
            }),
            "wheels swapped",
        );
        assert!(s.contains("motor"), "{s}");
        let s = only(
            &verdict(&Lab {
                body_offset: 90f64.to_radians(),
                ..RIGHT
            }),
            "rigid body rotated on the robot",
        );
        assert!(s.contains("90° left") && s.contains("by -90°"), "{s}");
        // A small offset is within the measurement; a clockwise one says right.
        assert!(
            verdict(&Lab {
                body_offset: 5f64.to_radians(),
                ..RIGHT
            })
            .findings
            .is_empty()
        );
        let s = only(
            &verdict(&Lab {
                body_offset: -30f64.to_radians(),
                ..RIGHT
            }),
            "rigid body rotated",
        );
        assert!(s.contains("30° right"), "{s}");
    }

    #[test]
    fn a_robot_that_did_not_move_or_a_body_nobody_moves_is_said_so() {
        let mut o = observe(&RIGHT);
        o.odo_forward_m = 0.01;
        let names = BTreeMap::new();
        let v = judge(&o, 1, &names, UpAxis::Y, "mocap.up_axis");
        assert!(
            v.findings[0].what.contains("drove 1.0 cm of 8.0 cm"),
            "{v:?}"
        );
        let mut o = observe(&RIGHT);
        o.forward = o.start.clone();
        let v = judge(&o, 1, &names, UpAxis::Y, "mocap.up_axis");
        assert!(
            v.findings[0].what.starts_with("no rigid body moved"),
            "{v:?}"
        );
        let mut o = observe(&RIGHT);
        o.turned.remove(&1);
        let v = judge(&o, 1, &names, UpAxis::Y, "mocap.up_axis");
        assert!(
            v.findings[0].what.contains("lost body 1 in the turn"),
            "{v:?}"
        );
    }
}
