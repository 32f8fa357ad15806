//! Reading and writing latency logs: HdrHistogram interval logs, one tagged histogram per stage
//! per interval, values in nanoseconds (see [`crate::stages`]).
//!
//! The text format is the one HdrHistogram's `HistogramLogWriter` defines and the hdrhistogram
//! crate implements (`hdrhistogram/src/serialization/interval_log/mod.rs`): comment lines
//! starting with `#`, optional `#[StartTime: S ...]` / `#[BaseTime: S ...]` headers, and one line
//! per interval, `Tag=NAME,START,DURATION,MAX,BASE64` (START and DURATION in seconds, BASE64 a
//! V2-serialized histogram). Parsing is left to that crate; this module adds what a user needs:
//! times relative to the start of the run, per-stage merging, and errors that name the file and
//! the line and say what was expected instead of panicking.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use base64::Engine as _;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, LogIteratorError, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2Serializer};
use thiserror::Error;

/// What one interval line is expected to look like; quoted in errors.
const EXPECTED_LINE: &str = "`Tag=NAME,START_S,DURATION_S,MAX,BASE64_V2_HISTOGRAM`";

/// The name reports use for intervals written without a tag.
pub const UNTAGGED: &str = "(untagged)";

/// Why a file could not be used as a latency log. Every variant names the file.
#[derive(Debug, Error)]
pub enum LogError {
    #[error("cannot read latency log {path}: {source}")]
    Open { path: PathBuf, source: io::Error },
    #[error(
        "{path} is empty: expected an HdrHistogram interval log (as written by `spfc run` or `latency-hist ping --log`)"
    )]
    Empty { path: PathBuf },
    #[error(
        "{path} is not an HdrHistogram interval log: {why}; expected `#` comment lines and interval lines {EXPECTED_LINE}"
    )]
    Foreign { path: PathBuf, why: String },
    #[error(
        "{path} is truncated: line {line} ends before its newline (the writer was probably killed mid-line); the {complete} complete intervals before it are readable if you cut that line"
    )]
    Truncated {
        path: PathBuf,
        line: usize,
        complete: usize,
    },
    #[error("{path}, line {line}: {why}; expected an interval line {EXPECTED_LINE}")]
    Malformed {
        path: PathBuf,
        line: usize,
        why: String,
    },
    #[error(
        "{path} holds no interval histograms: only comments/headers, expected at least one line {EXPECTED_LINE}"
    )]
    NoIntervals { path: PathBuf },
}

/// One interval histogram of a log.
#[derive(Debug, Clone)]
pub struct Interval {
    /// The stage tag ([`UNTAGGED`] when the line had none).
    pub tag: String,
    /// Start of the interval, in seconds since the start of the run (the log's StartTime, or
    /// its first interval when it has none).
    pub start_s: f64,
    /// Length of the interval in seconds.
    pub duration_s: f64,
    /// The samples, in nanoseconds.
    pub histogram: Histogram<u64>,
}

/// A whole latency log, decoded.
#[derive(Debug, Clone)]
pub struct Log {
    pub path: PathBuf,
    pub intervals: Vec<Interval>,
    /// Counters a histogram cannot hold, from `#[probe: ...]` comment lines (e.g. the ping's
    /// `sent=… received=… lost=… reordered=…`), without the brackets.
    pub notes: Vec<String>,
}

/// The comment prefix of counter lines (see [`Log::notes`]).
pub const NOTE_PREFIX: &str = "#[probe: ";

/// A time window over a run, in seconds since its start; `None` is unbounded. An interval is in
/// the window when its start is (so the granularity is the interval length, usually 1 s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Window {
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
}

impl Window {
    pub fn contains(&self, interval: &Interval) -> bool {
        self.from_s.is_none_or(|f| interval.start_s >= f)
            && self.to_s.is_none_or(|t| interval.start_s < t)
    }
}

impl Log {
    /// Read and decode a whole log file.
    pub fn read(path: &Path) -> Result<Log, LogError> {
        let bytes = std::fs::read(path).map_err(|source| LogError::Open {
            path: path.to_owned(),
            source,
        })?;
        Log::parse(path, &bytes)
    }

    /// Decode the bytes of a log; `path` is only used in errors.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Log, LogError> {
        let path_buf = || path.to_owned();
        if bytes.is_empty() {
            return Err(LogError::Empty { path: path_buf() });
        }
        if let Err(e) = std::str::from_utf8(bytes) {
            // A text log never holds NULs or invalid UTF-8: this is a binary file. Unless the
            // bad byte is in the last line, which is then a torn write.
            let at = e.valid_up_to();
            if !bytes[at..].contains(&b'\n') && bytes[..at].contains(&b'\n') {
                return Err(truncated(path, bytes, at, 0));
            }
            return Err(LogError::Foreign {
                path: path_buf(),
                why: format!("byte {at} is not UTF-8 text (a binary file?)"),
            });
        }
        if bytes.contains(&0) {
            return Err(LogError::Foreign {
                path: path_buf(),
                why: "it contains NUL bytes (a binary file?)".into(),
            });
        }

        let mut intervals = Vec::new();
        let mut base_time: Option<Duration> = None;
        let mut start_time: Option<Duration> = None;
        let mut origin: Option<f64> = None;
        let mut deserializer = Deserializer::new();
        let mut raw = Vec::new();

        for entry in IntervalLogIterator::new(bytes) {
            let entry = match entry {
                Ok(e) => e,
                Err(LogIteratorError::ParseError { offset }) => {
                    return Err(parse_error(path, bytes, offset, intervals.len()));
                }
            };
            let h = match entry {
                LogEntry::StartTime(t) => {
                    start_time = Some(t);
                    continue;
                }
                LogEntry::BaseTime(t) => {
                    base_time = Some(t);
                    continue;
                }
                LogEntry::Interval(h) => h,
            };
            let encoded = h.encoded_histogram();
            // `encoded` borrows from `bytes`: its address gives its offset, hence its line.
            let offset = (encoded.as_ptr() as usize).saturating_sub(bytes.as_ptr() as usize);
            let line = line_of(bytes, offset);
            let malformed = |why: String| LogError::Malformed {
                path: path_buf(),
                line,
                why,
            };
            raw.clear();
            base64::engine::general_purpose::STANDARD
                .decode_vec(encoded, &mut raw)
                .map_err(|e| malformed(format!("histogram payload is not base64 ({e})")))?;
            let checked = checked_v2(&raw).map_err(malformed)?;
            let histogram: Histogram<u64> = deserializer
                .deserialize(&mut &checked[..])
                .map_err(|e| malformed(format!("histogram payload does not decode ({e})")))?;

            let ts = secs(h.start_timestamp());
            let absolute = match (base_time, start_time) {
                (Some(base), _) => secs(base) + ts,
                // The Java reader's heuristic: with only a StartTime, timestamps more than a
                // year smaller than it are deltas (HdrHistogram `HistogramLogReader`).
                (None, Some(start)) if ts < secs(start) - 365.0 * 86_400.0 => secs(start) + ts,
                _ => ts,
            };
            let origin = *origin.get_or_insert(match start_time {
                Some(start) => secs(start).min(absolute),
                None => absolute,
            });
            intervals.push(Interval {
                tag: h
                    .tag()
                    .map_or_else(|| UNTAGGED.to_owned(), |t| t.to_string()),
                start_s: absolute - origin,
                duration_s: secs(h.duration()),
                histogram,
            });
        }
        if intervals.is_empty() {
            return Err(LogError::NoIntervals { path: path_buf() });
        }
        // Valid UTF-8 was checked above.
        let notes = std::str::from_utf8(bytes)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.strip_prefix(NOTE_PREFIX))
            .map(|l| format!("probe: {}", l.trim_end_matches(']')))
            .collect();
        Ok(Log {
            path: path_buf(),
            intervals,
            notes,
        })
    }

    /// End of the last interval, in seconds since the start of the run.
    pub fn span_s(&self) -> f64 {
        self.intervals
            .iter()
            .map(|i| i.start_s + i.duration_s)
            .fold(0.0, f64::max)
    }
}

/// The histograms of several logs merged per stage over a window, in report order (known stages
/// in pipeline order, then unknown tags alphabetically). Stages with no samples in the window
/// are left out.
pub fn merge_stages<'a>(
    logs: impl IntoIterator<Item = &'a Log>,
    window: Window,
) -> Vec<(String, Histogram<u64>)> {
    let mut stages: Vec<(String, Histogram<u64>)> = Vec::new();
    for log in logs {
        for interval in log.intervals.iter().filter(|i| window.contains(i)) {
            let idx = match stages.iter().position(|(t, _)| *t == interval.tag) {
                Some(i) => i,
                None => {
                    stages.push((interval.tag.clone(), crate::stages::new_histogram()));
                    stages.len() - 1
                }
            };
            // The merged histogram auto-resizes, so `add` cannot run out of range; should it
            // still refuse, copy bin by bin (exact to the input's bins).
            let merged = &mut stages[idx].1;
            if merged.add(&interval.histogram).is_err() {
                for v in interval.histogram.iter_recorded() {
                    let _ = merged.record_n(v.value_iterated_to(), v.count_at_value());
                }
            }
        }
    }
    stages.retain(|(_, h)| !h.is_empty());
    stages.sort_by(|(a, _), (b, _)| {
        crate::stages::order(a)
            .cmp(&crate::stages::order(b))
            .then_with(|| a.cmp(b))
    });
    stages
}

/// Cookies of HdrHistogram's V2 encodings (`hdrhistogram/src/serialization/mod.rs`:
/// `V2_COOKIE_BASE | 0x10` and `V2_COMPRESSED_COOKIE_BASE | 0x10`).
const V2_COOKIE: u32 = 0x1c84_9313;
const V2_COMPRESSED_COOKIE: u32 = 0x1c84_9314;
/// Cookie, payload length, normalizing offset, digits, lowest, highest, ratio.
const V2_HEADER_LEN: usize = 40;
/// Largest inflated histogram we accept; a real one is a few kB.
const MAX_INFLATED: u64 = 16 << 20;

/// Check the length fields of a serialized histogram before handing it to the deserializer,
/// which trusts them and would allocate whatever a corrupt header claims (up to 4 GiB). A
/// compressed histogram is inflated here, bounded, and returned as plain V2.
fn checked_v2(raw: &[u8]) -> Result<std::borrow::Cow<'_, [u8]>, String> {
    let be_u32 = |b: &[u8], at: usize| -> Option<usize> {
        let v = b.get(at..at + 4)?;
        Some(u32::from_be_bytes([v[0], v[1], v[2], v[3]]) as usize)
    };
    let short = || format!("histogram payload is cut short ({} bytes)", raw.len());
    let plain = |b: &[u8]| -> Result<(), String> {
        let len = be_u32(b, 4).ok_or_else(short)?;
        if b.len() < V2_HEADER_LEN || len > b.len() - V2_HEADER_LEN {
            return Err(format!(
                "histogram header claims {len} payload bytes but only {} follow it",
                b.len().saturating_sub(V2_HEADER_LEN)
            ));
        }
        Ok(())
    };
    match be_u32(raw, 0).ok_or_else(short)? as u32 {
        V2_COOKIE => {
            plain(raw)?;
            Ok(std::borrow::Cow::Borrowed(raw))
        }
        V2_COMPRESSED_COOKIE => {
            use std::io::Read as _;
            let len = be_u32(raw, 4).ok_or_else(short)?;
            let body = raw.get(8..8usize.saturating_add(len)).ok_or_else(|| {
                format!(
                    "compressed histogram claims {len} bytes, {} present",
                    raw.len() - 8
                )
            })?;
            let mut inflated = Vec::new();
            flate2::read::ZlibDecoder::new(body)
                .take(MAX_INFLATED + 1)
                .read_to_end(&mut inflated)
                .map_err(|e| format!("compressed histogram does not inflate ({e})"))?;
            if inflated.len() as u64 > MAX_INFLATED {
                return Err(format!(
                    "compressed histogram inflates past {MAX_INFLATED} bytes"
                ));
            }
            if be_u32(&inflated, 0) != Some(V2_COOKIE as usize) {
                return Err("compressed histogram does not hold a V2 histogram".into());
            }
            plain(&inflated)?;
            Ok(std::borrow::Cow::Owned(inflated))
        }
        other => Err(format!(
            "histogram payload starts with {other:#010x}, not a V2 histogram cookie"
        )),
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

/// 1-based line number of a byte offset.
fn line_of(bytes: &[u8], offset: usize) -> usize {
    let offset = offset.min(bytes.len());
    bytes[..offset].iter().filter(|&&b| b == b'\n').count() + 1
}

fn truncated(path: &Path, bytes: &[u8], offset: usize, complete: usize) -> LogError {
    LogError::Truncated {
        path: path.to_owned(),
        line: line_of(bytes, offset),
        complete,
    }
}

/// Classify the line the hdrhistogram parser stopped at.
fn parse_error(path: &Path, bytes: &[u8], offset: usize, complete: usize) -> LogError {
    let offset = offset.min(bytes.len());
    let rest = &bytes[offset..];
    let line_end = rest.iter().position(|&b| b == b'\n');
    if line_end.is_none() {
        // The parser needs the newline that ends every line the writer emits: a last line
        // without one is a torn write.
        return truncated(path, bytes, offset, complete);
    }
    let text = String::from_utf8_lossy(&rest[..line_end.unwrap_or(rest.len())]);
    let excerpt: String = text.chars().take(60).collect();
    if complete == 0 {
        return LogError::Foreign {
            path: path.to_owned(),
            why: format!(
                "line {} reads {excerpt:?}, which is neither a `#` comment nor an interval",
                line_of(bytes, offset)
            ),
        };
    }
    LogError::Malformed {
        path: path.to_owned(),
        line: line_of(bytes, offset),
        why: format!("{excerpt:?} is neither a `#` comment nor an interval"),
    }
}

/// Writes a latency log: the headers once, then tagged interval histograms, through the
/// hdrhistogram crate's interval-log writer with V2 serialization. Interval timestamps are
/// seconds on the monotonic clock since `started`, with BaseTime/StartTime the wall-clock time
/// of `started`, so a reader gets both "seconds into the run" and the date.
pub struct LogWriter<W: Write> {
    out: W,
    serializer: V2Serializer,
    started: Instant,
}

impl LogWriter<BufWriter<File>> {
    /// Create (truncate) `path` and write the headers.
    pub fn create(path: &Path, comment: &str, started: Instant) -> io::Result<Self> {
        let file = File::create(path).map_err(|e| {
            io::Error::new(e.kind(), format!("cannot create {}: {e}", path.display()))
        })?;
        LogWriter::new(BufWriter::new(file), comment, started)
    }
}

impl<W: Write> LogWriter<W> {
    /// Write the headers to `out`. `started` is the monotonic instant the run began; it maps to
    /// the current wall-clock time minus its age.
    pub fn new(mut out: W, comment: &str, started: Instant) -> io::Result<Self> {
        let wall_start = SystemTime::now()
            .checked_sub(started.elapsed())
            .unwrap_or_else(SystemTime::now);
        let mut serializer = V2Serializer::new();
        IntervalLogWriterBuilder::new()
            .add_comment(comment)
            .add_comment("values in nanoseconds; tags: see docs/reference/latency.md")
            .with_start_time(wall_start)
            .with_base_time(wall_start)
            .begin_log_with(&mut out, &mut serializer)?;
        Ok(LogWriter {
            out,
            serializer,
            started,
        })
    }

    /// Append one interval histogram. `tag` must be a valid interval-log tag (no `,`, space or
    /// line break: every constant in [`crate::stages`] is); `interval_start` is when its
    /// recording began.
    pub fn write(
        &mut self,
        tag: &str,
        histogram: &Histogram<u64>,
        interval_start: Instant,
        duration: Duration,
    ) -> io::Result<()> {
        let tag = Tag::new(tag).ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{tag:?} cannot be an interval-log tag"),
            )
        })?;
        let start = interval_start.saturating_duration_since(self.started);
        // A builder with no headers writes nothing: it only lends its writer for one line.
        IntervalLogWriterBuilder::new()
            .begin_log_with(&mut self.out, &mut self.serializer)?
            .write_histogram(histogram, start, duration, Some(tag))
            .map_err(|e| io::Error::other(e.to_string()))
    }

    /// Append a `#` comment line (e.g. counters a histogram cannot hold).
    pub fn comment(&mut self, text: &str) -> io::Result<()> {
        for line in text.split('\n') {
            writeln!(self.out, "#{line}")?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages;

    fn hist(values: &[u64]) -> Histogram<u64> {
        let mut h = stages::new_histogram();
        for &v in values {
            h.record(v).unwrap();
        }
        h
    }

    /// A log with two 1-second intervals of two stages, written by the real writer.
    fn two_interval_log() -> Vec<u8> {
        let started = Instant::now();
        let mut w = LogWriter::new(Vec::new(), "test run", started).unwrap();
        let second = Duration::from_secs(1);
        w.write(
            stages::CONTROL_STEP,
            &hist(&[100, 200, 300]),
            started,
            second,
        )
        .unwrap();
        w.write(stages::JITTER, &hist(&[7]), started, second)
            .unwrap();
        w.write(
            stages::CONTROL_STEP,
            &hist(&[400, 500]),
            started + second,
            second,
        )
        .unwrap();
        w.comment("[probe: sent=3 lost=0]").unwrap();
        w.into_inner()
    }

    #[test]
    fn written_log_round_trips_through_reader() {
        let bytes = two_interval_log();
        let text = std::str::from_utf8(&bytes).unwrap();
        assert!(text.contains("#[StartTime: "), "{text}");
        assert!(text.contains("#[BaseTime: "), "{text}");
        assert!(text.contains("\nTag=control_step,0.000,1.000,"), "{text}");
        assert!(text.contains("\nTag=control_step,1.000,1.000,"), "{text}");

        let log = Log::parse(Path::new("mem.hlog"), &bytes).unwrap();
        assert_eq!(log.intervals.len(), 3);
        let i = &log.intervals[2];
        assert_eq!(i.tag, "control_step");
        assert!((i.start_s - 1.0).abs() < 1e-9, "{}", i.start_s);
        assert!((i.duration_s - 1.0).abs() < 1e-9);
        assert_eq!(i.histogram.len(), 2);
        assert_eq!(i.histogram.max(), 500);
        assert!((log.span_s() - 2.0).abs() < 1e-9);
        assert_eq!(log.notes, ["probe: sent=3 lost=0"]);

        let merged = merge_stages([&log], Window::default());
        let tags: Vec<&str> = merged.iter().map(|(t, _)| t.as_str()).collect();
        // Pipeline order: control_step before jitter.
        assert_eq!(tags, ["control_step", "jitter"]);
        assert_eq!(merged[0].1.len(), 5);
        assert_eq!(merged[0].1.min(), 100);
        assert_eq!(merged[0].1.max(), 500);

        // The window keeps only the second interval.
        let late = merge_stages(
            [&log],
            Window {
                from_s: Some(0.5),
                to_s: None,
            },
        );
        assert_eq!(late.len(), 1);
        assert_eq!(late[0].1.len(), 2);
    }

    #[test]
    fn truncated_log_is_an_error_naming_the_line() {
        let bytes = two_interval_log();
        // Cut the last interval line in its base64 payload (before the trailing comment).
        let last = bytes.windows(4).rposition(|w| w == b"Tag=").unwrap();
        let cut = last + 40;
        let err = Log::parse(Path::new("cut.hlog"), &bytes[..cut]).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(
                err,
                LogError::Truncated {
                    line: 7,
                    complete: 2,
                    ..
                }
            ),
            "{msg}"
        );
        assert!(
            msg.contains("cut.hlog") && msg.contains("truncated"),
            "{msg}"
        );
    }

    #[test]
    fn every_truncation_point_is_an_error_or_a_shorter_log_never_a_panic() {
        let bytes = two_interval_log();
        for cut in 0..bytes.len() {
            match Log::parse(Path::new("cut.hlog"), &bytes[..cut]) {
                Ok(log) => {
                    // Only a cut right after a newline leaves a valid, shorter log.
                    assert_eq!(bytes[cut - 1], b'\n', "cut at {cut}");
                    assert!(log.intervals.len() <= 3);
                }
                Err(e) => assert!(e.to_string().contains("cut.hlog")),
            }
        }
    }

    #[test]
    fn foreign_files_are_errors_saying_what_was_expected() {
        let png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR";
        let err = Log::parse(Path::new("plot.png"), png).unwrap_err();
        assert!(matches!(err, LogError::Foreign { .. }), "{err}");
        assert!(err.to_string().contains("plot.png"));

        let csv = b"time,value\n0.1,5\n";
        let err = Log::parse(Path::new("data.csv"), csv).unwrap_err();
        assert!(matches!(err, LogError::Foreign { .. }), "{err}");
        assert!(err.to_string().contains("expected"), "{err}");

        // Looks like an interval line, but the payload is not a histogram.
        let fake = b"Tag=rtt,0.000,1.000,5.0,aGVsbG8gd29ybGQ=\n";
        let err = Log::parse(Path::new("fake.hlog"), fake).unwrap_err();
        assert!(matches!(err, LogError::Malformed { line: 1, .. }), "{err}");

        let err = Log::parse(Path::new("e.hlog"), b"").unwrap_err();
        assert!(matches!(err, LogError::Empty { .. }));
        let err = Log::parse(Path::new("c.hlog"), b"#just a comment\n").unwrap_err();
        assert!(matches!(err, LogError::NoIntervals { .. }));
    }

    #[test]
    fn missing_file_error_names_it() {
        let err = Log::read(Path::new("/nonexistent/latency.hlog")).unwrap_err();
        assert!(matches!(err, LogError::Open { .. }));
        assert!(err.to_string().contains("/nonexistent/latency.hlog"));
    }

    #[test]
    fn log_from_java_style_absolute_timestamps_is_relative_to_first_interval() {
        // No BaseTime/StartTime: timestamps are seconds since the epoch.
        let h = hist(&[1000]);
        let mut out = Vec::new();
        let mut ser = V2Serializer::new();
        let mut w = IntervalLogWriterBuilder::new()
            .begin_log_with(&mut out, &mut ser)
            .unwrap();
        for k in 0..3u64 {
            w.write_histogram(
                &h,
                Duration::from_secs(1_700_000_000 + k),
                Duration::from_secs(1),
                None,
            )
            .unwrap();
        }
        let log = Log::parse(Path::new("java.hlog"), &out).unwrap();
        let starts: Vec<f64> = log.intervals.iter().map(|i| i.start_s).collect();
        assert_eq!(starts, [0.0, 1.0, 2.0]);
        assert_eq!(log.intervals[0].tag, UNTAGGED);
    }

    fn interval_line(raw: &[u8]) -> String {
        format!(
            "Tag=rtt,0.000,1.000,1.0,{}\n",
            base64::engine::general_purpose::STANDARD.encode(raw)
        )
    }

    fn serialized(values: &[u64]) -> Vec<u8> {
        let mut raw = Vec::new();
        hdrhistogram::serialization::Serializer::serialize(
            &mut V2Serializer::new(),
            &hist(values),
            &mut raw,
        )
        .unwrap();
        raw
    }

    #[test]
    fn corrupt_payload_length_is_refused_before_allocating() {
        let mut raw = serialized(&[1, 50, 1000]);
        // Bytes 4..8 are the payload length: claim 2 GiB.
        raw[4] = 0x80;
        let line = interval_line(&raw);
        let err = Log::parse(Path::new("f.hlog"), line.as_bytes()).unwrap_err();
        assert!(
            matches!(&err, LogError::Malformed { line: 1, why, .. } if why.contains("claims")),
            "{err}"
        );
    }

    #[test]
    fn every_single_byte_corruption_is_an_error_or_a_histogram_never_a_panic() {
        let raw = serialized(&[1, 50, 1000, 123_456, 9_999_999]);
        for i in 0..raw.len() {
            for x in [0x01u8, 0x80, 0xff] {
                let mut bad = raw.clone();
                bad[i] ^= x;
                if let Ok(log) = Log::parse(Path::new("f.hlog"), interval_line(&bad).as_bytes()) {
                    assert_eq!(log.intervals.len(), 1);
                }
            }
        }
    }

    #[test]
    fn compressed_histograms_as_java_writes_them_are_read() {
        let mut out = Vec::new();
        let mut ser = hdrhistogram::serialization::V2DeflateSerializer::new();
        let mut w = IntervalLogWriterBuilder::new()
            .with_base_time(SystemTime::UNIX_EPOCH + Duration::from_secs(1_700_000_000))
            .begin_log_with(&mut out, &mut ser)
            .unwrap();
        w.write_histogram(
            &hist(&[10, 20, 30]),
            Duration::from_secs(5),
            Duration::from_secs(1),
            Tag::new("e2e"),
        )
        .unwrap();
        let log = Log::parse(Path::new("java.hlog"), &out).unwrap();
        assert_eq!(log.intervals[0].tag, "e2e");
        assert_eq!(log.intervals[0].histogram.len(), 3);
        assert_eq!(log.intervals[0].histogram.max(), 30);
        // BaseTime without StartTime: the first interval is the origin.
        assert_eq!(log.intervals[0].start_s, 0.0);
    }
}
