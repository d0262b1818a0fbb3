//! The figures of a Monte Carlo campaign: without a grid, each seed's steady angle error (|mean| + 2σ)
//! and worst error after the start, with their 95th percentiles; with a grid of two of the estimator's
//! parameter factors (`Rs` and `ψf`, or `Ld` and `Lq`), a heat map of the 95th percentile of each of the two per cell, on one logarithmic colour
//! scale, the cells with faulted runs framed in red.

use super::{
    Area, Entry, Figure, Marker, Pen, centred, colour, err, font, grid, legend, markers, polyline, span, tick,
};
use plotters::element::{Rectangle, Text};
use plotters::prelude::{ChartBuilder, DrawingBackend, RGBColor};
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{Color, WHITE};

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 640;
const TITLE: u32 = 40;
/// The column right of the panels: the legend (and, for the heat map, the colour bar).
const SIDE: u32 = 200;

/// One run of the seed figure.
pub(crate) struct SeedPoint {
    pub(crate) seed: f64,
    /// |mean| + 2σ of the steady angle error (degrees), if the run reached its steady window.
    pub(crate) steady: Option<f64>,
    /// Largest |angle error| after the start (degrees), if it started.
    pub(crate) worst: Option<f64>,
    /// Whether the run faulted or never started.
    pub(crate) failed: bool,
}

/// The figure of a campaign without a grid.
pub(crate) struct SeedFigure {
    /// The figure's title.
    pub(crate) title: String,
    /// One per run, in seed order.
    pub(crate) points: Vec<SeedPoint>,
    /// The 95th percentile of |mean| + 2σ over the seeds (degrees), drawn as a dashed line.
    pub(crate) steady_p95: Option<f64>,
    /// The 95th percentile of the worst error after the start (degrees), drawn as a dashed line.
    pub(crate) worst_p95: Option<f64>,
}

impl Figure for SeedFigure {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String> {
        let (title, body) = root.split_vertically(TITLE);
        centred(&title, self.title.clone(), 18)?;
        let (panels, key) = body.split_horizontally(WIDTH - SIDE);
        let (top, bottom) = panels.split_vertically((HEIGHT - TITLE) / 2);
        let (x0, x1) = span(self.points.iter().map(|p| p.seed), (0.0, 1.0));
        let x = (x0.min(self.points.first().map_or(0.0, |p| p.seed) - 0.5), x1);
        self.panel(&top, x, "Steady angle error |mean| + 2σ", |p| p.steady, self.steady_p95)?;
        self.panel(&bottom, x, "Worst |angle error| after the start", |p| p.worst, self.worst_p95)?;
        legend(
            &key,
            40,
            &[
                Entry::marker("a run", colour::BLUE, Marker::Circle),
                Entry::marker("faulted or not started", colour::RED, Marker::Cross),
                Entry::line("95th percentile", Pen::dashed(colour::GREY, 2)),
            ],
        )
    }
}

impl SeedFigure {
    fn panel<DB: DrawingBackend>(
        &self,
        area: &Area<DB>,
        x: (f64, f64),
        caption: &str,
        value: impl Fn(&SeedPoint) -> Option<f64>,
        p95: Option<f64>,
    ) -> Result<(), String> {
        let values: Vec<f64> = self.points.iter().filter_map(&value).collect();
        let (_, hi) = span(values.iter().copied().chain([0.0]), (0.0, 1.0));
        let mut c = ChartBuilder::on(area)
            .caption(caption, font(14))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x.0..x.1, 0.0..hi)
            .map_err(err)?;
        grid(&mut c.configure_mesh()).x_desc("seed").y_desc("electrical °").draw().map_err(err)?;
        if let Some(p) = p95 {
            polyline(&mut c, &[(x.0, p), (x.1, p)], Pen::dashed(colour::GREY, 2))?;
        }
        let pick = |failed: bool| -> Vec<(f64, f64)> {
            self.points
                .iter()
                .filter(|p| p.failed == failed)
                .filter_map(|p| Some((p.seed, value(p)?)))
                .collect()
        };
        markers(&mut c, &pick(false), Marker::Circle, colour::BLUE)?;
        markers(&mut c, &pick(true), Marker::Cross, colour::RED)
    }
}

/// One cell of the heat map.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellView {
    /// The 95th percentile over the cell's seeds (degrees), if any run has the figure.
    pub(crate) value: Option<f64>,
    /// Runs with a fault.
    pub(crate) faulted: usize,
    /// Runs that never started.
    pub(crate) not_started: usize,
}

/// The heat map of a grid: one parameter's factors across, the other's up; cells in across-major order.
pub(crate) struct HeatMap {
    /// The figure's title.
    pub(crate) title: String,
    /// The factors across, left to right: the estimator's `Rs` (or `Ld`) over the true one.
    pub(crate) x: Vec<f64>,
    /// The factors up, bottom to top: the estimator's `ψf` (or `Lq`) over the true one.
    pub(crate) y: Vec<f64>,
    /// The parameter across, as the axis names it (`Rs`, `Ld`).
    pub(crate) x_name: &'static str,
    /// The parameter up (`ψf`, `Lq`).
    pub(crate) y_name: &'static str,
    /// The 95th percentile of |mean| + 2σ per cell.
    pub(crate) steady: Vec<CellView>,
    /// The 95th percentile of the worst error after the start per cell.
    pub(crate) worst: Vec<CellView>,
}

/// A colour scale running from dark blue (small errors) through green to yellow (large): the
/// viridis map's stops, readable in grey too.
const STOPS: [RGBColor; 5] = [
    RGBColor(68, 1, 84),
    RGBColor(59, 82, 139),
    RGBColor(33, 145, 140),
    RGBColor(94, 201, 98),
    RGBColor(253, 231, 37),
];

/// The colour of `t` in [0, 1] on [`STOPS`].
fn shade(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let k = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - k as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The description of the axis of parameter `name`.
fn axis_desc(name: &str) -> String {
    format!("estimator's {name} / true {name}")
}

/// Smallest value the logarithmic colour scale shows (degrees).
const FLOOR: f64 = 1e-3;

impl HeatMap {
    /// The colour scale's range in log10 of degrees: every finite value of both panels, a decade at
    /// least wide around a constant.
    fn scale(&self) -> (f64, f64) {
        let logs =
            self.steady.iter().chain(&self.worst).filter_map(|c| c.value).map(|v| v.max(FLOOR).log10());
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for l in logs.filter(|l| l.is_finite()) {
            lo = lo.min(l);
            hi = hi.max(l);
        }
        if lo > hi {
            return (-1.0, 1.0);
        }
        if hi - lo < 1.0 {
            let mid = 0.5 * (hi + lo);
            return (mid - 0.5, mid + 0.5);
        }
        (lo, hi)
    }

    fn panel<DB: DrawingBackend>(
        &self,
        area: &Area<DB>,
        caption: &str,
        cells: &[CellView],
        (lo, hi): (f64, f64),
    ) -> Result<(), String> {
        let (nx, ny) = (self.x.len(), self.y.len());
        let label = |axis: &[f64], v: f64| -> String {
            let k = v.round();
            if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < axis.len() {
                tick(&axis[k as usize])
            } else {
                String::new()
            }
        };
        let mut c = ChartBuilder::on(area)
            .caption(caption, font(14))
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)
            .map_err(err)?;
        let (fx, fy) = (|v: &f64| label(&self.x, *v), |v: &f64| label(&self.y, *v));
        let (xd, yd) = (axis_desc(self.x_name), axis_desc(self.y_name));
        c.configure_mesh()
            .disable_mesh()
            .x_labels(nx)
            .y_labels(ny)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .label_style(font(12))
            .axis_desc_style(font(13))
            .x_desc(xd)
            .y_desc(yd)
            .draw()
            .map_err(err)?;
        let centre = Pos::new(HPos::Center, VPos::Center);
        for (k, cell) in cells.iter().enumerate() {
            let (x, y) = ((k / ny) as f64, (k % ny) as f64);
            let (fill, ink) = match cell.value {
                Some(v) if v.is_finite() => {
                    let t = (v.max(FLOOR).log10() - lo) / (hi - lo);
                    (shade(t), if t < 0.6 { WHITE } else { colour::BLACK })
                }
                _ => (colour::LIGHT, colour::BLACK),
            };
            c.draw_series([
                Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], fill.filled()),
                Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], WHITE.stroke_width(2)),
            ])
            .map_err(err)?;
            if cell.faulted > 0 || cell.not_started > 0 {
                let frame = [(x - 0.44, y - 0.44), (x + 0.44, y + 0.44)];
                c.draw_series([Rectangle::new(frame, colour::RED.stroke_width(3))]).map_err(err)?;
            }
            let mut lines = vec![cell.value.map_or_else(|| "no data".to_string(), |v| format!("{v:.2}°"))];
            if cell.faulted > 0 {
                lines.push(format!("{} faulted", cell.faulted));
            }
            if cell.not_started > 0 {
                lines.push(format!("{} no start", cell.not_started));
            }
            // 18 pixels between lines whatever the cell's height.
            let step = 18.0 * ny as f64 / f64::from(c.plotting_area().dim_in_pixel().1.max(1));
            let top = y + step * (lines.len() - 1) as f64 / 2.0;
            for (j, line) in lines.into_iter().enumerate() {
                let size = if j == 0 { 14 } else { 12 };
                let style = font(size).color(&ink).pos(centre);
                c.draw_series([Text::new(line, (x, top - step * j as f64), style)]).map_err(err)?;
            }
        }
        Ok(())
    }

    /// The colour bar: the scale from `lo` to `hi` (log10 of degrees), labelled in degrees.
    fn bar<DB: DrawingBackend>(&self, area: &Area<DB>, (lo, hi): (f64, f64)) -> Result<(), String> {
        // Two significant digits: the ticks of a logarithmic scale fall between round numbers.
        let fy = |v: &f64| {
            let d = 10f64.powf(*v);
            let decimals = (1.0 - d.log10().floor()).max(0.0) as usize;
            format!("{d:.decimals$}°")
        };
        let mut c = ChartBuilder::on(area)
            .caption("95th percentile", font(13))
            .margin_top(10)
            .margin_bottom(55)
            .margin_right(90)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1.0, lo..hi)
            .map_err(err)?;
        c.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(6)
            .y_label_formatter(&fy)
            .label_style(font(12))
            .draw()
            .map_err(err)?;
        let n = 100;
        c.draw_series((0..n).map(|k| {
            let (a, b) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            Rectangle::new([(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))], shade(a).filled())
        }))
        .map_err(err)?;
        Ok(())
    }
}

impl Figure for HeatMap {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String> {
        let (title, body) = root.split_vertically(TITLE);
        centred(&title, self.title.clone(), 18)?;
        let (panels, side) = body.split_horizontally(WIDTH - SIDE);
        let (left, right) = panels.split_horizontally((WIDTH - SIDE) / 2);
        let scale = self.scale();
        self.panel(
            &left,
            "Steady angle error |mean| + 2σ: 95th percentile over the seeds",
            &self.steady,
            scale,
        )?;
        self.panel(&right, "Worst |angle error| after the start: 95th percentile", &self.worst, scale)?;
        let (key, bar) = side.split_vertically(90);
        legend(&key, 40, &[Entry::line("faulted or not started", Pen::solid(colour::RED, 3))])?;
        self.bar(&bar, scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_colour_scale_runs_from_its_first_stop_to_its_last() {
        assert_eq!(shade(0.0), STOPS[0]);
        assert_eq!(shade(1.0), STOPS[4]);
        assert_eq!(shade(-1.0), STOPS[0]);
        assert_eq!(shade(0.5), STOPS[2]);
    }
}
