//! PNG and SVG plots: one histogram panel per stage (log-scaled counts, percentile markers, the
//! overflow bar) and a percentile-distribution panel with every stage.
//!
//! Drawing is plotters with only pure-Rust features; text is rendered by ab_glyph from the
//! DejaVu Sans Mono font embedded in this crate (`assets/`, Bitstream Vera licence, which allows
//! redistribution: `assets/DejaVu-LICENSE.txt`), so no fontconfig or freetype is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use hdrhistogram::Histogram;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

use crate::report::{Buckets, Run, Summary, all_tags, layout};
use crate::stages;

/// The embedded DejaVu Sans Mono font (spfc's scenario plots draw with it too).
pub static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");
/// The family name [`register_font`] registers [`FONT`] under.
pub const FAMILY: &str = "sans-serif";

/// Histogram bins per panel (before the overflow bar).
const BINS: usize = 60;
/// Panel size in pixels.
const PANEL: (u32, u32) = (560, 300);
/// Colours of the first and second run (matplotlib's tab10 blue and red).
const RUN_COLORS: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
/// Stage colours in the distribution panel (matplotlib's tab10); spfc's formation plots use
/// the same palette.
pub const STAGE_COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("nothing to plot: no stage has samples in the selected window")]
    Empty,
    #[error("cannot draw {path}: {why}")]
    Draw { path: PathBuf, why: String },
}

/// Image format, from the output option used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

/// Image size for a set of runs: two panels a row, one per stage plus the distribution and
/// the summary-table panels.
pub fn size(runs: &[Run]) -> (u32, u32) {
    let panels = all_tags(runs).len() + 2;
    let rows = panels.div_ceil(2) as u32;
    (PANEL.0 * 2, PANEL.1 * rows + 40)
}

/// Draw the plots of `runs` into `path`.
pub fn write(path: &Path, format: Format, runs: &[Run]) -> Result<(), PlotError> {
    if all_tags(runs).is_empty() {
        return Err(PlotError::Empty);
    }
    register_font();
    let dims = size(runs);
    let err = |why: String| PlotError::Draw {
        path: path.to_owned(),
        why,
    };
    match format {
        Format::Png => {
            let root = BitMapBackend::new(path, dims).into_drawing_area();
            draw(&root, runs).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        Format::Svg => {
            let root = SVGBackend::new(path, dims).into_drawing_area();
            draw(&root, runs).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
    }
}

/// Register [`FONT`] with plotters as [`FAMILY`] (once per process).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TTF (a test draws with it), so this cannot fail.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, runs: &[Run]) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let labels: Vec<&str> = runs.iter().map(|r| r.label.as_str()).collect();
    let title = if runs.len() == 2 {
        format!("latency: {} (blue) vs {} (red)", labels[0], labels[1])
    } else {
        format!("latency: {}", labels.join(", "))
    };
    let body = root.titled(&title, (FAMILY, 18)).map_err(e)?;
    let tags = all_tags(runs);
    let rows = (tags.len() + 2).div_ceil(2);
    let panels = body.split_evenly((rows, 2));
    for (tag, area) in tags.iter().zip(&panels) {
        draw_stage(area, tag, runs)?;
    }
    if let Some(area) = panels.get(tags.len()) {
        draw_distribution(area, &tags, runs)?;
    }
    if let Some(area) = panels.get(tags.len() + 1) {
        draw_table(area, &tags, runs)?;
    }
    Ok(())
}

/// The figures behind the plots, as a monospaced table (µs).
fn draw_table<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    tags: &[String],
    runs: &[Run],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let mut lines = vec![format!(
        "{:<16} {:>7} {:>8} {:>8} {:>8} {:>8}",
        "stage (µs)", "count", "p50", "p99", "p99.9", "max"
    )];
    let mut colors = vec![BLACK];
    for tag in tags {
        for (k, run) in runs.iter().enumerate() {
            let Some(h) = run.stage(tag) else { continue };
            let s = Summary::of(h);
            let name: String = if runs.len() > 1 {
                format!("{tag} {}", ["A", "B"].get(k).copied().unwrap_or("?"))
            } else {
                tag.clone()
            };
            lines.push(format!(
                "{:<16} {:>7} {:>8} {:>8} {:>8} {:>8}",
                name.chars().take(16).collect::<String>(),
                s.count,
                crate::report::us(s.p50),
                crate::report::us(s.p99),
                crate::report::us(s.p999),
                crate::report::us(s.max)
            ));
            colors.push(if runs.len() > 1 {
                RUN_COLORS[k % 2]
            } else {
                BLACK
            });
        }
    }
    let (_, h) = area.dim_in_pixel();
    let line_h = ((h as i32 - 40) / lines.len().max(1) as i32).clamp(8, 18);
    for (i, (line, color)) in lines.iter().zip(&colors).enumerate() {
        area.draw(&Text::new(
            line.clone(),
            (16, 30 + i as i32 * line_h),
            (FAMILY, 12).into_font().color(color),
        ))
        .map_err(e)?;
    }
    Ok(())
}

/// Axis numbers without needless decimals.
fn compact(v: f64) -> String {
    let a = v.abs();
    if a >= 100.0 || a == 0.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn draw_stage<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    tag: &str,
    runs: &[Run],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let hists: Vec<Option<&Histogram<u64>>> = runs.iter().map(|r| r.stage(tag)).collect();
    let present: Vec<&Histogram<u64>> = hists.iter().flatten().copied().collect();
    let (start, width) = layout(&present, BINS, 0.9999);
    let buckets: Vec<Option<Buckets>> = hists
        .iter()
        .map(|h| h.map(|h| Buckets::count(h, start, width, BINS)))
        .collect();
    let peak = buckets
        .iter()
        .flatten()
        .flat_map(|b| b.counts.iter().chain([&b.overflow]))
        .copied()
        .max()
        .unwrap_or(1)
        .max(1);
    // The axis stops a bin past the largest sample when that comes before the last bin (1-2-5
    // widths can overshoot); one more bin's width on the right holds the overflow bar.
    let largest = present.iter().map(|h| h.max()).max().unwrap_or(start);
    let shown = (largest.saturating_sub(start) / width + 1).min(BINS as u64);
    let x0 = us(start);
    let x_end = us(start + width * shown);
    let x1 = x_end + us(width) * 2.0;
    let overflow: u64 = buckets.iter().flatten().map(|b| b.overflow).sum();
    let caption = match stages::describe(tag) {
        Some(d) => format!("{tag}: {d}"),
        None => tag.to_owned(),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FAMILY, 14))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(58)
        .build_cartesian_2d(x0..x1, (0.8f64..peak as f64 * 3.0).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("latency (µs)")
        .y_desc("count")
        .x_labels(6)
        .y_labels(5)
        .light_line_style(WHITE.mix(0.0))
        .label_style((FAMILY, 11))
        .axis_desc_style((FAMILY, 12))
        .x_label_formatter(&|v| compact(*v))
        .y_label_formatter(&|v| format_count(*v))
        .draw()
        .map_err(e)?;

    let n_runs = buckets.len().max(1) as f64;
    for (k, b) in buckets.iter().enumerate() {
        let Some(b) = b else { continue };
        let color = RUN_COLORS[k % 2];
        // Runs share each bin side by side so neither hides the other.
        let w = us(width) / n_runs;
        let bars = b
            .counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, &c)| {
                let left = us(b.edge(i)) + w * k as f64;
                Rectangle::new([(left, 0.8), (left + w, c as f64)], color.mix(0.8).filled())
            });
        chart.draw_series(bars).map_err(e)?;
        if b.overflow > 0 {
            let left = x_end + us(width) * 0.5 + w * k as f64;
            chart
                .draw_series([Rectangle::new(
                    [(left, 0.8), (left + w, b.overflow as f64)],
                    color.mix(0.4).filled(),
                )])
                .map_err(e)?;
        }
    }
    // Percentile markers: vertical lines at p50, p99, p99.9 (solid first run, dashed second).
    let top = peak as f64 * 2.0;
    for (k, h) in hists.iter().enumerate() {
        let Some(h) = h else { continue };
        let s = Summary::of(h);
        let color = RUN_COLORS[k % 2];
        for (label, v) in [("p50", s.p50), ("p99", s.p99), ("p99.9", s.p999)] {
            let x = us(v).min(x_end);
            let line = [(x, 0.8), (x, top)];
            if k == 0 {
                chart
                    .draw_series(LineSeries::new(line, color.stroke_width(1)))
                    .map_err(e)?;
            } else {
                chart
                    .draw_series(DashedLineSeries::new(line, 4, 3, color.stroke_width(1)))
                    .map_err(e)?;
            }
            let y = if k == 0 { top } else { top / 4.0 };
            chart
                .draw_series([Text::new(
                    label.to_string(),
                    (x, y),
                    (FAMILY, 10).into_font().color(&color),
                )])
                .map_err(e)?;
        }
    }
    if overflow > 0 {
        chart
            .draw_series([Text::new(
                format!("≥{:.0}", x_end),
                (x_end, 1.6),
                (FAMILY, 10).into_font().color(&BLACK),
            )])
            .map_err(e)?;
    }
    Ok(())
}

/// The percentile-distribution plot: latency against percentile, the x axis in "nines"
/// (−log10(1 − q): 1 = 90 %, 2 = 99 %, 3 = 99.9 %), as HdrHistogram's plotter draws it.
fn draw_distribution<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    tags: &[String],
    runs: &[Run],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    // (run index, stage index, points)
    type Curve = (usize, usize, Vec<(f64, f64)>);
    let mut series: Vec<Curve> = Vec::new();
    let mut max_nines: f64 = 1.0;
    let mut max_y: f64 = 0.0;
    for (k, run) in runs.iter().enumerate() {
        for (s, tag) in tags.iter().enumerate() {
            let Some(h) = run.stage(tag) else { continue };
            // Beyond 1/count the curve has no samples behind it.
            let limit = (h.len() as f64).log10().max(1.0);
            let mut pts = Vec::new();
            for v in h.iter_quantiles(5) {
                let q = v.quantile_iterated_to();
                if q >= 1.0 {
                    break;
                }
                let nines = -(1.0 - q).log10();
                if nines > limit {
                    break;
                }
                pts.push((nines, us(v.value_iterated_to())));
            }
            pts.push((limit, us(h.max())));
            max_nines = max_nines.max(limit);
            max_y = pts.iter().map(|p| p.1).fold(max_y, f64::max);
            series.push((k, s, pts));
        }
    }
    let mut chart = ChartBuilder::on(area)
        .caption("percentile distribution", (FAMILY, 14))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(58)
        .build_cartesian_2d(0f64..max_nines.ceil(), 0f64..(max_y * 1.05).max(1.0))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (µs)")
        .x_labels(max_nines.ceil() as usize + 1)
        .light_line_style(WHITE.mix(0.0))
        .label_style((FAMILY, 11))
        .axis_desc_style((FAMILY, 12))
        .x_label_formatter(&|n| nines_label(*n))
        .y_label_formatter(&|v| compact(*v))
        .draw()
        .map_err(e)?;
    for (k, s, pts) in series {
        let color = STAGE_COLORS[s % STAGE_COLORS.len()];
        let name = if runs.len() > 1 {
            format!("{} ({})", tags[s], runs[k].label)
        } else {
            tags[s].clone()
        };
        if k == 0 {
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(e)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2))
                });
        } else {
            chart
                .draw_series(DashedLineSeries::new(pts, 5, 3, color.stroke_width(2)))
                .map_err(e)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], color.stroke_width(1))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FAMILY, 11))
        .draw()
        .map_err(e)?;
    Ok(())
}

fn nines_label(n: f64) -> String {
    if n.fract().abs() > 1e-9 {
        return String::new();
    }
    match n.round() as i32 {
        0 => "0%".into(),
        1 => "90%".into(),
        2 => "99%".into(),
        k => format!("99.{}%", "9".repeat((k - 2).max(0) as usize)),
    }
}

fn format_count(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.0}M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.0}k", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(label: &str, shift: u64) -> Run {
        let mut rtt = stages::new_histogram();
        let mut half = stages::new_histogram();
        for i in 0..5000u64 {
            // A skewed spread: 30..~80 µs with a sparse tail.
            let v = 30_000 + shift + (i * i) % 50_000 + if i % 997 == 0 { 400_000 } else { 0 };
            rtt.record(v).unwrap();
            half.record(v / 2).unwrap();
        }
        Run {
            label: label.into(),
            stages: vec![(stages::RTT.into(), rtt), (stages::RTT_HALF.into(), half)],
        }
    }

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("latency-hist-{}-{name}", std::process::id()))
    }

    #[test]
    fn png_and_svg_are_written_with_text() {
        let runs = [run("a", 0)];
        let png = tmp("a.png");
        write(&png, Format::Png, &runs).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let _ = std::fs::remove_file(&png);

        let svg = tmp("a.svg");
        write(&svg, Format::Svg, &[run("a", 0), run("b", 5_000)]).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg"), "{}", &text[..40.min(text.len())]);
        assert!(text.contains("percentile distribution"));
        assert!(text.contains("rtt_half: probe round trip / 2"));
        let _ = std::fs::remove_file(&svg);
    }

    #[test]
    fn nothing_to_plot_is_an_error() {
        let runs = [Run {
            label: "x".into(),
            stages: vec![],
        }];
        assert!(matches!(
            write(&tmp("e.png"), Format::Png, &runs),
            Err(PlotError::Empty)
        ));
    }

    #[test]
    fn nines_labels() {
        let got: Vec<String> = [0.0, 1.0, 2.0, 4.0, 1.5].map(nines_label).to_vec();
        assert_eq!(got, ["0%", "90%", "99%", "99.99%", ""]);
    }
}
