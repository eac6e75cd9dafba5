//! Rendering of results (SVG plots, CSV): pure functions returning strings.
//!
//! [`trajectory_svg`] draws the scene as in the paper's Fig. 7 (road edges, the ego solid and
//! the obstacles hollow at regular times), [`steering_svg`] the steering-wheel angle and its
//! change per driver step (Figs. 11–13), [`task_difficulty_svg`] demand, capability and task
//! difficulty per side (Figs. 8–10); [`fit::fit_steering_svg`] a fit's driver against model
//! steering (Figs. 24–26).

pub mod fit;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::scenario::RunResult;

/// Plot size, pixels.
const SIZE: (u32, u32) = (1000, 600);
/// Number of box snapshots drawn along the trajectory.
const SNAPSHOTS: usize = 12;

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Render with `draw` into an SVG string; a drawing error is written as an SVG comment.
fn render(size: (u32, u32), draw: impl FnOnce(&Area<'_>) -> Result<(), String>) -> String {
    let mut out = String::new();
    let result = {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        let r = root
            .fill(&WHITE)
            .map_err(|e| e.to_string())
            .and_then(|_| draw(&root));
        let p = root.present().map_err(|e| e.to_string());
        r.and(p)
    };
    if let Err(e) = result {
        let e = e.replace("--", "- -");
        out.push_str(&format!("<!-- plot error: {e} -->"));
    }
    out
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Range of values padded by `pad` fraction, never empty.
fn padded(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-6 {
        return (lo - 1.0, hi + 1.0);
    }
    let span = hi - lo;
    (lo - pad * span, hi + pad * span)
}

/// Rectangle corners of a box of `length` × `width` at `(x, y)` heading `yaw`.
fn corners(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> Vec<(f64, f64)> {
    let (s, c) = yaw.sin_cos();
    [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        .iter()
        .map(|(a, b)| {
            let (px, py) = (a * 0.5 * length, b * 0.5 * width);
            (x + c * px - s * py, y + s * px + c * py)
        })
        .collect()
}

/// The scene from above: road edges, the ego's path and box (solid) and the obstacles'
/// boxes (hollow) at regular times, as in Fig. 7. When the scene is much longer than wide
/// the lateral scale is exaggerated (said in the caption).
pub fn trajectory_svg(result: &RunResult) -> String {
    let s = &result.summary;
    let tr = &result.trace;
    let (Some(t), Some(x), Some(y), Some(yaw)) = (
        tr.column("t"),
        tr.column("x"),
        tr.column("y"),
        tr.column("yaw"),
    ) else {
        return render(SIZE, |_| Err("trace has no t/x/y/yaw".into()));
    };
    let scenario = &s.scenario;
    let obstacle_cols: Vec<_> = scenario
        .obstacles
        .iter()
        .map(|o| {
            (
                o,
                tr.column(&format!("obstacle_{}_x", o.id)),
                tr.column(&format!("obstacle_{}_y", o.id)),
                tr.column(&format!("obstacle_{}_yaw", o.id)),
            )
        })
        .collect();
    // The range covers the ego's path and the obstacles, and the edges within it.
    // Boxes reach half their diagonal beyond their centres.
    let ego_r = 0.5 * s.ego_length.hypot(s.ego_width);
    let mut xs: Vec<f64> = x.iter().flat_map(|v| [v - ego_r, v + ego_r]).collect();
    let mut ys: Vec<f64> = y.iter().flat_map(|v| [v - ego_r, v + ego_r]).collect();
    for (o, ox, oy, _) in &obstacle_cols {
        let r = 0.5 * o.length.hypot(o.width);
        xs.extend(ox.unwrap_or(&[]).iter().flat_map(|v| [v - r, v + r]));
        ys.extend(oy.unwrap_or(&[]).iter().flat_map(|v| [v - r, v + r]));
    }
    let (x_lo, x_hi) = padded(xs.iter().copied(), 0.02);
    // Edge segments that overlap the x range.
    for e in &scenario.road_edges {
        for w in e.points.windows(2) {
            let (a, b) = (w[0], w[1]);
            if a.x.max(b.x) >= x_lo && a.x.min(b.x) <= x_hi {
                ys.extend([a.y, b.y]);
            }
        }
    }
    let (mut y_lo, mut y_hi) = padded(ys.iter().copied(), 0.1);
    let (mut x_lo, mut x_hi) = (x_lo, x_hi);
    // Equal scales when the aspect allows, else the lateral scale is exaggerated.
    let plot_aspect = (SIZE.0 as f64 - 100.0) / (SIZE.1 as f64 - 110.0);
    let data_aspect = (x_hi - x_lo) / (y_hi - y_lo);
    let exaggerated = data_aspect > 4.0 * plot_aspect;
    if !exaggerated {
        if data_aspect > plot_aspect {
            let mid = 0.5 * (y_lo + y_hi);
            let half = 0.5 * (x_hi - x_lo) / plot_aspect;
            (y_lo, y_hi) = (mid - half, mid + half);
        } else {
            let mid = 0.5 * (x_lo + x_hi);
            let half = 0.5 * (y_hi - y_lo) * plot_aspect;
            (x_lo, x_hi) = (mid - half, mid + half);
        }
    }
    let caption = format!(
        "{}: trajectory{}{}",
        scenario.name,
        if exaggerated {
            " (lateral scale exaggerated)"
        } else {
            ""
        },
        match &s.collision {
            Some(c) => format!(", collision with {} at {:.2} s", c.object, c.time),
            None => ", no collision".to_string(),
        }
    );
    let n = t.len();
    let snapshot_rows: Vec<usize> = if n == 0 {
        Vec::new()
    } else {
        let mut v: Vec<usize> = (0..SNAPSHOTS)
            .map(|i| i * (n - 1) / (SNAPSHOTS - 1))
            .collect();
        v.dedup();
        v
    };
    render(SIZE, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()
            .map_err(err)?;
        let edge_colors = [BLACK, RGBColor(120, 120, 120), RGBColor(90, 60, 20)];
        for (i, e) in scenario.road_edges.iter().enumerate() {
            let color = edge_colors[i % edge_colors.len()];
            chart
                .draw_series(LineSeries::new(
                    e.points.iter().map(|p| (p.x, p.y)),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(format!("edge {}", e.id))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .draw_series(LineSeries::new(
                x.iter().zip(y).map(|(a, b)| (*a, *b)),
                BLUE.stroke_width(1),
            ))
            .map_err(err)?
            .label("ego")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLUE.mix(0.6).filled()));
        let ego_style = BLUE.mix(0.45).filled();
        chart
            .draw_series(snapshot_rows.iter().map(|&i| {
                Polygon::new(
                    corners(x[i], y[i], yaw[i], s.ego_length, s.ego_width),
                    ego_style,
                )
            }))
            .map_err(err)?;
        let palette = [RED, MAGENTA, GREEN, CYAN, RGBColor(200, 120, 0)];
        for (k, (o, ox, oy, oyaw)) in obstacle_cols.iter().enumerate() {
            let (Some(ox), Some(oy), Some(oyaw)) = (ox, oy, oyaw) else {
                continue;
            };
            let color = palette[k % palette.len()];
            chart
                .draw_series(snapshot_rows.iter().map(|&i| {
                    let mut c = corners(ox[i], oy[i], oyaw[i], o.length, o.width);
                    c.push(c[0]);
                    PathElement::new(c, color.stroke_width(2))
                }))
                .map_err(err)?
                .label(o.id.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(err)
    })
}

/// Time series panels: each is (title, y label, [(column, legend, color)]).
type Panel<'a> = (&'a str, &'a str, Vec<(String, String, RGBColor, f64)>);

fn series_svg(result: &RunResult, title: &str, panels: &[Panel<'_>]) -> String {
    let tr = &result.trace;
    let Some(t) = tr.column("t") else {
        return render(SIZE, |_| Err("trace has no t".into()));
    };
    let (t_lo, t_hi) = padded(t.iter().copied(), 0.0);
    let height = SIZE.1 / 2 * panels.len() as u32 + 40;
    render((SIZE.0, height), |root| {
        let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, (name, ylabel, series)) in areas.iter().zip(panels) {
            let values = series.iter().flat_map(|(c, _, _, scale)| {
                tr.column(c).unwrap_or(&[]).iter().map(move |v| v * scale)
            });
            let (y_lo, y_hi) = padded(values.chain([0.0]), 0.08);
            let mut chart = ChartBuilder::on(area)
                .caption(*name, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(t_lo..t_hi, y_lo..y_hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(*ylabel)
                .draw()
                .map_err(err)?;
            for (col, legend, color, scale) in series {
                let Some(values) = tr.column(col) else {
                    continue;
                };
                let color = *color;
                chart
                    .draw_series(LineSeries::new(
                        t.iter().zip(values).map(|(a, b)| (*a, b * scale)),
                        color.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label(legend.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(err)?;
        }
        Ok(())
    })
}

/// Steering-wheel angle and its change per driver step against time, degrees (Figs. 11–13).
pub fn steering_svg(result: &RunResult) -> String {
    let deg = 180.0 / std::f64::consts::PI;
    let ratio = result
        .trace
        .column("steering_angle")
        .zip(result.trace.column("steering_wheel_angle"))
        .and_then(|(a, w)| {
            a.iter()
                .zip(w)
                .find(|(a, _)| a.abs() > 1e-9)
                .map(|(a, w)| w / a)
        })
        .unwrap_or(16.0);
    let name = &result.summary.scenario.name;
    series_svg(
        result,
        &format!("{name}: steering"),
        &[
            (
                "steering-wheel angle",
                "angle (deg)",
                vec![(
                    "steering_wheel_angle".into(),
                    "steering-wheel angle".into(),
                    BLUE,
                    deg,
                )],
            ),
            (
                "steering-wheel angle change per driver step",
                "change (deg)",
                vec![(
                    "steering_change".into(),
                    "steering-wheel change".into(),
                    RED,
                    deg * ratio,
                )],
            ),
        ],
    )
}

/// Demand D, capability C and task difficulty TD of the most demanding object on each side
/// against time, 1/s (Figs. 8–10).
pub fn task_difficulty_svg(result: &RunResult) -> String {
    let name = &result.summary.scenario.name;
    let side = |s: &str| {
        vec![
            (format!("demand_{s}"), "demand D".to_string(), RED, 1.0),
            (
                format!("capability_{s}"),
                "capability C".to_string(),
                BLUE,
                1.0,
            ),
            (
                format!("task_difficulty_{s}"),
                "task difficulty TD".to_string(),
                BLACK,
                1.0,
            ),
        ]
    };
    series_svg(
        result,
        &format!("{name}: task difficulty"),
        &[
            ("left side", "1/s", side("left")),
            ("right side", "1/s", side("right")),
        ],
    )
}
