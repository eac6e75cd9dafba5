//! The fit's steering plot (as Figs. 24–26): per log, the driver's steering-wheel angle
//! against the fitted model's, closed and open loop, with the run plots' helpers.

use plotters::prelude::*;

use super::{SIZE, err, padded, render};
use crate::model::scenario::replay::SteeringSeries;

/// Most logs drawn in one plot (one panel each).
pub const MAX_PANELS: usize = 4;

/// Driver against model steering-wheel angle, degrees, one panel per log (at most
/// [`MAX_PANELS`]).
pub fn fit_steering_svg(title: &str, series: &[SteeringSeries]) -> String {
    let deg = 180.0 / std::f64::consts::PI;
    let panels = series.len().clamp(1, MAX_PANELS);
    render((SIZE.0, 300 * panels as u32 + 40), |root| {
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let areas = root.split_evenly((panels, 1));
        for (i, (s, area)) in series.iter().zip(areas.iter()).enumerate() {
            let (t0, t1) = (
                s.times.first().copied().unwrap_or(0.0),
                s.times.last().copied().unwrap_or(1.0).max(1e-6),
            );
            let values = s
                .driver
                .iter()
                .chain(&s.closed_loop)
                .chain(&s.open_loop)
                .map(|v| v * deg);
            let (lo, hi) = padded(values, 0.05);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("log {i}"), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(t0..t1, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc("steering-wheel angle (deg)")
                .draw()
                .map_err(err)?;
            let line = |v: &[f64]| {
                s.times
                    .iter()
                    .zip(v)
                    .map(|(t, a)| (*t, a * deg))
                    .collect::<Vec<_>>()
            };
            for (values, color, label) in [
                (&s.driver, BLACK, "driver"),
                (&s.closed_loop, BLUE, "model, closed loop"),
                (&s.open_loop, RED, "model, open loop"),
            ] {
                chart
                    .draw_series(LineSeries::new(line(values), color.stroke_width(2)))
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        Ok(())
    })
}
