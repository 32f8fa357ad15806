//! The `spfc-mocap` thread: blocks on the pose source (NatNet data socket), publishes each
//! pose into the latest-value slot, wakes a control step waiting for it, and hands it to the
//! recording and the latency monitor. A source error is logged once per kind, then retried.

use crate::latency::{Sample, Stage};
use ringbuf::HeapProd;
use ringbuf::traits::Producer;
use spfc_hal::pose::{PoseError, PoseErrorKind, PoseSample, PoseSource};
use spfc_handoff::Event;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// Where the mocap thread's output goes.
pub struct MocapOut {
    pub pose: triple_buffer::Input<Option<PoseSample>>,
    /// "A new pose is in the slot": wakes a control step waiting for it (never waits).
    pub fresh: Arc<Event>,
    pub recording: HeapProd<PoseSample>,
    pub latency: HeapProd<Sample>,
    pub drops: Arc<AtomicU64>,
}

/// Body of `spfc-mocap`, until `stop`.
pub fn run(mut source: impl PoseSource, mut o: MocapOut, stop: &AtomicBool, prefix: &str) {
    let mut last_err = None;
    while !stop.load(Ordering::Relaxed) {
        match source.next(Duration::from_millis(100)) {
            Ok(s) => {
                o.pose.write(Some(s));
                o.fresh.notify();
                if o.recording.try_push(s).is_err() {
                    o.drops.fetch_add(1, Ordering::Relaxed);
                }
                let sample = Sample::between(Stage::DatagramToParsed, s.received, s.parsed);
                if o.latency.try_push(sample).is_err() {
                    o.drops.fetch_add(1, Ordering::Relaxed);
                }
                last_err = None;
            }
            Err(e) if e.kind() == PoseErrorKind::Timeout => {}
            Err(e) => {
                let msg = e.to_string();
                if last_err.as_ref() != Some(&msg) {
                    spfc_logs::say!("{prefix}: mocap: {msg}");
                    last_err = Some(msg);
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}
