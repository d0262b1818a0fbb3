//! The figure of a detector sweep: the worst error (modulo 180°) over the trials against the rotor
//! angle, once on a linear angle axis and once as a polar plot (radius = error, angle = rotor angle), one
//! line per magnetic model and noise level.

use super::{Area, Entry, Figure, Pen, centred, colour, err, font, grid, legend, polyline, span};
use plotters::element::Text;
use plotters::prelude::{ChartBuilder, DrawingBackend};
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One line of the figure: its name and `(rotor angle °, error °)` points in angle order.
pub(crate) struct Group {
    pub(crate) name: String,
    pub(crate) points: Vec<(f64, f64)>,
}

/// The sweep's figure.
pub(crate) struct DetectionFigure {
    pub(crate) title: String,
    pub(crate) groups: Vec<Group>,
}

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 600;
const TITLE: u32 = 40;
const LEGEND: u32 = 200;
/// Side of the polar plot's square.
const POLAR: u32 = HEIGHT - TITLE;

impl DetectionFigure {
    fn pens(&self) -> Vec<Pen> {
        (0..self.groups.len()).map(|k| Pen::solid(colour::CYCLE[k % colour::CYCLE.len()], 2)).collect()
    }

    /// The largest error of any group (degrees), 1° at least.
    fn worst(&self) -> f64 {
        self.groups.iter().flat_map(|g| g.points.iter().map(|p| p.1)).fold(1.0, f64::max)
    }
}

impl Figure for DetectionFigure {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &Area<DB>) -> Result<(), String> {
        let (title, body) = root.split_vertically(TITLE);
        centred(&title, self.title.clone(), 18)?;
        let (linear, rest) = body.split_horizontally(WIDTH - LEGEND - POLAR);
        let (polar, key) = rest.split_horizontally(POLAR);
        self.linear(&linear)?;
        self.polar(&polar)?;
        let pens = self.pens();
        let entries: Vec<Entry> =
            self.groups.iter().zip(pens).map(|(g, p)| Entry::line(g.name.clone(), p)).collect();
        legend(&key, 40, &entries)
    }
}

impl DetectionFigure {
    fn linear<DB: DrawingBackend>(&self, area: &Area<DB>) -> Result<(), String> {
        let (_, hi) = span([0.0, self.worst()], (0.0, 1.0));
        let mut c = ChartBuilder::on(area)
            .caption("Against the rotor angle", font(14))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..360.0, 0.0..hi)
            .map_err(err)?;
        grid(&mut c.configure_mesh())
            .x_desc("rotor angle θ (electrical °)")
            .y_desc("worst |error| mod 180° (electrical °)")
            .x_labels(13)
            .draw()
            .map_err(err)?;
        for (g, pen) in self.groups.iter().zip(self.pens()) {
            polyline(&mut c, &g.points, pen)?;
        }
        Ok(())
    }

    /// Rings of equal error, spokes every 30° of rotor angle (0° to the right, counter-clockwise, as the
    /// angle is measured from phase a), and each group as a closed line.
    fn polar<DB: DrawingBackend>(&self, area: &Area<DB>) -> Result<(), String> {
        let step = tick_step(self.worst(), 4.0);
        let radius = (self.worst() / step).ceil() * step;
        let r = radius * 1.18;
        let mut c = ChartBuilder::on(area)
            .caption("Polar: radius = worst |error|", font(14))
            .margin(10)
            .build_cartesian_2d(-r..r, -r..r)
            .map_err(err)?;
        let grid = Pen::solid(colour::LIGHT, 1);
        let circle = |rad: f64| -> Vec<(f64, f64)> {
            (0..=180)
                .map(|k| f64::from(k) * 2f64.to_radians())
                .map(|a| (rad * a.cos(), rad * a.sin()))
                .collect()
        };
        let label = font(11).color(&colour::GREY).pos(Pos::new(HPos::Left, VPos::Bottom));
        let mut ring = step;
        while ring <= radius + 1e-9 * step {
            polyline(&mut c, &circle(ring), grid)?;
            let at = 80f64.to_radians();
            c.draw_series(std::iter::once(Text::new(
                format!("{}°", fmt_step(ring, step)),
                (ring * at.cos(), ring * at.sin()),
                label.clone(),
            )))
            .map_err(err)?;
            ring += step;
        }
        let spoke_label = font(12).color(&colour::BLACK).pos(Pos::new(HPos::Center, VPos::Center));
        for k in 0..12 {
            let a = f64::from(k * 30).to_radians();
            polyline(&mut c, &[(0.0, 0.0), (radius * a.cos(), radius * a.sin())], grid)?;
            let at = radius * 1.09;
            c.draw_series(std::iter::once(Text::new(
                format!("{}°", k * 30),
                (at * a.cos(), at * a.sin()),
                spoke_label.clone(),
            )))
            .map_err(err)?;
        }
        // The noisiest (outermost) first, so that the quieter lines inside stay visible.
        for (g, pen) in self.groups.iter().zip(self.pens()).rev() {
            let pen = Pen { width: 1, ..pen };
            let mut pts: Vec<(f64, f64)> = g
                .points
                .iter()
                .map(|&(deg, e)| {
                    let a = deg.to_radians();
                    (e * a.cos(), e * a.sin())
                })
                .collect();
            // A full turn of samples closes on itself.
            if let Some(&p0) = pts.first() {
                pts.push(p0);
            }
            polyline(&mut c, &pts, pen)?;
        }
        Ok(())
    }
}

/// A round tick step (1, 2 or 5 × 10^k) giving about `target` ticks over `span`.
fn tick_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// `v` with as many decimals as `step` needs.
fn fmt_step(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(tick_step(10.0, 8.0), 1.0);
        assert_eq!(tick_step(360.0, 8.0), 50.0);
        assert_eq!(tick_step(0.3, 8.0), 0.05);
        assert_eq!(fmt_step(0.15, 0.05), "0.15");
        assert_eq!(fmt_step(4.0, 2.0), "4");
    }
}
