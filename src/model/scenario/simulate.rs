//! The closed loop: the driver model (§2.4) acting every T_s on a [`Plant`], with the
//! obstacles moving along their trajectories and collision checks on a fine fixed step.

use std::cell::OnceCell;
use std::collections::BTreeMap;

use super::results::{Collision, RunResult, Summary, Trace};
use super::spec::{
    PlantKind, ResolvedScenario, ScenarioError, fourteen_dof_parameters, single_track_parameters,
};
use super::trajectory::MotionState;
use crate::model::MODEL_VERSION;
use crate::model::geometry::IndexedPolyline;
use crate::model::plant::{Controls, Kinematics, Plant, TIRE_NAMES, TireState};
use crate::model::single_track::SingleTrack;
use crate::model::snapshot::{
    self, EdgeCandidate, EgoState, Evaluation, ObstacleState, RoadEdge, Snapshot,
};
use crate::model::types::{BicycleParameters, DriverParameters, Side, Vec2};
use crate::model::vehicle::Vehicle;

/// Largest interval between two collision checks, s.
pub const COLLISION_STEP: f64 = 0.005;
/// Gravity, m/s², for the speed controller's rolling-resistance feed-forward.
const GRAVITY: f64 = 9.81;
/// Rolling-resistance coefficient assumed by the speed controller's feed-forward.
const FEED_FORWARD_ROLLING: f64 = 0.01;
/// Bound on the speed controller's integral state, m.
const INTEGRAL_LIMIT: f64 = 20.0;

/// Build the plant a resolved scenario names, at the ego's initial state.
///
/// The one place where a plant is chosen.
pub fn build_plant(spec: &ResolvedScenario) -> Result<Box<dyn Plant>, ScenarioError> {
    let e = &spec.ego;
    match spec.plant {
        PlantKind::SingleTrack => {
            let p = single_track_parameters(&spec.vehicle).map_err(ScenarioError::Invalid)?;
            Ok(Box::new(SingleTrack::new(
                p,
                e.position,
                e.yaw,
                spec.speed(),
            )))
        }
        PlantKind::FourteenDof => {
            let p = fourteen_dof_parameters(&spec.vehicle).map_err(ScenarioError::Invalid)?;
            Ok(Box::new(Vehicle::new(p, e.position, e.yaw, spec.speed())))
        }
    }
}

/// Build the plant and run the scenario.
pub fn simulate(spec: &ResolvedScenario) -> Result<RunResult, ScenarioError> {
    let mut plant = build_plant(spec)?;
    Ok(run(spec, plant.as_mut(), None))
}

/// Polylines with at most this many segments are measured segment by segment, longer ones
/// through a tree of boxes over their segments ([`IndexedPolyline`]); both in closed form.
const CLOSED_FORM_SEGMENTS: usize = 16;

/// A road edge for the collision checks.
enum EdgeShape<'a> {
    /// Few segments: the points, measured segment by segment.
    Short(&'a [Vec2]),
    /// Many segments: the segments near the ego found by the tree, measured one by one.
    Long(IndexedPolyline<'a>),
}

/// Collision geometry: the ego box and each object's shape.
struct CollisionWorld<'a> {
    ego: (f64, f64),
    obstacles: Vec<(f64, f64)>,
    edges: Vec<EdgeShape<'a>>,
}

/// A rectangle as centre, unit axes and half sizes, for closed-form distances.
#[derive(Debug, Clone, Copy)]
struct Box2 {
    centre: Vec2,
    ux: Vec2,
    uy: Vec2,
    half: (f64, f64),
}

impl Box2 {
    fn new(centre: Vec2, yaw: f64, half: (f64, f64)) -> Self {
        let (s, c) = yaw.sin_cos();
        Self {
            centre,
            ux: Vec2::new(c, s),
            uy: Vec2::new(-s, c),
            half,
        }
    }

    fn local(&self, p: Vec2) -> (f64, f64) {
        let d = p - self.centre;
        (d.dot(&self.ux), d.dot(&self.uy))
    }

    fn vertices(&self) -> [Vec2; 4] {
        let (a, b) = (self.ux * self.half.0, self.uy * self.half.1);
        let c = self.centre;
        [c + a - b, c + a + b, c - a + b, c - a - b]
    }

    /// Squared distance from a point to the rectangle (0 inside).
    fn point_distance2(&self, p: Vec2) -> f64 {
        let (x, y) = self.local(p);
        let dx = (x.abs() - self.half.0).max(0.0);
        let dy = (y.abs() - self.half.1).max(0.0);
        dx * dx + dy * dy
    }

    /// The axis-aligned box around the rectangle: its lower and upper corners.
    fn bounds(&self) -> (Vec2, Vec2) {
        let rx = self.half.0 * self.ux.x.abs() + self.half.1 * self.uy.x.abs();
        let ry = self.half.0 * self.ux.y.abs() + self.half.1 * self.uy.y.abs();
        let r = Vec2::new(rx, ry);
        (self.centre - r, self.centre + r)
    }

    /// Distance to a polyline: the least [`Box2::segment_distance`] over its segments.
    fn polyline_distance(&self, points: &[Vec2]) -> f64 {
        points
            .windows(2)
            .map(|w| self.segment_distance(w[0], w[1]))
            .fold(f64::INFINITY, f64::min)
    }

    /// The least of `bound` and [`Box2::polyline_distance`], with the segments that
    /// [`Box2::segment_distance_below`] shows to lie beyond the best so far not measured
    /// (the argument of [`IndexedPolyline::min_segment_distance_below`] for the same value).
    fn polyline_distance_below(&self, points: &[Vec2], bound: f64) -> f64 {
        points.windows(2).fold(bound, |best, w| {
            best.min(self.segment_distance_below(w[0], w[1], best))
        })
    }

    /// [`Box2::segment_distance`] when it may be below `best`; otherwise `best`. The test
    /// is the distance from the rectangle to the segment's bounding box in the rectangle's
    /// own frame (a lower bound of the distance, and a tight one for a segment alongside a
    /// side of a rotated rectangle, where the world-axis boxes of the edge's tree are
    /// loose), with a margin of 1e-6·(1 + best) m against its rounding.
    fn segment_distance_below(&self, a: Vec2, b: Vec2, best: f64) -> f64 {
        let (ax, ay) = self.local(a);
        let (bx, by) = self.local(b);
        let dx = (ax.min(bx) - self.half.0)
            .max(-self.half.0 - ax.max(bx))
            .max(0.0);
        let dy = (ay.min(by) - self.half.1)
            .max(-self.half.1 - ay.max(by))
            .max(0.0);
        let m = best + 1e-6 * (1.0 + best);
        if dx * dx + dy * dy > m * m {
            best
        } else {
            self.segment_distance(a, b)
        }
    }

    /// Projection radius on the unit direction `n`.
    fn radius_along(&self, n: Vec2) -> f64 {
        self.half.0 * self.ux.dot(&n).abs() + self.half.1 * self.uy.dot(&n).abs()
    }

    /// Whether the segment a–b meets the rectangle (Liang–Barsky clipping in its frame).
    fn meets_segment(&self, a: Vec2, b: Vec2) -> bool {
        let (ax, ay) = self.local(a);
        let (bx, by) = self.local(b);
        let (dx, dy) = (bx - ax, by - ay);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        for (p, q) in [
            (-dx, ax + self.half.0),
            (dx, self.half.0 - ax),
            (-dy, ay + self.half.1),
            (dy, self.half.1 - ay),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }

    /// Distance to the segment a–b: 0 when they meet, else the nearest vertex–edge pair of
    /// the two convex shapes (the segment being a two-vertex polygon).
    fn segment_distance(&self, a: Vec2, b: Vec2) -> f64 {
        if self.meets_segment(a, b) {
            return 0.0;
        }
        self.vertices()
            .iter()
            .map(|v| point_segment_distance2(*v, a, b))
            .fold(
                self.point_distance2(a).min(self.point_distance2(b)),
                f64::min,
            )
            .sqrt()
    }

    /// Distance to another rectangle: 0 when no separating axis exists (separating-axis
    /// test on the four edge normals), else the nearest vertex of either to the other.
    fn box_distance(&self, other: &Box2) -> f64 {
        let d = other.centre - self.centre;
        let separated = [self.ux, self.uy, other.ux, other.uy]
            .iter()
            .any(|n| d.dot(n).abs() > self.radius_along(*n) + other.radius_along(*n));
        if !separated {
            return 0.0;
        }
        let a = self.vertices().map(|v| other.point_distance2(v));
        let b = other.vertices().map(|v| self.point_distance2(v));
        a.iter()
            .chain(&b)
            .copied()
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }
}

/// Squared distance from p to the segment a–b.
fn point_segment_distance2(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm_squared()
}

impl<'a> CollisionWorld<'a> {
    fn new(spec: &'a ResolvedScenario, footprint: (f64, f64)) -> Self {
        let half = |l: f64, w: f64| (0.5 * l, 0.5 * w);
        let ego = half(footprint.0, footprint.1);
        Self {
            ego,
            obstacles: spec
                .obstacles
                .iter()
                .map(|o| half(o.length, o.width))
                .collect(),
            edges: spec
                .road_edges
                .iter()
                .map(|e| {
                    if e.points.len() <= CLOSED_FORM_SEGMENTS + 1 {
                        EdgeShape::Short(&e.points)
                    } else {
                        EdgeShape::Long(IndexedPolyline::new(&e.points))
                    }
                })
                .collect(),
        }
    }

    /// Distances from the ego to each obstacle, then each edge, into `out`.
    fn distances(&self, kin: &Kinematics, obstacles: &[ObstacleState], out: &mut Vec<f64>) {
        self.distances_below(kin, obstacles, &[], out);
    }

    /// [`CollisionWorld::distances`] for a run that needs each distance only when it is
    /// below the object's minimum clearance so far, `bounds[i]` (missing or not positive:
    /// unbounded). `out[i]` is the exact distance when that is below a positive bound, and
    /// otherwise a number at least the bound (so positive): the minimum clearances, their
    /// times and the collision test (a distance ≤ 0) come out exactly as from the exact
    /// distances, while an object farther than its closest approach so far costs a lower
    /// bound (an obstacle: the centres' distance less the two circumradii) or a descent of
    /// the edge's tree that skips every box beyond the bound.
    fn distances_below(
        &self,
        kin: &Kinematics,
        obstacles: &[ObstacleState],
        bounds: &[f64],
        out: &mut Vec<f64>,
    ) {
        out.clear();
        let bound = |i: usize| match bounds.get(i) {
            Some(b) if *b > 0.0 => *b,
            _ => f64::INFINITY,
        };
        let ego = Box2::new(kin.position, kin.yaw, self.ego);
        let ego_radius = self.ego.0.hypot(self.ego.1);
        for (i, (half, o)) in self.obstacles.iter().zip(obstacles).enumerate() {
            let b = bound(i);
            let apart = (o.position - kin.position).norm() - ego_radius - half.0.hypot(half.1);
            // The margin keeps the bound's rounding from hiding a distance just below `b`.
            out.push(if apart >= b + 1e-6 * (1.0 + b) {
                apart
            } else {
                ego.box_distance(&Box2::new(o.position, o.yaw, *half))
            });
        }
        let n = self.obstacles.len();
        for (i, e) in self.edges.iter().enumerate() {
            let b = bound(n + i);
            out.push(match e {
                EdgeShape::Short(points) => ego.polyline_distance_below(points, b),
                EdgeShape::Long(indexed) => {
                    let (lo, hi) = ego.bounds();
                    indexed
                        .min_segment_distance_below(lo, hi, b, |a, b, best| {
                            ego.segment_distance_below(a, b, best)
                        })
                        .unwrap_or_else(|| ego.polyline_distance(indexed.points()))
                }
            });
        }
    }
}

/// Trace column layout.
struct Columns {
    names: Vec<String>,
    n_objects: usize,
}

/// Fixed trace columns, before the per-tire and per-object ones.
const BASE_COLUMNS: [&str; 23] = [
    "t",
    "x",
    "y",
    "yaw",
    "vx",
    "vy",
    "yaw_rate",
    "longitudinal_speed",
    "lateral_acceleration",
    "steering_angle",
    "steering_wheel_angle",
    "steering_change",
    "demand_left",
    "demand_right",
    "capability_left",
    "capability_right",
    "task_difficulty_left",
    "task_difficulty_right",
    "drive_torque",
    "brake_torque",
    // The plant's centre-of-mass acceleration (world frame) and yaw acceleration, as the
    // driver saw them: a log with them fits back to its driver exactly.
    "ax",
    "ay",
    "yaw_acceleration",
];

impl Columns {
    fn new(spec: &ResolvedScenario) -> Self {
        let mut names: Vec<String> = BASE_COLUMNS.iter().map(|s| s.to_string()).collect();
        for q in [
            "slip_angle",
            "lateral_force",
            "longitudinal_force",
            "normal_load",
        ] {
            for t in TIRE_NAMES {
                names.push(format!("{q}_{t}"));
            }
        }
        names.push("roll".into());
        names.push("pitch".into());
        for o in &spec.obstacles {
            for q in ["x", "y", "yaw"] {
                names.push(format!("obstacle_{}_{q}", o.id));
            }
        }
        let ids = spec
            .obstacles
            .iter()
            .map(|o| &o.id)
            .chain(spec.road_edges.iter().map(|e| &e.id));
        let ids: Vec<&String> = ids.collect();
        for id in &ids {
            names.push(format!("steering_change_{id}"));
        }
        for id in &ids {
            names.push(format!("task_difficulty_{id}"));
        }
        // Which candidate gave each road edge's collision point ([`EdgeCandidate::code`]:
        // 0 none, 1 a vertex, 2 the middle of a side, 3 a preview point).
        for e in &spec.road_edges {
            names.push(format!("edge_candidate_{}", e.id));
        }
        Self {
            names,
            n_objects: ids.len(),
        }
    }
}

/// Everything one trace row needs.
struct RowInput<'a> {
    t: f64,
    kin: &'a Kinematics,
    tires: &'a [TireState; 4],
    roll_pitch: (f64, f64),
    delta: f64,
    ratio: f64,
    eval: Option<&'a Evaluation>,
    controls: &'a Controls,
    obstacles: &'a [ObstacleState],
}

fn fill_row(row: &mut Vec<f64>, n_objects: usize, r: &RowInput<'_>) {
    row.clear();
    let k = r.kin;
    let side_values = |side: Side| -> [f64; 3] {
        let Some(e) = r.eval else { return [0.0; 3] };
        let id = match side {
            Side::Left => e.most_demanding_left.as_ref(),
            Side::Right => e.most_demanding_right.as_ref(),
        };
        id.and_then(|id| e.objects.iter().find(|o| &o.id == id))
            .map_or([0.0; 3], |o| [o.demand, o.capability, o.task_difficulty])
    };
    let left = side_values(Side::Left);
    let right = side_values(Side::Right);
    row.extend_from_slice(&[
        r.t,
        k.position.x,
        k.position.y,
        k.yaw,
        k.velocity.x,
        k.velocity.y,
        k.yaw_rate,
        k.longitudinal_speed(),
        k.lateral_acceleration(),
        r.delta,
        r.delta * r.ratio,
        r.eval.map_or(0.0, |e| e.steering_change),
        left[0],
        right[0],
        left[1],
        right[1],
        left[2],
        right[2],
        r.controls.drive_torque,
        r.controls.brake_torque,
        k.acceleration.x,
        k.acceleration.y,
        k.yaw_acceleration,
    ]);
    row.extend(r.tires.iter().map(|t| t.slip_angle));
    row.extend(r.tires.iter().map(|t| t.lateral_force));
    row.extend(r.tires.iter().map(|t| t.longitudinal_force));
    row.extend(r.tires.iter().map(|t| t.normal_load));
    row.push(r.roll_pitch.0);
    row.push(r.roll_pitch.1);
    for o in r.obstacles {
        row.extend_from_slice(&[o.position.x, o.position.y, o.yaw]);
    }
    for i in 0..n_objects {
        row.push(
            r.eval
                .and_then(|e| e.objects.get(i))
                .map_or(0.0, |o| o.steering_change),
        );
    }
    for i in 0..n_objects {
        row.push(
            r.eval
                .and_then(|e| e.objects.get(i))
                .map_or(0.0, |o| o.task_difficulty),
        );
    }
    for i in r.obstacles.len()..n_objects {
        row.push(EdgeCandidate::code(
            r.eval
                .and_then(|e| e.objects.get(i))
                .and_then(|o| o.edge_candidate),
        ));
    }
}

/// The longitudinal PI controller of [`super::spec::SpeedControl`].
struct SpeedHold {
    target: f64,
    integral: f64,
}

impl SpeedHold {
    fn controls(
        &mut self,
        spec: &ResolvedScenario,
        bicycle: &BicycleParameters,
        kin: &Kinematics,
        h: f64,
        delta: f64,
    ) -> Controls {
        if !spec.hold_speed {
            return Controls {
                road_wheel_angle: delta,
                ..Controls::default()
            };
        }
        let c = &spec.speed_control;
        let u = kin.longitudinal_speed();
        let e = self.target - u;
        self.integral = (self.integral + e * h).clamp(-INTEGRAL_LIMIT, INTEGRAL_LIMIT);
        let m = bicycle.mass;
        let force = m * (c.proportional_gain * e + c.integral_gain * self.integral)
            + 0.5 * bicycle.drag_coefficient * u * u
            + FEED_FORWARD_ROLLING * m * GRAVITY;
        let torque = force * c.wheel_radius;
        Controls {
            road_wheel_angle: delta,
            drive_torque: torque.max(0.0),
            brake_torque: (-torque).max(0.0),
        }
    }
}

/// Running maxima of the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Maxima {
    task_difficulty: f64,
    steering_wheel_angle: f64,
    steering_wheel_rate: f64,
    lateral_acceleration: f64,
    slip_angle: f64,
}

/// Run a resolved scenario on `plant` (already at the ego's initial state), calling
/// `progress` with the fraction done.
///
/// Row k of the trace is the state at t_k = k·T_s and the steering commanded at t_k for
/// the step that follows (held: zero-order hold); with `trace_step`, rows between driver
/// steps repeat the last evaluation's columns. The plant is stepped in chunks of at most
/// [`COLLISION_STEP`] (it sub-steps inside), with a collision check after each; the run
/// stops at the first collision, with a last row at its time.
pub fn run(
    spec: &ResolvedScenario,
    plant: &mut dyn Plant,
    progress: Option<&dyn Fn(f64)>,
) -> RunResult {
    run_keeping(spec, plant, progress, None)
}

/// [`run`] with a trace of only the columns named in `keep` (in the run's column order;
/// unknown names are ignored), or every column for `None`. Everything else (the summary, the
/// run itself) is [`run`]'s. A replay that reads two columns of a long run keeps only those.
pub fn run_keeping(
    spec: &ResolvedScenario,
    plant: &mut dyn Plant,
    progress: Option<&dyn Fn(f64)>,
    keep: Option<&[&str]>,
) -> RunResult {
    run_with(
        spec,
        plant,
        &RunOptions {
            progress,
            keep,
            ..RunOptions::default()
        },
    )
    .result
}

/// A switch of driver during a run: from driver step `step` (t = step·T_s) on, the driver
/// has `driver`'s parameters (a takeover, [`crate::model::assess`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Takeover {
    /// The first driver step with the new driver.
    pub step: usize,
    /// The new driver.
    pub driver: DriverParameters,
}

/// What [`RunOptions::checkpoint`] calls.
pub type Checkpoint<'a, P> = &'a dyn Fn(&Resume, &P);

/// How [`run_with`] runs beyond the spec, on a plant of type `P`.
pub struct RunOptions<'a, P: ?Sized = dyn Plant> {
    /// Called with the fraction done.
    pub progress: Option<&'a dyn Fn(f64)>,
    /// Only these trace columns ([`run_keeping`]); `None`: all.
    pub keep: Option<&'a [&'a str]>,
    /// The road-wheel angle held before the first driver step, rad (the driver's δ of the
    /// step before, eq. 33); `None`: 0 (or the open-loop profile's).
    pub initial_steering: Option<f64>,
    /// The ego's acceleration (world frame, m/s²) and yaw acceleration (rad/s²) the driver
    /// sees at the first step, where measured ones are known (an assessment's snapshot);
    /// `None`: the plant's.
    pub initial_acceleration: Option<(Option<Vec2>, Option<f64>)>,
    /// Check for collision and clearance at t = 0 too (a run from a measured state may start
    /// in contact); the scenarios' runs start at their first step.
    pub check_at_start: bool,
    /// A change of driver during the run.
    pub takeover: Option<Takeover>,
    /// Called at the top of every driver step with the loop's state and the plant, before
    /// the driver acts: what [`RunOptions::resume`] needs to go on from there.
    pub checkpoint: Option<Checkpoint<'a, P>>,
    /// Go on from a checkpoint (the plant passed in must be the checkpoint's): the run is
    /// then the original run from that step on, with the original's minima and maxima so
    /// far. The trace starts at that step.
    pub resume: Option<&'a Resume>,
    /// The obstacles' states computed once for several runs of the same spec; ignored when
    /// it was made for another time grid or another number of obstacles.
    pub obstacle_timeline: Option<&'a ObstacleTimeline>,
}

impl<P: ?Sized> Default for RunOptions<'_, P> {
    fn default() -> Self {
        Self {
            progress: None,
            keep: None,
            initial_steering: None,
            initial_acceleration: None,
            check_at_start: false,
            takeover: None,
            checkpoint: None,
            resume: None,
            obstacle_timeline: None,
        }
    }
}

/// The time grid of a run: `n_driver` driver steps of `ts`, each cut into `chunks` plant
/// steps of `h` (collision checks at most [`COLLISION_STEP`] apart, whole trace rows).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Grid {
    ts: f64,
    n_driver: usize,
    chunks_per_row: usize,
    chunks: usize,
    h: f64,
}

impl Grid {
    fn of(spec: &ResolvedScenario) -> Self {
        let ts = spec.sample_time;
        let n_driver = ((spec.duration / ts) - 1e-9).ceil().max(1.0) as usize;
        let rows_per_step = spec
            .trace_step
            .map_or(1, |s| (ts / s).round().max(1.0) as usize);
        let checks_per_step = (ts / COLLISION_STEP).ceil().max(1.0) as usize;
        let chunks_per_row = checks_per_step.div_ceil(rows_per_step);
        let chunks = chunks_per_row * rows_per_step;
        Self {
            ts,
            n_driver,
            chunks_per_row,
            chunks,
            h: ts / chunks as f64,
        }
    }

    /// The time at the top of driver step `k` (`j` = 0) or after its chunk `j` − 1.
    fn time(&self, k: usize, j: usize) -> f64 {
        let t = k as f64 * self.ts;
        if j == 0 { t } else { t + j as f64 * self.h }
    }
}

/// The obstacles' own trajectory states (before an obstacle that follows the ego is moved
/// with it) at the times a run reads them: the top of each driver step and the end of each
/// of its chunks. An assessment runs one spec several times (the driver, the ideal driver,
/// the takeover search); each state is computed the first time a run reads it and then
/// served to every later run, the number [`super::trajectory::Trajectory::state`] gives at
/// that time, bit for bit (the times come from the same [`Grid`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleTimeline {
    grid: Grid,
    obstacles: usize,
    /// `(n_driver + 1) × (chunks + 1) × obstacles` states, by step, then time in the step,
    /// then obstacle; empty until read.
    states: Vec<OnceCell<MotionState>>,
}

/// Most states an [`ObstacleTimeline`] holds (80 bytes each, about 21 MB): a 10 s horizon
/// at 24 Hz has 2,410 grid times, so up to 108 obstacles are cached; a larger scene (a
/// snapshot may carry 1,000 obstacles) gets an empty timeline and its runs compute the
/// states themselves, as without one.
pub const MAX_TIMELINE_STATES: usize = 1 << 18;

impl ObstacleTimeline {
    /// An empty timeline for the runs of `spec` (one that holds nothing when it would need
    /// more than [`MAX_TIMELINE_STATES`] states).
    pub fn new(spec: &ResolvedScenario) -> Self {
        Self::with_limit(spec, MAX_TIMELINE_STATES)
    }

    /// [`ObstacleTimeline::new`] with another limit.
    pub fn with_limit(spec: &ResolvedScenario, max_states: usize) -> Self {
        let grid = Grid::of(spec);
        let obstacles = spec.obstacles.len();
        let n = (grid.n_driver + 1)
            .saturating_mul(grid.chunks + 1)
            .saturating_mul(obstacles);
        Self {
            grid,
            obstacles,
            states: if n <= max_states {
                vec![OnceCell::new(); n]
            } else {
                Vec::new()
            },
        }
    }

    /// How many states it can hold (0 when the scene was too large).
    pub fn capacity(&self) -> usize {
        self.states.len()
    }

    /// Whether it was made for the runs of `spec`.
    fn serves(&self, spec: &ResolvedScenario) -> bool {
        self.grid == Grid::of(spec) && self.obstacles == spec.obstacles.len()
    }

    /// The state of obstacle `i` at driver step `k`, time `j` of the step ([`Grid::time`]),
    /// computed by `compute` the first time; `None` outside the grid.
    fn state(
        &self,
        k: usize,
        j: usize,
        i: usize,
        compute: impl FnOnce() -> MotionState,
    ) -> Option<MotionState> {
        let index = (k * (self.grid.chunks + 1) + j) * self.obstacles + i;
        self.states
            .get(index)
            .map(|cell| *cell.get_or_init(compute))
    }
}

/// The closed loop's own state at the top of a driver step (the plant's is the plant's).
#[derive(Debug, Clone, PartialEq)]
pub struct Resume {
    step: usize,
    delta: f64,
    integral: f64,
    maxima: Maxima,
    min_clearance: Vec<f64>,
    min_clearance_time: Vec<f64>,
}

impl Resume {
    /// The driver step it was taken at.
    pub fn step(&self) -> usize {
        self.step
    }
}

/// What [`run_with`] returns: the run, and when each object's minimum clearance occurred.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run.
    pub result: RunResult,
    /// Time of each minimum clearance, s, in the order obstacles then road edges (the
    /// summary's `min_clearance` is keyed by id); the first time for ties.
    pub min_clearance_time: Vec<f64>,
}

/// [`run`] with the options of [`RunOptions`].
pub fn run_with<P: Plant + ?Sized>(
    spec: &ResolvedScenario,
    plant: &mut P,
    options: &RunOptions<'_, P>,
) -> RunOutput {
    let progress = options.progress;
    let keep = options.keep;
    let grid = Grid::of(spec);
    let Grid {
        ts,
        n_driver,
        chunks_per_row,
        chunks,
        h,
    } = grid;
    let timeline = options.obstacle_timeline.filter(|tl| tl.serves(spec));
    let cached = |k: usize, j: usize| timeline.map(|tl| (tl, k, j));

    let footprint = plant.footprint();
    let bicycle = plant.bicycle_parameters();
    let ratio = bicycle.steering_ratio;
    let world = CollisionWorld::new(spec, footprint);
    let columns = Columns::new(spec);
    // The indices of the trace's columns in a full row.
    let kept: Vec<usize> = (0..columns.names.len())
        .filter(|&i| keep.is_none_or(|k| k.contains(&columns.names[i].as_str())))
        .collect();
    let mut trace = Trace::new(kept.iter().map(|&i| columns.names[i].clone()).collect());
    let mut kept_row = Vec::with_capacity(kept.len());
    let mut record = |trace: &mut Trace, row: &[f64]| {
        kept_row.clear();
        kept_row.extend(kept.iter().map(|&i| row[i]));
        trace.push_row(&kept_row);
    };
    let mut row = Vec::with_capacity(columns.names.len());

    let ids: Vec<String> = spec
        .obstacles
        .iter()
        .map(|o| o.id.clone())
        .chain(spec.road_edges.iter().map(|e| e.id.clone()))
        .collect();
    let mut min_clearance = vec![f64::INFINITY; ids.len()];
    let mut min_clearance_time = vec![0.0; ids.len()];
    let mut distances = Vec::with_capacity(ids.len());

    let kin0 = plant.kinematics();
    let mut snap = Snapshot {
        ego: ego_state(&kin0, 0.0, footprint, bicycle),
        obstacles: spec
            .obstacles
            .iter()
            .map(|o| obstacle_state(&o.id, o.length, o.width, &o.trajectory, 0.0))
            .collect(),
        road_edges: spec.road_edges.iter().map(RoadEdge::from).collect(),
        driver: spec.driver,
        sample_time: ts,
        road_edge_method: spec.road_edge_method,
    };

    // The road edges never change during a run: index them once for every evaluation.
    let edges = snapshot::PreparedEdges::new(&snap.road_edges);
    let mut hold = SpeedHold {
        target: spec.speed(),
        integral: 0.0,
    };
    let mut maxima = Maxima::default();
    let mut delta = options
        .initial_steering
        .unwrap_or_else(|| spec.open_loop_steering.map_or(0.0, |p| p.angle(0.0)));
    let mut eval: Option<Evaluation> = None;
    let mut collision: Option<Collision> = None;
    let mut controls: Controls;
    let mut t = 0.0;
    let mut first = 0;
    if let Some(r) = options.resume {
        first = r.step;
        delta = r.delta;
        hold.integral = r.integral;
        maxima = r.maxima;
        min_clearance.clone_from(&r.min_clearance);
        min_clearance_time.clone_from(&r.min_clearance_time);
    } else if options.check_at_start {
        world.distances(&kin0, &snap.obstacles, &mut distances);
        min_clearance.copy_from_slice(&distances);
        if let Some(i) = distances.iter().position(|d| *d <= 0.0) {
            collision = Some(Collision {
                time: 0.0,
                object: ids[i].clone(),
            });
        }
    }
    // A run that starts in contact has its first row and stops.
    let n_driver = if collision.is_some() { 0 } else { n_driver };

    'outer: for k in first..=n_driver {
        t = k as f64 * ts;
        if let Some(checkpoint) = options.checkpoint {
            checkpoint(
                &Resume {
                    step: k,
                    delta,
                    integral: hold.integral,
                    maxima,
                    min_clearance: min_clearance.clone(),
                    min_clearance_time: min_clearance_time.clone(),
                },
                plant,
            );
        }
        if let Some(takeover) = &options.takeover
            && takeover.step == k
        {
            snap.driver = takeover.driver;
        }
        let kin = plant.kinematics();
        update_obstacles(spec, &mut snap.obstacles, t, &kin, cached(k, 0));
        // The driver acts (closed loop) or the profile is read (open loop).
        let previous = delta;
        match &spec.open_loop_steering {
            None => {
                snap.ego = ego_state(&kin, delta, footprint, bicycle);
                if k == first
                    && let Some((a, yaw_a)) = options.initial_acceleration
                {
                    snap.ego.acceleration = a.or(snap.ego.acceleration);
                    snap.ego.yaw_acceleration = yaw_a.or(snap.ego.yaw_acceleration);
                }
                let e = snapshot::evaluate_with_edges(&snap, &edges);
                delta = e
                    .steering_angle
                    .clamp(-bicycle.max_road_wheel_angle, bicycle.max_road_wheel_angle);
                for o in &e.objects {
                    maxima.task_difficulty = maxima.task_difficulty.max(o.task_difficulty);
                }
                if k > 0 {
                    let rate = (delta - previous).abs() * ratio / ts;
                    maxima.steering_wheel_rate = maxima.steering_wheel_rate.max(rate);
                }
                eval = Some(e);
            }
            Some(p) => delta = p.angle(t),
        }
        maxima.steering_wheel_angle = maxima.steering_wheel_angle.max(delta.abs() * ratio);
        controls = hold.controls(spec, &bicycle, &kin, 0.0, delta);
        let tires = plant.tires();
        fill_row(
            &mut row,
            columns.n_objects,
            &RowInput {
                t,
                kin: &kin,
                tires: &tires,
                roll_pitch: plant.roll_pitch(),
                delta,
                ratio,
                eval: eval.as_ref(),
                controls: &controls,
                obstacles: &snap.obstacles,
            },
        );
        record(&mut trace, &row);
        if k == n_driver {
            break;
        }
        if let Some(p) = progress
            && k % 24 == 0
        {
            p(k as f64 / n_driver as f64);
        }
        let mut applied = delta;
        // The state before each chunk is the one after the previous (one evaluation each).
        let mut kin_before = kin;
        for j in 0..chunks {
            let tj = t + j as f64 * h;
            let kin = kin_before;
            if let Some(p) = &spec.open_loop_steering {
                let next = p.angle(tj);
                let rate = (next - applied).abs() * ratio / h;
                maxima.steering_wheel_rate = maxima.steering_wheel_rate.max(rate);
                applied = next;
                maxima.steering_wheel_angle =
                    maxima.steering_wheel_angle.max(applied.abs() * ratio);
            }
            controls = hold.controls(spec, &bicycle, &kin, h, applied);
            plant.step(&controls, h);
            let t_after = grid.time(k, j + 1);
            let kin = plant.kinematics();
            kin_before = kin;
            let tires = plant.tires();
            maxima.lateral_acceleration = maxima
                .lateral_acceleration
                .max(kin.lateral_acceleration().abs());
            for tire in &tires {
                maxima.slip_angle = maxima.slip_angle.max(tire.slip_angle.abs());
            }
            update_obstacles(spec, &mut snap.obstacles, t_after, &kin, cached(k, j + 1));
            world.distances_below(&kin, &snap.obstacles, &min_clearance, &mut distances);
            for ((m, when), d) in min_clearance
                .iter_mut()
                .zip(&mut min_clearance_time)
                .zip(&distances)
            {
                if *d < *m {
                    *m = *d;
                    *when = t_after;
                }
            }
            let hit = distances.iter().position(|d| *d <= 0.0);
            let row_due = (j + 1) % chunks_per_row == 0 && j + 1 < chunks;
            if hit.is_some() || row_due {
                fill_row(
                    &mut row,
                    columns.n_objects,
                    &RowInput {
                        t: t_after,
                        kin: &kin,
                        tires: &tires,
                        roll_pitch: plant.roll_pitch(),
                        delta: applied,
                        ratio,
                        eval: eval.as_ref(),
                        controls: &controls,
                        obstacles: &snap.obstacles,
                    },
                );
                record(&mut trace, &row);
            }
            if let Some(i) = hit {
                t = t_after;
                collision = Some(Collision {
                    time: t_after,
                    object: ids[i].clone(),
                });
                break 'outer;
            }
        }
    }
    if let Some(p) = progress {
        p(1.0);
    }
    let result = RunResult {
        summary: Summary {
            collided: collision.is_some(),
            collision,
            min_clearance: ids
                .into_iter()
                .zip(min_clearance)
                .collect::<BTreeMap<_, _>>(),
            max_task_difficulty: maxima.task_difficulty,
            max_steering_wheel_angle: maxima.steering_wheel_angle,
            max_steering_wheel_rate: maxima.steering_wheel_rate,
            max_lateral_acceleration: maxima.lateral_acceleration,
            max_slip_angle: maxima.slip_angle,
            final_time: t,
            ego_length: footprint.0,
            ego_width: footprint.1,
            model_version: MODEL_VERSION.to_string(),
            scenario: spec.clone(),
        },
        trace,
    };
    RunOutput {
        result,
        min_clearance_time,
    }
}

fn ego_state(
    kin: &Kinematics,
    delta: f64,
    footprint: (f64, f64),
    vehicle: BicycleParameters,
) -> EgoState {
    EgoState {
        position: kin.position,
        yaw: kin.yaw,
        velocity: kin.velocity,
        acceleration: Some(kin.acceleration),
        yaw_rate: kin.yaw_rate,
        yaw_acceleration: Some(kin.yaw_acceleration),
        steering_angle: delta,
        length: footprint.0,
        width: footprint.1,
        vehicle,
    }
}

fn obstacle_state(
    id: &str,
    length: f64,
    width: f64,
    trajectory: &super::trajectory::Trajectory,
    t: f64,
) -> ObstacleState {
    let m = trajectory.state(t);
    ObstacleState {
        id: id.to_string(),
        position: m.position,
        yaw: m.yaw,
        velocity: m.velocity,
        acceleration: m.acceleration,
        yaw_rate: m.yaw_rate,
        yaw_acceleration: m.yaw_acceleration,
        length,
        width,
    }
}

/// Move the snapshot's obstacles to time `t` in place (no allocation); `ego` is the
/// simulated ego at `t`, for the obstacles that follow it; `cached`, a timeline for the run
/// with the grid point (driver step, time in the step) that `t` is.
fn update_obstacles(
    spec: &ResolvedScenario,
    obstacles: &mut [ObstacleState],
    t: f64,
    ego: &Kinematics,
    cached: Option<(&ObstacleTimeline, usize, usize)>,
) {
    for (i, (o, s)) in obstacles.iter_mut().zip(&spec.obstacles).enumerate() {
        let compute = || s.trajectory.state(t);
        let mut m = cached
            .and_then(|(tl, k, j)| tl.state(k, j, i, compute))
            .unwrap_or_else(compute);
        if s.follows_ego {
            // x(t) = x_traj(t) + (x_ego(t) − (x_ego(0) + v₀·t)): the trajectory is written
            // against the nominal x_V = x_ego(0) + v₀·t; differentiating, the velocity gains
            // ẋ_ego − v₀ and the acceleration ẍ_ego (v₀ constant).
            let v0 = spec.speed();
            m.position.x += ego.position.x - (spec.ego.position.x + v0 * t);
            m.velocity.x += ego.velocity.x - v0;
            m.acceleration.x += ego.acceleration.x;
        }
        o.position = m.position;
        o.yaw = m.yaw;
        o.velocity = m.velocity;
        o.acceleration = m.acceleration;
        o.yaw_rate = m.yaw_rate;
        o.yaw_acceleration = m.yaw_acceleration;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry2d_f64::math::{Pose, Vector};
    use parry2d_f64::query;
    use parry2d_f64::shape::{Cuboid, Polyline, Segment};
    use proptest::prelude::*;

    fn vector(v: Vec2) -> Vector {
        Vector::new(v.x, v.y)
    }

    fn parry_box(b: &Box2, yaw: f64) -> (Pose, Cuboid) {
        (
            Pose::new(vector(b.centre), yaw),
            Cuboid::new(Vector::new(b.half.0, b.half.1)),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn closed_form_distances_agree_with_parry(
            (x, y, yaw) in (-6.0..6.0f64, -6.0..6.0f64, -3.2..3.2f64),
            (yaw0, l, w) in (-3.2..3.2f64, 0.3..9.0f64, 0.3..3.0f64),
            (ax, ay, bx, by) in (-8.0..8.0f64, -8.0..8.0f64, -8.0..8.0f64, -8.0..8.0f64),
        ) {
            let ego = Box2::new(Vec2::zeros(), yaw0, (2.2, 0.85));
            let other = Box2::new(Vec2::new(x, y), yaw, (0.5 * l, 0.5 * w));
            let (p1, s1) = parry_box(&ego, yaw0);
            let (p2, s2) = parry_box(&other, yaw);
            let reference = query::distance(&p1, &s1, &p2, &s2).expect("cuboids").distance;
            prop_assert!((ego.box_distance(&other) - reference).abs() < 1e-9);
            prop_assert!((other.box_distance(&ego) - reference).abs() < 1e-9);

            let (a, b) = (Vec2::new(ax, ay), Vec2::new(bx, by));
            let seg = Segment::new(vector(a), vector(b));
            let reference = query::distance(&p1, &s1, &Pose::IDENTITY, &seg)
                .expect("segment")
                .distance;
            prop_assert!((ego.segment_distance(a, b) - reference).abs() < 1e-9);
        }
    }

    /// A winding road edge from (-10, 2): one segment of length `step` per heading change.
    fn winding_polyline(turns: &[f64], step: f64) -> Vec<Vec2> {
        let mut heading = 0.0f64;
        let mut p = Vec2::new(-10.0, 2.0);
        let mut points = vec![p];
        for t in turns {
            heading += t;
            p += Vec2::new(heading.cos(), heading.sin()) * step;
            points.push(p);
        }
        points
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// A long winding edge (the tree's path): the same distance as parry's polyline with
        /// its own bounding-volume tree, and as the segment-by-segment scan.
        #[test]
        fn long_edge_distance_through_the_tree_agrees_with_parry(
            turns in proptest::collection::vec(-0.6..0.6f64, 20..300),
            step in 0.5..6.0f64,
            (x, y, yaw) in (-20.0..200.0f64, -30.0..30.0f64, -3.2..3.2f64),
        ) {
            let points = winding_polyline(&turns, step);
            let ego = Box2::new(Vec2::new(x, y), yaw, (2.2, 0.85));
            let indexed = IndexedPolyline::new(&points);
            let (lo, hi) = ego.bounds();
            let tree = indexed
                .min_segment_distance(lo, hi, |a, b| ego.segment_distance(a, b))
                .expect("finite points");
            let (pose, cuboid) = parry_box(&ego, yaw);
            let polyline = Polyline::new(points.iter().map(|q| vector(*q)).collect(), None);
            let reference = query::distance(&pose, &cuboid, &Pose::IDENTITY, &polyline)
                .expect("polyline")
                .distance;
            prop_assert!((tree - reference).abs() < 1e-9, "tree {tree} parry {reference}");
            prop_assert_eq!(tree, ego.polyline_distance(&points));
        }

        /// The bounded distances of a run's collision checks: exact wherever an object is
        /// nearer than its bound, otherwise at least the bound (and positive), for a short
        /// edge, a long one (the tree) and an obstacle, with bounds above, below and at the
        /// exact distances, and none (infinite, zero, negative) meaning unbounded.
        #[test]
        fn bounded_distances_are_exact_below_their_bounds(
            turns in proptest::collection::vec(-0.6..0.6f64, 20..200),
            step in 0.5..6.0f64,
            (x, y, yaw) in (-20.0..150.0f64, -30.0..30.0f64, -3.2..3.2f64),
            (ox, oy, oyaw) in (-20.0..150.0f64, -30.0..30.0f64, -3.2..3.2f64),
            scales in proptest::collection::vec(0.0..2.0f64, 3),
            offsets in proptest::collection::vec(-2.0..2.0f64, 3),
        ) {
            let long = winding_polyline(&turns, step);
            let short: Vec<Vec2> = long.iter().take(8).map(|q| q + Vec2::new(3.0, -4.0)).collect();
            let world = CollisionWorld {
                ego: (2.2, 0.85),
                obstacles: vec![(2.3, 0.9)],
                edges: vec![EdgeShape::Short(&short), EdgeShape::Long(IndexedPolyline::new(&long))],
            };
            let kin = Kinematics {
                position: Vec2::new(x, y),
                yaw,
                velocity: Vec2::zeros(),
                acceleration: Vec2::zeros(),
                yaw_rate: 0.0,
                yaw_acceleration: 0.0,
            };
            let obstacle = ObstacleState {
                id: "o".into(),
                position: Vec2::new(ox, oy),
                yaw: oyaw,
                velocity: Vec2::zeros(),
                acceleration: Vec2::zeros(),
                yaw_rate: 0.0,
                yaw_acceleration: 0.0,
                length: 4.6,
                width: 1.8,
            };
            let obstacles = [obstacle];
            let mut exact = Vec::new();
            world.distances(&kin, &obstacles, &mut exact);
            prop_assert_eq!(exact.len(), 3);
            let mut bounds: Vec<f64> = exact
                .iter()
                .zip(scales.iter().zip(&offsets))
                .map(|(d, (s, o))| d * s + o)
                .collect();
            for extra in [exact.clone(), vec![f64::INFINITY; 3], vec![0.0, -1.0, f64::NAN]] {
                bounds.extend(extra);
            }
            for b in bounds.chunks(3) {
                let mut below = Vec::new();
                world.distances_below(&kin, &obstacles, b, &mut below);
                for ((d, v), b) in exact.iter().zip(&below).zip(b) {
                    if *b > 0.0 && *d >= *b {
                        prop_assert!(*v >= *b, "bound {b}: {v} for {d}");
                    } else {
                        prop_assert_eq!(*v, *d, "bound {}", b);
                    }
                }
            }
        }
    }

    /// A timeline made once gives every run the states it would compute itself, including
    /// obstacles that follow the ego (moved after the cached state) and a resumed run; one
    /// made for another grid is ignored.
    #[test]
    fn runs_with_an_obstacle_timeline_are_the_runs_without() {
        for (builtin, plant) in [
            ("multi_obstacle", "single_track"),
            ("tight_gap", "single_track"),
        ] {
            let spec = super::super::spec::ScenarioSpec::from_json(
                &serde_json::json!({"builtin": builtin, "plant": plant, "duration": 3.0})
                    .to_string(),
            )
            .and_then(|s| s.resolve())
            .expect("a valid spec");
            assert!(!spec.obstacles.is_empty());
            let plant = || -> Box<dyn Plant> {
                Box::new(SingleTrack::new(
                    single_track_parameters(&spec.vehicle).expect("sedan"),
                    spec.ego.position,
                    spec.ego.yaw,
                    spec.speed(),
                ))
            };
            let timeline = ObstacleTimeline::new(&spec);
            let plain = run_with(&spec, plant().as_mut(), &RunOptions::default());
            let with = |tl: &ObstacleTimeline| {
                run_with(
                    &spec,
                    plant().as_mut(),
                    &RunOptions {
                        obstacle_timeline: Some(tl),
                        ..RunOptions::default()
                    },
                )
            };
            let cached = with(&timeline);
            assert_eq!(plain.result, cached.result, "{builtin}");
            assert_eq!(plain.min_clearance_time, cached.min_clearance_time);

            let mut other = spec.clone();
            other.duration = 1.0;
            let foreign = ObstacleTimeline::new(&other);
            let ignored = with(&foreign);
            assert_eq!(
                plain.result, ignored.result,
                "{builtin}: a foreign timeline"
            );

            let small = ObstacleTimeline::with_limit(&spec, 10);
            assert_eq!(
                small.capacity(),
                0,
                "over its limit a timeline holds nothing"
            );
            assert!(timeline.capacity() > 10);
            let uncached = with(&small);
            assert_eq!(
                plain.result, uncached.result,
                "{builtin}: an empty timeline"
            );
        }
    }

    #[test]
    fn the_box_bounds_hold_the_vertices_and_touch_them() {
        let b = Box2::new(Vec2::new(3.0, -1.0), 0.7, (2.2, 0.85));
        let (lo, hi) = b.bounds();
        let v = b.vertices();
        for q in &v {
            assert!(q.x >= lo.x - 1e-12 && q.x <= hi.x + 1e-12);
            assert!(q.y >= lo.y - 1e-12 && q.y <= hi.y + 1e-12);
        }
        let min_x = v.iter().map(|q| q.x).fold(f64::INFINITY, f64::min);
        let max_y = v.iter().map(|q| q.y).fold(f64::NEG_INFINITY, f64::max);
        assert!((min_x - lo.x).abs() < 1e-12 && (max_y - hi.y).abs() < 1e-12);
    }

    #[test]
    fn closed_form_distances_in_simple_cases() {
        let unit = Box2::new(Vec2::zeros(), 0.0, (1.0, 0.5));
        // A square 1 m to the right of the front, rotated 45°: its nearest vertex.
        let d = 0.5 * std::f64::consts::SQRT_2;
        let r = Box2::new(
            Vec2::new(2.0 + d, 0.0),
            std::f64::consts::FRAC_PI_4,
            (0.5, 0.5),
        );
        assert!((unit.box_distance(&r) - 1.0).abs() < 1e-12);
        // Overlapping and touching boxes: 0.
        assert_eq!(
            unit.box_distance(&Box2::new(Vec2::new(1.5, 0.2), 0.3, (1.0, 1.0))),
            0.0
        );
        assert_eq!(
            unit.box_distance(&Box2::new(Vec2::new(2.0, 0.0), 0.0, (1.0, 0.5))),
            0.0
        );
        // A segment crossing the box with both ends outside: 0; a parallel one 1 m above.
        assert_eq!(
            unit.segment_distance(Vec2::new(-3.0, 0.1), Vec2::new(3.0, -0.1)),
            0.0
        );
        assert!(
            (unit.segment_distance(Vec2::new(-3.0, 1.5), Vec2::new(3.0, 1.5)) - 1.0).abs() < 1e-12
        );
    }
}
