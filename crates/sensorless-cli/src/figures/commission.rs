//! The commissioning figure: the rotor's speed and the current amplitude over the sequence, each stage
//! shaded.

use super::{Area, Figure, Pen, colour, err, font, grid, polyline, span};
use plotters::prelude::{ChartBuilder, DrawingBackend};
use plotters::style::Color;
use sensorless_sim::commission::CommissionRun;

/// The figure of one commissioning.
pub(crate) struct CommissionFigure<'a> {
    pub(crate) title: String,
    pub(crate) run: &'a CommissionRun,
}

impl Figure for CommissionFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1100, 700)
    }

    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String> {
        let (title, body) = root.split_vertically(40);
        super::centred(&title, self.title.clone(), 18)?;
        let panels = body.split_evenly((2, 1));
        let trace = &self.run.trace;
        let t_end = trace.last().map_or(1.0, |s| s.t);
        let series: [(&str, Vec<(f64, f64)>); 2] = [
            ("rotor speed (rpm)", trace.iter().map(|s| (s.t, s.speed_rpm)).collect()),
            ("current amplitude (A)", trace.iter().map(|s| (s.t, s.current)).collect()),
        ];
        for (area, (label, points)) in panels.iter().zip(series) {
            let (lo, hi) = span(points.iter().map(|p| p.1), (0.0, 1.0));
            let mut c = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(err)?;
            grid(&mut c.configure_mesh()).x_desc("time (s)").y_desc(label).draw().map_err(err)?;
            // Each stage's span, shaded in turn, named at its start.
            let mut start = 0.0;
            for (k, (stage, time)) in self.run.stage_times.iter().enumerate() {
                let shade = colour::CYCLE[k % colour::CYCLE.len()].mix(0.08);
                c.draw_series(std::iter::once(plotters::element::Rectangle::new(
                    [(start, lo), (start + time, hi)],
                    shade.filled(),
                )))
                .map_err(err)?;
                if *time > 0.02 * t_end {
                    c.draw_series(std::iter::once(plotters::element::Text::new(
                        stage.name().to_string(),
                        (start, hi),
                        font(11),
                    )))
                    .map_err(err)?;
                }
                start += time;
            }
            polyline(&mut c, &points, Pen::solid(colour::BLUE, 2))?;
        }
        Ok(())
    }
}
