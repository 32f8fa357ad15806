//! `lab.mcap`: every agent of a run and the ground truth in one file. For `spfc demo` it is
//! written after the run from the agents' `run.mcap` files and the emulator's truth CSV (so
//! nothing extra runs while the robots drive); for `spfc sim` from the lockstep's traces.
//! The sources are merged in log-time order (each is in order but for the log thread's 50 ms
//! batches; see `REORDER_NS`). Memory: the agents' compressed files, the truth CSV and 2 s of
//! messages.
//!
//! Added to what the agents recorded: `/truth/K/pose` and `/tf` world → `truthK` (the
//! emulator's 200 Hz, the sim's 50 Hz), and `/lab/scene`: the path (once) and, twice a second,
//! the formation's slots (where each robot should be, from the lead's true progress) with a
//! line from each robot to its slot.

use crate::scenario::Scenario;
use spfc_core::path::Pose2;
use spfc_logs::recording::foxglove::{
    Color, FrameTransform, LinePrimitive, Pose, PoseInFrame, SceneEntity, SceneUpdate,
    SpherePrimitive, Time, Vector3,
};
use spfc_logs::recording::spfc_schemas as agent;
use spfc_logs::recording::{Channel, Recording, WORLD};
use std::collections::BTreeMap;
use std::path::Path;

pub const FILE_NAME: &str = "lab.mcap";

/// What went into a lab file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabSummary {
    /// Messages copied per agent file (0 when an agent left none, e.g. it was killed).
    pub agent_messages: Vec<(u32, u64)>,
    pub truth_rows: u64,
    pub scene_updates: u64,
}

/// The schema of a channel being copied, by name: a Foxglove one or spfc's.
fn schema_for(name: &str) -> Option<serde_json::Value> {
    spfc_logs::recording::foxglove::schema(name).or_else(|| agent::schema(name))
}

/// One message on its way into the lab file.
struct Msg {
    ch: Channel,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// Messages of one source in (nearly) time order: an agent's file or the truth CSV.
trait Source {
    fn pull(&mut self, rec: &mut Recording) -> Result<Option<Msg>, String>;
}

/// One agent's recording. A file that is unfinished or damaged (a SIGKILLed agent) gives what
/// could be read and a warning.
struct AgentFile<'a> {
    file: &'a Path,
    stream: Option<mcap::MessageStream<'a>>,
    channels: &'a std::cell::RefCell<BTreeMap<String, Channel>>,
    copied: u64,
}

impl Source for AgentFile<'_> {
    fn pull(&mut self, rec: &mut Recording) -> Result<Option<Msg>, String> {
        let Some(stream) = self.stream.as_mut() else {
            return Ok(None);
        };
        let m = match stream.next() {
            Some(Ok(m)) => m,
            Some(Err(e)) => {
                eprintln!(
                    "spfc: {}: read up to a damaged record: {e}",
                    self.file.display()
                );
                self.stream = None;
                return Ok(None);
            }
            None => return Ok(None),
        };
        let mut channels = self.channels.borrow_mut();
        let ch = match channels.get(&m.channel.topic) {
            Some(c) => *c,
            None => {
                let name = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
                let c = rec.channel(&m.channel.topic, name, schema_for(name).as_ref())?;
                channels.insert(m.channel.topic.clone(), c);
                c
            }
        };
        self.copied += 1;
        Ok(Some(Msg {
            ch,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.into_owned(),
        }))
    }
}

/// How far out of time order a source may be (the agents' log thread writes in 50 ms
/// batches); the merge holds this much of every source in memory.
const REORDER_NS: u64 = 2_000_000_000;

/// Merge the sources into `rec` in log-time order: pull from the source that is furthest
/// behind until every source is `REORDER_NS` past the earliest held message, then write it.
fn merge(rec: &mut Recording, sources: &mut [&mut dyn Source]) -> Result<(), String> {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    let mut heap: BinaryHeap<Reverse<(u64, u64, usize)>> = BinaryHeap::new();
    let mut held: BTreeMap<u64, Msg> = BTreeMap::new();
    let mut frontier: Vec<u64> = vec![0; sources.len()];
    let mut seq = 0u64;
    while let Some((i, &f)) = frontier.iter().enumerate().min_by_key(|(_, f)| **f) {
        let ready = heap
            .peek()
            .is_some_and(|Reverse((t, _, _))| f == u64::MAX || f >= t.saturating_add(REORDER_NS));
        if ready {
            let Reverse((_, k, _)) = heap.pop().expect("peeked");
            let m = held.remove(&k).expect("held");
            rec.write_encoded(m.ch, m.log_time, m.publish_time, &m.data)?;
            continue;
        }
        if f == u64::MAX {
            break;
        }
        match sources[i].pull(rec)? {
            Some(m) => {
                frontier[i] = frontier[i].max(m.log_time);
                heap.push(Reverse((m.log_time, seq, i)));
                held.insert(seq, m);
                seq += 1;
            }
            None => frontier[i] = u64::MAX,
        }
    }
    Ok(())
}

/// The emulator's epoch (truth t = 0) in Unix ns, from its log.
pub fn emulator_epoch(log: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix(lab_emu::CLOCK_LINE))?;
    line.trim().parse().ok()
}

/// A ground-truth pose: (t s, robot 1-based, x, y, θ).
type TruthRow = (f64, usize, f64, f64, f64);

/// One truth CSV row.
fn truth_row(line: &str) -> Option<TruthRow> {
    let r = lab_emu::truth::Row::parse(line)?;
    Some((r.t, r.robot, r.x, r.y, r.theta))
}

/// Where each member's slot is when the lead is at path distance `s_lead`: Δs along the path,
/// e_y,ref to the left.
fn slots(s: &Scenario, s_lead: f64) -> Vec<(u32, Pose2)> {
    s.formation
        .members()
        .iter()
        .map(|m| {
            let p = s
                .path
                .pose((s_lead + m.delta_s).clamp(0.0, s.path.length()));
            let (sn, cs) = p.theta.sin_cos();
            (
                m.id,
                Pose2::new(p.x - sn * m.ey_ref, p.y + cs * m.ey_ref, p.theta),
            )
        })
        .collect()
}

fn formation_entity(t: Time, slots: &[(u32, Pose2)], robots: &[Option<(f64, f64)>]) -> SceneEntity {
    let mut e = SceneEntity::new(t, WORLD, "formation");
    let mut link = Vec::new();
    for (i, (id, p)) in slots.iter().enumerate() {
        e.spheres.push(SpherePrimitive {
            pose: Pose::floor(p.x, p.y, 0.0, 0.0),
            size: Vector3 {
                x: 0.06,
                y: 0.06,
                z: 0.06,
            },
            color: Color {
                a: 0.6,
                ..Color::agent(*id)
            },
        });
        if let Some(Some((x, y))) = robots.get(i) {
            link.push(Vector3 {
                x: *x,
                y: *y,
                z: 0.0,
            });
            link.push(Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            });
        }
    }
    e.lines.push(LinePrimitive {
        kind: 2,
        pose: Pose::floor(0.0, 0.0, 0.0, 0.0),
        thickness: 0.005,
        scale_invariant: false,
        points: link,
        color: Color {
            r: 1.0,
            g: 1.0,
            b: 1.0,
            a: 0.8,
        },
        colors: Vec::new(),
        indices: Vec::new(),
    });
    e
}

/// The emulator's truth CSV as poses, transforms and formation snapshots.
struct Truth<'a> {
    s: &'a Scenario,
    rows: Box<dyn Iterator<Item = TruthRow> + 'a>,
    epoch: u64,
    tf: Channel,
    poses: Vec<Channel>,
    scene: Channel,
    names: Vec<String>,
    lead: Option<usize>,
    tracker: spfc_core::spatial::Tracker,
    last: Vec<Option<(f64, f64)>>,
    next_snapshot: f64,
    pending: std::collections::VecDeque<Msg>,
    sum: LabSummary,
}

impl<'a> Truth<'a> {
    fn new(
        rec: &mut Recording,
        s: &'a Scenario,
        rows: Box<dyn Iterator<Item = TruthRow> + 'a>,
        epoch: u64,
    ) -> Result<Self, String> {
        let robots = s.formation.members().len();
        Ok(Truth {
            s,
            rows,
            epoch,
            tf: rec.channel("/tf", "foxglove.FrameTransform", None)?,
            poses: (1..=robots)
                .map(|k| rec.channel(&format!("/truth/{k}/pose"), "foxglove.PoseInFrame", None))
                .collect::<Result<_, _>>()?,
            scene: rec.channel("/lab/scene", "foxglove.SceneUpdate", None)?,
            names: (1..=robots).map(|k| format!("truth{k}")).collect(),
            lead: s.formation.members().iter().position(|m| m.delta_s == 0.0),
            tracker: spfc_core::spatial::Tracker::new(Default::default()),
            last: vec![None; robots],
            next_snapshot: 0.0,
            pending: Default::default(),
            sum: LabSummary::default(),
        })
    }

    fn push(&mut self, ch: Channel, ns: u64, msg: &impl serde::Serialize) -> Result<(), String> {
        let data = serde_json::to_vec(msg).map_err(|e| e.to_string())?;
        self.pending.push_back(Msg {
            ch,
            log_time: ns,
            publish_time: ns,
            data,
        });
        Ok(())
    }

    fn row(&mut self, (t, k, x, y, theta): TruthRow) -> Result<(), String> {
        let ns = self.epoch + (t.max(0.0) * 1e9) as u64;
        let stamp = Time::from_ns(ns);
        if self.sum.truth_rows == 0 {
            let u = SceneUpdate {
                deletions: Vec::new(),
                entities: vec![spfc_logs::recording::foxglove::path_entity(
                    &self.s.path,
                    stamp,
                    "path",
                )],
            };
            self.push(self.scene, ns, &u)?;
            self.sum.scene_updates += 1;
        }
        let pose = Pose::floor(x, y, theta, 0.0);
        let tf = FrameTransform {
            timestamp: stamp,
            parent_frame_id: WORLD,
            child_frame_id: &self.names[k - 1],
            translation: pose.position,
            rotation: pose.orientation,
        };
        let data = serde_json::to_vec(&tf).map_err(|e| e.to_string())?;
        self.pending.push_back(Msg {
            ch: self.tf,
            log_time: ns,
            publish_time: ns,
            data,
        });
        let p = PoseInFrame {
            timestamp: stamp,
            frame_id: WORLD,
            pose,
        };
        self.push(self.poses[k - 1], ns, &p)?;
        self.sum.truth_rows += 1;
        self.last[k - 1] = Some((x, y));
        if Some(k - 1) == self.lead
            && t >= self.next_snapshot
            && let Some(sp) = self.tracker.update(&self.s.path, Pose2::new(x, y, theta))
        {
            self.next_snapshot = t + 0.5;
            let u = SceneUpdate {
                deletions: Vec::new(),
                entities: vec![formation_entity(stamp, &slots(self.s, sp.s), &self.last)],
            };
            self.push(self.scene, ns, &u)?;
            self.sum.scene_updates += 1;
        }
        Ok(())
    }
}

impl Source for Truth<'_> {
    fn pull(&mut self, _rec: &mut Recording) -> Result<Option<Msg>, String> {
        while self.pending.is_empty() {
            let Some(r) = self.rows.next() else {
                return Ok(None);
            };
            if r.1 >= 1 && r.1 <= self.poses.len() {
                self.row(r)?;
            }
        }
        Ok(self.pending.pop_front())
    }
}

/// The lab file's metadata record: the scenario, and which clock the log times are on.
fn scenario_metadata(rec: &mut Recording, s: &Scenario, clock: &str) -> Result<(), String> {
    let ids: Vec<String> = s
        .formation
        .members()
        .iter()
        .map(|m| m.id.to_string())
        .collect();
    rec.metadata(
        "spfc.lab",
        &[
            ("scenario", s.name.clone()),
            ("scenario_file", s.file.display().to_string()),
            ("agents", ids.join(",")),
            ("path_length_m", format!("{:.3}", s.path.length())),
            ("formed_after_s", s.formed_after.to_string()),
            ("spfc", env!("CARGO_PKG_VERSION").to_string()),
            ("clock", clock.to_string()),
        ],
    )
}

/// Merge the agents' messages with the truth and finish the file.
fn merge_all<S: Source>(
    mut rec: Recording,
    agents: &mut [S],
    truth: &mut Truth<'_>,
) -> Result<(), String> {
    let mut sources: Vec<&mut dyn Source> =
        agents.iter_mut().map(|a| a as &mut dyn Source).collect();
    sources.push(truth);
    merge(&mut rec, &mut sources)?;
    rec.finish()
}

/// Write `out/lab.mcap` for a finished demo in `out`.
pub fn write_demo(out: &Path, s: &Scenario) -> Result<LabSummary, String> {
    let epoch = emulator_epoch(&out.join("lab-emu.log"))
        .ok_or_else(|| format!("{}: no clock line", out.join("lab-emu.log").display()))?;
    let text = std::fs::read_to_string(out.join("truth.csv"))
        .map_err(|e| format!("{}: {e}", out.join("truth.csv").display()))?;
    let mut rec = Recording::create(&out.join(FILE_NAME))?;
    scenario_metadata(&mut rec, s, "unix")?;
    let channels = std::cell::RefCell::new(BTreeMap::new());
    let rows = text.lines().skip(1).filter_map(truth_row);
    let mut truth = Truth::new(&mut rec, s, Box::new(rows), epoch)?;
    channels.borrow_mut().insert("/tf".to_string(), truth.tf);
    let files: Vec<std::path::PathBuf> = s
        .formation
        .members()
        .iter()
        .map(|m| out.join(format!("agent{}", m.id)).join(agent::FILE_NAME))
        .collect();
    let bytes: Vec<Vec<u8>> = files
        .iter()
        .map(|f| {
            std::fs::read(f).unwrap_or_else(|e| {
                eprintln!("spfc: lab.mcap: {}: {e}", f.display());
                Vec::new()
            })
        })
        .collect();
    let mut agents: Vec<AgentFile<'_>> = files
        .iter()
        .zip(&bytes)
        .map(|(file, b)| AgentFile {
            file,
            stream: mcap::MessageStream::new(b)
                .map_err(|e| eprintln!("spfc: lab.mcap: {}: {e}", file.display()))
                .ok(),
            channels: &channels,
            copied: 0,
        })
        .collect();
    merge_all(rec, &mut agents, &mut truth)?;
    let mut sum = truth.sum;
    sum.agent_messages = s
        .formation
        .members()
        .iter()
        .zip(&agents)
        .map(|(m, a)| (m.id, a.copied))
        .collect();
    Ok(sum)
}

/// A simulated agent's control-period series as telemetry (`spfc.SimTelemetry`).
struct SeriesSource<'a> {
    id: u32,
    ch: Channel,
    points: std::slice::Iter<'a, crate::plots::Point>,
}

impl Source for SeriesSource<'_> {
    fn pull(&mut self, _rec: &mut Recording) -> Result<Option<Msg>, String> {
        let Some(p) = self.points.next() else {
            return Ok(None);
        };
        let ns = (p.t.max(0.0) * 1e9) as u64;
        let v = serde_json::json!({"agent": self.id, "t": p.t, "e_y_minus_ref": p.ey,
            "e_psi": p.epsi, "v": p.v, "w": p.w, "formation_error": p.formation_error});
        Ok(Some(Msg {
            ch: self.ch,
            log_time: ns,
            publish_time: ns,
            data: serde_json::to_vec(&v).map_err(|e| e.to_string())?,
        }))
    }
}

/// The JSON Schema of a simulated agent's telemetry.
fn sim_telemetry_schema() -> serde_json::Value {
    let num = serde_json::json!({"type": ["number", "null"]});
    serde_json::json!({"title": "spfc.SimTelemetry", "type": "object", "properties": {
        "agent": {"type": "integer"}, "t": num, "e_y_minus_ref": num, "e_psi": num,
        "v": num, "w": num, "formation_error": num}})
}

/// Write `dir/lab.mcap` for a lockstep run: the simulated truth of every robot (`/truth/K/pose`,
/// `/tf`), each agent's control series (`/agentN/telemetry`) and the scene. Times are the
/// virtual clock's: log time 0 is the simulation's start (1970-01-01 in a viewer).
pub fn write_sim(
    dir: &Path,
    s: &Scenario,
    traces: &[crate::metrics::Trace],
    series: &[crate::plots::Series],
) -> Result<LabSummary, String> {
    let mut rec = Recording::create(&dir.join(FILE_NAME))?;
    scenario_metadata(&mut rec, s, "virtual (simulation start = 0)")?;
    // Every trace is sampled at the same instants (the lockstep's truth clock).
    let n = traces.iter().map(|t| t.samples.len()).max().unwrap_or(0);
    let rows = (0..n).flat_map(move |i| {
        traces
            .iter()
            .enumerate()
            .filter_map(move |(k, tr)| tr.samples.get(i).map(|p| (p.t, k + 1, p.x, p.y, p.theta)))
    });
    let mut truth = Truth::new(&mut rec, s, Box::new(rows), 0)?;
    let mut agents: Vec<SeriesSource<'_>> = Vec::new();
    for sr in series {
        let ch = rec.channel(
            &format!("/agent{}/telemetry", sr.id),
            "spfc.SimTelemetry",
            Some(&sim_telemetry_schema()),
        )?;
        agents.push(SeriesSource {
            id: sr.id,
            ch,
            points: sr.points.iter(),
        });
    }
    merge_all(rec, &mut agents, &mut truth)?;
    let mut sum = truth.sum;
    sum.agent_messages = series
        .iter()
        .map(|sr| (sr.id, sr.points.len() as u64))
        .collect();
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pre-made messages on one channel, in the order given.
    struct Fixed {
        ch: Channel,
        times: std::vec::IntoIter<u64>,
    }

    impl Source for Fixed {
        fn pull(&mut self, _rec: &mut Recording) -> Result<Option<Msg>, String> {
            Ok(self.times.next().map(|t| Msg {
                ch: self.ch,
                log_time: t,
                publish_time: t,
                data: t.to_string().into_bytes(),
            }))
        }
    }

    #[test]
    fn merge_writes_sources_in_time_order_within_the_reorder_window() {
        let dir = std::env::temp_dir().join(format!("spfc-merge-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("m.mcap");
        let mut rec = Recording::create(&file).unwrap();
        let a = rec.channel("/a", "foxglove.PoseInFrame", None).unwrap();
        let b = rec.channel("/b", "foxglove.PoseInFrame", None).unwrap();
        let ms = 1_000_000u64;
        // /a in 50 ms batches written late (as the log thread does), /b steady; one /b message
        // 1.5 s late, still within the window.
        let mut ta: Vec<u64> = Vec::new();
        for batch in 0..20u64 {
            ta.extend((0..5).rev().map(|i| (batch * 5 + i) * 10 * ms));
        }
        let mut tb: Vec<u64> = (0..100).map(|i| i * 10 * ms + 5 * ms).collect();
        tb.swap(10, 160 / 10);
        let mut sa = Fixed {
            ch: a,
            times: ta.clone().into_iter(),
        };
        let mut sb = Fixed {
            ch: b,
            times: tb.clone().into_iter(),
        };
        merge(&mut rec, &mut [&mut sa, &mut sb]).unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&file).unwrap();
        let times: Vec<u64> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap().log_time)
            .collect();
        assert_eq!(times.len(), ta.len() + tb.len());
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.stats.as_ref().map(|s| s.message_count), Some(200));
        assert!(!summary.chunk_indexes.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A SIGKILLed agent leaves a file without its summary, cut anywhere: copied up to the cut,
    /// never a panic.
    #[test]
    fn an_unfinished_agent_file_is_copied_up_to_where_it_ends() {
        let dir = std::env::temp_dir().join(format!("spfc-cut-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("a.mcap");
        let mut rec = Recording::create(&file).unwrap();
        let ch = rec
            .channel("/x", "spfc.Status", agent::schema("spfc.Status").as_ref())
            .unwrap();
        for i in 0..20_000u64 {
            rec.write(
                ch,
                i * 1000,
                &serde_json::json!({"agent": 1, "t": i, "to": "tracking"}),
            )
            .unwrap();
        }
        rec.finish().unwrap();
        let whole = std::fs::read(&file).unwrap();
        let channels = std::cell::RefCell::new(BTreeMap::new());
        let mut out = Recording::create(&dir.join("out.mcap")).unwrap();
        let mut copied = Vec::new();
        for cut in [whole.len(), whole.len() * 2 / 3, whole.len() / 3, 100, 8, 0] {
            let bytes = &whole[..cut];
            let mut src = AgentFile {
                file: &file,
                stream: mcap::MessageStream::new(bytes).ok(),
                channels: &channels,
                copied: 0,
            };
            while src.pull(&mut out).unwrap().is_some() {}
            copied.push(src.copied);
        }
        out.finish().unwrap();
        assert_eq!(copied[0], 20_000);
        assert!(
            copied[1] > 0 && copied[1] < 20_000 && copied[2] < copied[1],
            "{copied:?}"
        );
        assert_eq!(&copied[3..], [0, 0, 0]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn slots_sit_behind_the_lead_along_the_path_and_in_their_lanes() {
        let s = Scenario::load(&crate::scenario::resolve("triangle")).unwrap();
        let lead_s = 3.0;
        for ((id, p), m) in slots(&s, lead_s).iter().zip(s.formation.members()) {
            assert_eq!(*id, m.id);
            let on_path = s.path.pose(lead_s + m.delta_s);
            // Distance from the path point equals |e_y,ref|, on the left for e_y,ref > 0.
            let (dx, dy) = (p.x - on_path.x, p.y - on_path.y);
            assert!(((dx * dx + dy * dy).sqrt() - m.ey_ref.abs()).abs() < 1e-9);
            let left = -on_path.theta.sin() * dx + on_path.theta.cos() * dy;
            assert!((left - m.ey_ref).abs() < 1e-9, "agent {id}");
        }
    }
}
