//! The figure of one run: a strip of the drive's phases with the events marked (faults, restarts,
//! detections, motion checks), six panels over the run's time (speed; angle error; id and iq; voltages
//! and modulation index against the limit; NIS against its chi-square bounds and the divergence limit;
//! torque and load), and a close-up of the first pulse test with the phase currents of every pulse.

use super::{
    Area, Entry, Figure, Marker, Pen, band, centred, colour, err, font, grid, legend, markers, polyline,
    span, tick,
};
use crate::output::polarity_name;
use ekf::NisMonitor;
use plotters::chart::DualCoordChartContext;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::element::Text;
use plotters::prelude::{Cartesian2d, ChartBuilder, DrawingBackend, IntoLogRange, LogCoord, RGBColor};
use plotters::style::text_anchor::{HPos, Pos, VPos};
use sensorless_drive::{NIS_WINDOW, PhaseKind};
use sensorless_sim::{PulseKind, PulseRecord, Record, Trace};

/// What the figure draws its limits from: the drive's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Limits {
    /// The DC link the drive was configured for (V): the base of the modulation index.
    pub(crate) dc_voltage: f64,
    /// The controller's voltage limit as a modulation index (1 = the linear limit `Vdc/√3`).
    pub(crate) modulation_limit: f64,
    /// The mean NIS over the divergence window that counts as divergence.
    pub(crate) nis_limit: f64,
}

/// The figure of `trace`, titled `title`.
pub(crate) struct RunFigure<'a> {
    pub(crate) trace: &'a Trace,
    pub(crate) title: String,
    pub(crate) limits: Limits,
}

const WIDTH: u32 = 1280;
const LEGEND: u32 = 215;
const TITLE: u32 = 40;
const STRIP: u32 = 84;
const PANEL: u32 = 190;
const PANELS: u32 = 6;
const CLOSE_UP: u32 = 300;
/// Label areas shared by every panel, so that their time axes line up.
const LEFT_LABELS: u32 = 66;
const RIGHT_LABELS: u32 = 56;
/// Pulses further apart than this (s) belong to different tests.
const TEST_GAP: f64 = 2e-3;
/// Floor of the logarithmic NIS axis.
const NIS_FLOOR: f64 = 1e-3;

type Linear = Cartesian2d<RangedCoordf64, RangedCoordf64>;
/// A panel's chart: the primary axes on the left, and a secondary coordinate system that owns the right
/// label area (empty but for the voltage panel's modulation index), so that every panel's plotting
/// area has the same width.
type Chart<'a, DB, Y = RangedCoordf64> =
    DualCoordChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>, Linear>;

/// Where a time panel goes: its area, the time axis and the events it marks.
struct Panel<'p, DB: DrawingBackend> {
    area: &'p Area<DB>,
    x: (f64, f64),
    events: &'p [Event],
    /// The lowest panel, which names the time axis.
    bottom: bool,
}

impl<'p, DB: DrawingBackend> Panel<'p, DB> {
    /// The panel's chart (linear axes), with the event lines drawn first, behind the data; `secondary`
    /// scales the right axis as the left one divided by it, and names it.
    fn chart(
        &self,
        caption: &str,
        y: (f64, f64),
        y_desc: &str,
        secondary: Option<(f64, &str)>,
    ) -> Result<Chart<'p, DB>, String> {
        let x = self.x;
        let scale = secondary.map_or(1.0, |s| s.0);
        let mut chart = builder(self.area, caption, self.bottom)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)
            .map_err(err)?
            .set_secondary_coord(x.0..x.1, (y.0 / scale)..(y.1 / scale));
        mesh(&mut chart, y_desc, self.bottom)?;
        if let Some((_, desc)) = secondary {
            chart
                .configure_secondary_axes()
                .y_desc(desc)
                .y_label_formatter(&tick)
                .label_style(font(12))
                .axis_desc_style(font(13))
                .draw()
                .map_err(err)?;
        }
        for e in self.events {
            polyline(&mut *chart, &[(e.t, y.0), (e.t, y.1)], e.kind.pen())?;
        }
        Ok(chart)
    }
}

/// The builder of a time panel: caption, and the label areas every panel shares.
fn builder<'a, 'b, DB: DrawingBackend>(
    area: &'a Area<DB>,
    caption: &str,
    bottom: bool,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.caption(caption, font(14))
        .margin_right(8)
        .x_label_area_size(if bottom { 40 } else { 24 })
        .y_label_area_size(LEFT_LABELS)
        .right_y_label_area_size(RIGHT_LABELS);
    b
}

impl Figure for RunFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, TITLE + STRIP + PANELS * PANEL + CLOSE_UP)
    }

    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String> {
        let (title, rest) = root.split_vertically(TITLE);
        centred(&title, self.title.clone(), 20)?;
        let (strip, mut rest) = rest.split_vertically(STRIP);
        let x = (0.0, self.end());
        let events = events(self.trace);
        self.strip(&strip, x, &events)?;
        let r = &self.trace.records;
        for k in 0..PANELS {
            let (row, below) = rest.split_vertically(PANEL);
            rest = below;
            let (plot, key) = row.split_horizontally(WIDTH - LEGEND);
            let p = Panel { area: &plot, x, events: &events, bottom: k + 1 == PANELS };
            let entries = match k {
                0 => self.speed(&p, r)?,
                1 => self.angle_error(&p, r)?,
                2 => self.currents(&p, r)?,
                3 => self.voltages(&p, r)?,
                4 => self.nis(&p, r)?,
                _ => self.torque(&p, r)?,
            };
            legend(&key, 34, &entries)?;
        }
        let (plot, key) = rest.split_horizontally(WIDTH - LEGEND);
        let entries = self.close_up(&plot)?;
        legend(&key, 34, &entries)
    }
}

/// Something to mark on the time axis.
#[derive(Debug, Clone, PartialEq)]
struct Event {
    t: f64,
    kind: EventKind,
    label: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EventKind {
    Fault,
    Restart,
    Detection,
    Catch,
}

impl EventKind {
    const ALL: [EventKind; 4] =
        [EventKind::Fault, EventKind::Restart, EventKind::Detection, EventKind::Catch];

    fn pen(self) -> Pen {
        match self {
            EventKind::Fault => Pen::dashed(colour::RED, 2),
            EventKind::Restart => Pen::dashed(colour::ORANGE, 2),
            EventKind::Detection => Pen::solid(colour::GREEN, 1),
            EventKind::Catch => Pen::solid(colour::PURPLE, 1),
        }
    }

    fn name(self) -> &'static str {
        match self {
            EventKind::Fault => "fault",
            EventKind::Restart => "restart",
            EventKind::Detection => "detection",
            EventKind::Catch => "motion check",
        }
    }
}

/// The faults, restarts, detections and motion checks of `trace`, in time order.
fn events(trace: &Trace) -> Vec<Event> {
    let s = &trace.summary;
    let mut out: Vec<Event> = s
        .faults
        .iter()
        .map(|f| Event { t: f.t, kind: EventKind::Fault, label: f.reason.name().to_string() })
        .collect();
    // A restart is the drive leaving the fault phase; with the catch, its motion check's first short
    // comes before the next record.
    for w in trace.records.windows(2) {
        if w[0].phase == PhaseKind::Fault && w[1].phase != PhaseKind::Fault {
            let first_pulse = trace.pulses.iter().find(|p| p.t > w[0].t).map_or(w[1].t, |p| p.t.min(w[1].t));
            out.push(Event { t: first_pulse, kind: EventKind::Restart, label: "restart".into() });
        }
    }
    for d in &s.detections {
        let label = match (d.angle, d.error_deg) {
            (Some(a), Some(e)) => format!("detected {:.1}° ({e:+.1}°)", a.to_degrees().rem_euclid(360.0)),
            _ => format!("polarity {}", polarity_name(d.polarity)),
        };
        out.push(Event { t: d.t + d.test_time, kind: EventKind::Detection, label });
    }
    for c in &s.catches {
        let label = match (c.verdict, c.speed_found_rpm) {
            ("turning", Some(n)) => format!("caught at {n:.0} rpm"),
            (v, _) => v.to_string(),
        };
        out.push(Event { t: c.t, kind: EventKind::Catch, label });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// `c` blended with white, opaque: a band laid over another replaces it.
fn tint(c: RGBColor, amount: f64) -> RGBColor {
    let t = |v: u8| (255.0 - amount * (255.0 - f64::from(v))).round() as u8;
    RGBColor(t(c.0), t(c.1), t(c.2))
}

fn phase_colour(p: PhaseKind) -> RGBColor {
    match p {
        PhaseKind::Catch => colour::PURPLE,
        PhaseKind::Detect => colour::GREEN,
        PhaseKind::Commission => colour::BROWN,
        PhaseKind::Align => colour::PINK,
        PhaseKind::Seed => colour::OLIVE,
        PhaseKind::Run => colour::BLUE,
        PhaseKind::Fault => colour::RED,
    }
}

/// The phases over time: each record's phase until the next record, with the motion checks' shorts
/// and the pulse tests (which run between two records) laid over them.
fn phase_bands(trace: &Trace, end: f64) -> Vec<(f64, f64, PhaseKind)> {
    let r = &trace.records;
    let mut out: Vec<(f64, f64, PhaseKind)> = Vec::new();
    if let Some(first) = r.first()
        && first.t > 0.0
    {
        out.push((0.0, first.t, first.phase));
    }
    for (k, rec) in r.iter().enumerate() {
        let until = r.get(k + 1).map_or(end, |n| n.t);
        match out.last_mut() {
            Some(last) if last.2 == rec.phase && (last.1 - rec.t).abs() < 1e-12 => last.1 = until,
            _ => out.push((rec.t, until, rec.phase)),
        }
    }
    for test in clusters(&trace.pulses) {
        for p in test {
            let phase = if p.kind == PulseKind::Short { PhaseKind::Catch } else { PhaseKind::Detect };
            out.push((p.t, p.t + p.duration + p.decay_time.unwrap_or(0.0), phase));
        }
    }
    out
}

/// The pulses and shorts grouped into tests: a pause longer than [`TEST_GAP`] starts a new one.
fn clusters(pulses: &[PulseRecord]) -> Vec<&[PulseRecord]> {
    let mut out = Vec::new();
    let mut start = 0;
    for k in 1..=pulses.len() {
        let split = k == pulses.len() || {
            let prev = &pulses[k - 1];
            pulses[k].t - (prev.t + prev.duration + prev.decay_time.unwrap_or(0.0)) > TEST_GAP
        };
        if split && k > start {
            out.push(&pulses[start..k]);
            start = k;
        }
    }
    out
}

/// Points `(t, f(record))`, broken (NaN) where `keep` is false.
fn series(records: &[Record], keep: impl Fn(&Record) -> bool, f: impl Fn(&Record) -> f64) -> Vec<(f64, f64)> {
    records.iter().map(|r| (r.t, if keep(r) { f(r) } else { f64::NAN })).collect()
}

fn always(_: &Record) -> bool {
    true
}

/// The angle estimate exists once the estimator is seeded.
fn estimated(r: &Record) -> bool {
    matches!(r.phase, PhaseKind::Seed | PhaseKind::Run)
}

/// The commanded αβ voltage in the estimated rotor frame (the frame the controller works in).
fn v_dq(r: &Record) -> (f64, f64) {
    let (s, c) = r.theta_hat.sin_cos();
    (r.v_alpha * c + r.v_beta * s, -r.v_alpha * s + r.v_beta * c)
}

impl RunFigure<'_> {
    /// The end of the time axis: the last record's period, or the last pulse's decay.
    fn end(&self) -> f64 {
        let t = &self.trace;
        let records = t.records.last().map_or(0.0, |r| r.t + t.sample_time);
        let pulses = t.pulses.last().map_or(0.0, |p| p.t + p.duration + p.decay_time.unwrap_or(0.0));
        records.max(pulses).max(t.sample_time)
    }

    fn strip<DB: DrawingBackend>(
        &self,
        area: &Area<DB>,
        x: (f64, f64),
        events: &[Event],
    ) -> Result<(), String> {
        let (plot, key) = area.split_horizontally(WIDTH - LEGEND);
        let mut chart = ChartBuilder::on(&plot)
            .margin_right(8)
            .margin_top(4)
            .y_label_area_size(LEFT_LABELS)
            .right_y_label_area_size(RIGHT_LABELS)
            .build_cartesian_2d(x.0..x.1, 0.0..1.0)
            .map_err(err)?;
        let bands = phase_bands(self.trace, x.1);
        for &(a, b, p) in &bands {
            band(&mut chart, (a, 0.0), (b, 0.36), tint(phase_colour(p), 0.45), 1.0)?;
        }
        // Phase names where their band is wide enough to hold them.
        let px_per_s = f64::from(WIDTH - LEGEND - LEFT_LABELS - RIGHT_LABELS) / (x.1 - x.0);
        let name_style = font(12).color(&colour::BLACK).pos(Pos::new(HPos::Center, VPos::Center));
        for &(a, b, p) in &bands {
            if (b - a) * px_per_s > 9.0 * p.name().len() as f64 {
                chart
                    .draw_series(std::iter::once(Text::new(
                        p.name(),
                        (0.5 * (a + b), 0.18),
                        name_style.clone(),
                    )))
                    .map_err(err)?;
            }
        }
        // Event labels on three staggered rows above the bands, so that close events stay legible.
        let label_style = font(12).color(&colour::BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        for (k, e) in events.iter().enumerate() {
            let y = [0.88, 0.68, 0.48][k % 3];
            polyline(&mut chart, &[(e.t, 0.0), (e.t, y + 0.08)], e.kind.pen())?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!(" {}", e.label),
                    (e.t, y),
                    label_style.clone(),
                )))
                .map_err(err)?;
        }
        let entries: Vec<Entry> = EventKind::ALL.iter().map(|k| Entry::line(k.name(), k.pen())).collect();
        legend(&key, 12, &entries)
    }

    fn speed<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let reference = series(r, always, |r| r.speed_ref_rpm);
        let truth = series(r, always, |r| r.speed_rpm);
        let estimate = series(r, estimated, |r| r.speed_hat_rpm);
        let y = span(reference.iter().chain(&truth).chain(&estimate).map(|p| p.1), (-1.0, 1.0));
        let mut c = p.chart("Speed: reference, true and estimated", y, "rpm", None)?;
        let pens =
            [Pen::solid(colour::BLUE, 2), Pen::solid(colour::ORANGE, 1), Pen::dashed(colour::BLACK, 1)];
        polyline(&mut *c, &truth, pens[0])?;
        polyline(&mut *c, &estimate, pens[1])?;
        polyline(&mut *c, &reference, pens[2])?;
        Ok(vec![
            Entry::line("true", pens[0]),
            Entry::line("estimated", pens[1]),
            Entry::line("reference", pens[2]),
        ])
    }

    fn angle_error<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let e = series(r, estimated, |r| r.angle_error.to_degrees());
        let band_deg = sensorless_sim::trace::CONVERGENCE_BAND_DEG;
        let (lo, hi) = span(e.iter().map(|p| p.1), (-band_deg, band_deg));
        let y = (lo.min(-2.5 * band_deg).max(-185.0), hi.max(2.5 * band_deg).min(185.0));
        let mut c = p.chart("Angle error: estimated − true (from the seed on)", y, "electrical °", None)?;
        band(&mut *c, (p.x.0, -band_deg), (p.x.1, band_deg), colour::GREEN, 0.15)?;
        let pen = Pen::solid(colour::RED, 1);
        polyline(&mut *c, &e, pen)?;
        Ok(vec![
            Entry::line("error", pen),
            Entry {
                label: format!("±{band_deg}° (converged)"),
                pen: Pen::solid(colour::GREEN, 6),
                marker: None,
            },
        ])
    }

    fn currents<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let id = series(r, always, |r| r.i_d_meas);
        let iq = series(r, always, |r| r.i_q_meas);
        let id_ref = series(r, always, |r| r.i_d_ref);
        let iq_ref = series(r, always, |r| r.i_q_ref);
        let y = span([&id, &iq, &id_ref, &iq_ref].into_iter().flatten().map(|p| p.1), (-1.0, 1.0));
        let mut c = p.chart("Currents in the estimated rotor frame: measured and reference", y, "A", None)?;
        // The references thin, dashed and dark, over the wider measured lines: each shows through the
        // other.
        let pens = [
            Pen::solid(colour::BLUE, 2),
            Pen::solid(colour::ORANGE, 2),
            Pen::dashed(RGBColor(0, 0, 90), 1),
            Pen::dashed(RGBColor(110, 45, 0), 1),
        ];
        polyline(&mut *c, &id, pens[0])?;
        polyline(&mut *c, &iq, pens[1])?;
        polyline(&mut *c, &id_ref, pens[2])?;
        polyline(&mut *c, &iq_ref, pens[3])?;
        Ok(vec![
            Entry::line("id measured", pens[0]),
            Entry::line("iq measured", pens[1]),
            Entry::line("id reference", pens[2]),
            Entry::line("iq reference", pens[3]),
        ])
    }

    fn voltages<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let base = self.limits.dc_voltage / 3f64.sqrt();
        let limit = self.limits.modulation_limit * base;
        // The limit follows the link the drive measured (a sag lowers it); the index stays on the
        // configured link.
        let limit_line = series(r, always, |r| self.limits.modulation_limit * r.dc_voltage / 3f64.sqrt());
        let vd = series(r, always, |r| v_dq(r).0);
        let vq = series(r, always, |r| v_dq(r).1);
        let magnitude = series(r, always, |r| r.v_alpha.hypot(r.v_beta));
        let (lo, hi) = span([&vd, &vq, &magnitude].into_iter().flatten().map(|p| p.1), (0.0, limit));
        let y = (lo.min(-0.05 * limit), hi.max(1.08 * limit));
        let mut c = p.chart(
            "Commanded voltage (estimated frame) against the limit",
            y,
            "V",
            Some((base, "modulation index")),
        )?;
        let pens = [
            Pen::solid(colour::BLUE, 1),
            Pen::solid(colour::ORANGE, 1),
            Pen::solid(colour::GREEN, 2),
            Pen::dashed(colour::RED, 2),
        ];
        polyline(&mut *c, &vd, pens[0])?;
        polyline(&mut *c, &vq, pens[1])?;
        polyline(&mut *c, &magnitude, pens[2])?;
        polyline(&mut *c, &limit_line, pens[3])?;
        Ok(vec![
            Entry::line("vd", pens[0]),
            Entry::line("vq", pens[1]),
            Entry::line("|v|", pens[2]),
            Entry::line(format!("limit m = {}", self.limits.modulation_limit), pens[3]),
        ])
    }

    fn nis<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let x = p.x;
        let running = |r: &Record| r.phase == PhaseKind::Run;
        let floor = |v: f64| v.max(NIS_FLOOR);
        let per_sample = series(r, running, |r| floor(r.nis));
        let mean = window_mean(r);
        // The bounds of a consistent filter's windowed mean, as the drive's monitor computes them.
        let (lower, upper) = NisMonitor::<f64, NIS_WINDOW>::new(2, 0.95).map_err(err)?.bounds();
        let top =
            per_sample.iter().map(|p| p.1).filter(|v| v.is_finite()).fold(self.limits.nis_limit, f64::max);
        let caption =
            format!("Normalised innovation squared (2 measurements; mean over {NIS_WINDOW} samples)");
        let mut c: Chart<'_, DB, LogCoord<f64>> = builder(p.area, &caption, p.bottom)
            .build_cartesian_2d(x.0..x.1, (NIS_FLOOR..top * 3.0).log_scale())
            .map_err(err)?
            .set_secondary_coord(x.0..x.1, 0.0..1.0);
        mesh(&mut c, "NIS", p.bottom)?;
        for e in p.events {
            polyline(&mut *c, &[(e.t, NIS_FLOOR), (e.t, top * 3.0)], e.kind.pen())?;
        }
        let pens = [
            Pen::solid(colour::LIGHT, 1),
            Pen::solid(colour::BLUE, 2),
            Pen::dashed(colour::GREEN, 2),
            Pen::dashed(colour::RED, 2),
        ];
        polyline(&mut *c, &per_sample, pens[0])?;
        polyline(&mut *c, &mean, pens[1])?;
        for b in [lower, upper] {
            polyline(&mut *c, &[(x.0, b), (x.1, b)], pens[2])?;
        }
        polyline(&mut *c, &[(x.0, self.limits.nis_limit), (x.1, self.limits.nis_limit)], pens[3])?;
        Ok(vec![
            Entry::line("per sample", pens[0]),
            Entry::line(format!("mean of {NIS_WINDOW}"), pens[1]),
            Entry::line(format!("95 % bounds {lower:.2}–{upper:.2}"), pens[2]),
            Entry::line(format!("divergence {}", self.limits.nis_limit), pens[3]),
        ])
    }

    fn torque<DB: DrawingBackend>(&self, p: &Panel<'_, DB>, r: &[Record]) -> Result<Vec<Entry>, String> {
        let torque = series(r, always, |r| r.torque);
        let load = series(r, always, |r| r.load_torque);
        let y = span(torque.iter().chain(&load).map(|p| p.1), (-1.0, 1.0));
        let mut c = p.chart("Torque: electromagnetic (plant) and load", y, "N m", None)?;
        let pens = [Pen::solid(colour::BLUE, 1), Pen::dashed(colour::BLACK, 2)];
        polyline(&mut *c, &torque, pens[0])?;
        polyline(&mut *c, &load, pens[1])?;
        Ok(vec![Entry::line("electromagnetic", pens[0]), Entry::line("load", pens[1])])
    }

    /// The first test in close-up, pulse by pulse: the motion check's shorts and the pulse test's
    /// pulses in the order applied, each as three bars, the phase currents read at its end.
    fn close_up<DB: DrawingBackend>(&self, area: &Area<DB>) -> Result<Vec<Entry>, String> {
        let tests = clusters(&self.trace.pulses);
        let first = tests.iter().find(|t| t.iter().any(|p| p.kind != PulseKind::Short)).or(tests.first());
        let Some(&test) = first else {
            let mut c = ChartBuilder::on(area)
                .caption("No motion check or pulse test in this run", font(14))
                .x_label_area_size(40)
                .y_label_area_size(LEFT_LABELS)
                .build_cartesian_2d(0.0..1.0, -1.0..1.0)
                .map_err(err)?;
            c.configure_mesh().disable_mesh().label_style(font(12)).draw().map_err(err)?;
            return Ok(Vec::new());
        };
        let (caption, body) = area.split_vertically(24);
        centred(&caption, self.close_up_caption(test), 14)?;
        let shortest = test
            .iter()
            .filter(|p| p.kind != PulseKind::Short)
            .map(|p| p.duration)
            .fold(f64::INFINITY, f64::min);
        let marker_of = |p: &PulseRecord| match p.kind {
            PulseKind::Short => Marker::Cross,
            PulseKind::Pulse(_) if p.duration <= 1.5 * shortest => Marker::Circle,
            PulseKind::Pulse(_) => Marker::Triangle,
        };
        // Three parts, each on its own current scale: the motion check's shorts, the short pulses (the
        // saliency's small differences) and the long pulses (the polarity's large ones).
        let parts: Vec<(Vec<&PulseRecord>, &str)> = [
            (Marker::Cross, "motion-check shorts: duration (µs)"),
            (Marker::Circle, "short pulses: switch state (C1 C2 C3)"),
            (Marker::Triangle, "long pulses: switch state (C1 C2 C3)"),
        ]
        .into_iter()
        .map(|(m, desc)| (test.iter().filter(|p| marker_of(p) == m).collect::<Vec<_>>(), desc))
        .filter(|g| !g.0.is_empty())
        .collect();
        // Each part as wide as its count asks, and a sixth of the row at least.
        let width = f64::from(body.dim_in_pixel().0);
        let weights: Vec<f64> =
            parts.iter().map(|g| (g.0.len() as f64).max(test.len() as f64 / 6.0)).collect();
        let total: f64 = weights.iter().sum();
        let mut rest = body;
        for (k, (group, desc)) in parts.iter().enumerate() {
            let part = if k + 1 == parts.len() {
                rest.clone()
            } else {
                let (left, right) = rest.split_horizontally((width * weights[k] / total) as u32);
                rest = right;
                left
            };
            let labels: Vec<String> = group
                .iter()
                .map(|p| match p.kind {
                    PulseKind::Short => format!("{:.0}", p.duration * 1e6),
                    PulseKind::Pulse(v) => v.to_string(),
                })
                .collect();
            bars(&part, group, &labels, desc, k == 0, &marker_of)?;
        }
        let mut entries = vec![
            Entry::line("ia", Pen::solid(colour::BLUE, 6)),
            Entry::line("ib", Pen::solid(colour::ORANGE, 6)),
            Entry::line("ic", Pen::solid(colour::GREEN, 6)),
        ];
        let mut kinds: Vec<(Marker, f64)> = Vec::new();
        for p in test {
            let m = marker_of(p);
            if !kinds.iter().any(|k| k.0 == m) {
                kinds.push((m, p.duration));
            }
        }
        for (m, d) in kinds {
            let label = match m {
                Marker::Cross => "motion-check short".to_string(),
                Marker::Circle => format!("short pulse, {:.0} µs", d * 1e6),
                Marker::Triangle => format!("long pulse, {:.0} µs", d * 1e6),
            };
            entries.push(Entry::marker(label, colour::BLACK, m));
        }
        Ok(entries)
    }

    fn close_up_caption(&self, test: &[PulseRecord]) -> String {
        let shorts = test.iter().filter(|p| p.kind == PulseKind::Short).count();
        let (from, to) = (test[0].t, test.last().map_or(test[0].t, |p| p.t + p.duration));
        let mut parts = Vec::new();
        if shorts > 0 {
            let verdict = self
                .trace
                .summary
                .catches
                .iter()
                .find(|c| c.t >= from - 1e-9)
                .map_or(String::new(), |c| format!(": {}", c.verdict));
            parts.push(format!("motion check, {shorts} shorts{verdict}"));
        }
        let detection = self.trace.summary.detections.iter().find(|d| d.t >= from - 1e-9 && d.t <= to + 1e-9);
        if let Some(d) = detection {
            let found = match (d.angle, d.error_deg) {
                (Some(a), Some(e)) => format!(
                    "θ = {:.1}° (true {:.1}°, error {e:+.1}°)",
                    a.to_degrees().rem_euclid(360.0),
                    d.true_angle.to_degrees().rem_euclid(360.0)
                ),
                _ => "no full angle".to_string(),
            };
            parts.push(format!(
                "pulse test, {} pulses in {:.1} ms: {found}, polarity {} (margin {:.2})",
                d.pulses,
                d.test_time * 1e3,
                polarity_name(d.polarity),
                d.margin
            ));
        }
        format!("The first test, from {:.1} ms: {}", from * 1e3, parts.join("; "))
    }
}

/// One part of the close-up: a group of three bars per pulse (the phase currents at its end) with the
/// pulse's marker on each bar's end, labelled `labels` under the axis. `first` carries the current axis.
fn bars<DB: DrawingBackend>(
    area: &Area<DB>,
    group: &[&PulseRecord],
    labels: &[String],
    desc: &str,
    first: bool,
    marker_of: &dyn Fn(&PulseRecord) -> Marker,
) -> Result<(), String> {
    let n = group.len() as f64;
    let y = span(group.iter().flat_map(|p| p.measured.to_array()).chain([0.0]), (-1.0, 1.0));
    // Currents too small to read (a rotor at rest under a short) still get an axis of ±0.1 A.
    let y = (y.0.min(-0.1), y.1.max(0.1));
    let mut c = ChartBuilder::on(area)
        .margin_right(8)
        .x_label_area_size(44)
        .y_label_area_size(if first { LEFT_LABELS } else { 44 })
        .build_cartesian_2d(-0.6..n - 0.4, y.0..y.1)
        .map_err(err)?;
    grid(&mut c.configure_mesh())
        .disable_x_mesh()
        .x_labels(0)
        .x_desc(desc)
        .y_desc(if first { "phase current at the end (A)" } else { "" })
        .draw()
        .map_err(err)?;
    polyline(&mut c, &[(-0.6, 0.0), (n - 0.4, 0.0)], Pen::solid(colour::GREY, 1))?;
    let phases = [colour::BLUE, colour::ORANGE, colour::GREEN];
    for (k, p) in group.iter().enumerate() {
        let i = p.measured.to_array();
        for (j, c0) in phases.into_iter().enumerate() {
            let x = k as f64 + (j as f64 - 1.0) * 0.26;
            band(&mut c, (x - 0.11, 0.0), (x + 0.11, i[j]), c0, 1.0)?;
            markers(&mut c, &[(x, i[j])], marker_of(p), colour::BLACK)?;
        }
    }
    // The labels just under the axis: each pulse's vector or each short's duration.
    let below = y.0 - 0.03 * (y.1 - y.0);
    let style = font(11).color(&colour::BLACK).pos(Pos::new(HPos::Center, VPos::Top));
    // Every label where they fit, every second or third where they would overlap.
    let slot = f64::from(area.dim_in_pixel().0) / n.max(1.0);
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(1) as f64;
    let every = (7.0 * longest / slot).ceil().max(1.0) as usize;
    for (k, l) in labels.iter().enumerate().step_by(every) {
        c.draw_series(std::iter::once(Text::new(l.clone(), (k as f64, below), style.clone())))
            .map_err(err)?;
    }
    Ok(())
}

/// The windowed mean NIS of the run samples, restarted wherever the run is interrupted (the drive's
/// monitor starts empty after a fault).
fn window_mean(r: &[Record]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(r.len());
    let mut window: std::collections::VecDeque<f64> = std::collections::VecDeque::with_capacity(NIS_WINDOW);
    for rec in r {
        if rec.phase != PhaseKind::Run {
            window.clear();
            out.push((rec.t, f64::NAN));
            continue;
        }
        if window.len() == NIS_WINDOW {
            window.pop_front();
        }
        window.push_back(rec.nis);
        let full = window.len() == NIS_WINDOW;
        let mean = window.iter().sum::<f64>() / window.len() as f64;
        out.push((rec.t, if full { mean.max(NIS_FLOOR) } else { f64::NAN }));
    }
    out
}

fn mesh<DB, Y>(c: &mut Chart<'_, DB, Y>, y_desc: &str, bottom: bool) -> Result<(), String>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut m = c.configure_mesh();
    grid(&mut m).y_desc(y_desc);
    if bottom {
        m.x_desc("time (s)");
    }
    m.draw().map_err(err)
}
