//! What one `spfc run` records into `run.mcap` in its log folder, all from the log thread:
//! the poses as the mocap thread received them (lossless SPSC ring, mocap rate), the control
//! step's telemetry rows (the ring the CSV is written from), per-second latency intervals from
//! the latency monitor (a bounded channel between two non-real-time threads), and events
//! derived from the rows: status changes and consensus changes (neighbours, degraded).
//! The real-time threads only `try_push` fixed-size values; nothing here runs on them.

use crossbeam_channel::Receiver;
use hdrhistogram::Histogram;
use ringbuf::HeapCons;
use ringbuf::traits::Consumer;
use serde::Serialize;
use serde_json::json;
use spfc_core::control::Reason;
use spfc_core::telemetry::Row;
use spfc_hal::pose::PoseSample;
use spfc_logs::recording::foxglove::{
    Color, CylinderPrimitive, FrameTransform, LinePrimitive, Pose, PoseInFrame, SceneEntity,
    SceneUpdate, TextPrimitive, Time, Vector3,
};
use spfc_logs::recording::{Channel, Clock, Recording, WORLD};
use std::path::Path;
use std::time::{Duration, Instant};

pub use spfc_logs::recording::spfc_schemas::{FILE_NAME, schema};

/// An iRobot Create's footprint (m): 0.34 m across, 0.09 m tall (Create 2 manual).
const BODY_DIAMETER: f64 = 0.34;
const BODY_HEIGHT: f64 = 0.09;

/// One latency stage over one interval of the monitor (µs), sent once a second per stage.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LatencyInterval {
    pub stage: &'static str,
    /// When the interval ended.
    #[serde(skip)]
    pub end: Instant,
    pub length_s: f64,
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl LatencyInterval {
    /// The figures of `h` (values in ns), an interval of `length` ending now.
    pub fn of(stage: &'static str, h: &Histogram<u64>, length: Duration) -> Self {
        LatencyInterval {
            stage,
            end: Instant::now(),
            length_s: length.as_secs_f64(),
            count: h.len(),
            p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
            p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
            max_us: h.max() as f64 / 1e3,
        }
    }
}

/// The channels of one agent (a lab file copies them by topic).
struct Channels {
    tf: Channel,
    pose: Channel,
    mocap: Channel,
    telemetry: Channel,
    status: Channel,
    consensus: Channel,
    latency: Channel,
    scene: Channel,
}

impl Channels {
    fn create(rec: &mut Recording, agent: u32) -> Result<Self, String> {
        let spfc = |rec: &mut Recording, topic: &str, name: &str| {
            rec.channel(topic, name, schema(name).as_ref())
        };
        Ok(Channels {
            tf: rec.channel("/tf", "foxglove.FrameTransform", None)?,
            pose: rec.channel(&format!("/agent{agent}/pose"), "foxglove.PoseInFrame", None)?,
            mocap: spfc(rec, &format!("/agent{agent}/mocap"), "spfc.MocapBody")?,
            telemetry: spfc(rec, &format!("/agent{agent}/telemetry"), "spfc.Telemetry")?,
            status: spfc(rec, &format!("/agent{agent}/status"), "spfc.Status")?,
            consensus: spfc(rec, &format!("/agent{agent}/consensus"), "spfc.Consensus")?,
            latency: spfc(
                rec,
                &format!("/agent{agent}/latency"),
                "spfc.LatencyInterval",
            )?,
            scene: rec.channel(
                &format!("/agent{agent}/scene"),
                "foxglove.SceneUpdate",
                None,
            )?,
        })
    }
}

fn put(rec: &mut Option<Recording>, agent: u32, ch: Channel, t_ns: u64, msg: &impl Serialize) {
    if let Some(r) = rec.as_mut()
        && let Err(e) = r.write(ch, t_ns, msg)
    {
        spfc_logs::say!("agent{agent}: recording stopped: {e}");
        *rec = None;
    }
}

/// Where the log thread's values go. A write error is reported once and ends the recording;
/// the CSV and the run go on.
pub struct AgentRecorder {
    rec: Option<Recording>,
    ch: Channels,
    clock: Clock,
    agent: u32,
    frame: String,
    poses: HeapCons<PoseSample>,
    latency: Receiver<LatencyInterval>,
    status: Option<Reason>,
    consensus: Option<(u32, bool)>,
}

impl AgentRecorder {
    /// `dir/run.mcap` for agent `agent` whose clock started at `epoch`; `path` when the agent
    /// file gave one (drawn once; a path the planner sends later is in the lab file only).
    pub fn create(
        dir: &Path,
        agent: u32,
        epoch: Instant,
        poses: HeapCons<PoseSample>,
        latency: Receiver<LatencyInterval>,
        path: Option<&spfc_core::path::Path>,
    ) -> Result<Self, String> {
        let mut rec = Recording::create(&dir.join(FILE_NAME))?;
        let ch = Channels::create(&mut rec, agent)?;
        let clock = Clock::new(epoch);
        rec.metadata(
            "spfc.run",
            &[
                ("agent", agent.to_string()),
                ("spfc", env!("CARGO_PKG_VERSION").to_string()),
                ("started_unix_ns", clock.at(epoch).to_string()),
                ("clock", "unix".to_string()),
            ],
        )?;
        if let Some(p) = path {
            let t = clock.at(epoch);
            let e = spfc_logs::recording::foxglove::path_entity(p, Time::from_ns(t), "path");
            let u = SceneUpdate {
                deletions: Vec::new(),
                entities: vec![e],
            };
            rec.write(ch.scene, t, &u)?;
        }
        Ok(AgentRecorder {
            rec: Some(rec),
            ch,
            clock,
            agent,
            frame: format!("agent{agent}"),
            poses,
            latency,
            status: None,
            consensus: None,
        })
    }

    fn put(&mut self, ch: Channel, t_ns: u64, msg: &impl Serialize) {
        put(&mut self.rec, self.agent, ch, t_ns, msg);
    }

    /// One telemetry row, and the events it shows.
    pub fn row(&mut self, r: &Row) {
        let t_ns = self.clock.secs(r.t);
        let a = self.agent;
        self.put(
            self.ch.telemetry,
            t_ns,
            &json!({"agent": a, "t": r.t, "x": r.x, "y": r.y, "theta": r.theta, "s": r.s,
                    "e_y": r.ey, "e_psi": r.epsi, "v": r.v, "w": r.w, "sdot_ref": r.sdot_ref,
                    "neighbours": r.neighbours, "degraded": r.degraded,
                    "formation_error": r.formation_error, "solve_us": r.solve_us,
                    "pose_age_ms": r.pose_age_ms, "status": r.reason.as_str(),
                    "mpc_status": r.mpc.map(|m| m.as_str()),
                    "sdot": r.sdot, "beta": r.beta}),
        );
        if self.status != Some(r.reason) {
            self.put(
                self.ch.status,
                t_ns,
                &json!({"agent": a, "t": r.t, "from": self.status.map(Reason::as_str),
                        "to": r.reason.as_str(), "v": r.v, "w": r.w}),
            );
            self.status = Some(r.reason);
            self.scene(t_ns, r.reason);
        }
        // Consensus events: every change of the neighbour count or the degraded flag (a solo
        // run, which never has a neighbour, records none).
        let now = (r.neighbours, r.degraded);
        if self.consensus != Some(now) {
            if self.consensus.is_some() || r.neighbours > 0 || r.degraded {
                self.put(
                    self.ch.consensus,
                    t_ns,
                    &json!({"agent": a, "t": r.t, "neighbours": r.neighbours,
                            "degraded": r.degraded, "formation_error": r.formation_error}),
                );
            }
            self.consensus = Some(now);
        }
    }

    /// The robot drawn in its own frame (follows `/tf`), labelled with its status.
    fn scene(&mut self, t_ns: u64, status: Reason) {
        let t = Time::from_ns(t_ns);
        let color = Color::agent(self.agent);
        let mut e = SceneEntity::new(t, &self.frame, &self.frame);
        e.cylinders.push(CylinderPrimitive {
            pose: Pose::floor(0.0, 0.0, 0.0, BODY_HEIGHT / 2.0),
            size: Vector3 {
                x: BODY_DIAMETER,
                y: BODY_DIAMETER,
                z: BODY_HEIGHT,
            },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Color { a: 0.8, ..color },
        });
        e.lines.push(LinePrimitive {
            kind: 0,
            pose: Pose::floor(0.0, 0.0, 0.0, BODY_HEIGHT + 0.005),
            thickness: 0.02,
            scale_invariant: false,
            points: vec![
                Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                },
                Vector3 {
                    x: BODY_DIAMETER / 2.0,
                    y: 0.0,
                    z: 0.0,
                },
            ],
            color: Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            },
            colors: Vec::new(),
            indices: Vec::new(),
        });
        e.texts.push(TextPrimitive {
            pose: Pose::floor(0.0, 0.0, 0.0, BODY_HEIGHT + 0.15),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color,
            text: format!("{}: {}", self.frame, status.as_str()),
        });
        let u = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![e],
        };
        self.put(self.ch.scene, t_ns, &u);
    }

    /// Drain what the mocap thread and the latency monitor sent since the last call.
    pub fn poll(&mut self) {
        while let Some(p) = self.poses.try_pop() {
            self.pose(&p);
        }
        while let Ok(l) = self.latency.try_recv() {
            let t_ns = self.clock.at(l.end);
            let mut v = serde_json::to_value(l).unwrap_or_default();
            v["agent"] = json!(self.agent);
            self.put(self.ch.latency, t_ns, &v);
        }
    }

    /// A pose as received: logged at its arrival, stamped with its mid-exposure time (arrival
    /// minus the latency the server reported).
    fn pose(&mut self, p: &PoseSample) {
        let log_ns = self.clock.at(p.received);
        let stamp = Time::from_ns(log_ns.saturating_sub((p.latency_s * 1e9) as u64));
        let pose = Pose::floor(p.x, p.y, p.theta, 0.0);
        let tf = FrameTransform {
            timestamp: stamp,
            parent_frame_id: WORLD,
            child_frame_id: &self.frame,
            translation: pose.position,
            rotation: pose.orientation,
        };
        put(&mut self.rec, self.agent, self.ch.tf, log_ns, &tf);
        let pif = PoseInFrame {
            timestamp: stamp,
            frame_id: WORLD,
            pose,
        };
        self.put(self.ch.pose, log_ns, &pif);
        self.put(
            self.ch.mocap,
            log_ns,
            &json!({"agent": self.agent, "body_id": p.body_id, "frame": p.frame, "x": p.x,
                    "y": p.y, "theta": p.theta, "latency_ms": p.latency_s * 1e3}),
        );
    }

    /// Drain the last values and write the summary and indexes.
    pub fn finish(mut self) {
        self.poll();
        if let Some(rec) = self.rec.take()
            && let Err(e) = rec.finish()
        {
            spfc_logs::say!("agent{}: recording: {e}", self.agent);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringbuf::HeapRb;
    use ringbuf::traits::{Producer, Split};
    use spfc_core::path::{Path as FloorPath, Pose2};
    use std::collections::BTreeMap;

    fn row(t: f64, reason: Reason, neighbours: u32) -> Row {
        Row {
            t,
            x: t,
            y: 0.0,
            theta: 0.0,
            s: t,
            ey: 0.01,
            epsi: 0.0,
            v: 0.2,
            w: 0.0,
            sdot_ref: 0.2,
            neighbours,
            degraded: false,
            formation_error: f64::NAN,
            solve_us: 150.0,
            pose_age_ms: 3.0,
            reason,
            mpc: None,
            sdot: 0.2,
            beta: 0.0,
        }
    }

    /// What the log thread is fed comes out on its channels: every pose, every row, one status
    /// event per change, one consensus event per change, the path once, a latency interval.
    #[test]
    fn the_log_threads_values_land_on_their_channels() {
        let dir = std::env::temp_dir().join(format!("spfc-agent-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let epoch = Instant::now();
        let (mut poses_in, poses) = HeapRb::<PoseSample>::new(64).split();
        let (tx, rx) = crossbeam_channel::bounded(4);
        let path = FloorPath::from_pieces(Pose2::default(), &[(1.0, 0.0)]).unwrap();
        let mut r = AgentRecorder::create(&dir, 2, epoch, poses, rx, Some(&path)).unwrap();
        for k in 0..40u64 {
            let at = epoch + Duration::from_millis(k * 8);
            poses_in
                .try_push(PoseSample {
                    body_id: 2,
                    x: 0.5,
                    y: -0.25,
                    theta: 0.3,
                    frame: k,
                    latency_s: 0.005,
                    received: at,
                    parsed: at,
                })
                .unwrap();
        }
        let reasons = [Reason::WaitingForPose, Reason::Tracking, Reason::Tracking];
        for (i, reason) in reasons.iter().enumerate() {
            r.row(&row(i as f64 * 0.1, *reason, i as u32));
        }
        let mut h = Histogram::<u64>::new(3).unwrap();
        h.record(1500).unwrap();
        tx.try_send(LatencyInterval::of("e2e", &h, Duration::from_secs(1)))
            .unwrap();
        r.finish();
        let bytes = std::fs::read(dir.join(FILE_NAME)).unwrap();
        let mut count: BTreeMap<String, usize> = BTreeMap::new();
        let mut pose_xy = None;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *count.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.topic == "/agent2/pose" {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                pose_xy = Some((v["pose"]["position"]["x"].clone(), v["frame_id"].clone()));
                // Stamped 5 ms before it was logged (mid-exposure).
                let ts = &v["timestamp"];
                let stamp =
                    ts["sec"].as_u64().unwrap() * 1_000_000_000 + ts["nsec"].as_u64().unwrap();
                assert_eq!(m.log_time - stamp, 5_000_000);
            }
        }
        let want: BTreeMap<String, usize> = [
            ("/tf", 40),
            ("/agent2/pose", 40),
            ("/agent2/mocap", 40),
            ("/agent2/telemetry", 3),
            // start → waiting_for_pose → tracking.
            ("/agent2/status", 2),
            // 0 → 1 → 2 neighbours: the first change from none is an event, and the second.
            ("/agent2/consensus", 2),
            ("/agent2/latency", 1),
            // The path, then one robot entity per status change.
            ("/agent2/scene", 3),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        assert_eq!(count, want);
        assert_eq!(pose_xy, Some((json!(0.5), json!("world"))));
        assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "finished");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
