//! The figures of a run (`--plot DIR`), each written as PNG and SVG with plotters:
//!
//! - `map`: top-down, the route, the obstacles, every aircraft's track and the formation at
//!   intervals, fitted to the flight at one scale; below it an enlarged panel of the closest
//!   approach between two aircraft and of each obstacle pass (`crate::map_layout`), framed
//!   and lettered on the map; labels placed so that none overlaps another;
//! - `altitude`: every aircraft's altitude and the route's against time;
//! - `formation_error`: each wingman's distance from its slot against time;
//! - `separation`: the smallest distance between two aircraft and the smallest obstacle
//!   clearance against time, with their limits, each minimum marked with the pair (or the
//!   aircraft and the obstacle) and when;
//! - `mpc_solve_time`: each MPC cycle's compute time against time, with the MPC period;
//! - `loop_times`: a histogram of execution time per loop, its deadline marked.
//!
//! The numbers come from the run's recording (its bounded [`crate::metrics::Series`] and MPC
//! tally); this module only draws. Text is set in DejaVu Sans, built into the binary, so a machine without fonts draws
//! the same PNGs.

use crate::map_layout::{LabelBox, MapLayout, Placer, Side, Zoom};
use crate::metrics::{self, Encounters, Series};
use crate::recording::Recording;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use shared::samples::{ExecutionBuckets, LoopKind, LoopStatsSample};
use shared::scenario::Scenario;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why the figures could not be written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The directory could not be made.
    #[error("cannot create the plot directory {path}: {source}")]
    Dir {
        /// The directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A figure could not be drawn or written.
    #[error("cannot draw {path}: {detail}")]
    Draw {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
}

/// One loop's execution times, for the `loop_times` figure.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopTimes {
    /// What the loop is (`sim_proc`, `autopilot_proc x3`, ...).
    pub name: String,
    /// Its relative deadline (ns).
    pub deadline_ns: u64,
    /// Its cycles' execution times.
    pub buckets: ExecutionBuckets,
    /// Cycles that missed the deadline.
    pub misses: u64,
}

/// The loops of a process-stack run, one per process kind (the instances of a kind and the
/// incarnations of a restarted process summed), in sim, autopilot, MPC order.
pub fn loop_times_of_stack(loops: &[(String, LoopStatsSample)]) -> Vec<LoopTimes> {
    [LoopKind::Sim, LoopKind::Autopilot, LoopKind::Mpc]
        .into_iter()
        .filter_map(|kind| {
            let of_kind: Vec<&LoopStatsSample> = loops
                .iter()
                .map(|(_, s)| s)
                .filter(|s| s.kind == kind as u32)
                .collect();
            let first = of_kind.first()?;
            let mut buckets = ExecutionBuckets::default();
            for s in &of_kind {
                buckets.add(&s.execution_buckets);
            }
            let instances: std::collections::BTreeSet<u32> =
                of_kind.iter().map(|s| s.instance).collect();
            let process = match kind {
                LoopKind::Sim => "sim_proc",
                LoopKind::Autopilot => "autopilot_proc",
                LoopKind::Mpc => "mpc_proc",
            };
            Some(LoopTimes {
                name: match instances.len() {
                    1 => process.to_string(),
                    k => format!("{process} x{k}"),
                },
                deadline_ns: first.deadline_ns,
                buckets,
                misses: of_kind.iter().map(|s| s.deadline_misses).sum(),
            })
        })
        .collect()
}

/// The loops of an in-process run: each aircraft's autopilot period (its autopilot step and
/// physics steps) against the autopilot period, and each MPC cycle against the MPC period.
pub fn loop_times_in_process(scenario: &Scenario, recording: &Recording) -> Vec<LoopTimes> {
    let period_ns = (scenario.rates.autopilot_period_s * 1e9).round() as u64;
    let mut vehicle = ExecutionBuckets::default();
    for v in recording.vehicle_period_ns.iter_recorded() {
        let b = ExecutionBuckets::bucket(v.value_iterated_to());
        vehicle.counts[b] += v.count_at_value();
    }
    let over = recording
        .vehicle_period_ns
        .count_between(period_ns + 1, u64::MAX);
    let mpc_ns = (scenario.rates.mpc_period_s * 1e9).round() as u64;
    let mut mpc = ExecutionBuckets::default();
    for v in recording.mpc.cycle_ns.iter_recorded() {
        let b = ExecutionBuckets::bucket(v.value_iterated_to());
        mpc.counts[b] += v.count_at_value();
    }
    let mpc_over = recording.mpc.over_period;
    vec![
        LoopTimes {
            name: "aircraft period (autopilot + physics)".into(),
            deadline_ns: period_ns,
            buckets: vehicle,
            misses: over,
        },
        LoopTimes {
            name: "MPC cycle".into(),
            deadline_ns: mpc_ns,
            buckets: mpc,
            misses: mpc_over,
        },
    ]
}

/// Writes a run's figures into `dir`: a process-stack run's loops from its processes'
/// heartbeats (`stack_loops`), an in-process run's from its recording. `clock` is the run's
/// (`realtime`, `lockstep` or `inprocess`). Returns the files written.
pub fn write_run(
    dir: &Path,
    scenario: &Scenario,
    recording: &Recording,
    stack_loops: Option<&[(String, LoopStatsSample)]>,
    clock: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    let (loop_times, run) = match stack_loops {
        Some(loops) => (
            loop_times_of_stack(loops),
            format!("process stack, clock {clock}"),
        ),
        None => (
            loop_times_in_process(scenario, recording),
            "in process".to_string(),
        ),
    };
    write_all(dir, scenario, recording, &loop_times, &run)
}

/// The figures' file stems, in the order they are written.
pub const FIGURES: [&str; 6] = [
    "map",
    "altitude",
    "formation_error",
    "separation",
    "mpc_solve_time",
    "loop_times",
];

/// What the figures draw, computed once for both formats.
struct Figures<'a> {
    scenario: &'a Scenario,
    title: String,
    series: Series,
    /// Per aircraft: (east, north) every row (m).
    tracks: Vec<Vec<(f64, f64)>>,
    /// The formation at intervals: time and every aircraft's (east, north).
    snapshots: Vec<(f64, Vec<(f64, f64)>)>,
    /// The route's (east, north) every second.
    route: Vec<(f64, f64)>,
    /// MPC cycles: time (s) and compute time (ms).
    mpc_ms: Vec<(f64, f64)>,
    loops: &'a [LoopTimes],
    /// Spells in which a link between two aircraft was down (s), merged over the links.
    link_down_s: Vec<(f64, f64)>,
    /// Where and when the flight came closest.
    encounters: Encounters,
    /// The map's enlarged panels.
    zooms: Vec<Zoom>,
}

/// The map's plotting area's width (pixels), in a figure 1200 wide.
const MAP_PLOT_WIDTH_PX: f64 = 1090.0;

/// The most the map stretches its thin axis to fill the figure (a long thin flight): beyond,
/// the margins stay empty.
const MAP_STRETCH_MAX: f64 = 2.0;

/// The map's caption, axis labels and margins (pixels of height).
const MAP_FRAME_PX: f64 = 140.0;

/// The row of enlarged panels under the map (pixels of height).
const ZOOM_ROW_PX: f64 = 400.0;

/// Panel `k`'s letter: A, B, ...
fn zoom_letter(k: usize) -> String {
    char::from(b'A' + (k % 26) as u8).to_string()
}

/// Where the map of a run puts its labels and which panels it enlarges: the map drawn as
/// `--plot` draws it, into memory.
pub fn map_layout(
    scenario: &Scenario,
    recording: &Recording,
    run: &str,
) -> Result<MapLayout, PlotError> {
    register_font();
    let figures = Figures::new(scenario, recording, &[], run);
    let (w, h) = figures.map_size();
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
    let fail = |e: Box<dyn std::error::Error>| PlotError::Draw {
        path: "map (in memory)".into(),
        detail: e.to_string(),
    };
    root.fill(&WHITE).map_err(|e| fail(Box::new(e)))?;
    figures.map(&root).map_err(fail)
}

/// Writes every figure into `dir` (made if missing) as PNG and SVG; returns the files written.
/// `run` says what flew, for the titles (`stack, clock realtime`, say).
pub fn write_all(
    dir: &Path,
    scenario: &Scenario,
    recording: &Recording,
    loops: &[LoopTimes],
    run: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    prepare(dir)?;
    let figures = Figures::new(scenario, recording, loops, run);
    let mut written = Vec::new();
    for stem in FIGURES {
        write_formats(dir, stem, figures.size(stem), &figures, &mut written)?;
    }
    Ok(written)
}

/// A figure that draws on either backend.
trait Drawing {
    fn draw_on<DB: DrawingBackend>(&self, stem: &str, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static;
}

impl Drawing for Figures<'_> {
    fn draw_on<DB: DrawingBackend>(&self, stem: &str, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        self.draw(stem, root)
    }
}

/// Writes figure `stem` of `drawing` into `dir` as PNG and SVG of `size`, adding the files to
/// `written`.
fn write_formats(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    drawing: &impl Drawing,
    written: &mut Vec<PathBuf>,
) -> Result<(), PlotError> {
    for ext in ["png", "svg"] {
        let path = dir.join(format!("{stem}.{ext}"));
        let drawn = if ext == "png" {
            drawing.draw_on(stem, &BitMapBackend::new(&path, size).into_drawing_area())
        } else {
            drawing.draw_on(stem, &SVGBackend::new(&path, size).into_drawing_area())
        };
        drawn.map_err(|e| PlotError::Draw {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        written.push(path);
    }
    Ok(())
}

/// Draws a link sweep of `scenario` into `dir` as `sweep.png` and `sweep.svg`: the smallest
/// separation and the formation error against the latency, a line per loss. Returns the files.
pub fn write_sweep(
    dir: &Path,
    scenario: &Scenario,
    points: &[crate::sweep::SweepPoint],
) -> Result<Vec<PathBuf>, PlotError> {
    prepare(dir)?;
    let mut written = Vec::new();
    let sweep = SweepFigure { scenario, points };
    write_formats(dir, "sweep", (1200, 500), &sweep, &mut written)?;
    Ok(written)
}

struct SweepFigure<'a> {
    scenario: &'a Scenario,
    points: &'a [crate::sweep::SweepPoint],
}

impl Drawing for SweepFigure<'_> {
    fn draw_on<DB: DrawingBackend>(&self, _: &str, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        draw_sweep(root, self.scenario, self.points)
    }
}

fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    scenario: &Scenario,
    points: &[crate::sweep::SweepPoint],
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    let mut losses: Vec<crate::sweep::Loss> = Vec::new();
    for p in points {
        if !losses.contains(&p.loss) {
            losses.push(p.loss);
        }
    }
    let latency_ms = extent(points.iter().map(|p| p.latency_s * 1e3), (0.0, 1.0));
    let x = latency_ms.0..latency_ms.1.max(latency_ms.0 + 1.0);
    let d_min = scenario.mpc.d_min_m;
    type Pick = fn(&crate::sweep::SweepPoint) -> f64;
    let panels_of: [(&str, &str, Pick, Option<f64>); 2] = [
        (
            "smallest separation",
            "separation (m)",
            |p| p.min_separation_m,
            Some(d_min),
        ),
        (
            "formation error, rms",
            "formation error (m)",
            |p| p.formation_error_rms_m,
            None,
        ),
    ];
    for (panel, (what, unit, pick, line)) in panels.iter().zip(panels_of) {
        let (_, hi) = extent(points.iter().map(pick), (0.0, 1.0));
        let top = (hi.max(line.unwrap_or(0.0)) * 1.15).max(1.0);
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{}, decentralized: {what}", scenario.name),
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x.clone(), 0.0..top)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("link latency (ms)")
            .y_desc(unit)
            .draw()?;
        for (k, loss) in losses.iter().enumerate() {
            let series: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.loss == *loss)
                .map(|p| (p.latency_s * 1e3, pick(p)))
                .collect();
            let c = color(k);
            chart
                .draw_series(LineSeries::new(series.clone(), c.stroke_width(2)))?
                .label(format!("loss {}", loss.label()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart.draw_series(series.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        }
        if let Some(v) = line {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x.start, v), (x.end, v)],
                    8,
                    5,
                    RED.stroke_width(2),
                ))?
                .label(format!("d_min {v} m"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        legend_at(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    root.present()?;
    Ok(())
}

/// Makes `dir` if it is missing, and the figures' font ready.
fn prepare(dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Dir {
        path: dir.display().to_string(),
        source,
    })?;
    register_font();
    Ok(())
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid font: registering it cannot fail.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

type Drawn = Result<(), Box<dyn std::error::Error>>;

/// The ten colours of matplotlib's `tab10`, which aircraft (and series) take in turn, here and
/// in the log's 3-D scene.
pub const TAB10: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// The colour of aircraft (or series) `i`.
fn color(i: usize) -> RGBColor {
    let (r, g, b) = TAB10[i % TAB10.len()];
    RGBColor(r, g, b)
}

fn aircraft_label(i: usize) -> String {
    if i == 0 {
        "aircraft 0 (leader)".to_string()
    } else {
        format!("aircraft {i}")
    }
}

/// The smallest and largest of `values` (finite ones only), or `fallback` if there are none.
fn extent(values: impl IntoIterator<Item = f64>, fallback: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo <= hi { (lo, hi) } else { fallback }
}

/// `(lo, hi)` widened by `fraction` of its span on both sides, and to at least `min_span`.
fn padded((lo, hi): (f64, f64), fraction: f64, min_span: f64) -> (f64, f64) {
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo) * (1.0 + 2.0 * fraction)).max(0.5 * min_span);
    (mid - half, mid + half)
}

/// A roomy interval between formation snapshots: about eight over the run, a round number.
fn snapshot_interval_s(duration_s: f64) -> f64 {
    let raw = duration_s / 8.0;
    [
        1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0,
    ]
    .into_iter()
    .find(|&s| s >= raw)
    .unwrap_or(600.0)
}

impl<'a> Figures<'a> {
    fn new(
        scenario: &'a Scenario,
        recording: &Recording,
        loops: &'a [LoopTimes],
        run: &str,
    ) -> Self {
        let series = recording.series().clone();
        let n = scenario.vehicles.len();
        let tracks = (0..n)
            .map(|i| {
                series.east_m[i]
                    .iter()
                    .zip(&series.north_m[i])
                    .map(|(&e, &n)| (e, n))
                    .collect()
            })
            .collect();
        let end_s = recording.ticks() as f64 * recording.sample_period_s;
        let interval = snapshot_interval_s(end_s);
        // Each snapshot at the series' row nearest its time.
        let snapshots = (0..)
            .map(|k| k as f64 * interval)
            .take_while(|&t| t < end_s)
            .filter_map(|t| {
                let k = series
                    .time_s
                    .partition_point(|&s| s < t)
                    .min(series.len().checked_sub(1)?);
                let k = match k.checked_sub(1) {
                    Some(j) if (series.time_s[j] - t).abs() < (series.time_s[k] - t).abs() => j,
                    _ => k,
                };
                Some((
                    t,
                    (0..n)
                        .map(|i| (series.east_m[i][k], series.north_m[i][k]))
                        .collect(),
                ))
            })
            .collect();
        let route = (0..=end_s.ceil() as usize)
            .map(|t| {
                let p = scenario.route.at_time(t as f64).position_ned_m;
                (p.y, p.x)
            })
            .collect();
        let mpc_ms = recording.mpc.compute_ms.clone();
        let encounters = recording.encounters().clone();
        let zooms = crate::map_layout::zooms(scenario, &encounters);
        Self {
            scenario,
            title: format!("{} ({run})", scenario.name),
            series,
            tracks,
            snapshots,
            route,
            mpc_ms,
            loops,
            link_down_s: recording
                .exchange
                .as_ref()
                .map(|x| x.down_spells())
                .unwrap_or_default(),
            encounters,
            zooms,
        }
    }

    fn size(&self, stem: &str) -> (u32, u32) {
        match stem {
            "map" => self.map_size(),
            "separation" => (1200, 800),
            "loop_times" => (1200, 60 + 300 * self.loops.len().max(1) as u32),
            _ => (1200, 600),
        }
    }

    fn end_s(&self) -> f64 {
        self.series.time_s.last().copied().unwrap_or(0.0).max(1.0)
    }

    fn draw<DB: DrawingBackend>(&self, stem: &str, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        match stem {
            "map" => {
                self.map(root)?;
            }
            "altitude" => self.altitude(root)?,
            "formation_error" => self.formation_error(root)?,
            "separation" => self.separation(root)?,
            "mpc_solve_time" => self.mpc_solve_time(root)?,
            _ => self.loop_times(root)?,
        }
        root.present()?;
        Ok(())
    }

    /// The map's extent (east, north; m): the flight, the route and the obstacles, padded.
    fn map_extent(&self) -> ((f64, f64), (f64, f64)) {
        let end_s = self.end_s();
        let obstacle_points = self.scenario.obstacles.iter().flat_map(|o| {
            [0.0, end_s].into_iter().flat_map(move |t| {
                let c = o.center_at(t);
                [
                    (c.y - o.radius_m, c.x - o.radius_m),
                    (c.y + o.radius_m, c.x + o.radius_m),
                ]
            })
        });
        let all: Vec<(f64, f64)> = self
            .tracks
            .iter()
            .flatten()
            .chain(&self.route)
            .copied()
            .chain(obstacle_points)
            .collect();
        let east = padded(
            extent(all.iter().map(|p| p.0), (-100.0, 100.0)),
            0.05,
            200.0,
        );
        let north = padded(
            extent(all.iter().map(|p| p.1), (-100.0, 100.0)),
            0.05,
            200.0,
        );
        (east, north)
    }

    /// The map's plotting area (pixels) for the map's extent: as wide as the figure allows, as
    /// high as the flight's shape asks at one scale for both axes, within bounds.
    fn map_plot_px((east, north): ((f64, f64), (f64, f64))) -> (f64, f64) {
        let w = MAP_PLOT_WIDTH_PX;
        let h = (w * (north.1 - north.0) / (east.1 - east.0)).clamp(320.0, 1100.0);
        (w, h)
    }

    /// The map figure's size: the map fitted to the flight, and the row of enlarged panels.
    fn map_size(&self) -> (u32, u32) {
        let (_, h) = Self::map_plot_px(self.map_extent());
        let zooms = if self.zooms.is_empty() {
            0.0
        } else {
            ZOOM_ROW_PX
        };
        (1200, (h + MAP_FRAME_PX + zooms).round() as u32)
    }

    /// Draws the map: the whole flight at one scale, fitted to it, and below it an enlarged
    /// panel of each moment [`crate::map_layout::zooms`] picks, framed and lettered on the map.
    /// Returns where its labels went and its panels.
    fn map<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<MapLayout, Box<dyn std::error::Error>>
    where
        DB::ErrorType: 'static,
    {
        let end_s = self.end_s();
        let (east, north) = self.map_extent();
        // Fitted to the flight: at one scale where the figure's shape allows, else the thin
        // axis stretched, at most MAP_STRETCH_MAX times, and said so.
        let (pw, ph) = Self::map_plot_px((east, north));
        let aspect = pw / ph;
        let (w, h) = (east.1 - east.0, north.1 - north.0);
        let (east, north, stretch) = if w / h < aspect {
            let span = (h * aspect / MAP_STRETCH_MAX).max(w);
            (padded(east, 0.0, span), north, ("east", h * aspect / span))
        } else {
            let span = (w / aspect / MAP_STRETCH_MAX).max(h);
            (east, padded(north, 0.0, span), ("north", w / aspect / span))
        };
        let stretched = if stretch.1 > 1.05 {
            format!(", {} stretched {:.1}x", stretch.0, stretch.1)
        } else {
            String::new()
        };
        let (main, below) = if self.zooms.is_empty() {
            (root.clone(), None)
        } else {
            let (_, total_h) = root.dim_in_pixel();
            let (a, b) = root.split_vertically(total_h - ZOOM_ROW_PX as u32);
            (a, Some(b))
        };
        let mut chart = ChartBuilder::on(&main)
            .caption(
                format!(
                    "{}: top view, formation every {:.0} s{stretched}",
                    self.title,
                    snapshot_interval_s(end_s)
                ),
                ("sans-serif", 24),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(east.0..east.1, north.0..north.1)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("east (m)")
            .y_desc("north (m)")
            .light_line_style(WHITE)
            .draw()?;
        self.draw_obstacles(&mut chart, end_s, None)?;
        chart
            .draw_series(DashedLineSeries::new(
                self.route.iter().copied(),
                10,
                6,
                BLACK.stroke_width(1),
            ))?
            .label("route")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        for (i, track) in self.tracks.iter().enumerate() {
            let c = color(i);
            chart
                .draw_series(LineSeries::new(track.iter().copied(), c.stroke_width(2)))?
                .label(aircraft_label(i))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        for (_, row) in &self.snapshots {
            if let Some(&leader) = row.first() {
                for &p in row.iter().skip(1) {
                    chart.draw_series(LineSeries::new([leader, p], BLACK.mix(0.5)))?;
                }
            }
            chart.draw_series(
                row.iter()
                    .enumerate()
                    .map(|(i, &p)| Circle::new(p, 4, color(i).filled())),
            )?;
        }
        // Each enlarged panel's frame on the map, lettered.
        for z in &self.zooms {
            let (e, n) = z.center_en_m;
            let r = z.half_m;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(e - r, n - r), (e + r, n + r)],
                RED.stroke_width(2),
            )))?;
        }
        // The legend's corner is kept clear of labels.
        let (x0, y0) = chart.backend_coord(&(east.0, north.1));
        let (x1, y1) = chart.backend_coord(&(east.1, north.0));
        let mut placer = Placer::new((x0, y0, x1, y1));
        let legend_rows = 2 + self.tracks.len() as i32;
        placer.reserve(LabelBox {
            text: "legend".into(),
            x0,
            y0,
            x1: x0 + 330,
            y1: y0 + 10 + 22 * legend_rows,
        });
        let px_to_data = |(x, y): (i32, i32)| -> (f64, f64) {
            (
                east.0 + (x - x0) as f64 / (x1 - x0) as f64 * (east.1 - east.0),
                north.1 - (y - y0) as f64 / (y1 - y0) as f64 * (north.1 - north.0),
            )
        };
        let label = |chart: &mut Chart<'_, DB>,
                     placer: &mut Placer,
                     texts: &[String],
                     (at, side): ((f64, f64), Side),
                     size: i32|
         -> Result<bool, Box<dyn std::error::Error>> {
            let anchor = chart.backend_coord(&at);
            for text in texts {
                let (w, h) =
                    main.estimate_text_size(text, &("sans-serif", size).into_text_style(&main))?;
                if let Some(corner) =
                    placer.place_preferring(text, anchor, (w as i32, h as i32), side)
                {
                    chart.draw_series(std::iter::once(Text::new(
                        text.clone(),
                        px_to_data(corner),
                        ("sans-serif", size),
                    )))?;
                    return Ok(true);
                }
            }
            Ok(false)
        };
        // The panels' letters first, then the obstacles' names (in full, or their number where
        // the full name has no room), then the snapshots' times where there is room.
        for (k, z) in self.zooms.iter().enumerate() {
            let (e, n) = z.center_en_m;
            let letter = zoom_letter(k);
            label(
                &mut chart,
                &mut placer,
                &[letter],
                ((e + z.half_m, n + z.half_m), Side::Right),
                18,
            )?;
        }
        for (k, o) in self.scenario.obstacles.iter().enumerate() {
            let c = o.center_at(0.0);
            let top = o
                .top_altitude_m
                .map_or_else(String::new, |t| format!(", top {t:.0} m"));
            let drift = if o.velocity_ne_mps.norm() > 0.0 {
                format!(", drifting to {end_s:.0} s")
            } else {
                String::new()
            };
            label(
                &mut chart,
                &mut placer,
                &[format!("obstacle {k}{top}{drift}"), format!("{k}")],
                ((c.y, c.x + o.radius_m), Side::Above),
                15,
            )?;
        }
        for (t, row) in &self.snapshots {
            if let Some(&leader) = row.first() {
                label(
                    &mut chart,
                    &mut placer,
                    &[format!("{t:.0} s")],
                    (leader, Side::Right),
                    14,
                )?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
        let mut labels: Vec<LabelBox> = placer.boxes().to_vec();
        if let Some(below) = below {
            let panels = below.split_evenly((1, self.zooms.len()));
            for (k, (z, panel)) in self.zooms.iter().zip(&panels).enumerate() {
                labels.extend(self.zoom_panel(panel, k, z)?);
            }
        }
        Ok(MapLayout {
            labels,
            zooms: self.zooms.clone(),
        })
    }

    /// The obstacles, filled, with their margins dashed: a drifting one where it began, faint,
    /// and where it ended; or, `at` a moment, where each was then.
    fn draw_obstacles<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        end_s: f64,
        at: Option<f64>,
    ) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        for (k, o) in self.scenario.obstacles.iter().enumerate() {
            let circle = |t: f64, r: f64| -> Vec<(f64, f64)> {
                let c = o.center_at(t);
                (0..=64)
                    .map(|j| {
                        let a = j as f64 / 64.0 * std::f64::consts::TAU;
                        (c.y + r * a.sin(), c.x + r * a.cos())
                    })
                    .collect()
            };
            let drifts = o.velocity_ne_mps.norm() > 0.0;
            let times: Vec<f64> = match at {
                Some(t) => vec![t],
                None if drifts => vec![0.0, end_s],
                None => vec![0.0],
            };
            for (j, &t) in times.iter().enumerate() {
                let fill = if j == 0 && times.len() > 1 {
                    0.15
                } else {
                    0.35
                };
                let s = chart.draw_series(std::iter::once(Polygon::new(
                    circle(t, o.radius_m),
                    BLACK.mix(fill).filled(),
                )))?;
                if k == 0 && j == 0 {
                    s.label("obstacle (with its margin dashed)")
                        .legend(|(x, y)| {
                            Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLACK.mix(0.35).filled())
                        });
                }
                chart.draw_series(DashedLineSeries::new(
                    circle(t, o.radius_m + self.scenario.mpc.obstacle_margin_m),
                    6,
                    4,
                    BLACK.mix(0.6).stroke_width(1),
                ))?;
            }
        }
        Ok(())
    }

    /// Enlarged panel `k`: the tracks of the 20 s around its moment at one scale, the
    /// obstacles, where every aircraft was at the moment; for the closest approach, the line
    /// between the pair. Returns its labels' boxes.
    fn zoom_panel<DB: DrawingBackend>(
        &self,
        panel: &DrawingArea<DB, Shift>,
        k: usize,
        z: &Zoom,
    ) -> Result<Vec<LabelBox>, Box<dyn std::error::Error>>
    where
        DB::ErrorType: 'static,
    {
        let (e, n) = z.center_en_m;
        let r = z.half_m;
        let (pw, ph) = panel.dim_in_pixel();
        // The panel's plotting area is about (pw - 75) x (ph - 95): one scale for both axes.
        let aspect = (pw as f64 - 75.0) / (ph as f64 - 95.0);
        let (east, north) = if aspect >= 1.0 {
            ((e - r * aspect, e + r * aspect), (n - r, n + r))
        } else {
            ((e - r, e + r), (n - r / aspect, n + r / aspect))
        };
        // Its title, a line for each thing it shows, left-aligned over it.
        let mut boxes = Vec::new();
        let (bx, by) = panel.get_base_pixel();
        for (j, line) in z.lines.iter().enumerate() {
            let text = if j == 0 {
                format!("{}: {line}", zoom_letter(k))
            } else {
                line.clone()
            };
            let font = ("sans-serif", 14).into_text_style(panel);
            let (w, h) = panel.estimate_text_size(&text, &font)?;
            let (x, y) = (10, 6 + 18 * j as i32);
            panel.draw(&Text::new(text.clone(), (x, y), font))?;
            boxes.push(LabelBox {
                text,
                x0: bx + x,
                y0: by + y,
                x1: bx + x + w as i32,
                y1: by + y + h as i32,
            });
        }
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .margin_top(14 + 18 * z.lines.len() as u32)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(east.0..east.1, north.0..north.1)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 12))
            .x_labels(4)
            .y_labels(4)
            .light_line_style(WHITE)
            .draw()?;
        self.draw_obstacles(&mut chart, self.end_s(), Some(z.time_s))?;
        let s = &self.series;
        let window = |t: f64| (t - z.time_s).abs() <= 10.0;
        let at = s
            .time_s
            .partition_point(|&t| t < z.time_s)
            .min(s.len().saturating_sub(1));
        let inside =
            |p: &(f64, f64)| p.0 >= east.0 && p.0 <= east.1 && p.1 >= north.0 && p.1 <= north.1;
        for (i, track) in self.tracks.iter().enumerate() {
            let points: Vec<(f64, f64)> = track
                .iter()
                .zip(&s.time_s)
                .filter(|(p, t)| window(**t) && inside(p))
                .map(|(p, _)| *p)
                .collect();
            chart.draw_series(LineSeries::new(points, color(i).stroke_width(2)))?;
            if let Some(&p) = track.get(at) {
                chart.draw_series(std::iter::once(Circle::new(p, 5, color(i).filled())))?;
            }
        }
        let mut placer = {
            let (x0, y0) = chart.backend_coord(&(east.0, north.1));
            let (x1, y1) = chart.backend_coord(&(east.1, north.0));
            Placer::new((x0, y0, x1, y1))
        };
        if let Some((a, b)) = z.pair
            && let (Some(&pa), Some(&pb)) = (self.tracks[a].get(at), self.tracks[b].get(at))
        {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![pa, pb],
                BLACK.stroke_width(1),
            )))?;
            let text = format!("{:.1} m", z.distance_m);
            let anchor = chart.backend_coord(&z.center_en_m);
            let (w, h) =
                panel.estimate_text_size(&text, &("sans-serif", 13).into_text_style(panel))?;
            if let Some(corner) = placer.place(&text, anchor, (w as i32, h as i32)) {
                let (ox, oy) = panel.get_base_pixel();
                panel.draw(&Text::new(
                    text,
                    (corner.0 - ox, corner.1 - oy),
                    ("sans-serif", 13),
                ))?;
            }
        }
        boxes.extend(placer.boxes().iter().cloned());
        Ok(boxes)
    }

    fn altitude<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let s = &self.series;
        let y = padded(
            extent(
                s.altitude_m
                    .iter()
                    .flatten()
                    .chain(&s.route_altitude_m)
                    .copied(),
                (90.0, 110.0),
            ),
            0.1,
            10.0,
        );
        let mut chart = ChartBuilder::on(root)
            .caption(format!("{}: altitude", self.title), ("sans-serif", 24))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..self.end_s(), y.0..y.1)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("time (s)")
            .y_desc("altitude (m)")
            .draw()?;
        chart
            .draw_series(DashedLineSeries::new(
                s.time_s
                    .iter()
                    .copied()
                    .zip(s.route_altitude_m.iter().copied()),
                10,
                6,
                BLACK.stroke_width(1),
            ))?
            .label("route")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        for (i, alt) in s.altitude_m.iter().enumerate() {
            let c = color(i);
            chart
                .draw_series(LineSeries::new(
                    s.time_s.iter().copied().zip(alt.iter().copied()),
                    c.stroke_width(2),
                ))?
                .label(aircraft_label(i))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        legend(&mut chart)
    }

    fn formation_error<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let s = &self.series;
        let top = extent(s.formation_error_m.iter().flatten().copied(), (0.0, 1.0)).1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "{}: formation error (the first {:.0} s, shaded, are settling)",
                    self.title,
                    metrics::WINDOW_S
                ),
                ("sans-serif", 24),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..self.end_s(), 0.0..(top * 1.1).max(1.0))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("time (s)")
            .y_desc("distance from slot (m)")
            .draw()?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (metrics::WINDOW_S.min(self.end_s()), top * 1.1)],
            BLACK.mix(0.06).filled(),
        )))?;
        if s.formation_error_m.is_empty() {
            chart.draw_series(std::iter::once(Text::new(
                "one aircraft: no formation",
                (0.4 * self.end_s(), 0.5),
                ("sans-serif", 20),
            )))?;
            return Ok(());
        }
        for (w, e) in s.formation_error_m.iter().enumerate() {
            let c = color(w + 1);
            chart
                .draw_series(LineSeries::new(
                    s.time_s.iter().copied().zip(e.iter().copied()),
                    c.stroke_width(2),
                ))?
                .label(format!("aircraft {} (wingman)", w + 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        legend(&mut chart)
    }

    fn separation<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let s = &self.series;
        let panels = root.split_evenly((2, 1));
        let d_min = self.scenario.mpc.d_min_m;
        let collision = Scenario::COLLISION_DISTANCE_M;
        let end = self.end_s();
        // Separations far beyond the limit say nothing: the axis stops at the data or at
        // 20 d_min, whichever is lower (what is above is drawn at the top).
        let (lowest, highest) = extent(s.min_separation_m.iter().copied(), (0.0, d_min));
        let cap = (highest * 1.1).min(20.0 * d_min).max(2.0 * d_min);
        let who = self.encounters.closest.map_or_else(String::new, |c| {
            format!(
                ": aircraft {} and {} at {:.1} s",
                c.aircraft, c.other, c.time_s
            )
        });
        let mut chart = ChartBuilder::on(&panels[0])
            .caption(
                format!(
                    "{}: smallest distance between two aircraft (lowest {:.1} m{who})",
                    self.title, lowest
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..end, 0.0..cap)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("time (s)")
            .y_desc("separation (m)")
            .draw()?;
        // The spells a link was down, shaded under the curve.
        let shade = RGBColor(255, 190, 120).mix(0.45);
        let spells = self
            .link_down_s
            .iter()
            .map(|&(a, b)| Rectangle::new([(a.min(end), 0.0), (b.min(end), cap)], shade.filled()));
        let drawn = chart.draw_series(spells)?;
        if !self.link_down_s.is_empty() {
            drawn
                .label(format!(
                    "a link down ({}+ plans dropped in a row)",
                    crate::exchange_record::DOWN_SPELL_MIN
                ))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 20, y + 6)], shade.filled())
                });
        }
        for segment in finite_segments(&s.time_s, &s.min_separation_m, cap) {
            chart.draw_series(LineSeries::new(segment, color(0).stroke_width(2)))?;
        }
        if let Some(c) = self.encounters.closest {
            minimum(
                &mut chart,
                (c.time_s, c.distance_m.min(cap)),
                format!(
                    "aircraft {} and {}: {:.1} m at {:.1} s",
                    c.aircraft, c.other, c.distance_m, c.time_s
                ),
                end,
            )?;
        }
        limit(
            &mut chart,
            end,
            d_min,
            RED,
            &format!("d_min {d_min} m (the MPC's constraint)"),
        )?;
        limit(
            &mut chart,
            end,
            collision,
            BLACK,
            &format!("collision {collision} m"),
        )?;
        legend(&mut chart)?;

        if self.scenario.obstacles.is_empty() {
            panels[1].draw(&Text::new(
                "no obstacles in this scenario",
                (480, 150),
                ("sans-serif", 22),
            ))?;
            return Ok(());
        }
        let margin = self.scenario.mpc.obstacle_margin_m;
        let lowest = extent(s.min_obstacle_clearance_m.iter().copied(), (0.0, margin)).0;
        let cap = (6.0 * margin).max(100.0);
        let floor = lowest.min(0.0) - 0.1 * cap;
        let pass = self.encounters.closest_pass();
        let mut chart = ChartBuilder::on(&panels[1])
            .caption(
                format!(
                    "smallest clearance from an obstacle's surface (lowest {lowest:.1} m{}; \
                     gaps: above every obstacle)",
                    pass.map_or_else(String::new, |p| format!(
                        ": aircraft {} at obstacle {}, {:.1} s",
                        p.aircraft, p.other, p.time_s
                    ))
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..end, floor..cap)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("time (s)")
            .y_desc("clearance (m)")
            .draw()?;
        for segment in finite_segments(&s.time_s, &s.min_obstacle_clearance_m, cap) {
            chart.draw_series(LineSeries::new(segment, color(2).stroke_width(2)))?;
        }
        // The closest pass of all, named.
        if let Some(p) = pass {
            minimum(
                &mut chart,
                (p.time_s, p.distance_m.min(cap)),
                format!(
                    "aircraft {} at obstacle {}: {:.1} m at {:.1} s",
                    p.aircraft, p.other, p.distance_m, p.time_s
                ),
                end,
            )?;
        }
        limit(
            &mut chart,
            end,
            margin,
            RED,
            &format!("margin {margin} m (the MPC's keep-out)"),
        )?;
        limit(&mut chart, end, 0.0, BLACK, "surface")?;
        legend(&mut chart)
    }

    fn mpc_solve_time<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let period_ms = self.scenario.rates.mpc_period_s * 1e3;
        let top = extent(self.mpc_ms.iter().map(|p| p.1), (0.0, 1.0)).1;
        let mut sorted: Vec<f64> = self.mpc_ms.iter().map(|p| p.1).collect();
        sorted.sort_by(f64::total_cmp);
        let p = |q: f64| {
            sorted
                .get(((sorted.len() as f64 * q).ceil() as usize).saturating_sub(1))
                .copied()
                .unwrap_or(0.0)
        };
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "{}: MPC cycle compute time ({} cycles, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms)",
                    self.title,
                    sorted.len(),
                    p(0.5),
                    p(0.99),
                    top
                ),
                ("sans-serif", 22),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..self.end_s(), 0.0..(top.max(period_ms) * 1.1))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .x_desc("time (s)")
            .y_desc("compute time (ms)")
            .draw()?;
        let c = color(0);
        chart
            .draw_series(
                self.mpc_ms
                    .iter()
                    .map(|&(t, ms)| Circle::new((t, ms), 2, c.filled())),
            )?
            .label("one MPC cycle (its QP solves and commands)")
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
        limit(
            &mut chart,
            self.end_s(),
            period_ms,
            RED,
            &format!("MPC period {period_ms:.0} ms (the deadline)"),
        )?;
        legend(&mut chart)
    }

    fn loop_times<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let (title, body) = root.split_vertically(50);
        title.draw(&Text::new(
            format!("{}: execution time per loop, deadline in red", self.title),
            (20, 15),
            ("sans-serif", 24),
        ))?;
        if self.loops.is_empty() {
            return Ok(());
        }
        let panels = body.split_evenly((self.loops.len(), 1));
        for (k, (lp, panel)) in self.loops.iter().zip(&panels).enumerate() {
            let used: Vec<(f64, f64, u64)> = lp
                .buckets
                .counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(b, &c)| {
                    let (lo, hi) = ExecutionBuckets::bounds_ns(b);
                    // The first bucket also holds everything shorter: drawn from 0.5 us.
                    let lo = if b == 0 { 500 } else { lo };
                    (lo as f64 * 1e-3, hi as f64 * 1e-3, c)
                })
                .collect();
            let deadline_us = lp.deadline_ns as f64 * 1e-3;
            let x_lo = used.first().map_or(1.0, |u| u.0).min(deadline_us) / 1.5;
            let x_hi = used.last().map_or(1.0, |u| u.1).max(deadline_us) * 1.5;
            let most = used.iter().map(|u| u.2).max().unwrap_or(1) as f64;
            let total = lp.buckets.total();
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!(
                        "{}: {} cycles, {} past the deadline of {}",
                        lp.name,
                        total,
                        lp.misses,
                        human_us(deadline_us)
                    ),
                    ("sans-serif", 20),
                )
                .margin(12)
                .x_label_area_size(45)
                .y_label_area_size(70)
                .build_cartesian_2d((x_lo..x_hi).log_scale(), (0.5..most * 2.0).log_scale())?;
            chart
                .configure_mesh()
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 16))
                .x_desc("execution time")
                .y_desc("cycles")
                .x_labels(8)
                .x_label_formatter(&|v| human_us(*v))
                .y_label_formatter(&|v| format!("{v:.0}"))
                .draw()?;
            let c = color(k);
            chart.draw_series(used.iter().map(|&(lo, hi, count)| {
                Rectangle::new([(lo, 0.5), (hi, count as f64)], c.mix(0.8).filled())
            }))?;
            chart.draw_series(LineSeries::new(
                [(deadline_us, 0.5), (deadline_us, most * 2.0)],
                RED.stroke_width(2),
            ))?;
        }
        Ok(())
    }
}

/// `1.5 ms`, `5 ms`, `250 us`, `0.5 us`.
fn human_us(us: f64) -> String {
    let short = |v: f64| {
        let text = format!("{v:.1}");
        text.strip_suffix(".0").map_or(text.clone(), str::to_string)
    };
    if us >= 1000.0 {
        format!("{} ms", short(us / 1000.0))
    } else {
        format!("{} us", short(us))
    }
}

/// The runs of `(t, v)` with `v` finite, `v` clamped to `cap`: the pieces of a line with gaps.
fn finite_segments(time_s: &[f64], values: &[f64], cap: f64) -> Vec<Vec<(f64, f64)>> {
    let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&t, &v) in time_s.iter().zip(values) {
        if v.is_finite() {
            segments
                .last_mut()
                .expect("never empty")
                .push((t, v.min(cap)));
        } else if !segments.last().is_some_and(Vec::is_empty) {
            segments.push(Vec::new());
        }
    }
    segments.retain(|s| !s.is_empty());
    segments
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A labelled horizontal line at `value` across the chart.
fn limit<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    end_s: f64,
    value: f64,
    c: RGBColor,
    label: &str,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, value), (end_s, value)],
            8,
            5,
            c.stroke_width(2),
        ))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    Ok(())
}

/// A minimum marked on a chart: a ring at `at` and what it was, beside it (on the side of the
/// chart with room).
fn minimum<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    at: (f64, f64),
    text: String,
    end_s: f64,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    chart.draw_series(std::iter::once(Circle::new(at, 7, BLACK.stroke_width(2))))?;
    let right = at.0 < 0.6 * end_s;
    let style =
        ("sans-serif", 15)
            .into_font()
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(
                if right {
                    plotters::style::text_anchor::HPos::Left
                } else {
                    plotters::style::text_anchor::HPos::Right
                },
                plotters::style::text_anchor::VPos::Bottom,
            ));
    let (x, y) = chart.backend_coord(&at);
    let dx = if right { 10 } else { -10 };
    let area = chart.plotting_area().strip_coord_spec();
    let (bx, by) = area.get_base_pixel();
    area.draw(&Text::new(text, (x + dx - bx, y - 8 - by), style))?;
    Ok(())
}

fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Drawn
where
    DB::ErrorType: 'static,
{
    legend_at(chart, SeriesLabelPosition::UpperRight)
}

fn legend_at<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    position: SeriesLabelPosition,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_break_at_infinite_values_and_clamp_to_the_cap() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        let v = [1.0, f64::INFINITY, 5.0, 50.0, f64::INFINITY];
        assert_eq!(
            finite_segments(&t, &v, 10.0),
            vec![vec![(0.0, 1.0)], vec![(2.0, 5.0), (3.0, 10.0)]]
        );
    }

    #[test]
    fn the_stack_loops_are_summed_per_kind() {
        let stats = |kind: LoopKind, instance: u32, ns: u64, misses: u64| {
            let mut s = LoopStatsSample {
                kind: kind as u32,
                instance,
                deadline_ns: 5_000_000,
                deadline_misses: misses,
                ..LoopStatsSample::default()
            };
            s.execution_buckets.record(ns);
            (format!("{kind:?} {instance}"), s)
        };
        let loops = [
            stats(LoopKind::Sim, 0, 100_000, 1),
            stats(LoopKind::Autopilot, 0, 20_000, 0),
            stats(LoopKind::Autopilot, 1, 20_000, 2),
            // A restarted autopilot's second incarnation: the same instance.
            stats(LoopKind::Autopilot, 1, 40_000, 0),
            stats(LoopKind::Mpc, 0, 9_000_000, 0),
        ];
        let t = loop_times_of_stack(&loops);
        let names: Vec<&str> = t.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["sim_proc", "autopilot_proc x2", "mpc_proc"]);
        assert_eq!((t[1].buckets.total(), t[1].misses), (3, 2));
        assert_eq!(t[2].deadline_ns, 5_000_000);
    }

    #[test]
    fn durations_read_in_the_unit_that_suits_them() {
        assert_eq!(human_us(5000.0), "5 ms");
        assert_eq!(human_us(1500.0), "1.5 ms");
        assert_eq!(human_us(250.0), "250 us");
        assert_eq!(human_us(0.5), "0.5 us");
    }

    #[test]
    fn snapshots_are_a_round_interval_about_an_eighth_of_the_run() {
        assert_eq!(snapshot_interval_s(240.0), 30.0);
        assert_eq!(snapshot_interval_s(60.0), 10.0);
        assert_eq!(snapshot_interval_s(3.0), 1.0);
    }
}
