//! Figures as PNG and SVG files (plotters on its bitmap and SVG backends). The text uses
//! DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`, licence in
//! `assets/README.md`), so a PNG looks the same on every machine and needs no system font
//! (the SVG names the family `sans-serif` and lets the viewer pick its own).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

/// DejaVu Sans, the one font of every chart.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The font family name charts use (registered on first use).
pub const FAMILY: &str = "sans-serif";

/// Register the embedded font with plotters (once per process).
pub fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        // Under the generic family every default text style of plotters asks for, and under
        // its own name.
        register_font(FAMILY, FontStyle::Normal, FONT).is_ok()
            && register_font("DejaVu Sans", FontStyle::Normal, FONT).is_ok()
    });
    if ok { Ok(()) } else { Err(anyhow!("the embedded chart font does not parse")) }
}

/// A drawing error of any backend as an error naming what failed.
pub fn draw_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

/// A figure that draws itself on any plotters backend.
pub trait Figure {
    /// Draw the whole figure onto `root` (already sized; the caller presents it).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Draw `fig` into `<stem>.png` and `<stem>.svg`, `size` pixels; returns both paths.
pub fn save_png_svg(fig: &impl Figure, stem: &Path, size: (u32, u32)) -> Result<[PathBuf; 2]> {
    crate::interrupt::check()?;
    ensure_font()?;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    drawn_into(&png, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        fig.draw(&root).map_err(|e| e.context(format!("cannot draw {}", png.display())))?;
        root.present().map_err(|e| anyhow!("cannot write {}: {e}", png.display()))
    })?;
    crate::interrupt::check()?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        fig.draw(&root).map_err(|e| e.context(format!("cannot draw {}", svg.display())))?;
        root.present().map_err(|e| anyhow!("cannot draw {}: {e}", svg.display()))?;
    }
    crate::commands::write_file(&svg, text)?;
    Ok([png, svg])
}

/// `draw(tmp)` writes the file, then it is renamed to `path`: `tmp` lies in a fresh folder
/// beside `path` that only this user can enter (made by `mkdir`, which never follows a link),
/// so nothing planted at `path` or beside it is followed or opened, and a drawing that fails
/// leaves nothing at `path`.
fn drawn_into(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    static SERIAL: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| anyhow!("{} names no file", path.display()))?;
    let serial = SERIAL.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let private = dir.join(format!(".coordfield-draw.{}.{serial}", std::process::id()));
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(&private)
        .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))?;
    let tmp = private.join(name);
    let drawn = draw(&tmp)
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| anyhow!("cannot write {}: {e}", path.display())));
    let _ = std::fs::remove_file(&tmp);
    let _ = std::fs::remove_dir(&private);
    drawn
}

/// Width and height (pixels) of the bench chart.
pub const BENCH_CHART_SIZE: (u32, u32) = (1200, 700);

/// Distinct colours for the bars of up to 16 series (then they repeat).
const COLOURS: [RGBColor; 16] = [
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
    RGBColor(57, 59, 121),
    RGBColor(173, 73, 74),
    RGBColor(99, 121, 57),
    RGBColor(206, 109, 189),
    RGBColor(140, 162, 82),
    RGBColor(107, 110, 207),
];

/// One bar of a grouped chart: its height and the half-width of its error bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    pub value: f64,
    pub err: f64,
}

/// A grouped bar chart: `groups` along x (e.g. metrics), one bar per series in each group
/// (e.g. algorithms, `values[series][group]`), error bars, the series in a legend on the right.
#[derive(Debug, Clone)]
pub struct GroupedBars<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    pub groups: &'a [String],
    pub series: &'a [String],
    pub values: &'a [Vec<Bar>],
    /// The values' upper bound (e.g. 1 for rates): the axis ends just above it and the error
    /// bars are cut there. None: the axis fits the tallest error bar.
    pub bound: Option<f64>,
}

/// Draw `chart` into `<stem>.png` and `<stem>.svg`, `size` pixels.
pub fn grouped_bars(stem: &Path, size: (u32, u32), chart: &GroupedBars<'_>) -> Result<[PathBuf; 2]> {
    save_png_svg(chart, stem, size)
}

impl Figure for GroupedBars<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        draw_grouped_bars(root, self)
    }
}

fn draw_grouped_bars<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, chart: &GroupedBars<'_>) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| draw_err(e);
    let (w, h) = root.dim_in_pixel();
    let size = (w, h);
    let n_groups = chart.groups.len().max(1);
    let n_series = chart.series.len().max(1);
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (title_area, body) = root.split_vertically(56);
    title_area
        .draw(&Text::new(
            chart.title.to_owned(),
            (size.0 as i32 / 2, 28),
            (FAMILY, 22).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(|e| err(&e))?;
    let legend_w = 250u32.min(size.0 / 3);
    let (plot_area, legend_area) = body.split_horizontally(size.0 - legend_w);

    let fitted = chart
        .values
        .iter()
        .flatten()
        .map(|b| if b.value.is_finite() { b.value + b.err.max(0.0) } else { 0.0 })
        .fold(1.0f64, f64::max)
        * 1.05;
    let top = chart.bound.map_or(fitted, |b| b * 1.05);
    let clip = chart.bound.unwrap_or(f64::INFINITY);
    let mut cc = ChartBuilder::on(&plot_area)
        .margin_left(10)
        .margin_right(10)
        .margin_bottom(10)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..n_groups as f64 - 0.5, 0f64..top)
        .map_err(|e| err(&e))?;
    cc.configure_mesh()
        .disable_x_mesh()
        .x_desc(chart.x_desc)
        .y_desc(chart.y_desc)
        .x_labels(0)
        .y_label_formatter(&|y: &f64| format!("{y:.1}"))
        .y_label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .draw()
        .map_err(|e| err(&e))?;

    // Group names under the axis, centred on their groups (absolute pixel positions).
    for (g, name) in chart.groups.iter().enumerate() {
        let (px, py) = cc.backend_coord(&(g as f64, 0.0));
        root.draw(&Text::new(
            name.clone(),
            (px, py + 8),
            (FAMILY, 16).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(|e| err(&e))?;
    }

    // Bars: each group spans 0.8 of its unit, split among the series.
    let span = 0.8;
    let w = span / n_series as f64;
    for (s, bars) in chart.values.iter().enumerate() {
        let colour = COLOURS[s % COLOURS.len()];
        for (g, bar) in bars.iter().enumerate().take(n_groups) {
            if !bar.value.is_finite() {
                continue;
            }
            let x0 = g as f64 - span / 2.0 + s as f64 * w;
            let x1 = x0 + w * 0.9;
            cc.draw_series(std::iter::once(Rectangle::new([(x0, 0.0), (x1, bar.value)], colour.filled())))
                .map_err(|e| err(&e))?;
            if bar.err > 0.0 && bar.err.is_finite() {
                let xm = (x0 + x1) / 2.0;
                let cap = w * 0.25;
                let (lo, hi) = ((bar.value - bar.err).max(0.0), bar.value + bar.err);
                let style = BLACK.stroke_width(1);
                let mut whisker = vec![
                    PathElement::new(vec![(xm, lo), (xm, hi.min(clip))], style),
                    PathElement::new(vec![(xm - cap, lo), (xm + cap, lo)], style),
                ];
                // A cut whisker has no cap at its top.
                if hi <= clip {
                    whisker.push(PathElement::new(vec![(xm - cap, hi), (xm + cap, hi)], style));
                }
                cc.draw_series(whisker).map_err(|e| err(&e))?;
            }
        }
    }

    draw_legend(&legend_area, chart)
}

/// The legend: one swatch and name per series, top right, and what bars and whiskers mean.
fn draw_legend<DB: DrawingBackend>(legend_area: &DrawingArea<DB, Shift>, chart: &GroupedBars<'_>) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| draw_err(e);
    let row = 24i32;
    legend_area
        .draw(&Text::new("algorithm".to_owned(), (12, 14), (FAMILY, 16).into_font().color(&BLACK)))
        .map_err(|e| err(&e))?;
    for (s, name) in chart.series.iter().enumerate() {
        let y = 44 + s as i32 * row;
        let colour = COLOURS[s % COLOURS.len()];
        legend_area.draw(&Rectangle::new([(12, y), (30, y + 16)], colour.filled())).map_err(|e| err(&e))?;
        legend_area
            .draw(&Text::new(name.clone(), (38, y), (FAMILY, 15).into_font().color(&BLACK)))
            .map_err(|e| err(&e))?;
    }
    let note_y = 44 + chart.series.len() as i32 * row + 12;
    let mut notes = vec!["bars: mean", "whiskers: 95% CI"];
    if chart.bound.is_some() {
        notes.push("(whiskers cut at the bound)");
    }
    for (k, note) in notes.iter().enumerate() {
        legend_area
            .draw(&Text::new((*note).to_owned(), (12, note_y + 18 * k as i32), (FAMILY, 13).into_font().color(&BLACK)))
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// One line of a [`Lines`] chart: its name and points `(x, mean, ci95)`.
#[derive(Debug, Clone)]
pub struct Line {
    pub name: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// A line chart: each series a line through its points, with 95% CI whiskers, the series in
/// a legend on the right; y from 0 to `top`.
#[derive(Debug, Clone)]
pub struct Lines<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    pub lines: &'a [Line],
    pub top: f64,
}

impl Figure for Lines<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let err = |e: &dyn std::fmt::Display| draw_err(e);
        let (w, _) = root.dim_in_pixel();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (title_area, body) = root.split_vertically(56);
        title_area
            .draw(&Text::new(
                self.title.to_owned(),
                (w as i32 / 2, 28),
                (FAMILY, 22).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
            ))
            .map_err(|e| err(&e))?;
        let legend_w = 300u32.min(w / 3);
        let (plot_area, legend_area) = body.split_horizontally(w - legend_w);
        let xs = self.lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)).filter(|x| x.is_finite());
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
        let pad = (x1 - x0) * 0.03;
        let top = if self.top.is_finite() && self.top > 0.0 { self.top } else { 1.0 };
        let mut cc = ChartBuilder::on(&plot_area)
            .margin(10)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0 - pad..x1 + pad, 0f64..top)
            .map_err(|e| err(&e))?;
        cc.configure_mesh()
            .x_desc(self.x_desc)
            .y_desc(self.y_desc)
            .x_label_formatter(&|x: &f64| format!("{x:.0}"))
            .y_label_formatter(&|y: &f64| format!("{y:.1}"))
            .label_style((FAMILY, 14))
            .axis_desc_style((FAMILY, 16))
            .draw()
            .map_err(|e| err(&e))?;
        let cap = (x1 - x0) * 0.006;
        for (k, line) in self.lines.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let pts: Vec<(f64, f64)> =
                line.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|p| (p.0, p.1)).collect();
            cc.draw_series(std::iter::once(PathElement::new(pts.clone(), colour.stroke_width(2))))
                .map_err(|e| err(&e))?;
            cc.draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled()))).map_err(|e| err(&e))?;
            for &(x, m, ci) in line.points.iter().filter(|p| p.1.is_finite() && p.2.is_finite() && p.2 > 0.0) {
                let (lo, hi) = ((m - ci).max(0.0), (m + ci).min(top));
                let style = colour.stroke_width(1);
                cc.draw_series([
                    PathElement::new(vec![(x, lo), (x, hi)], style),
                    PathElement::new(vec![(x - cap, lo), (x + cap, lo)], style),
                    PathElement::new(vec![(x - cap, hi), (x + cap, hi)], style),
                ])
                .map_err(|e| err(&e))?;
            }
        }
        for (k, line) in self.lines.iter().enumerate() {
            let y = 20 + k as i32 * 22;
            let colour = COLOURS[k % COLOURS.len()];
            legend_area.draw(&Rectangle::new([(12, y + 6), (34, y + 10)], colour.filled())).map_err(|e| err(&e))?;
            legend_area
                .draw(&Text::new(line.name.clone(), (40, y), (FAMILY, 14).into_font().color(&BLACK)))
                .map_err(|e| err(&e))?;
        }
        let note_y = 20 + self.lines.len() as i32 * 22 + 12;
        legend_area
            .draw(&Text::new("whiskers: 95% CI".to_owned(), (12, note_y), (FAMILY, 13).into_font().color(&BLACK)))
            .map_err(|e| err(&e))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_font_registers() {
        ensure_font().expect("font");
        ensure_font().expect("font twice");
    }
}
