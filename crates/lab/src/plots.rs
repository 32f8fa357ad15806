//! The scenario figure set (PNG), the same for `spfc sim` and `spfc demo`: the x–y plane with
//! the path, every robot's trace and formation snapshots; e_y − e_y,ref and e_ψ against time;
//! v and w against time; the formation error against time; and for scale runs the step
//! (solve) time and formation error against the number of agents.
//!
//! Drawn with plotters' pure-Rust backends; text uses the DejaVu font embedded in
//! `latency_hist` (no system font libraries needed).

use crate::metrics::Trace;
use crate::scenario::Scenario;
use latency_hist::plot::{FAMILY, register_font};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path as FsPath, PathBuf};
use thiserror::Error;

/// One control step of one agent, as the executive's telemetry has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Time (s), on the same clock as the traces.
    pub t: f64,
    /// e_y − e_y,ref (m).
    pub ey: f64,
    /// e_ψ (rad).
    pub epsi: f64,
    /// Commanded v (m/s) and w (rad/s).
    pub v: f64,
    pub w: f64,
    /// Formation error from the consensus law (m): max |(Δs_j − Δs_i) − (s_j − s_i)|.
    pub formation_error: f64,
}

/// One agent's time series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub id: u32,
    pub points: Vec<Point>,
}

/// One point of a scale run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ScalePoint {
    pub agents: usize,
    pub step_p50_us: f64,
    pub step_p99_us: f64,
    pub formation_max_m: f64,
    pub realtime_ratio: f64,
}

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("cannot draw {path}: {why}")]
    Draw { path: PathBuf, why: String },
    #[error("nothing to plot: {0}")]
    Empty(&'static str),
}

const SIZE: (u32, u32) = (1000, 700);
/// matplotlib's tab10, shared with latency-hist's plots.
const PALETTE: [RGBColor; 10] = latency_hist::plot::STAGE_COLORS;
/// Legends only up to this many agents (beyond, colours repeat and a legend is clutter).
const MAX_LEGEND: usize = 12;

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn bounds(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

fn draw_file(
    path: &FsPath,
    f: impl FnOnce(&Area) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<PathBuf, PlotError> {
    register_font();
    let err = |why: String| PlotError::Draw {
        path: path.to_path_buf(),
        why,
    };
    {
        let root = BitMapBackend::new(path, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        f(&root).map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(path.to_path_buf())
}

/// A time-series panel: one line per agent of `get(point)`.
fn panel(
    area: &Area,
    title: &str,
    ylabel: &str,
    series: &[Series],
    get: impl Fn(&Point) -> f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let (t0, t1) = bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.t)));
    let (y0, y1) = bounds(series.iter().flat_map(|s| s.points.iter().map(&get)));
    let mut c = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, y0..y1)?;
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc(ylabel)
        .label_style((FAMILY, 13))
        .draw()?;
    for (i, s) in series.iter().enumerate() {
        let col = colour(i);
        let l = c.draw_series(LineSeries::new(
            s.points
                .iter()
                .map(|p| (p.t, get(p)))
                .filter(|p| p.1.is_finite()),
            col.stroke_width(1),
        ))?;
        if series.len() <= MAX_LEGEND {
            l.label(format!("agent {}", s.id))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col));
        }
    }
    if series.len() <= MAX_LEGEND {
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FAMILY, 12))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

/// Widen the x or the y range so that a metre is as long on both axes of `area`'s plot (its
/// label areas taken off, as [`xy`] and [`write_placement`] lay them out).
/// A chart of the floor at equal scales (a ring is round, a heading true) over the x and y
/// ranges widened by `pad` (m), with its title and axis names.
fn floor_chart<'a, 'b>(
    root: &'a Area<'b>,
    title: &str,
    x_desc: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    pad: f64,
) -> Result<
    ChartContext<
        'a,
        BitMapBackend<'b>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    Box<dyn std::error::Error>,
> {
    let ((x0, x1), (y0, y1)) = equal_scales(root, (x0 - pad, x1 + pad), (y0 - pad, y1 + pad));
    let mut c = ChartBuilder::on(root)
        .caption(title, (FAMILY, 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc("floor y (m)")
        .label_style((FAMILY, 13))
        .draw()?;
    Ok(c)
}

fn equal_scales(
    area: &Area,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> ((f64, f64), (f64, f64)) {
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = (f64::from(w - 90), f64::from(h - 80));
    let (sx, sy) = ((x1 - x0) / pw, (y1 - y0) / ph);
    if sx > sy {
        let (c, half) = ((y0 + y1) / 2.0, sx * ph / 2.0);
        ((x0, x1), (c - half, c + half))
    } else {
        let (c, half) = ((x0 + x1) / 2.0, sy * pw / 2.0);
        ((c - half, c + half), (y0, y1))
    }
}

/// The x–y plane: path (grey), each robot's trace, and formation snapshots (black rings with
/// the robots joined) at a few instants.
fn xy(
    area: &Area,
    scenario: &Scenario,
    traces: &[Trace],
) -> Result<(), Box<dyn std::error::Error>> {
    let path = &scenario.path;
    let n = 400;
    let line: Vec<(f64, f64)> = (0..=n)
        .map(|k| {
            let p = path.pose(path.length() * k as f64 / n as f64);
            (p.x, p.y)
        })
        .collect();
    let all = || {
        line.iter().copied().chain(
            traces
                .iter()
                .flat_map(|t| t.samples.iter().map(|s| (s.x, s.y))),
        )
    };
    let ((x0, x1), (y0, y1)) =
        equal_scales(area, bounds(all().map(|p| p.0)), bounds(all().map(|p| p.1)));
    let mut c = ChartBuilder::on(area)
        .caption(
            format!("{}: path, traces and formation snapshots", scenario.name),
            (FAMILY, 20),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    c.configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FAMILY, 13))
        .draw()?;
    c.draw_series(LineSeries::new(
        line.iter().copied(),
        RGBColor(170, 170, 170).stroke_width(6),
    ))?
    .label("path")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(170, 170, 170)));
    for (i, t) in traces.iter().enumerate() {
        let col = colour(i);
        let l = c.draw_series(LineSeries::new(
            t.samples.iter().map(|s| (s.x, s.y)),
            col.stroke_width(1),
        ))?;
        if traces.len() <= MAX_LEGEND {
            l.label(format!("agent {}", t.id))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col));
        }
    }
    // Snapshots at 5 instants spread over the run.
    let t_end = traces
        .iter()
        .filter_map(|t| t.samples.last().map(|s| s.t))
        .fold(0.0, f64::max);
    for k in 0..5 {
        let at = t_end * (0.05 + 0.9 * k as f64 / 4.0);
        let pts: Vec<(f64, f64)> = traces
            .iter()
            .filter_map(|t| {
                let i = t.samples.partition_point(|s| s.t < at);
                t.samples.get(i.min(t.samples.len().saturating_sub(1)))
            })
            .map(|s| (s.x, s.y))
            .collect();
        c.draw_series(
            pts.iter()
                .map(|&p| Circle::new(p, 4, BLACK.stroke_width(1))),
        )?;
        // Join each robot to the front agent of the snapshot (small formations only).
        if traces.len() <= MAX_LEGEND
            && let Some(&lead) = pts.first()
        {
            c.draw_series(
                pts.iter()
                    .skip(1)
                    .map(|&p| PathElement::new(vec![lead, p], BLACK.mix(0.4))),
            )?;
        }
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FAMILY, 12))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    Ok(())
}

/// Write the figure set into `dir`: `xy.png`, `errors.png` (e_y − e_y,ref and e_ψ),
/// `speeds.png` (v and w) and `formation.png`. Returns the files written.
pub fn write_all(
    dir: &FsPath,
    scenario: &Scenario,
    traces: &[Trace],
    series: &[Series],
) -> Result<Vec<PathBuf>, PlotError> {
    if traces.iter().all(|t| t.samples.is_empty()) {
        return Err(PlotError::Empty("no trace has samples"));
    }
    let mut out = Vec::new();
    out.push(draw_file(&dir.join("xy.png"), |root| {
        xy(root, scenario, traces)?;
        Ok(())
    })?);
    out.push(draw_file(&dir.join("errors.png"), |root| {
        let p = root.split_evenly((2, 1));
        panel(&p[0], "lateral error e_y − e_y,ref", "cm", series, |q| {
            q.ey * 100.0
        })?;
        panel(&p[1], "heading error e_ψ", "deg", series, |q| {
            q.epsi.to_degrees()
        })?;
        Ok(())
    })?);
    out.push(draw_file(&dir.join("speeds.png"), |root| {
        let p = root.split_evenly((2, 1));
        panel(&p[0], "linear speed v", "m/s", series, |q| q.v)?;
        panel(&p[1], "angular speed w", "rad/s", series, |q| q.w)?;
        Ok(())
    })?);
    out.push(draw_file(&dir.join("formation.png"), |root| {
        panel(
            root,
            "formation error (consensus: max over neighbours)",
            "cm",
            series,
            |q| q.formation_error * 100.0,
        )?;
        Ok(())
    })?);
    Ok(out)
}

/// `scale.png`: step (solve) time p50/p99 and the worst formation error against N.
pub fn write_scale(dir: &FsPath, points: &[ScalePoint]) -> Result<PathBuf, PlotError> {
    if points.is_empty() {
        return Err(PlotError::Empty("no scale points"));
    }
    draw_file(&dir.join("scale.png"), |root| {
        let p = root.split_evenly((2, 1));
        let (n0, n1) = bounds(points.iter().map(|q| q.agents as f64));
        let (_, t1) = bounds(points.iter().map(|q| q.step_p99_us));
        let mut c = ChartBuilder::on(&p[0])
            .caption("control step (solve) time per agent", (FAMILY, 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(n0..n1, 0.0..t1)?;
        c.configure_mesh()
            .x_desc("agents")
            .y_desc("µs")
            .label_style((FAMILY, 13))
            .draw()?;
        for (name, col, get) in [
            (
                "p50",
                colour(0),
                (|q: &ScalePoint| q.step_p50_us) as fn(&ScalePoint) -> f64,
            ),
            ("p99", colour(3), |q: &ScalePoint| q.step_p99_us),
        ] {
            c.draw_series(LineSeries::new(
                points.iter().map(|q| (q.agents as f64, get(q))),
                col.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col));
            c.draw_series(
                points
                    .iter()
                    .map(|q| Circle::new((q.agents as f64, get(q)), 4, col.filled())),
            )?;
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .label_font((FAMILY, 12))
            .draw()?;
        let (_, f1) = bounds(points.iter().map(|q| q.formation_max_m * 100.0));
        let mut c = ChartBuilder::on(&p[1])
            .caption("worst formation error after forming", (FAMILY, 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(n0..n1, 0.0..f1)?;
        c.configure_mesh()
            .x_desc("agents")
            .y_desc("cm")
            .label_style((FAMILY, 13))
            .draw()?;
        c.draw_series(LineSeries::new(
            points
                .iter()
                .map(|q| (q.agents as f64, q.formation_max_m * 100.0)),
            colour(2).stroke_width(2),
        ))?;
        c.draw_series(points.iter().map(|q| {
            Circle::new(
                (q.agents as f64, q.formation_max_m * 100.0),
                4,
                colour(2).filled(),
            )
        }))?;
        Ok(())
    })
}

/// One panel of `sweep.png`: a metric's value per seed on each side.
pub struct SweepPanel {
    pub title: String,
    pub unit: String,
    /// (seed, value) per side, in the order of `labels`.
    pub sides: Vec<Vec<(u64, f64)>>,
}

/// `dir/sweep.png`: one panel per metric, every seed's value on each side (points joined seed
/// by seed, so a pair is read vertically).
pub fn write_sweep(
    dir: &FsPath,
    labels: &[String],
    panels: &[SweepPanel],
) -> Result<PathBuf, PlotError> {
    if panels.is_empty() || panels.iter().all(|p| p.sides.iter().all(Vec::is_empty)) {
        return Err(PlotError::Empty("no finished runs"));
    }
    let rows = panels.len().div_ceil(2);
    let file = dir.join("sweep.png");
    register_font();
    let err = |why: String| PlotError::Draw {
        path: file.clone(),
        why,
    };
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root =
            BitMapBackend::new(&file, (SIZE.0 * 3 / 2, 300 * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        for (area, p) in root.split_evenly((rows, 2)).iter().zip(panels) {
            let all = || p.sides.iter().flatten();
            let (s0, s1) = bounds(all().map(|q| q.0 as f64));
            let (y0, y1) = bounds(all().map(|q| q.1));
            let mut c = ChartBuilder::on(area)
                .caption(&p.title, (FAMILY, 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(s0..s1, y0..y1)?;
            c.configure_mesh()
                .x_desc("seed")
                .y_desc(p.unit.as_str())
                .label_style((FAMILY, 12))
                .draw()?;
            for (i, (side, label)) in p.sides.iter().zip(labels).enumerate() {
                let col = colour(i);
                let pts: Vec<(f64, f64)> = side
                    .iter()
                    .map(|q| (q.0 as f64, q.1))
                    .filter(|q| q.1.is_finite())
                    .collect();
                c.draw_series(LineSeries::new(pts.clone(), col.mix(0.4).stroke_width(1)))?;
                c.draw_series(pts.iter().map(|q| Circle::new(*q, 4, col.filled())))?
                    .label(label.as_str())
                    .legend(move |(x, y)| Circle::new((x + 9, y), 4, col.filled()));
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FAMILY, 12))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| err(e.to_string()))?;
    Ok(file)
}

/// One robot's start slot on the placement sheet: floor frame (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotMark {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// `placement.png` of a lab folder: each robot's start slot as a ring of the robot's
/// `footprint` (m) with its heading and id, on the floor frame with Motive's axes named
/// (`axes`, e.g. "x = Motive x, y = −Motive z").
pub fn write_placement(
    file: &FsPath,
    title: &str,
    axes: &str,
    slots: &[SlotMark],
    footprint: f64,
) -> Result<PathBuf, PlotError> {
    if slots.is_empty() {
        return Err(PlotError::Empty("no slot to place"));
    }
    let r = footprint / 2.0;
    draw_file(file, |root| {
        let pad = footprint + 0.3;
        let (x0, x1) = bounds(slots.iter().map(|s| s.x).chain([0.0]));
        let (y0, y1) = bounds(slots.iter().map(|s| s.y).chain([0.0]));
        let x_desc = format!("floor x (m)   [{axes}]");
        let mut c = floor_chart(root, title, &x_desc, (x0, x1), (y0, y1), pad)?;
        // The origin and the floor's axes, 0.5 m long.
        c.draw_series([
            PathElement::new(vec![(0.0, 0.0), (0.5, 0.0)], RED.stroke_width(2)),
            PathElement::new(vec![(0.0, 0.0), (0.0, 0.5)], GREEN.stroke_width(2)),
        ])?;
        for (i, s) in slots.iter().enumerate() {
            let col = colour(i);
            let ring: Vec<(f64, f64)> = (0..=48)
                .map(|k| {
                    let a = std::f64::consts::TAU * f64::from(k) / 48.0;
                    (s.x + r * a.cos(), s.y + r * a.sin())
                })
                .collect();
            c.draw_series([PathElement::new(ring, col.stroke_width(2))])?;
            let tip = (s.x + r * s.theta.cos(), s.y + r * s.theta.sin());
            c.draw_series([PathElement::new(vec![(s.x, s.y), tip], col.stroke_width(3))])?;
            // The id beside the ring, behind the heading; coordinates are in the table.
            let back = s.theta + std::f64::consts::PI;
            c.draw_series([Text::new(
                s.id.to_string(),
                (s.x + 1.3 * r * back.cos(), s.y + 1.3 * r * back.sin()),
                (FAMILY, 16),
            )])?;
        }
        Ok(())
    })
}

/// `spfc identify`'s plot: the robot's measured floor path (black) and the identified model's
/// (red, re-anchored on the measured pose every second, as the fit compares them).
pub fn write_identify(
    file: &FsPath,
    title: &str,
    measured: &[(f64, f64)],
    predicted: &[(f64, f64)],
) -> Result<PathBuf, PlotError> {
    if measured.is_empty() {
        return Err(PlotError::Empty("no pose to plot"));
    }
    draw_file(file, |root| {
        let pad = 0.1;
        let (x0, x1) = bounds(measured.iter().chain(predicted).map(|p| p.0));
        let (y0, y1) = bounds(measured.iter().chain(predicted).map(|p| p.1));
        let mut c = floor_chart(root, title, "floor x (m)", (x0, x1), (y0, y1), pad)?;
        c.draw_series([PathElement::new(measured.to_vec(), BLACK.stroke_width(2))])?
            .label("Motive")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
        c.draw_series(predicted.iter().map(|p| Circle::new(*p, 1, RED.filled())))?
            .label("identified model")
            .legend(|(x, y)| Circle::new((x + 8, y), 3, RED.filled()));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FAMILY, 13))
            .draw()?;
        Ok(())
    })
}
