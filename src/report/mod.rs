//! Rendering of results (SVG plots, CSV): pure functions returning strings.
//!
//! [`trajectory_svg`] draws the scene as in the paper's Fig. 7 (road edges, the ego solid and
//! the obstacles hollow at regular times, each ego outline marked with its time),
//! [`steering_svg`] the steering-wheel angle and its change per driver step (Figs. 11–13),
//! [`task_difficulty_svg`] demand, capability and task difficulty per side (Figs. 8–10).
//!
//! Every title says what was run ([`run_title`]: scenario, speed, driver); legends sit in a
//! column right of the plot, never over the data. The capability C = 1/TTA reaches
//! thousands of 1/s when an avoidance is nearly done (TTA → 0), which would flatten D and
//! TD: the axis is scaled to D and TD and C is clipped at its top, the legend giving C's
//! peak.
//! [`fit::fit_steering_svg`] draws a fit's driver against the model's steering (Figs. 24–26).

pub mod fit;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::scenario::RunResult;
use crate::model::types::DriverParameters;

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

/// Width of the legend column right of the plots, pixels.
const LEGEND_WIDTH: u32 = 230;

/// How a legend entry is drawn.
#[derive(Debug, Clone, Copy)]
enum Mark {
    /// A line (a time series, a road edge).
    Line(RGBColor),
    /// A filled box (the ego).
    Filled(RGBColor),
    /// A hollow box (an obstacle).
    Hollow(RGBColor),
    /// Text only.
    Note,
}

/// Draw `entries` as a column in `area` (beside the plot), from `top` pixels down.
fn draw_legend(area: &Area<'_>, top: i32, entries: &[(String, Mark)]) -> Result<(), String> {
    let font = ("sans-serif", 15).into_font();
    for (i, (label, mark)) in entries.iter().enumerate() {
        let y = top + 24 * i as i32;
        let (x0, x1) = (8, 32);
        match *mark {
            Mark::Line(c) => area
                .draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(2)))
                .map_err(err)?,
            Mark::Filled(c) => area
                .draw(&Rectangle::new(
                    [(x0, y - 6), (x1, y + 6)],
                    c.mix(0.6).filled(),
                ))
                .map_err(err)?,
            Mark::Hollow(c) => area
                .draw(&Rectangle::new(
                    [(x0, y - 6), (x1, y + 6)],
                    c.stroke_width(2),
                ))
                .map_err(err)?,
            Mark::Note => {}
        }
        // A note is indented under the entry it qualifies.
        let x = if matches!(mark, Mark::Note) {
            x0 + 12
        } else {
            x1 + 8
        };
        area.draw(&Text::new(label.clone(), (x, y - 8), font.clone()))
            .map_err(err)?;
    }
    Ok(())
}

/// The driver in words: the ideal one, or its parameters (eqs. 48–49).
pub fn driver_words(d: &DriverParameters) -> String {
    if *d == DriverParameters::ideal() {
        return "ideal driver".to_owned();
    }
    let rate = d.max_steering_wheel_rate.map_or_else(
        || "no rate cap".to_owned(),
        |r| format!("δ̇max {r:.2} rad/s"),
    );
    format!(
        "driver K_sen {:.2}, TD_min {:.2} 1/s, {rate}",
        d.sensitivity_gain, d.min_difficulty
    )
}

/// What was run: the scenario, its speed, the driver (and its profile when it came from
/// one), and the plant when it is not the default.
pub fn run_title(result: &RunResult) -> String {
    let s = &result.summary.scenario;
    let mut title = format!(
        "{} at {:.0} km/h, {}",
        s.name,
        s.ego.speed_kmh,
        driver_words(&s.driver)
    );
    if let Some(profile) = &s.driver_profile {
        title.push_str(&format!(" (profile {profile})"));
    }
    if s.plant != crate::model::scenario::spec::DEFAULT_PLANT {
        title.push_str(&format!(", {} plant", s.plant.name()));
    }
    title
}

/// The scene from above: road edges, the ego's path and box (solid) and the obstacles'
/// boxes (hollow) at regular times, as in Fig. 7. When the scene is much longer than wide
/// the lateral scale is exaggerated (said in the caption).
pub fn trajectory_svg(result: &RunResult) -> String {
    trajectory_svg_with(result, None, "")
}

/// A second ego path drawn over a trajectory plot: its legend and points.
struct Overlay<'a> {
    legend: String,
    x: &'a [f64],
    y: &'a [f64],
}

/// An assessment's prediction ([`crate::model::assess`]) drawn as the run plots are: the
/// driver's predicted path and boxes, the obstacles extrapolated, the road edges, and the
/// ideal driver's path from the same state as a line; the caption says `intervene_by`.
pub fn assessment_svg(a: &crate::model::assess::Assessment) -> String {
    let ideal = &a.ideal.run.trace;
    let (x, y) = (
        ideal.column("x").unwrap_or(&[]),
        ideal.column("y").unwrap_or(&[]),
    );
    let legend = match &a.ideal.collision {
        Some(c) => format!("ideal driver: hits {} at {:.2} s", c.object, c.time),
        None => "ideal driver: no collision".to_owned(),
    };
    let suffix = match a.intervene_by {
        None => String::new(),
        Some(t) => format!(", intervene by {t:.2} s"),
    };
    trajectory_svg_with(&a.driver.run, Some(Overlay { legend, x, y }), &suffix)
}

fn trajectory_svg_with(result: &RunResult, overlay: Option<Overlay<'_>>, suffix: &str) -> String {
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
    if let Some(o) = &overlay {
        xs.extend(o.x.iter().flat_map(|v| [v - ego_r, v + ego_r]));
        ys.extend(o.y.iter().flat_map(|v| [v - ego_r, v + ego_r]));
    }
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
    let plot_aspect = (SIZE.0 as f64 - LEGEND_WIDTH as f64 - 100.0) / (SIZE.1 as f64 - 110.0);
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
        "{}: trajectory{}{}{suffix}",
        run_title(result),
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
    let every = if snapshot_rows.len() > 1 {
        t[snapshot_rows[1]] - t[snapshot_rows[0]]
    } else {
        0.0
    };
    render(SIZE, |root| {
        let root = root.titled(&caption, ("sans-serif", 19)).map_err(err)?;
        let (plot, side) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
        let mut chart = ChartBuilder::on(&plot)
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
        let mut legend = Vec::new();
        let edge_colors = [BLACK, RGBColor(120, 120, 120), RGBColor(90, 60, 20)];
        for (i, e) in scenario.road_edges.iter().enumerate() {
            let color = edge_colors[i % edge_colors.len()];
            chart
                .draw_series(LineSeries::new(
                    e.points.iter().map(|p| (p.x, p.y)),
                    color.stroke_width(2),
                ))
                .map_err(err)?;
            legend.push((format!("edge {}", e.id), Mark::Line(color)));
        }
        chart
            .draw_series(LineSeries::new(
                x.iter().zip(y).map(|(a, b)| (*a, *b)),
                BLUE.stroke_width(1),
            ))
            .map_err(err)?;
        legend.push(("ego".to_owned(), Mark::Filled(BLUE)));
        if let Some(o) = &overlay {
            let color = RGBColor(0, 150, 60);
            chart
                .draw_series(LineSeries::new(
                    o.x.iter().zip(o.y).map(|(a, b)| (*a, *b)),
                    color.stroke_width(2),
                ))
                .map_err(err)?;
            legend.push((o.legend.clone(), Mark::Line(color)));
        }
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
                .map_err(err)?;
            legend.push((o.id.clone(), Mark::Hollow(color)));
        }
        // Each ego outline's time, alternately above and below it (neighbours overlap when
        // the ego is slow); the obstacles' outlines are at the same times.
        let font = ("sans-serif", 12).into_font().color(&RGBColor(20, 20, 120));
        chart
            .draw_series(snapshot_rows.iter().enumerate().map(|(k, &i)| {
                let dy = if k % 2 == 0 { -26 } else { 14 };
                EmptyElement::at((x[i], y[i]))
                    + Text::new(format!("{:.1} s", t[i]), (-12, dy), font.clone())
            }))
            .map_err(err)?;
        legend.push((format!("outlines every {every:.2} s"), Mark::Note));
        draw_legend(&side, 30, &legend)
    })
}

/// One curve of a time-series panel.
struct Curve {
    /// The trace column.
    column: String,
    /// Its legend.
    legend: String,
    color: RGBColor,
    /// Factor applied to the column (unit conversion).
    scale: f64,
    /// Left out of the axis range and clipped at its top (the capability's spikes).
    clipped: bool,
}

impl Curve {
    fn new(column: impl Into<String>, legend: impl Into<String>, color: RGBColor) -> Self {
        Self {
            column: column.into(),
            legend: legend.into(),
            color,
            scale: 1.0,
            clipped: false,
        }
    }
}

/// A time-series panel: its caption, y label and curves.
struct Panel {
    name: String,
    ylabel: String,
    curves: Vec<Curve>,
    /// The axis reaches at least this high (a difficulty of 10⁻⁵ 1/s is no difficulty:
    /// it is drawn as the flat line it is, not magnified to fill the panel).
    min_top: f64,
}

fn series_svg(result: &RunResult, title: &str, panels: &[Panel]) -> String {
    let tr = &result.trace;
    let Some(t) = tr.column("t") else {
        return render(SIZE, |_| Err("trace has no t".into()));
    };
    let (t_lo, t_hi) = padded(t.iter().copied(), 0.0);
    let height = SIZE.1 / 2 * panels.len() as u32 + 40;
    render((SIZE.0, height), |root| {
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, panel) in areas.iter().zip(panels) {
            let (plot, side) = area.split_horizontally(SIZE.0 - LEGEND_WIDTH);
            let values = |c: &Curve| -> Vec<f64> {
                tr.column(&c.column)
                    .unwrap_or(&[])
                    .iter()
                    .map(|v| v * c.scale)
                    .collect()
            };
            let ranged: Vec<f64> = panel
                .curves
                .iter()
                .filter(|c| !c.clipped)
                .flat_map(values)
                .collect();
            let (mut y_lo, mut y_hi) = padded(ranged.iter().copied().chain([0.0]), 0.08);
            // With nothing but clipped curves to go by, scale to the most of their values:
            // the 90th percentile, so that a spike still does not set the axis.
            if ranged.iter().all(|v| v.abs() < 1e-12) {
                let mut clipped: Vec<f64> = panel
                    .curves
                    .iter()
                    .filter(|c| c.clipped)
                    .flat_map(values)
                    .filter(|v| v.is_finite())
                    .collect();
                clipped.sort_by(f64::total_cmp);
                if let Some(&p90) = clipped.get(clipped.len() * 9 / 10)
                    && p90 > 1e-12
                {
                    (y_lo, y_hi) = padded([0.0, p90].into_iter(), 0.08);
                }
            }
            y_hi = y_hi.max(panel.min_top);
            let mut chart = ChartBuilder::on(&plot)
                .caption(&panel.name, ("sans-serif", 17))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(t_lo..t_hi, y_lo..y_hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(&panel.ylabel)
                .draw()
                .map_err(err)?;
            let mut legend = Vec::new();
            for curve in &panel.curves {
                let Some(column) = tr.column(&curve.column) else {
                    continue;
                };
                let color = curve.color;
                let scaled = column.iter().map(|v| v * curve.scale);
                let mut label = curve.legend.clone();
                if curve.clipped {
                    let peak = t
                        .iter()
                        .zip(scaled.clone())
                        .filter(|(_, v)| v.is_finite())
                        .max_by(|a, b| a.1.total_cmp(&b.1));
                    if let Some((at, peak)) = peak
                        && peak > y_hi
                    {
                        legend.push((label.clone(), Mark::Line(color)));
                        label = format!(
                            "clipped: peak {} {} at {at:.2} s",
                            short(peak),
                            panel.ylabel
                        );
                    }
                }
                chart
                    .draw_series(LineSeries::new(
                        t.iter().zip(scaled).map(|(a, b)| {
                            let b = if curve.clipped {
                                b.clamp(y_lo, y_hi)
                            } else {
                                b
                            };
                            (*a, b)
                        }),
                        color.stroke_width(2),
                    ))
                    .map_err(err)?;
                let mark = if label.starts_with("clipped") {
                    Mark::Note
                } else {
                    Mark::Line(color)
                };
                legend.push((label, mark));
            }
            draw_legend(&side, 40, &legend)?;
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
    let mut angle = Curve::new("steering_wheel_angle", "steering-wheel angle", BLUE);
    angle.scale = deg;
    let mut change = Curve::new("steering_change", "steering-wheel change", RED);
    change.scale = deg * ratio;
    series_svg(
        result,
        &format!("{}: steering", run_title(result)),
        &[
            Panel {
                name: "steering-wheel angle".into(),
                ylabel: "angle (deg)".into(),
                curves: vec![angle],
                min_top: 0.0,
            },
            Panel {
                name: "steering-wheel angle change per driver step".into(),
                ylabel: "change (deg)".into(),
                curves: vec![change],
                min_top: 0.0,
            },
        ],
    )
}

/// The least top of a task-difficulty axis, 1/s (the paper's drivers notice 0.05 to 0.7).
const MIN_DIFFICULTY_TOP: f64 = 0.5;

/// A number in a few digits.
fn short(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Demand D, capability C and task difficulty TD of the most demanding object on each side
/// against time, 1/s (Figs. 8–10). The axis is scaled to D and TD; C, whose spikes reach
/// thousands of 1/s as an avoidance completes, is clipped at the top (its peak is given).
pub fn task_difficulty_svg(result: &RunResult) -> String {
    let side = |s: &str| {
        let mut capability = Curve::new(format!("capability_{s}"), "capability C", BLUE);
        capability.clipped = true;
        vec![
            Curve::new(format!("demand_{s}"), "demand D", RED),
            capability,
            Curve::new(format!("task_difficulty_{s}"), "task difficulty TD", BLACK),
        ]
    };
    series_svg(
        result,
        &format!("{}: task difficulty", run_title(result)),
        &[
            Panel {
                name: "left side".into(),
                ylabel: "1/s".into(),
                curves: side("left"),
                min_top: MIN_DIFFICULTY_TOP,
            },
            Panel {
                name: "right side".into(),
                ylabel: "1/s".into(),
                curves: side("right"),
                min_top: MIN_DIFFICULTY_TOP,
            },
        ],
    )
}
