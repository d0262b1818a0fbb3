//! The program's figures, drawn once by code generic over the drawing back end and rendered both as an
//! SVG document and as a PNG image.
//!
//! Drawn with `plotters` rather than the hand-written SVG the program used to write: the figures need
//! PNG beside SVG from the same drawing code, stacked panels that share a time axis, a logarithmic axis
//! (the NIS), a second axis (the modulation index), text measured for the layout, and a polar plot;
//! plotters gives all of that behind its `DrawingBackend` trait. Its build stays small with its default
//! features off: the SVG back end, the bitmap back end without an image encoder (the `png` crate encodes
//! the buffer), line series, and text through `ab_glyph` from a font compiled into the program (DejaVu
//! Sans, from the `dejavu` crate). So a figure looks the same on any machine, and neither the build nor
//! a run needs a system font.
//!
//! Legends sit in a column of their own to the right of each panel, never on the data, and long series
//! are decimated to a few thousand points per line by keeping each bucket's extremes, so spikes survive.

pub(crate) mod commission;
pub(crate) mod detect;
pub(crate) mod montecarlo;
pub(crate) mod run;

use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::element::{Circle, Cross, DashedPathElement, PathElement, Rectangle, Text, TriangleMarker};
use plotters::prelude::{
    ChartContext, CoordTranslate, DashedLineSeries, DrawingArea, DrawingBackend, IntoDrawingArea, IntoFont,
    LineSeries, RGBColor,
};
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{Color, FontStyle, ShapeStyle, WHITE};
use std::sync::OnceLock;

/// A region of a figure in pixels.
pub(crate) type Area<DB> = DrawingArea<DB, Shift>;

/// A figure: its size and how to draw it on any back end.
pub(crate) trait Figure {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the figure on `root`, which is white and of [`Figure::size`].
    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String>;
}

/// The message of a drawing error.
pub(crate) fn err(e: impl std::fmt::Display) -> String {
    format!("cannot draw the figure: {e}")
}

/// The text family every figure uses, registered once from the font compiled into the program.
const FONT: &str = "sans-serif";

fn font_ready() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    });
    if ok { Ok(()) } else { Err("cannot draw the figure: the built-in font does not load".into()) }
}

/// `figure` as a standalone SVG document.
pub(crate) fn svg(figure: &impl Figure) -> Result<String, String> {
    font_ready()?;
    let mut text = String::new();
    {
        let root = plotters::prelude::SVGBackend::with_string(&mut text, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        figure.draw(&root)?;
        root.present().map_err(err)?;
    }
    Ok(text)
}

/// `figure` as a PNG image (8-bit RGB).
pub(crate) fn png(figure: &impl Figure) -> Result<Vec<u8>, String> {
    font_ready()?;
    let (w, h) = figure.size();
    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    {
        let root = plotters::prelude::BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        figure.draw(&root)?;
        root.present().map_err(err)?;
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::High);
    let mut writer = encoder.write_header().map_err(err)?;
    writer.write_image_data(&pixels).map_err(err)?;
    writer.finish().map_err(err)?;
    Ok(out)
}

/// Text of `size` pixels in the figures' font.
pub(crate) fn font(size: u32) -> plotters::style::FontDesc<'static> {
    (FONT, size).into_font()
}

/// The figures' grid and axis text on a chart's mesh: light grid lines, 12-pixel labels, 13-pixel axis
/// descriptions; the tick labels as [`tick`] writes them.
pub(crate) fn grid<'m, 'a, 'b, X, Y, DB>(
    m: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    DB: DrawingBackend,
{
    m.x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .label_style(font(12))
        .axis_desc_style(font(13))
}

/// `text` of `size` pixels centred in `area` (a figure's title, a panel's caption).
pub(crate) fn centred<DB: DrawingBackend>(area: &Area<DB>, text: String, size: u32) -> Result<(), String> {
    let (w, h) = area.dim_in_pixel();
    let style = font(size).color(&colour::BLACK).pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new(text, (w as i32 / 2, h as i32 / 2), style)).map_err(err)
}

/// The colours of the figures (the usual ten-colour cycle, so that true / estimated / reference read the
/// same in every panel).
pub(crate) mod colour {
    use plotters::prelude::RGBColor;
    pub(crate) const BLUE: RGBColor = RGBColor(31, 119, 180);
    pub(crate) const ORANGE: RGBColor = RGBColor(255, 127, 14);
    pub(crate) const GREEN: RGBColor = RGBColor(44, 160, 44);
    pub(crate) const RED: RGBColor = RGBColor(214, 39, 40);
    pub(crate) const PURPLE: RGBColor = RGBColor(148, 103, 189);
    pub(crate) const BROWN: RGBColor = RGBColor(140, 86, 75);
    pub(crate) const PINK: RGBColor = RGBColor(227, 119, 194);
    pub(crate) const GREY: RGBColor = RGBColor(127, 127, 127);
    pub(crate) const OLIVE: RGBColor = RGBColor(188, 189, 34);
    pub(crate) const CYAN: RGBColor = RGBColor(23, 190, 207);
    pub(crate) const BLACK: RGBColor = RGBColor(0, 0, 0);
    pub(crate) const LIGHT: RGBColor = RGBColor(200, 200, 200);
    /// A line per group of a sweep, in order.
    pub(crate) const CYCLE: [RGBColor; 8] = [BLUE, ORANGE, GREEN, RED, PURPLE, BROWN, PINK, CYAN];
}

/// How a line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Pen {
    pub(crate) colour: RGBColor,
    /// Stroke width in pixels; 0 draws no line (a marker only).
    pub(crate) width: u32,
    pub(crate) dashed: bool,
}

impl Pen {
    pub(crate) const fn solid(colour: RGBColor, width: u32) -> Self {
        Self { colour, width, dashed: false }
    }

    pub(crate) const fn dashed(colour: RGBColor, width: u32) -> Self {
        Self { colour, width, dashed: true }
    }

    fn style(self) -> ShapeStyle {
        self.colour.stroke_width(self.width)
    }
}

/// A point marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Marker {
    Circle,
    Triangle,
    Cross,
}

/// One line of a legend.
pub(crate) struct Entry {
    pub(crate) label: String,
    pub(crate) pen: Pen,
    pub(crate) marker: Option<Marker>,
}

impl Entry {
    pub(crate) fn line(label: impl Into<String>, pen: Pen) -> Self {
        Self { label: label.into(), pen, marker: None }
    }

    pub(crate) fn marker(label: impl Into<String>, colour: RGBColor, marker: Marker) -> Self {
        Self { label: label.into(), pen: Pen::solid(colour, 0), marker: Some(marker) }
    }
}

/// The legend column beside a panel: one entry per line, from `top` pixels down.
pub(crate) fn legend<DB: DrawingBackend>(area: &Area<DB>, top: i32, entries: &[Entry]) -> Result<(), String> {
    let text = font(13).color(&colour::BLACK).pos(Pos::new(HPos::Left, VPos::Center));
    for (k, e) in entries.iter().enumerate() {
        let y = top + 18 * k as i32;
        let (x0, x1) = (6, 34);
        if e.pen.width > 0 {
            if e.pen.dashed {
                area.draw(&DashedPathElement::new(vec![(x0, y), (x1, y)], 6, 4, e.pen.style()))
                    .map_err(err)?;
            } else {
                area.draw(&PathElement::new(vec![(x0, y), (x1, y)], e.pen.style())).map_err(err)?;
            }
        }
        if let Some(m) = e.marker {
            marker(area, (20, y), m, e.pen.colour)?;
        }
        area.draw(&Text::new(e.label.clone(), (40, y), text.clone())).map_err(err)?;
    }
    Ok(())
}

/// Draws `m` centred on `at` (pixels of `area`).
fn marker<DB: DrawingBackend>(area: &Area<DB>, at: (i32, i32), m: Marker, c: RGBColor) -> Result<(), String> {
    match m {
        Marker::Circle => area.draw(&Circle::new(at, 3, c.filled())),
        Marker::Triangle => area.draw(&TriangleMarker::new(at, 4, c.filled())),
        Marker::Cross => area.draw(&Cross::new(at, 3, c.stroke_width(1))),
    }
    .map_err(err)
}

/// Markers `m` at `points` of a chart.
pub(crate) fn markers<DB, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    points: &[(f64, f64)],
    m: Marker,
    c: RGBColor,
) -> Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let finite = points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite());
    match m {
        Marker::Circle => chart.draw_series(finite.map(|p| Circle::new(p, 3, c.filled()))).map(|_| ()),
        Marker::Triangle => {
            chart.draw_series(finite.map(|p| TriangleMarker::new(p, 4, c.filled()))).map(|_| ())
        }
        Marker::Cross => chart.draw_series(finite.map(|p| Cross::new(p, 3, c.stroke_width(1)))).map(|_| ()),
    }
    .map_err(err)
}

/// Longest polyline drawn: two points per pixel column of the widest panel and then some.
const MAX_POINTS: usize = 4000;

/// Draws `points` as a line, broken where a point is not finite (a quantity that does not exist then,
/// such as the angle error before the estimator is seeded).
pub(crate) fn polyline<DB, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    points: &[(f64, f64)],
    pen: Pen,
) -> Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    for piece in points.split(|p| !(p.0.is_finite() && p.1.is_finite())).filter(|s| !s.is_empty()) {
        let piece = decimate(piece);
        if pen.dashed {
            chart.draw_series(DashedLineSeries::new(piece, 6, 4, pen.style())).map_err(err)?;
        } else {
            chart.draw_series(LineSeries::new(piece, pen.style())).map_err(err)?;
        }
    }
    Ok(())
}

/// A filled band between `from` and `to` (data coordinates, corners).
pub(crate) fn band<DB, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    from: (f64, f64),
    to: (f64, f64),
    c: RGBColor,
    opacity: f64,
) -> Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    chart
        .draw_series(std::iter::once(Rectangle::new([from, to], c.mix(opacity).filled())))
        .map(|_| ())
        .map_err(err)
}

/// At most [`MAX_POINTS`] of `points`: each bucket's lowest and highest, in time order.
fn decimate(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(MAX_POINTS / 2);
    let mut out = Vec::with_capacity(MAX_POINTS + 2);
    for chunk in points.chunks(bucket) {
        let (mut lo, mut hi) = (chunk[0], chunk[0]);
        for &p in chunk {
            if p.1 < lo.1 {
                lo = p;
            }
            if p.1 > hi.1 {
                hi = p;
            }
        }
        if lo.0 <= hi.0 {
            out.extend([lo, hi]);
        } else {
            out.extend([hi, lo]);
        }
    }
    out
}

/// A tick label: the value with at most three decimals, trailing zeros dropped.
pub(crate) fn tick(v: &f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// The range of the finite `values`, padded by 5 % each side; `[-1, 1]` around a constant and
/// `fallback` when there is none.
pub(crate) fn span(values: impl IntoIterator<Item = f64>, fallback: (f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return fallback;
    }
    if hi - lo < 1e-9 * (1.0 + hi.abs()) {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_bounds_size() {
        let pts: Vec<(f64, f64)> =
            (0..100_000).map(|k| (k as f64, if k == 54_321 { 9.0 } else { 0.0 })).collect();
        let d = decimate(&pts);
        assert!(d.len() <= MAX_POINTS + 2);
        assert!(d.iter().any(|p| p.1 == 9.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(&1000.0), "1000");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&-0.0001), "0");
        assert_eq!(tick(&0.001), "0.001");
    }

    #[test]
    fn spans_pad_and_survive_constants_and_nothing() {
        assert_eq!(span([0.0, 10.0, f64::NAN], (0.0, 1.0)), (-0.5, 10.5));
        assert_eq!(span([3.0, 3.0], (0.0, 1.0)), (2.0, 4.0));
        assert_eq!(span([f64::NAN], (0.0, 1.0)), (0.0, 1.0));
    }
}
