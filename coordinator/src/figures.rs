//! The figures every `coordfield run` writes (PNG and SVG), drawn from the run's trace
//! ([`world::trace::Trace`], the one record both modes produce):
//!
//! - `map`: the city (roads, parks, buildings, traffic lights with their aspects), the
//!   pedestrians, vehicles, UAVs by type and the live tasks at the busiest moment;
//! - `phi`: the task potential φ of DESIGN.md §3 over the map at that moment (geodesic
//!   distances, zero inside buildings, computed by `uav_agent::field::phi_geodesic`), with its
//!   hotspots (local maxima) marked;
//! - `trajectories`: every UAV's path with its start and end, and every task where it was
//!   released (tracking tasks with the path of their target).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use citymap::city::City;
use citymap::geom::v2;
use citymap::grid::DistanceField;
use citymap::scenario::Scenario;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use world::trace::{CityGeometry, LIGHT_DARK, SceneFrame, TaskEvent, TaskSample, Trace};

use crate::charts::{FAMILY, Figure, draw_err, save_png_svg};

/// Width and height (pixels) of the run figures.
pub const FIGURE_SIZE: (u32, u32) = (1240, 1000);

/// The stems of the run figures in the output folder (`<stem>.png`, `<stem>.svg`).
pub const FIGURE_STEMS: [&str; 3] = ["map", "phi", "trajectories"];

const TITLE_H: u32 = 64;
const X_LABEL_H: u32 = 50;
const Y_LABEL_W: u32 = 70;
const MARGIN: u32 = 12;

pub(crate) const PATROL_UAV: RGBColor = RGBColor(31, 119, 180);
pub(crate) const TRACKING_UAV: RGBColor = RGBColor(214, 39, 40);
const GROUND: RGBColor = RGBColor(246, 244, 238);
const ROAD: RGBColor = RGBColor(214, 214, 214);
const PARK: RGBColor = RGBColor(196, 228, 182);
const BUILDING: RGBColor = RGBColor(128, 128, 140);
const PEDESTRIAN: RGBColor = RGBColor(150, 70, 170);
const VEHICLE: RGBColor = RGBColor(20, 20, 20);
const TASK_PATROL: RGBColor = RGBColor(0, 118, 118);
const TASK_TRACKING: RGBColor = RGBColor(255, 127, 14);
const TASK_INSPECTION: RGBColor = RGBColor(148, 103, 189);
const ASPECT: [RGBColor; 3] = [RGBColor(30, 170, 60), RGBColor(240, 190, 0), RGBColor(220, 30, 30)];

/// The city the trace was recorded in, regenerated from its resolved scenario (checked
/// against the recorded geometry).
pub fn city_of(trace: &Trace) -> Result<City> {
    let sc = Scenario::parse(&trace.header.scenario_toml).context("the trace's scenario does not parse")?;
    let city = City::generate(&sc.city, sc.seed);
    if city.buildings.len() != trace.header.city.buildings.len() {
        anyhow::bail!(
            "the trace's city has {} buildings, this build generates {} from its scenario",
            trace.header.city.buildings.len(),
            city.buildings.len()
        );
    }
    Ok(city)
}

/// φ sampled at the centres of a regular grid over the map (row-major, `iy * nx + ix`).
#[derive(Clone, Debug)]
pub struct PhiGrid {
    pub nx: usize,
    pub ny: usize,
    /// Cell edge (m).
    pub cell: f64,
    pub values: Vec<f64>,
}

impl PhiGrid {
    /// The largest value (0 for an empty field).
    pub fn max(&self) -> f64 {
        self.values.iter().copied().fold(0.0, f64::max)
    }

    /// Local maxima (8-neighbourhood) of at least `min_share` of the maximum, strongest first,
    /// at least `min_gap` metres apart, at most `k`: `(x, y, φ)`.
    pub fn hotspots(&self, k: usize, min_share: f64, min_gap: f64) -> Vec<(f64, f64, f64)> {
        let max = self.max();
        if max <= 0.0 {
            return Vec::new();
        }
        let at = |ix: i64, iy: i64| {
            if ix < 0 || iy < 0 || ix >= self.nx as i64 || iy >= self.ny as i64 {
                0.0
            } else {
                self.values[iy as usize * self.nx + ix as usize]
            }
        };
        let mut peaks = Vec::new();
        for iy in 0..self.ny as i64 {
            for ix in 0..self.nx as i64 {
                let v = at(ix, iy);
                if v < min_share * max {
                    continue;
                }
                let is_peak = (-1..=1).all(|dy| (-1..=1).all(|dx| (dx == 0 && dy == 0) || at(ix + dx, iy + dy) <= v));
                if is_peak {
                    peaks.push(((ix as f64 + 0.5) * self.cell, (iy as f64 + 0.5) * self.cell, v));
                }
            }
        }
        peaks.sort_by(|a, b| b.2.total_cmp(&a.2));
        let mut kept: Vec<(f64, f64, f64)> = Vec::new();
        for p in peaks {
            if kept.len() < k && kept.iter().all(|q| (q.0 - p.0).hypot(q.1 - p.1) >= min_gap) {
                kept.push(p);
            }
        }
        kept
    }
}

/// Computes φ for sets of live tasks, keeping each fixed task's distance field.
#[derive(Debug)]
pub struct PhiSampler<'a> {
    city: &'a City,
    /// Distance fields by task id and anchor cell.
    fields: HashMap<(u32, (usize, usize)), DistanceField>,
}

impl<'a> PhiSampler<'a> {
    pub fn new(city: &'a City) -> Self {
        Self { city, fields: HashMap::new() }
    }

    /// φ(x) = Σ_j w_j exp(−d_j(x)²/2σ_j²) over `tasks` (d_j through free space, 0 inside
    /// buildings), at the centres of cells of `step` grid cells.
    pub fn sample(&mut self, tasks: &[TaskSample], step: usize) -> PhiGrid {
        let grid = &self.city.grid;
        let step = step.max(1);
        let mut keys = Vec::with_capacity(tasks.len());
        for t in tasks {
            let p = v2(f64::from(t.pos[0]), f64::from(t.pos[1]));
            let Some(cell) = grid.cell_of(p) else { continue };
            let key = (t.id, cell);
            self.fields.entry(key).or_insert_with(|| DistanceField::compute(grid, p));
            keys.push((key, t));
        }
        // Moving targets leave stale fields behind: keep only the current ones.
        let live: std::collections::HashSet<_> = keys.iter().map(|(k, _)| *k).collect();
        self.fields.retain(|k, _| live.contains(k));
        let sources: Vec<(&DistanceField, f64, f64)> = keys
            .iter()
            .filter_map(|(k, t)| Some((self.fields.get(k)?, f64::from(t.urgency), f64::from(t.sigma).max(1.0))))
            .collect();
        let (nx, ny) = (grid.nx.div_ceil(step), grid.ny.div_ceil(step));
        let cell = grid.cell * step as f64;
        let mut values = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                let x = v2((ix as f64 + 0.5) * cell, (iy as f64 + 0.5) * cell);
                values.push(uav_agent::field::phi_geodesic(self.city, x, &sources));
            }
        }
        PhiGrid { nx, ny, cell, values }
    }
}

/// Write the three run figures (PNG and SVG) of `trace` into `out`; returns the paths.
pub fn write_run_figures(out: &Path, trace: &Trace) -> Result<Vec<PathBuf>> {
    let city = city_of(trace)?;
    crate::interrupt::check()?;
    let scene = trace.busiest_scene().or(trace.scenes.last()).context("the trace has no scene frame")?;
    let phi = PhiSampler::new(&city).sample(&scene.tasks, 1);
    let [map, heat, traj] = FIGURE_STEMS.map(|stem| out.join(stem));
    let mut paths = Vec::new();
    paths.extend(save_png_svg(&MapFigure { trace, scene }, &map, FIGURE_SIZE)?);
    paths.extend(save_png_svg(&PhiFigure { trace, scene, phi: &phi }, &heat, FIGURE_SIZE)?);
    paths.extend(save_png_svg(&TrajectoryFigure { trace }, &traj, FIGURE_SIZE)?);
    Ok(paths)
}

type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The title, a square map chart with axes in metres, and the legend area on the right.
fn layout<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    size_m: f64,
    title: &str,
    subtitle: &str,
) -> Result<(MapChart<'a, DB>, DrawingArea<DB, Shift>)> {
    root.fill(&WHITE).map_err(draw_err)?;
    let (w, h) = root.dim_in_pixel();
    let (title_area, body) = root.split_vertically(TITLE_H);
    let centre = Pos::new(HPos::Center, VPos::Center);
    title_area
        .draw(&Text::new(title.to_owned(), (w as i32 / 2, 22), (FAMILY, 24).into_font().color(&BLACK).pos(centre)))
        .map_err(draw_err)?;
    title_area
        .draw(&Text::new(
            subtitle.to_owned(),
            (w as i32 / 2, 48),
            (FAMILY, 16).into_font().color(&RGBColor(70, 70, 70)).pos(centre),
        ))
        .map_err(draw_err)?;
    // A square plot: its side is the height left, the legend takes the rest of the width.
    let side = h - TITLE_H - X_LABEL_H - 2 * MARGIN;
    let map_w = (side + Y_LABEL_W + 2 * MARGIN).min(w);
    let (map_area, legend) = body.split_horizontally(map_w);
    let s = size_m.max(1.0);
    let mut chart = ChartBuilder::on(&map_area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_H)
        .y_label_area_size(Y_LABEL_W)
        .build_cartesian_2d(0f64..s, 0f64..s)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m, east)")
        .y_desc("y (m, north)")
        .x_labels(11)
        .y_labels(11)
        .x_label_formatter(&|v: &f64| format!("{v:.0}"))
        .y_label_formatter(&|v: &f64| format!("{v:.0}"))
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .draw()
        .map_err(draw_err)?;
    Ok((chart, legend))
}

/// Pixels per metre of the chart.
fn px_per_m<DB: DrawingBackend>(chart: &MapChart<'_, DB>, size_m: f64) -> f64 {
    let (a, _) = chart.backend_coord(&(0.0, 0.0));
    let (b, _) = chart.backend_coord(&(size_m, 0.0));
    f64::from(b - a) / size_m.max(1.0)
}

/// How strongly the city is drawn.
#[derive(Clone, Copy, PartialEq)]
enum CityStyle {
    /// Full colours (the map).
    Full,
    /// Faded, as a backdrop for other data.
    Faded,
}

fn rect_of(r: &[f32; 4]) -> [(f64, f64); 2] {
    [(f64::from(r[0]), f64::from(r[1])), (f64::from(r[2]), f64::from(r[3]))]
}

fn draw_city<DB: DrawingBackend>(chart: &mut MapChart<'_, DB>, g: &CityGeometry, style: CityStyle) -> Result<()> {
    let s = f64::from(g.size_m);
    let faded = |c: RGBColor| if style == CityStyle::Full { c.to_rgba() } else { c.mix(0.45) };
    chart.draw_series(std::iter::once(Rectangle::new([(0.0, 0.0), (s, s)], GROUND.filled()))).map_err(draw_err)?;
    chart.draw_series(g.parks.iter().map(|r| Rectangle::new(rect_of(r), faded(PARK).filled()))).map_err(draw_err)?;
    chart
        .draw_series(g.roads.iter().map(|&(ns, c, w)| {
            let (c, hw) = (f64::from(c), f64::from(w) / 2.0);
            let r = if ns { [(c - hw, 0.0), (c + hw, s)] } else { [(0.0, c - hw), (s, c + hw)] };
            Rectangle::new(r, faded(ROAD).filled())
        }))
        .map_err(draw_err)?;
    chart
        .draw_series(g.buildings.iter().map(|r| Rectangle::new(rect_of(r), faded(BUILDING).filled())))
        .map_err(draw_err)?;
    Ok(())
}

fn task_colour(kind: u8) -> RGBColor {
    match kind {
        ipc_types::task_kind::PATROL => TASK_PATROL,
        ipc_types::task_kind::TRACKING => TASK_TRACKING,
        _ => TASK_INSPECTION,
    }
}

fn uav_colour(kind: u8) -> RGBColor {
    if kind == ipc_types::uav_kind::PATROL { PATROL_UAV } else { TRACKING_UAV }
}

/// A task marker: a ring of its service radius for patrol areas, a cross for tracking, a
/// square for inspection.
fn draw_task<DB: DrawingBackend>(
    chart: &mut MapChart<'_, DB>,
    kind: u8,
    pos: [f32; 2],
    radius: f32,
    ppm: f64,
) -> Result<()> {
    let (x, y) = (f64::from(pos[0]), f64::from(pos[1]));
    let c = task_colour(kind);
    match kind {
        ipc_types::task_kind::PATROL => {
            // A dashed ring of the area's radius (in map metres: it is clipped at the map edge).
            let r = f64::from(radius).max(4.0 / ppm.max(1e-9));
            let arc = |a0: f64, a1: f64| -> Vec<(f64, f64)> {
                (0..=4)
                    .map(|k| a0 + (a1 - a0) * f64::from(k) / 4.0)
                    .map(|a| (x + r * a.cos(), y + r * a.sin()))
                    .collect()
            };
            let dash = std::f64::consts::TAU / 72.0;
            chart
                .draw_series(
                    (0..72).step_by(2).map(|k| {
                        PathElement::new(arc(f64::from(k) * dash, f64::from(k + 1) * dash), c.stroke_width(2))
                    }),
                )
                .map_err(draw_err)?;
            chart.plotting_area().draw(&Cross::new((x, y), 5, c.stroke_width(2))).map_err(draw_err)?;
        }
        ipc_types::task_kind::TRACKING => {
            chart.plotting_area().draw(&Cross::new((x, y), 8, c.stroke_width(3))).map_err(draw_err)?;
        }
        _ => {
            chart
                .plotting_area()
                .draw(&(EmptyElement::at((x, y)) + Rectangle::new([(-7, -7), (7, 7)], c.stroke_width(3))))
                .map_err(draw_err)?;
        }
    }
    Ok(())
}

/// One legend entry: what to draw as the swatch.
enum Swatch {
    Fill(RGBAColor),
    Dot(RGBColor, i32),
    Ring(RGBColor),
    Cross(RGBColor),
    Square(RGBColor),
    Block(RGBColor),
    Triangle(RGBColor),
    Line(RGBColor),
    Pair(RGBColor, RGBColor),
    Heading,
}

fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, top: i32, items: &[(Swatch, String)]) -> Result<i32> {
    let mut y = top;
    let (sx, tx) = (22, 46);
    for (swatch, label) in items {
        let c = (sx, y + 8);
        match swatch {
            Swatch::Heading => {
                y += 8;
                area.draw(&Text::new(label.clone(), (10, y), (FAMILY, 17).into_font().color(&BLACK)))
                    .map_err(draw_err)?;
                y += 26;
                continue;
            }
            Swatch::Fill(col) => {
                area.draw(&Rectangle::new([(sx - 9, y), (sx + 9, y + 16)], col.filled())).map_err(draw_err)?
            }
            Swatch::Dot(col, r) => area.draw(&Circle::new(c, *r, col.filled())).map_err(draw_err)?,
            Swatch::Ring(col) => area.draw(&Circle::new(c, 8, col.stroke_width(2))).map_err(draw_err)?,
            Swatch::Cross(col) => area.draw(&Cross::new(c, 7, col.stroke_width(3))).map_err(draw_err)?,
            Swatch::Square(col) => area
                .draw(&Rectangle::new([(sx - 6, y + 2), (sx + 6, y + 14)], col.stroke_width(3)))
                .map_err(draw_err)?,
            Swatch::Block(col) => {
                area.draw(&Rectangle::new([(sx - 4, y + 4), (sx + 4, y + 12)], col.filled())).map_err(draw_err)?
            }
            Swatch::Triangle(col) => area.draw(&TriangleMarker::new(c, 8, col.filled())).map_err(draw_err)?,
            Swatch::Line(col) => area
                .draw(&PathElement::new(vec![(sx - 12, y + 8), (sx + 12, y + 8)], col.stroke_width(3)))
                .map_err(draw_err)?,
            Swatch::Pair(a, b) => {
                area.draw(&Circle::new((sx - 5, y + 8), 5, a.filled())).map_err(draw_err)?;
                area.draw(&Circle::new((sx + 6, y + 8), 5, b.filled())).map_err(draw_err)?;
            }
        }
        area.draw(&Text::new(label.clone(), (tx, y), (FAMILY, 15).into_font().color(&BLACK))).map_err(draw_err)?;
        y += 26;
    }
    Ok(y)
}

fn city_legend(style: CityStyle) -> Vec<(Swatch, String)> {
    let f = |c: RGBColor| if style == CityStyle::Full { c.to_rgba() } else { c.mix(0.45) };
    vec![
        (Swatch::Heading, "City".to_owned()),
        (Swatch::Fill(f(BUILDING)), "building".to_owned()),
        (Swatch::Fill(f(ROAD)), "road".to_owned()),
        (Swatch::Fill(f(PARK)), "park".to_owned()),
    ]
}

fn task_legend() -> Vec<(Swatch, String)> {
    vec![
        (Swatch::Heading, "Tasks".to_owned()),
        (Swatch::Ring(TASK_PATROL), "patrol area".to_owned()),
        (Swatch::Cross(TASK_TRACKING), "tracking".to_owned()),
        (Swatch::Square(TASK_INSPECTION), "inspection".to_owned()),
    ]
}

fn subtitle(trace: &Trace, what: &str) -> String {
    let h = &trace.header;
    format!(
        "scenario {} · algorithm {} · seed {} · {} UAVs · {}",
        h.scenario,
        h.algorithm,
        h.seed,
        h.uav_kinds.len(),
        what
    )
}

fn uav_counts(trace: &Trace) -> (usize, usize) {
    let p = trace.header.uav_kinds.iter().filter(|k| **k == ipc_types::uav_kind::PATROL).count();
    (p, trace.header.uav_kinds.len() - p)
}

/// The city map at one scene.
struct MapFigure<'a> {
    trace: &'a Trace,
    scene: &'a SceneFrame,
}

impl Figure for MapFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let (trace, scene) = (self.trace, self.scene);
        let g = &trace.header.city;
        let size = f64::from(g.size_m);
        let what = format!("t = {:.0} s ({} live tasks)", scene.t, scene.tasks.len());
        let (mut chart, legend) = layout(root, size, "City map", &subtitle(trace, &what))?;
        let ppm = px_per_m(&chart, size);
        draw_city(&mut chart, g, CityStyle::Full)?;
        for t in &scene.tasks {
            draw_task(&mut chart, t.kind, t.pos, t.radius, ppm)?;
        }
        let pt = |p: &[f32; 2]| (f64::from(p[0]), f64::from(p[1]));
        chart
            .draw_series(scene.pedestrians.iter().map(|p| Circle::new(pt(p), 2, PEDESTRIAN.filled())))
            .map_err(draw_err)?;
        chart
            .draw_series(
                scene
                    .vehicles
                    .iter()
                    .map(|p| EmptyElement::at(pt(p)) + Rectangle::new([(-3, -3), (3, 3)], VEHICLE.filled())),
            )
            .map_err(draw_err)?;
        // Each light: the north–south aspect above-left, the east–west one below-right.
        for (pos, code) in g.lights.iter().zip(&scene.lights) {
            let at = pt(pos);
            if *code == LIGHT_DARK {
                chart.plotting_area().draw(&Circle::new(at, 5, BLACK.filled())).map_err(draw_err)?;
                continue;
            }
            let (ns, ew) = (usize::from(code / 3).min(2), usize::from(code % 3).min(2));
            let area = chart.plotting_area();
            area.draw(&(EmptyElement::at(at) + Circle::new((-3, -3), 3, ASPECT[ns].filled()))).map_err(draw_err)?;
            area.draw(&(EmptyElement::at(at) + Circle::new((3, 3), 3, ASPECT[ew].filled()))).map_err(draw_err)?;
        }
        // UAVs at this tick: sensing radius, heading, marker by type.
        if let Some(frame) = trace.tick_at(scene.tick) {
            for (i, u) in frame.uavs.iter().enumerate() {
                let kind = trace.header.uav_kinds.get(i).copied().unwrap_or(0);
                let c = uav_colour(kind);
                let at = pt(&u.pos);
                let r = f64::from(trace.header.uav_sensing_m.get(i).copied().unwrap_or(0.0));
                let area = chart.plotting_area();
                area.draw(&Circle::new(at, (r * ppm).round() as i32, c.mix(0.10).filled())).map_err(draw_err)?;
                area.draw(&Circle::new(at, (r * ppm).round() as i32, c.mix(0.5).stroke_width(1))).map_err(draw_err)?;
                let head = (at.0 + f64::from(u.vel[0]) * 2.0, at.1 + f64::from(u.vel[1]) * 2.0);
                area.draw(&PathElement::new(vec![at, head], c.stroke_width(2))).map_err(draw_err)?;
                if kind == ipc_types::uav_kind::PATROL {
                    area.draw(&TriangleMarker::new(at, 12, WHITE.filled())).map_err(draw_err)?;
                    area.draw(&TriangleMarker::new(at, 9, c.filled())).map_err(draw_err)?;
                } else {
                    area.draw(&Circle::new(at, 8, WHITE.filled())).map_err(draw_err)?;
                    area.draw(&Circle::new(at, 6, c.filled())).map_err(draw_err)?;
                }
            }
        }
        let (np, nt) = uav_counts(trace);
        let mut items = vec![
            (Swatch::Heading, "UAVs".to_owned()),
            (Swatch::Triangle(PATROL_UAV), format!("patrol UAV ({np})")),
            (Swatch::Dot(TRACKING_UAV, 7), format!("tracking UAV ({nt})")),
            (Swatch::Ring(RGBColor(120, 120, 120)), "sensing radius".to_owned()),
            (Swatch::Line(RGBColor(60, 60, 60)), "velocity (2 s ahead)".to_owned()),
            (Swatch::Heading, "Traffic".to_owned()),
            (Swatch::Block(VEHICLE), format!("vehicle ({})", scene.vehicles.len())),
            (Swatch::Dot(PEDESTRIAN, 3), format!("pedestrian ({})", scene.pedestrians.len())),
            (Swatch::Pair(ASPECT[0], ASPECT[2]), "light: N–S, E–W aspect".to_owned()),
            (Swatch::Dot(BLACK, 5), "light out (fault)".to_owned()),
        ];
        items.extend(task_legend());
        items.extend(city_legend(CityStyle::Full));
        draw_legend(&legend, 10, &items)?;
        Ok(())
    }
}

/// A perceptually ordered colour map (viridis, 9 control points), `v` in [0, 1].
pub fn viridis(v: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (v.floor() as usize).min(STOPS.len() - 2);
    let f = v - i as f64;
    let lerp = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// The φ heatmap at one scene.
struct PhiFigure<'a> {
    trace: &'a Trace,
    scene: &'a SceneFrame,
    phi: &'a PhiGrid,
}

impl Figure for PhiFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let (trace, scene, phi) = (self.trace, self.scene, self.phi);
        let g = &trace.header.city;
        let size = f64::from(g.size_m);
        let what = format!("t = {:.0} s, the moment with the most live tasks ({})", scene.t, scene.tasks.len());
        let (mut chart, legend) = layout(root, size, "Task potential φ(x, y)", &subtitle(trace, &what))?;
        let ppm = px_per_m(&chart, size);
        let max = phi.max();
        chart
            .draw_series(std::iter::once(Rectangle::new([(0.0, 0.0), (size, size)], viridis(0.0).filled())))
            .map_err(draw_err)?;
        // Runs of equal colour along each row (64 levels) keep the SVG small.
        const LEVELS: f64 = 64.0;
        let level = |v: f64| if max > 0.0 { (v / max * LEVELS).floor().min(LEVELS - 1.0) } else { 0.0 };
        let mut cells = Vec::new();
        for iy in 0..phi.ny {
            let mut ix = 0;
            while ix < phi.nx {
                let l = level(phi.values[iy * phi.nx + ix]);
                let mut end = ix + 1;
                while end < phi.nx && level(phi.values[iy * phi.nx + end]) == l {
                    end += 1;
                }
                if l > 0.0 {
                    let (x0, x1) = (ix as f64 * phi.cell, (end as f64 * phi.cell).min(size));
                    let (y0, y1) = (iy as f64 * phi.cell, ((iy + 1) as f64 * phi.cell).min(size));
                    cells.push(Rectangle::new([(x0, y0), (x1, y1)], viridis((l + 0.5) / LEVELS).filled()));
                }
                ix = end;
            }
        }
        chart.draw_series(cells).map_err(draw_err)?;
        // Buildings are outside φ's domain.
        chart
            .draw_series(g.buildings.iter().map(|r| Rectangle::new(rect_of(r), RGBColor(90, 90, 96).filled())))
            .map_err(draw_err)?;
        for t in &scene.tasks {
            draw_task(&mut chart, t.kind, t.pos, t.radius, ppm)?;
        }
        let hotspots = phi.hotspots(6, 0.3, 120.0);
        for (k, (x, y, v)) in hotspots.iter().enumerate() {
            let area = chart.plotting_area();
            area.draw(&Circle::new((*x, *y), 13, WHITE.stroke_width(3))).map_err(draw_err)?;
            area.draw(&Circle::new((*x, *y), 13, BLACK.stroke_width(1))).map_err(draw_err)?;
            let label = format!("H{} φ={:.2}", k + 1, v);
            let w = 9 * label.chars().count() as i32;
            area.draw(
                &(EmptyElement::at((*x, *y))
                    + Rectangle::new([(14, -30), (18 + w, -10)], WHITE.mix(0.85).filled())
                    + Text::new(label, (17, -28), (FAMILY, 15).into_font().color(&BLACK))),
            )
            .map_err(draw_err)?;
        }
        // The colour bar.
        let (bx, by, bw, bh) = (24, 44, 26, 320);
        legend
            .draw(&Text::new("φ (urgency-weighted)".to_owned(), (10, 12), (FAMILY, 17).into_font().color(&BLACK)))
            .map_err(draw_err)?;
        for k in 0..bh {
            let v = 1.0 - f64::from(k) / f64::from(bh - 1);
            legend
                .draw(&Rectangle::new([(bx, by + k), (bx + bw, by + k + 1)], viridis(v).filled()))
                .map_err(draw_err)?;
        }
        legend.draw(&Rectangle::new([(bx, by), (bx + bw, by + bh)], BLACK.stroke_width(1))).map_err(draw_err)?;
        for k in 0..=4 {
            let y = by + (bh - 1) * (4 - k) / 4;
            let v = max * f64::from(k) / 4.0;
            legend
                .draw(&PathElement::new(vec![(bx + bw, y), (bx + bw + 6, y)], BLACK.stroke_width(1)))
                .map_err(draw_err)?;
            legend
                .draw(&Text::new(
                    format!("{v:.2}"),
                    (bx + bw + 10, y),
                    (FAMILY, 14).into_font().color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
                ))
                .map_err(draw_err)?;
        }
        let mut items = vec![
            (Swatch::Ring(BLACK), format!("hotspot Hk: local max ≥ 30% ({})", hotspots.len())),
            (Swatch::Fill(RGBColor(90, 90, 96).to_rgba()), "building (φ = 0)".to_owned()),
        ];
        items.extend(task_legend());
        let y = draw_legend(&legend, by + bh + 20, &items)?;
        let notes =
            ["φ = Σ_j w_j(t) exp(−d_j²/2σ_j²),", "d_j: distance through free", "space (10 m grid), w_j: urgency"];
        for (k, n) in notes.iter().enumerate() {
            legend
                .draw(&Text::new((*n).to_owned(), (10, y + 14 + 20 * k as i32), (FAMILY, 14).into_font().color(&BLACK)))
                .map_err(draw_err)?;
        }
        Ok(())
    }
}

/// Two families of colours: blues and greens for patrol UAVs, reds and oranges for tracking.
fn path_colour(kind: u8, k: usize) -> RGBColor {
    const PATROL: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(23, 190, 207),
        RGBColor(57, 59, 121),
        RGBColor(107, 110, 207),
        RGBColor(0, 150, 120),
        RGBColor(82, 84, 163),
    ];
    const TRACKING: [RGBColor; 6] = [
        RGBColor(214, 39, 40),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(173, 73, 74),
        RGBColor(190, 140, 0),
        RGBColor(120, 20, 60),
    ];
    if kind == ipc_types::uav_kind::PATROL { PATROL[k % PATROL.len()] } else { TRACKING[k % TRACKING.len()] }
}

/// Every UAV's path over the faded city.
struct TrajectoryFigure<'a> {
    trace: &'a Trace,
}

impl Figure for TrajectoryFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let trace = self.trace;
        let g = &trace.header.city;
        let size = f64::from(g.size_m);
        let t_end = trace.ticks.last().map_or(0.0, |f| f.t);
        let what = format!("0–{t_end:.0} s");
        let (mut chart, legend) = layout(root, size, "UAV trajectories", &subtitle(trace, &what))?;
        let ppm = px_per_m(&chart, size);
        draw_city(&mut chart, g, CityStyle::Faded)?;
        // Tracking targets' paths from the scene frames.
        let mut target_paths: HashMap<u32, Vec<(f64, f64)>> = HashMap::new();
        for s in &trace.scenes {
            for t in s.tasks.iter().filter(|t| t.kind == ipc_types::task_kind::TRACKING) {
                target_paths.entry(t.id).or_default().push((f64::from(t.pos[0]), f64::from(t.pos[1])));
            }
        }
        let mut ids: Vec<_> = target_paths.keys().copied().collect();
        ids.sort_unstable();
        for id in ids {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    target_paths.remove(&id).unwrap_or_default(),
                    RGBColor(40, 40, 40).mix(0.55).stroke_width(1),
                )))
                .map_err(draw_err)?;
        }
        let n = trace.header.uav_kinds.len();
        let every = (1.0 / trace.header.tick_s.max(1e-3)).round().max(1.0) as usize;
        let mut per_kind = [0usize; 2];
        for i in 0..n {
            let kind = trace.header.uav_kinds[i];
            let c = path_colour(kind, per_kind[usize::from(kind.min(1))]);
            per_kind[usize::from(kind.min(1))] += 1;
            let mut pts: Vec<(f64, f64)> = trace
                .ticks
                .iter()
                .step_by(every)
                .filter_map(|f| f.uavs.get(i))
                .map(|u| (f64::from(u.pos[0]), f64::from(u.pos[1])))
                .collect();
            if let Some(last) = trace.ticks.last().and_then(|f| f.uavs.get(i)) {
                pts.push((f64::from(last.pos[0]), f64::from(last.pos[1])));
            }
            let (Some(&start), Some(&end)) = (pts.first(), pts.last()) else { continue };
            chart.draw_series(std::iter::once(PathElement::new(pts, c.stroke_width(2)))).map_err(draw_err)?;
            let area = chart.plotting_area();
            area.draw(&Circle::new(start, 6, c.filled())).map_err(draw_err)?;
            area.draw(&Circle::new(start, 6, BLACK.stroke_width(1))).map_err(draw_err)?;
            area.draw(&(EmptyElement::at(end) + Rectangle::new([(-4, -4), (4, 4)], c.filled()))).map_err(draw_err)?;
            area.draw(&(EmptyElement::at(end) + Rectangle::new([(-4, -4), (4, 4)], BLACK.stroke_width(1))))
                .map_err(draw_err)?;
            area.draw(
                &(EmptyElement::at(start)
                    + Text::new(format!("{i}"), (7, -16), (FAMILY, 12).into_font().color(&BLACK))),
            )
            .map_err(draw_err)?;
        }
        let mut released = 0;
        for (_, e) in trace.releases() {
            if let TaskEvent::Released { kind, pos, radius, .. } = e {
                draw_task(&mut chart, *kind, *pos, *radius, ppm)?;
                released += 1;
            }
        }
        let (np, nt) = uav_counts(trace);
        let mut items = vec![
            (Swatch::Heading, "UAV paths".to_owned()),
            (Swatch::Line(path_colour(ipc_types::uav_kind::PATROL, 0)), format!("patrol UAV ({np}, blues)")),
            (Swatch::Line(path_colour(ipc_types::uav_kind::TRACKING, 0)), format!("tracking UAV ({nt}, reds)")),
            (Swatch::Dot(RGBColor(90, 90, 90), 6), "start (with UAV id)".to_owned()),
            (Swatch::Square(RGBColor(90, 90, 90)), "end".to_owned()),
            (Swatch::Line(RGBColor(110, 110, 110)), "tracked target's path".to_owned()),
        ];
        items.extend(task_legend());
        items.push((Swatch::Heading, format!("{released} tasks, at release")));
        items.extend(city_legend(CityStyle::Faded));
        draw_legend(&legend, 10, &items)?;
        Ok(())
    }
}
