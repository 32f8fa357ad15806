//! The latency monitor: stage samples arrive over lossless SPSC rings from the real-time
//! threads, are recorded into HdrHistograms (bounded, no allocation while recording), written
//! once a second as a tagged interval log (`latency.hlog`, values in nanoseconds) that
//! `latency-hist` and the standard HdrHistogram tools read, and summarised on stderr.

use crate::recording::LatencyInterval;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2Serializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use ringbuf::HeapCons;
use ringbuf::traits::Consumer;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

/// A measured stage of the pipeline. The tag names are the interval log's tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Stage {
    /// Datagram received → frame parsed and validated.
    DatagramToParsed,
    /// Age of the pose at the control step (received → step start).
    PoseAge,
    /// The control step (MPC solve inside).
    ControlStep,
    /// Step end → command bytes written to the serial port.
    StepToSerial,
    /// Datagram received → command bytes written (the pose's whole trip).
    E2e,
    /// Control loop wake-up minus its deadline.
    Jitter,
    /// Consensus message one-way (sender's stamp → received).
    ConsensusOneway,
    /// Consensus echo round trip.
    ConsensusRtt,
}

impl Stage {
    pub const ALL: [Stage; 8] = [
        Stage::DatagramToParsed,
        Stage::PoseAge,
        Stage::ControlStep,
        Stage::StepToSerial,
        Stage::E2e,
        Stage::Jitter,
        Stage::ConsensusOneway,
        Stage::ConsensusRtt,
    ];

    /// The interval log tag, shared with `latency-hist` so the two cannot drift apart.
    pub fn tag(self) -> &'static str {
        use spfc_logs::stages as t;
        match self {
            Stage::DatagramToParsed => t::DATAGRAM_TO_PARSED,
            Stage::PoseAge => t::POSE_AGE,
            Stage::ControlStep => t::CONTROL_STEP,
            Stage::StepToSerial => t::STEP_TO_SERIAL,
            Stage::E2e => t::E2E,
            Stage::Jitter => t::JITTER,
            Stage::ConsensusOneway => t::CONSENSUS_ONEWAY,
            Stage::ConsensusRtt => t::CONSENSUS_RTT,
        }
    }
}

/// One measurement: a stage and its duration (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    pub stage: Stage,
    pub ns: u64,
}

impl Sample {
    pub fn between(stage: Stage, from: Instant, to: Instant) -> Sample {
        Sample {
            stage,
            ns: to.saturating_duration_since(from).as_nanos() as u64,
        }
    }
}

fn histogram() -> Histogram<u64> {
    // 1 ns .. 60 s at 3 significant digits; fixed size, so recording never allocates.
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("static histogram bounds")
}

/// Percentiles of one stage over a summary period (µs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageSummary {
    pub stage: Stage,
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// Consumer side, run by the monitor thread.
pub struct Monitor {
    inputs: Vec<HeapCons<Sample>>,
    interval: [Histogram<u64>; 8],
    total: [Histogram<u64>; 8],
    summary: [Histogram<u64>; 8],
    /// Where each 1 s interval's control-step p99 (ns) goes, for the status report.
    step_p99: Option<Arc<AtomicU64>>,
}

impl Monitor {
    pub fn new(inputs: Vec<HeapCons<Sample>>) -> Self {
        Monitor {
            inputs,
            interval: std::array::from_fn(|_| histogram()),
            total: std::array::from_fn(|_| histogram()),
            summary: std::array::from_fn(|_| histogram()),
            step_p99: None,
        }
    }

    /// Publish each interval's control-step p99 (ns, 0 until the first) into `out`.
    pub fn with_step_p99(mut self, out: Arc<AtomicU64>) -> Self {
        self.step_p99 = Some(out);
        self
    }

    /// Move every queued sample into the histograms.
    pub fn drain(&mut self) {
        for c in &mut self.inputs {
            while let Some(s) = c.try_pop() {
                let i = s.stage as usize;
                let v = s.ns.max(1);
                self.interval[i].saturating_record(v);
                self.summary[i].saturating_record(v);
                self.total[i].saturating_record(v);
            }
        }
    }

    fn summarise(h: &[Histogram<u64>; 8]) -> Vec<StageSummary> {
        Stage::ALL
            .iter()
            .filter(|s| !h[**s as usize].is_empty())
            .map(|&stage| {
                let x = &h[stage as usize];
                StageSummary {
                    stage,
                    count: x.len(),
                    p50_us: x.value_at_quantile(0.5) as f64 / 1e3,
                    p99_us: x.value_at_quantile(0.99) as f64 / 1e3,
                    max_us: x.max() as f64 / 1e3,
                }
            })
            .collect()
    }

    /// Whole-run percentiles.
    pub fn totals(&self) -> Vec<StageSummary> {
        Self::summarise(&self.total)
    }

    /// One line: `stage p50/p99/max µs` per stage since the last summary; resets it.
    pub fn summary_line(&mut self) -> String {
        let s = Self::summarise(&self.summary);
        for h in &mut self.summary {
            h.reset();
        }
        s.iter()
            .map(|x| {
                format!(
                    "{} {:.0}/{:.0}/{:.0}us",
                    x.stage.tag(),
                    x.p50_us,
                    x.p99_us,
                    x.max_us
                )
            })
            .collect::<Vec<_>>()
            .join("  ")
    }
}

/// Run the monitor until `stop`, writing `log` (interval log) every second and a summary line
/// to stderr every `summary_period`; each interval's per-stage figures also go to `intervals`
/// (the recording; never waited on). Returns the whole-run totals.
pub fn run_monitor<W: Write>(
    mut m: Monitor,
    mut log: W,
    summary_period: Duration,
    prefix: String,
    stop: Arc<AtomicBool>,
    intervals: Option<crossbeam_channel::Sender<LatencyInterval>>,
) -> Vec<StageSummary> {
    let start = Instant::now();
    let mut serializer = V2Serializer::new();
    let mut writer = IntervalLogWriterBuilder::new()
        .add_comment("spfc latency log; values in nanoseconds; one tag per stage")
        .with_start_time(SystemTime::now())
        .with_base_time(SystemTime::now())
        .with_max_value_divisor(1.0)
        .begin_log_with(&mut log, &mut serializer);
    let mut last_interval = Duration::ZERO;
    let mut last_summary = Instant::now();
    loop {
        let done = stop.load(Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(if done { 0 } else { 50 }));
        m.drain();
        let el = start.elapsed();
        if el - last_interval >= Duration::from_secs(1) || done {
            let steps = &m.interval[Stage::ControlStep as usize];
            if let Some(out) = &m.step_p99
                && !steps.is_empty()
            {
                out.store(steps.value_at_quantile(0.99), Ordering::Relaxed);
            }
            if let Ok(wr) = writer.as_mut() {
                for st in Stage::ALL {
                    let h = &mut m.interval[st as usize];
                    if !h.is_empty() {
                        if let Some(tx) = &intervals {
                            let _ =
                                tx.try_send(LatencyInterval::of(st.tag(), h, el - last_interval));
                        }
                        let _ = wr.write_histogram(
                            h,
                            last_interval,
                            el - last_interval,
                            Tag::new(st.tag()),
                        );
                        h.reset();
                    }
                }
            }
            last_interval = el;
        }
        if last_summary.elapsed() >= summary_period {
            last_summary = Instant::now();
            let line = m.summary_line();
            if !line.is_empty() {
                spfc_logs::say!("{prefix} latency {line}");
            }
        }
        if done {
            break;
        }
    }
    drop(writer);
    let _ = log.flush();
    m.totals()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringbuf::HeapRb;
    use ringbuf::traits::{Producer, Split};

    #[test]
    fn samples_from_several_rings_land_in_their_stage() {
        let (mut p1, c1) = HeapRb::<Sample>::new(16).split();
        let (mut p2, c2) = HeapRb::<Sample>::new(16).split();
        for ns in [1000, 2000, 3000] {
            p1.try_push(Sample {
                stage: Stage::ControlStep,
                ns,
            })
            .unwrap();
        }
        p2.try_push(Sample {
            stage: Stage::E2e,
            ns: 500_000,
        })
        .unwrap();
        let mut m = Monitor::new(vec![c1, c2]);
        m.drain();
        let t = m.totals();
        assert_eq!(t.len(), 2);
        let cs = t.iter().find(|s| s.stage == Stage::ControlStep).unwrap();
        assert_eq!(cs.count, 3);
        assert!((cs.p50_us - 2.0).abs() < 0.01 && (cs.max_us - 3.0).abs() < 0.01);
        let line = m.summary_line();
        assert!(
            line.contains("control_step 2/3/3us") && line.contains("e2e 500/500/500us"),
            "{line}"
        );
        assert_eq!(m.summary_line(), "", "summary resets");
    }

    #[test]
    fn interval_log_is_readable_by_hdrhistogram() {
        let dir = std::env::temp_dir().join(format!("spfc-lat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("latency.hlog");
        let (mut p, c) = HeapRb::<Sample>::new(64).split();
        for ns in 1..=50u64 {
            p.try_push(Sample {
                stage: Stage::Jitter,
                ns: ns * 1000,
            })
            .unwrap();
        }
        let stop = Arc::new(AtomicBool::new(true));
        run_monitor(
            Monitor::new(vec![c]),
            std::io::BufWriter::new(std::fs::File::create(&file).unwrap()),
            Duration::from_secs(60),
            String::new(),
            stop,
            None,
        );
        let text = std::fs::read(&file).unwrap();
        use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
        let mut found = 0;
        for e in IntervalLogIterator::new(&text) {
            if let Ok(LogEntry::Interval(h)) = e {
                assert_eq!(h.tag().unwrap().as_str(), "jitter");
                use base64::Engine;
                let raw = base64::engine::general_purpose::STANDARD
                    .decode(h.encoded_histogram())
                    .unwrap();
                let hist: Histogram<u64> = hdrhistogram::serialization::Deserializer::new()
                    .deserialize(&mut std::io::Cursor::new(raw))
                    .unwrap();
                assert_eq!(hist.len(), 50);
                found += 1;
            }
        }
        assert_eq!(found, 1);
        std::fs::remove_dir_all(&dir).ok();
    }
}
