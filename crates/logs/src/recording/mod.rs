//! MCAP recordings of a run, for Foxglove, Lichtblick, PlotJuggler and rerun.
//!
//! - [`Recording`]: one MCAP file (zstd-compressed chunks, message and chunk indexes, a
//!   summary written by [`Recording::finish`]); JSON messages, each channel with a JSON Schema.
//! - [`foxglove`]: the Foxglove well-known schemas used (poses, transforms, scene).
//! - `spfc_agent::recording`: what `spfc run` records, fed from its log thread.
//! - `spfc_lab::recording`: `lab.mcap` of `spfc demo` and `spfc sim`: every agent and the
//!   ground truth.
//!
//! Topics (N = agent id, K = robot index): `/tf` (world → `agentN`, and → `truthK` in a lab
//! file), `/agentN/pose` and `/agentN/mocap` at the mocap rate, `/agentN/telemetry` at the
//! control rate, `/agentN/status` and `/agentN/consensus` on change, `/agentN/latency` once a
//! second per stage, `/agentN/scene`; in a lab file also `/truth/K/pose` and `/lab/scene`.
//! Log times are Unix nanoseconds, so the files of one lab line up.

pub mod foxglove;
pub mod spfc_schemas;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The floor frame (z up) every pose is in.
pub const WORLD: &str = "world";

/// Uncompressed chunk size: what the writer holds in memory before compressing a chunk.
const CHUNK_BYTES: u64 = 256 * 1024;

/// A channel of a [`Recording`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel(u16);

/// One MCAP file being written. Every call is on a non-real-time thread.
pub struct Recording {
    path: PathBuf,
    writer: Writer<BufWriter<File>>,
    schemas: BTreeMap<String, u16>,
    sequence: u32,
    buf: Vec<u8>,
}

impl Recording {
    pub fn create(path: &Path) -> Result<Self, String> {
        let file = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            // Compress on the calling thread: no worker threads beside the executive's.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(concat!("spfc ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Recording {
            path: path.to_path_buf(),
            writer,
            schemas: BTreeMap::new(),
            sequence: 0,
            buf: Vec::with_capacity(4096),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> String {
        format!("{}: {e}", self.path.display())
    }

    /// A JSON channel on `topic` with the schema `name` (a Foxglove well-known schema, or an
    /// spfc one given as `schema`).
    pub fn channel(
        &mut self,
        topic: &str,
        name: &str,
        schema: Option<&serde_json::Value>,
    ) -> Result<Channel, String> {
        let id = match self.schemas.get(name) {
            Some(&id) => id,
            None => {
                let s = match schema {
                    Some(s) => s.clone(),
                    None => foxglove::schema(name)
                        .ok_or_else(|| self.err(format!("no schema {name}")))?,
                };
                let text = serde_json::to_vec(&s).map_err(|e| self.err(e))?;
                let id = self
                    .writer
                    .add_schema(name, "jsonschema", &text)
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(name.to_string(), id);
                id
            }
        };
        let c = self
            .writer
            .add_channel(id, topic, "json", &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        Ok(Channel(c))
    }

    /// Write one message at `log_time_ns` (Unix ns).
    pub fn write(
        &mut self,
        ch: Channel,
        log_time_ns: u64,
        msg: &impl Serialize,
    ) -> Result<(), String> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).map_err(|e| self.err(e))?;
        self.write_raw(ch, log_time_ns, log_time_ns)
    }

    fn write_raw(&mut self, ch: Channel, log_time: u64, publish_time: u64) -> Result<(), String> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: ch.0,
            sequence: self.sequence,
            log_time,
            publish_time,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// Write an already encoded message (copied from another recording, or merged).
    pub fn write_encoded(
        &mut self,
        ch: Channel,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), String> {
        self.buf.clear();
        self.buf.extend_from_slice(data);
        self.write_raw(ch, log_time, publish_time)
    }

    /// A metadata record (indexed in the summary): what run this is.
    pub fn metadata(&mut self, name: &str, pairs: &[(&str, String)]) -> Result<(), String> {
        let metadata = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect();
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata,
            })
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// Write the last chunk, the indexes and the summary.
    pub fn finish(mut self) -> Result<(), String> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(())
    }
}

/// Monotonic instants as Unix nanoseconds, fixed once: `Instant`s of one process map to one
/// wall clock, so recordings of processes on one host line up.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    epoch: Instant,
    epoch_ns: u64,
}

impl Clock {
    pub fn new(epoch: Instant) -> Self {
        let now_ns = unix_ns(SystemTime::now());
        let since = Instant::now().saturating_duration_since(epoch).as_nanos() as u64;
        Clock {
            epoch,
            epoch_ns: now_ns.saturating_sub(since),
        }
    }

    pub fn at(&self, t: Instant) -> u64 {
        match t.checked_duration_since(self.epoch) {
            Some(d) => self.epoch_ns + d.as_nanos() as u64,
            None => self
                .epoch_ns
                .saturating_sub(self.epoch.duration_since(t).as_nanos() as u64),
        }
    }

    /// `secs` seconds after the epoch (may be negative).
    pub fn secs(&self, secs: f64) -> u64 {
        (i128::from(self.epoch_ns) + (secs * 1e9) as i128).max(0) as u64
    }
}

pub fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
