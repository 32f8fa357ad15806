//! The bridge as a ROS 2 node on rmw_zenoh: it hears what the station hears (the agents'
//! state messages at the formation's `station` address, the NatNet stream) and publishes it;
//! it takes `/goal_pose` and the Trigger services `/formation/stop` and `/formation/resume`
//! and acts through the station's key, as the station's page would.
//!
//! Threads: the mocap listener publishes each frame's poses, odometry and tf as it arrives; a
//! status thread publishes `/formation/status` and `/formation/path` twice a second; the goal
//! worker plans and sends goals; Zenoh's own runtime runs the subscriber and queryable
//! callbacks, which only decode, check and hand over.

use crate::cdr::{self, Header, Odometry, Pose, PoseStamped, Transform};
use crate::foxglove;
use crate::rmw::{self, Attachment, Kind, Node, Qos, RosType};
use spfc_core::formation::Formation;
use spfc_hal::natnet::ClientSettings;
use spfc_lab::operator::Station;
use spfc_lab::station::{control, listen, live::Live};
use spfc_wire::command::Command;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The node's name and namespace.
pub const NODE_NAME: &str = "formation_bridge";
/// The fixed frame of every pose (REP 105: mocap poses are global).
pub const MAP: &str = "map";
/// How often `/formation/status` and `/formation/path` go out (Hz).
pub const STATUS_HZ: f64 = 2.0;

/// What `run` needs.
pub struct Options {
    pub formation: Formation,
    /// The station's signing key; `None`: goals and resume are refused (said in the reply),
    /// and stop too unless there is a `stop_key`.
    pub station: Option<Station>,
    /// A key of the formation's `stop_keys`: without the station's key the bridge can still
    /// stop the formation (and do nothing else).
    pub stop_key: Option<spfc_wire::StationKey>,
    pub mocap: ClientSettings,
    pub zenoh: zenoh::Config,
    pub domain: u32,
    /// Also serve Foxglove's WebSocket protocol here.
    pub foxglove: Option<SocketAddr>,
    /// Write the session id, the node's tokens and the Foxglove address here once up (JSON).
    pub info_file: Option<std::path::PathBuf>,
}

/// Counts of what the bridge did and refused (also in `/formation/status`, item "bridge").
#[derive(Debug, Default)]
pub struct Counters {
    pub published: AtomicU64,
    pub goals_taken: AtomicU64,
    /// A sample without rmw_zenoh's 33-byte attachment (rmw_zenoh drops those too).
    pub refused_attachment: AtomicU64,
    /// Truncated or malformed CDR.
    pub refused_cdr: AtomicU64,
    /// A NaN or infinite coordinate, or an orientation that is no rotation.
    pub refused_value: AtomicU64,
    /// `frame_id` other than `map`.
    pub refused_frame: AtomicU64,
    /// Planned but refused by the station (no key, a lane off the floor, a robot out of place).
    pub refused_plan: AtomicU64,
    pub stops: AtomicU64,
    pub resumes: AtomicU64,
    pub refused_requests: AtomicU64,
}

impl Counters {
    pub fn pairs(&self) -> Vec<(String, String)> {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
        vec![
            ("published".into(), g(&self.published)),
            ("goals_taken".into(), g(&self.goals_taken)),
            ("refused_attachment".into(), g(&self.refused_attachment)),
            ("refused_cdr".into(), g(&self.refused_cdr)),
            ("refused_value".into(), g(&self.refused_value)),
            ("refused_frame".into(), g(&self.refused_frame)),
            ("refused_plan".into(), g(&self.refused_plan)),
            ("stops".into(), g(&self.stops)),
            ("resumes".into(), g(&self.resumes)),
            ("refused_requests".into(), g(&self.refused_requests)),
        ]
    }
}

/// A publisher with its rmw_zenoh bookkeeping: sequence numbers from 1, the endpoint's GID.
struct Pub {
    p: zenoh::pubsub::Publisher<'static>,
    seq: i64,
    gid: [u8; 16],
}

impl Pub {
    fn put(&mut self, payload: Vec<u8>, counters: &Counters) {
        self.seq += 1;
        let a = Attachment {
            sequence: self.seq,
            source_timestamp_ns: spfc_hal::clock::unix_ns() as i64,
            gid: self.gid,
        };
        if self
            .p
            .put(payload)
            .attachment(a.encode().to_vec())
            .wait()
            .is_ok()
        {
            counters.published.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The node's declarations: its tokens live as long as this value (or the session).
struct Graph {
    session: zenoh::Session,
    node: Node,
    next_id: u32,
    tokens: Vec<(String, zenoh::liveliness::LivelinessToken)>,
}

impl Graph {
    fn endpoint(
        &mut self,
        kind: Kind,
        topic: &str,
        t: &RosType,
        qos: &Qos,
    ) -> Result<(String, [u8; 16]), String> {
        self.next_id += 1;
        let token = self.node.endpoint_token(self.next_id, kind, topic, t, qos);
        let tok = self
            .session
            .liveliness()
            .declare_token(token.clone())
            .wait()
            .map_err(|e| format!("liveliness token {token}: {e}"))?;
        let gid = rmw::gid_of(&token);
        self.tokens.push((token, tok));
        Ok((rmw::data_key(self.node.domain, topic, t), gid))
    }

    fn publisher(&mut self, topic: &str, t: &RosType, qos: &Qos) -> Result<Pub, String> {
        let (key, gid) = self.endpoint(Kind::Publisher, topic, t, qos)?;
        let p = self
            .session
            .declare_publisher(key.clone())
            .encoding(zenoh::bytes::Encoding::APPLICATION_CDR)
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()
            .map_err(|e| format!("publisher {key}: {e}"))?;
        Ok(Pub { p, seq: 0, gid })
    }
}

/// Per robot: its pose and odometry publishers and the last pose (for the twist).
struct Robot {
    id: u32,
    frame: String,
    pose: Pub,
    odom: Pub,
    last: Option<([f64; 3], Instant)>,
}

/// A goal that passed the checks, for the goal worker.
#[derive(Debug)]
struct Goal {
    x: f64,
    y: f64,
    theta: f64,
}

/// Check a `/goal_pose` sample as RViz's 2D Goal Pose tool sends it (frame = the fixed frame,
/// z = 0, a yaw-only orientation). Counts what it refuses.
fn take_goal(payload: &[u8], attachment: Option<&[u8]>, c: &Counters) -> Result<Goal, String> {
    if attachment.and_then(Attachment::decode).is_none() {
        c.refused_attachment.fetch_add(1, Ordering::Relaxed);
        return Err("no rmw_zenoh attachment (33 bytes)".into());
    }
    let p = PoseStamped::decode(payload).inspect_err(|_| {
        c.refused_cdr.fetch_add(1, Ordering::Relaxed);
    });
    let p = p.map_err(|e| format!("CDR: {e}"))?;
    let q = p.pose.orientation;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let finite = p.pose.position.iter().chain(&q).all(|v| v.is_finite());
    if !finite || !(0.5..=1.5).contains(&norm) {
        c.refused_value.fetch_add(1, Ordering::Relaxed);
        return Err(format!(
            "position {:?} orientation {:?}: expected finite numbers and a unit quaternion",
            p.pose.position, q
        ));
    }
    if p.header.frame_id != MAP {
        c.refused_frame.fetch_add(1, Ordering::Relaxed);
        return Err(format!(
            "frame_id {:?}: goals are taken in {MAP:?} (set RViz's fixed frame to map)",
            p.header.frame_id
        ));
    }
    Ok(Goal {
        x: p.pose.position[0],
        y: p.pose.position[1],
        theta: p.pose.yaw(),
    })
}

/// Ends the bridge when dropped: the node's tokens are withdrawn, the session closed.
pub struct Running {
    pub zid: String,
    pub tokens: Vec<String>,
    pub counters: Arc<Counters>,
    pub foxglove: Option<SocketAddr>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    graph: Option<Graph>,
    _keep: Vec<Box<dyn std::any::Any + Send>>,
}

impl Running {
    /// Withdraw every token (the ROS graph sees the node leave), stop the threads, close.
    pub fn shutdown(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self._keep.clear();
        if let Some(g) = self.graph.take() {
            for (_, t) in g.tokens {
                let _ = t.undeclare().wait();
            }
            let _ = g.session.close().wait();
        }
    }
}

fn spawn(
    name: &str,
    f: impl FnOnce() + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, String> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| format!("thread {name}: {e}"))
}

fn unix_ns_of(at: Instant) -> u64 {
    let now = Instant::now();
    spfc_hal::clock::unix_ns().saturating_sub(now.saturating_duration_since(at).as_nanos() as u64)
}

/// Open the session, declare the node, start the threads.
pub fn start(o: Options) -> Result<Running, String> {
    let Some(state_addr) = o.formation.station else {
        return Err(format!(
            "{}: no station address: add station = \"IP:PORT\" (where the agents send their \
             state; the bridge hears them there, in the station's place)",
            o.formation.file
        ));
    };
    let sock = UdpSocket::bind(state_addr)
        .map_err(|e| format!("station address {state_addr} (formation `station`): {e}"))?;
    let session = zenoh::open(o.zenoh)
        .wait()
        .map_err(|e| format!("zenoh session: {e}"))?;
    let zid = session.zid().to_string();
    let node = Node {
        domain: o.domain,
        zid: zid.clone(),
        id: 0,
        namespace: "/".into(),
        name: NODE_NAME.into(),
    };
    let node_token = node.token();
    let nt = session
        .liveliness()
        .declare_token(node_token.clone())
        .wait()
        .map_err(|e| format!("liveliness token {node_token}: {e}"))?;
    let mut g = Graph {
        session: session.clone(),
        node,
        next_id: 0,
        tokens: vec![(node_token, nt)],
    };
    let counters = Arc::new(Counters::default());
    let live = Arc::new(Mutex::new(Live::new(&o.formation)));
    let stop = Arc::new(AtomicBool::new(false));
    let formation = Arc::new(o.formation);
    let station = o.station.map(Arc::new);
    let stop_key = o.stop_key.map(Arc::new);

    let mut robots = Vec::new();
    for m in formation.members() {
        let ns = format!("/robot{}", m.id);
        robots.push(Robot {
            id: m.id,
            frame: format!("robot{}/base_link", m.id),
            pose: g.publisher(&format!("{ns}/pose"), &rmw::POSE_STAMPED, &Qos::SENSOR)?,
            odom: g.publisher(&format!("{ns}/odom"), &rmw::ODOMETRY, &Qos::SENSOR)?,
            last: None,
        });
    }
    let mut tf = g.publisher("/tf", &rmw::TF_MESSAGE, &Qos::TF)?;
    let mut status = g.publisher("/formation/status", &rmw::DIAGNOSTIC_ARRAY, &Qos::DEFAULT)?;
    let mut path = g.publisher("/formation/path", &rmw::PATH, &Qos::DEFAULT)?;

    let fox = match o.foxglove {
        Some(addr) => Some(foxglove::Server::start(addr, &formation, stop.clone())?),
        None => None,
    };
    let fox_addr = fox.as_ref().map(|f| f.addr);

    // Goals: checked in Zenoh's callback, planned and sent by the worker.
    let (goal_tx, goal_rx) = mpsc::sync_channel::<Goal>(4);
    let (goal_key, _) = g.endpoint(
        Kind::Subscription,
        "/goal_pose",
        &rmw::POSE_STAMPED,
        &Qos {
            best_effort: false,
            depth: 5,
        },
    )?;
    let c = counters.clone();
    let goal_sub = session
        .declare_subscriber(goal_key.clone())
        .callback(move |s| {
            let att = s.attachment().map(|a| a.to_bytes());
            match take_goal(&s.payload().to_bytes(), att.as_deref(), &c) {
                Ok(goal) => {
                    if goal_tx.try_send(goal).is_err() {
                        c.refused_plan.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(e) => spfc_logs::say!("spfc-bridge: /goal_pose refused: {e}"),
            }
        })
        .wait()
        .map_err(|e| format!("subscriber {goal_key}: {e}"))?;

    let mut keep: Vec<Box<dyn std::any::Any + Send>> = vec![Box::new(goal_sub)];
    for (name, cmd) in [
        ("/formation/stop", Command::StopAll),
        ("/formation/resume", Command::Resume),
    ] {
        let (key, gid) = g.endpoint(Kind::ServiceServer, name, &rmw::TRIGGER, &Qos::SERVICE)?;
        let (f, st, sk, l, c) = (
            formation.clone(),
            station.clone(),
            stop_key.clone(),
            live.clone(),
            counters.clone(),
        );
        let q = session
            .declare_queryable(key.clone())
            .complete(true)
            .callback(move |q| {
                let req = q.attachment().and_then(|a| Attachment::decode(&a.to_bytes()));
                let body = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let (ok, msg) = match (req, cdr::decode_trigger_request(&body), &st, &sk) {
                    (None, _, _, _) => (false, "refused: no rmw_zenoh attachment".to_string()),
                    (_, Err(e), _, _) => (false, format!("refused: request CDR: {e}")),
                    (Some(_), Ok(()), None, Some(k)) if cmd == Command::StopAll => {
                        control::stop_with(f.clone(), k.clone(), l.clone());
                        c.stops.fetch_add(1, Ordering::Relaxed);
                        (true, "stop-all signed with the stop key and sent to every agent".to_string())
                    }
                    (_, _, None, Some(_)) => (
                        false,
                        "refused: this bridge holds a stop key only (--stop-key): it can stop the formation, not resume it; resume from the station".to_string(),
                    ),
                    (_, _, None, None) => (
                        false,
                        "refused: this bridge has no station key (--station-key): it cannot sign commands".to_string(),
                    ),
                    (Some(_), Ok(()), Some(st), _) => {
                        control::command(f.clone(), st.clone(), l.clone(), cmd);
                        match cmd {
                            Command::StopAll => c.stops.fetch_add(1, Ordering::Relaxed),
                            Command::Resume => c.resumes.fetch_add(1, Ordering::Relaxed),
                            // Not a service of this node: the station's own heartbeat.
                            Command::Heartbeat => 0,
                        };
                        (true, match cmd {
                            Command::StopAll => "stop-all signed and sent to every agent".to_string(),
                            Command::Resume => "resume signed and sent to every agent".to_string(),
                            Command::Heartbeat => "heartbeat signed and sent to every agent".to_string(),
                        })
                    }
                };
                if !ok {
                    c.refused_requests.fetch_add(1, Ordering::Relaxed);
                }
                // The reply carries the request's sequence number and the client's GID.
                let att = Attachment {
                    sequence: req.map_or(0, |a| a.sequence),
                    source_timestamp_ns: spfc_hal::clock::unix_ns() as i64,
                    gid: req.map_or(gid, |a| a.gid),
                };
                let _ = q
                    .reply(q.key_expr().clone(), cdr::encode_trigger_response(ok, &msg))
                    .encoding(zenoh::bytes::Encoding::APPLICATION_CDR)
                    .attachment(att.encode().to_vec())
                    .wait();
            })
            .wait()
            .map_err(|e| format!("queryable {key}: {e}"))?;
        keep.push(Box::new(q));
    }

    let mut threads = Vec::new();
    let (l, s) = (live.clone(), stop.clone());
    let (key, operator) = (formation.key.clone(), formation.operator.clone());
    threads.push(spawn("bridge-states", move || {
        listen::states(sock, key, operator, l, s)
    })?);

    let (l, s, c) = (live.clone(), stop.clone(), counters.clone());
    let members = formation.members().to_vec();
    let fx = fox.as_ref().map(|f| f.hub.clone());
    let mocap = o.mocap;
    threads.push(spawn("bridge-mocap", move || {
        let mut transforms: Vec<Transform> = Vec::new();
        listen::mocap_with(mocap, members, l, s, |at, poses| {
            let ns = unix_ns_of(at);
            transforms.clear();
            for (id, p) in poses {
                let Some(r) = robots.iter_mut().find(|r| r.id == *id) else {
                    continue;
                };
                let pose = Pose::planar(p[0], p[1], p[2]);
                let header = Header::at(ns, MAP);
                r.pose.put(
                    PoseStamped {
                        header: header.clone(),
                        pose,
                    }
                    .encode(),
                    &c,
                );
                let (linear, angular) = match r.last {
                    Some((q, t0)) if at > t0 => {
                        let dt = (at - t0).as_secs_f64();
                        let (sn, cs) = p[2].sin_cos();
                        let (dx, dy) = ((p[0] - q[0]) / dt, (p[1] - q[1]) / dt);
                        let dth = (p[2] - q[2] + std::f64::consts::PI)
                            .rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        // The twist in the child frame (REP 105 / nav_msgs/Odometry).
                        (
                            [cs * dx + sn * dy, -sn * dx + cs * dy, 0.0],
                            [0.0, 0.0, dth / dt],
                        )
                    }
                    _ => ([0.0; 3], [0.0; 3]),
                };
                r.last = Some((*p, at));
                r.odom.put(
                    Odometry {
                        header: header.clone(),
                        child_frame_id: r.frame.clone(),
                        pose,
                        pose_covariance: [0.0; 36],
                        linear,
                        angular,
                        twist_covariance: [0.0; 36],
                    }
                    .encode(),
                    &c,
                );
                transforms.push(Transform {
                    header,
                    child_frame_id: r.frame.clone(),
                    pose,
                });
                if let Some(h) = &fx {
                    h.pose(*id, ns, *p);
                }
            }
            if !transforms.is_empty() {
                tf.put(cdr::encode_tf(&transforms), &c);
            }
        })
    })?);

    if let Some(hub) = fox.as_ref().map(|f| f.hub.clone()) {
        let (l, s) = (live.clone(), stop.clone());
        threads.push(spawn("bridge-foxglove-live", move || {
            // The agents' state messages come at 10 Hz: so do their live series.
            let mut seen = foxglove::Seen::default();
            let mut tick = 0u64;
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                tick += 1;
                let j = match l.lock() {
                    Ok(l) => l.to_json(Instant::now()),
                    Err(_) => return,
                };
                let agents = j["agents"].as_array().map_or(&[][..], Vec::as_slice);
                hub.agents_live(
                    spfc_hal::clock::unix_ns(),
                    agents,
                    &mut seen,
                    tick.is_multiple_of(10),
                );
            }
        })?);
    }

    let (l, s, c) = (live.clone(), stop.clone(), counters.clone());
    let fx = fox.as_ref().map(|f| f.hub.clone());
    threads.push(spawn("bridge-status", move || {
        let period = Duration::from_secs_f64(1.0 / STATUS_HZ);
        while !s.load(Ordering::Relaxed) {
            std::thread::sleep(period);
            let now = Instant::now();
            let ns = spfc_hal::clock::unix_ns();
            let (j, plan) = match l.lock() {
                Ok(l) => (l.to_json(now), l.current_path().cloned()),
                Err(_) => return,
            };
            let header = Header::at(ns, MAP);
            let mut items = crate::status::agents(&j);
            items.push(cdr::Status {
                level: 0,
                name: format!("{NODE_NAME}: bridge"),
                message: "counters".into(),
                hardware_id: "spfc-bridge".into(),
                values: c.pairs(),
            });
            status.put(cdr::encode_diagnostics(&header, &items), &c);
            if let Some(p) = &plan {
                let poses: Vec<PoseStamped> = p
                    .sample(0.05)
                    .into_iter()
                    .map(|(_, q, _)| PoseStamped {
                        header: header.clone(),
                        pose: Pose::planar(q.x, q.y, q.theta),
                    })
                    .collect();
                path.put(cdr::encode_path(&header, &poses), &c);
            }
            if let Some(h) = &fx {
                h.status(ns, plan.as_ref());
            }
        }
    })?);

    let (f, st, l, s, c) = (
        formation.clone(),
        station.clone(),
        live.clone(),
        stop.clone(),
        counters.clone(),
    );
    threads.push(spawn("bridge-goals", move || {
        while !s.load(Ordering::Relaxed) {
            let Ok(goal) = goal_rx.recv_timeout(Duration::from_millis(200)) else {
                continue;
            };
            let r = match &st {
                None => Err("no station key (--station-key): goals cannot be signed".to_string()),
                Some(st) => control::set_goal(&f, &l, [goal.x, goal.y, goal.theta])
                    .and_then(|_| control::go(&f, st, &l)),
            };
            match r {
                Ok(n) => {
                    c.goals_taken.fetch_add(1, Ordering::Relaxed);
                    spfc_logs::say!(
                        "spfc-bridge: /goal_pose ({:.2}, {:.2}, {:.0}°) planned and sent as plan {n}",
                        goal.x,
                        goal.y,
                        goal.theta.to_degrees()
                    );
                }
                Err(e) => {
                    c.refused_plan.fetch_add(1, Ordering::Relaxed);
                    spfc_logs::say!("spfc-bridge: /goal_pose refused by the station: {e}");
                }
            }
        }
    })?);
    if let Some(f) = fox {
        keep.push(Box::new(f));
    }
    let tokens: Vec<String> = g.tokens.iter().map(|(t, _)| t.clone()).collect();
    if let Some(file) = &o.info_file {
        let info = serde_json::json!({
            "zid": zid, "tokens": tokens, "foxglove": fox_addr.map(|a| a.to_string()),
        });
        std::fs::write(file, info.to_string()).map_err(|e| format!("{}: {e}", file.display()))?;
    }
    Ok(Running {
        zid,
        tokens,
        counters,
        foxglove: fox_addr,
        stop,
        threads,
        graph: Some(g),
        _keep: keep,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(frame: &str, x: f64, q: [f64; 4]) -> Vec<u8> {
        PoseStamped {
            header: Header::at(1, frame),
            pose: Pose {
                position: [x, 2.0, 0.0],
                orientation: q,
            },
        }
        .encode()
    }

    #[test]
    fn a_goal_is_taken_only_whole_finite_in_map_and_with_an_attachment() {
        let c = Counters::default();
        let att = Attachment {
            sequence: 1,
            source_timestamp_ns: 0,
            gid: [0; 16],
        }
        .encode();
        let yaw90 = Pose::planar(0.0, 0.0, std::f64::consts::FRAC_PI_2).orientation;
        let g = take_goal(&goal("map", 1.5, yaw90), Some(&att), &c).unwrap();
        assert_eq!((g.x, g.y), (1.5, 2.0));
        assert!((g.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let good = goal("map", 1.5, yaw90);
        assert!(take_goal(&good, None, &c).is_err());
        assert!(take_goal(&good[..40], Some(&att), &c).is_err());
        assert!(take_goal(&goal("map", f64::NAN, yaw90), Some(&att), &c).is_err());
        assert!(take_goal(&goal("map", 1.0, [0.0; 4]), Some(&att), &c).is_err());
        let e = take_goal(&goal("odom", 1.0, yaw90), Some(&att), &c).unwrap_err();
        assert!(e.contains("\"odom\""), "{e}");
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        assert_eq!(
            (
                n(&c.refused_attachment),
                n(&c.refused_cdr),
                n(&c.refused_value),
                n(&c.refused_frame)
            ),
            (1, 1, 2, 1)
        );
    }
}
