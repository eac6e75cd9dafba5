//! Intervention advice (the switching function of the paper's §5): from one snapshot, will
//! this driver avoid a collision, and until when can an assistant leave the wheel to them?
//!
//! The prediction is the closed loop of [`crate::model::scenario::simulate`] started from
//! the snapshot's state:
//! - the ego on the chosen [`PlantKind`] at the snapshot's position, yaw, velocity (body
//!   u, v) and yaw rate, with the snapshot's road-wheel angle held until the driver's first
//!   step (on the 14-DOF the states a snapshot lacks at their quasi-steady equilibrium,
//!   [`Vehicle::with_quasi_steady`]); its speed held by the scenarios' PI controller at the snapshot's longitudinal
//!   speed (the paper's driver steers only, §2.4);
//! - the obstacles extrapolated at constant acceleration and yaw rate
//!   ([`Trajectory::ConstantAcceleration`]), the road edges fixed;
//! - the driver (eqs. 31–33, 45–49) acting every `sample_time`, collisions checked every
//!   [`COLLISION_STEP`](crate::model::scenario::simulate::COLLISION_STEP) or finer, for `horizon` seconds.
//!
//! A takeover at τ switches the driver's parameters to the ideal driver's (K_sen = 1,
//! TD_min = 0, no rate cap: only the vehicle's road-wheel limit; the human's preview time
//! kept, it describes the road rather than the person) from the driver step at τ on. The
//! ideal driver's outcome is the takeover at 0.
//!
//! `intervene_by` is the latest takeover time on the driver's grid τ_k = k·T_s, before the
//! human's collision, whose prediction has no collision. Whether a takeover at τ avoids is
//! not monotone in τ in general (waiting can let a crossing obstacle pass first), so the
//! search scans τ coarsely every [`COARSE_STEP`] and bisects only inside the bracket
//! between the latest safe coarse time and the next (unsafe) one; inside that bracket it
//! assumes one switch from safe to unsafe. Where the outcome is monotone that is the brute
//! force answer; where it is not, a later safe window narrower than the coarse step can be
//! missed, and the answer is always a takeover time that was simulated and avoids.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::plant::Plant;
use super::scenario::results::{Collision, RunResult};
use super::scenario::simulate::{ObstacleTimeline, Resume, RunOptions, Takeover, run_with};
use super::scenario::spec::{
    EgoSpec, FieldError, PlantKind, ResolvedEdge, ResolvedObstacle, ResolvedScenario, SpeedControl,
    fourteen_dof_parameters, single_track_parameters,
};
use super::scenario::trajectory::Trajectory;
use super::single_track::SingleTrack;
use super::snapshot::Snapshot;
use super::types::DriverParameters;
use super::vehicle::Vehicle;

/// Horizon when a request names none, s.
pub const DEFAULT_HORIZON: f64 = 4.0;
/// Longest horizon, s.
pub const MAX_HORIZON: f64 = 10.0;
/// The plant when a request names none: the single track, which the snapshot's bicycle
/// parameters describe exactly and which has no hidden state a snapshot lacks (the 14-DOF
/// starts its roll, pitch, wheel hop and spin at their quasi-steady equilibrium, which a
/// real car in a transient is not at). Not the cheaper one: docs/assessment.md.
pub const DEFAULT_PLANT: PlantKind = PlantKind::SingleTrack;
/// Below this speed, m/s, an obstacle is standing: it keeps its yaw rather than one along
/// its velocity.
pub const STANDING_SPEED: f64 = 0.1;
/// Spacing of the coarse scan of takeover times, s (then bisection in one bracket).
pub const COARSE_STEP: f64 = 0.5;

/// What to assess: a snapshot (its driver the one predicted), a horizon and a plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AssessmentInput {
    /// The scene, the driver and the sample time.
    pub snapshot: Snapshot,
    /// Predicted time, s, within (0, [`MAX_HORIZON`]].
    pub horizon: f64,
    /// The vehicle model.
    pub plant: PlantKind,
}

/// The minimum clearance to one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    /// The obstacle's or road edge's id.
    pub id: String,
    /// Smallest distance between the ego's rectangle and the object, m (0 on contact).
    pub distance: f64,
    /// When, s from the snapshot.
    pub time: f64,
}

/// One sample of the predicted ego trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time from the snapshot, s.
    pub t: f64,
    /// Centre of mass, m.
    pub x: f64,
    /// Centre of mass, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw: f64,
    /// Speed along the body's x axis, m/s.
    pub speed: f64,
    /// Road-wheel angle commanded, rad.
    pub steering_angle: f64,
}

/// One predicted closed loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The first collision, if any (the prediction stops there).
    pub collision: Option<Collision>,
    /// The minimum clearance to each obstacle, then each road edge.
    pub clearances: Vec<Clearance>,
    /// The ego sampled at every driver step (and at the collision).
    pub trajectory: Vec<Sample>,
    /// The run, for plots ([`crate::report::trajectory_svg`]).
    pub run: RunResult,
}

/// How `intervene_by` was found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// Closed loops simulated for the search (the human's and the ideal driver's not
    /// counted).
    pub runs: usize,
    /// Spacing of the coarse scan, s.
    pub coarse_step: f64,
    /// Whether a safe takeover time was found after an unsafe one in the coarse scan (the
    /// outcome is not monotone in the takeover time here).
    pub non_monotone: bool,
}

/// The answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    /// No collision within the horizon for this driver.
    pub capable: bool,
    /// This driver's prediction.
    pub driver: Prediction,
    /// The ideal driver's prediction from the same state.
    pub ideal: Prediction,
    /// The latest takeover time that still avoids, s from now; `None` when the driver
    /// avoids on their own, 0 when no takeover does (the ideal driver also collides) or
    /// only an immediate one does.
    pub intervene_by: Option<f64>,
    /// The search behind `intervene_by` (`None` when there was none).
    pub search: Option<Search>,
    /// The driver that takes over.
    pub takeover_driver: DriverParameters,
}

/// Why an input cannot be assessed (the pointers are relative to the input's fields).
pub fn problems(horizon: f64) -> Vec<FieldError> {
    let mut out = Vec::new();
    if !(horizon.is_finite() && horizon > 0.0 && horizon <= MAX_HORIZON) {
        out.push(FieldError::new(
            "/horizon",
            format!("must be within (0, {MAX_HORIZON}] s, got {horizon}"),
        ));
    }
    out
}

/// The driver who takes over from `human`: the ideal driver with the human's preview time.
pub fn takeover_driver(human: &DriverParameters) -> DriverParameters {
    DriverParameters {
        preview_time: human.preview_time,
        ..DriverParameters::ideal()
    }
}

/// The prediction as a resolved scenario (a custom scene of `horizon` seconds).
pub fn scenario(input: &AssessmentInput) -> ResolvedScenario {
    let s = &input.snapshot;
    let e = &s.ego;
    let (sin, cos) = e.yaw.sin_cos();
    let u = cos * e.velocity.x + sin * e.velocity.y;
    let mut vehicle = Map::new();
    let mut put = |k: &str, v: f64| {
        if let Some(n) = serde_json::Number::from_f64(v) {
            vehicle.insert(k.to_owned(), Value::Number(n));
        }
    };
    put("length", e.length);
    put("width", e.width);
    if input.plant == PlantKind::SingleTrack {
        // The single track is the bicycle model the snapshot describes.
        let b = &e.vehicle;
        put("mass", b.mass);
        put("yaw_inertia", b.yaw_inertia);
        put("cg_to_front", b.cg_to_front);
        put("cg_to_rear", b.cg_to_rear);
        put("front_cornering_stiffness", b.front_cornering_stiffness);
        put("rear_cornering_stiffness", b.rear_cornering_stiffness);
        put("drag_coefficient", b.drag_coefficient);
        put("steering_ratio", b.steering_ratio);
        put("max_road_wheel_angle", b.max_road_wheel_angle);
    }
    ResolvedScenario {
        name: "assessment".to_owned(),
        builtin: None,
        ego: EgoSpec {
            position: e.position,
            yaw: e.yaw,
            speed_kmh: u * 3.6,
        },
        road_edges: s
            .road_edges
            .iter()
            .map(|r| ResolvedEdge {
                id: r.id.clone(),
                points: r.points.clone(),
                side: r.side,
            })
            .collect(),
        obstacles: s
            .obstacles
            .iter()
            .map(|o| ResolvedObstacle {
                id: o.id.clone(),
                length: o.length,
                width: o.width,
                // A moving obstacle keeps its world acceleration, its heading along its
                // velocity (turning at the yaw rate the acceleration gives, the measured one
                // for a consistent snapshot); a standing one keeps its yaw.
                trajectory: Trajectory::ConstantAcceleration {
                    position: o.position,
                    velocity: o.velocity,
                    acceleration: o.acceleration,
                    yaw_rate: 0.0,
                    yaw: (o.velocity.norm() < STANDING_SPEED).then_some(o.yaw),
                },
                follows_ego: false,
            })
            .collect(),
        open_loop_steering: None,
        driver: s.driver,
        driver_profile: None,
        plant: input.plant,
        vehicle,
        duration: input.horizon,
        sample_time: s.sample_time,
        road_edge_method: s.road_edge_method,
        trace_step: None,
        hold_speed: true,
        speed_control: SpeedControl::default(),
    }
}

/// The snapshot's ego velocity in the body frame (u, v).
fn body_velocity(input: &AssessmentInput) -> (f64, f64) {
    let e = &input.snapshot.ego;
    let (sin, cos) = e.yaw.sin_cos();
    (
        cos * e.velocity.x + sin * e.velocity.y,
        -sin * e.velocity.x + cos * e.velocity.y,
    )
}

/// The trace columns a prediction keeps (the plot's and the samples').
fn kept_columns(spec: &ResolvedScenario) -> Vec<String> {
    let mut v: Vec<String> = ["t", "x", "y", "yaw", "longitudinal_speed", "steering_angle"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for o in &spec.obstacles {
        for q in ["x", "y", "yaw"] {
            v.push(format!("obstacle_{}_{q}", o.id));
        }
    }
    v
}

/// A prepared assessment on a plant of type `P`: the scenario, the plant at the snapshot's
/// state, and a way to run it with a takeover.
struct Predictor<'a, P> {
    input: &'a AssessmentInput,
    spec: ResolvedScenario,
    plant: P,
    takeover: DriverParameters,
    /// The obstacles' states on the runs' time grid, shared by every run.
    timeline: ObstacleTimeline,
}

impl<P: Plant + Clone + 'static> Predictor<'_, P> {
    fn options<'b>(&'b self, step: Option<usize>, keep: &'b [&'b str]) -> RunOptions<'b, P> {
        RunOptions {
            keep: Some(keep),
            initial_steering: Some(self.input.snapshot.ego.steering_angle),
            initial_acceleration: Some((
                self.input.snapshot.ego.acceleration,
                self.input.snapshot.ego.yaw_acceleration,
            )),
            check_at_start: true,
            takeover: step.map(|step| Takeover {
                step,
                driver: self.takeover,
            }),
            obstacle_timeline: Some(&self.timeline),
            ..RunOptions::default()
        }
    }

    /// Whether a takeover at step `k` avoids every collision within the horizon, run from
    /// the start (the reference the checkpoints are checked against).
    fn avoids(&self, k: usize) -> bool {
        let mut plant = self.plant.clone();
        !run_with(&self.spec, &mut plant, &self.options(Some(k), &[]))
            .result
            .summary
            .collided
    }

    /// The same from the human's checkpoint at step `k`.
    fn avoids_from(&self, checkpoint: &(Resume, P)) -> bool {
        let (resume, plant) = checkpoint;
        let mut plant = plant.clone();
        let options = RunOptions {
            resume: Some(resume),
            ..self.options(Some(resume.step()), &[])
        };
        !run_with(&self.spec, &mut plant, &options)
            .result
            .summary
            .collided
    }

    /// The prediction with a takeover at `step` (`None`: the human throughout), and with
    /// `checkpoints` the loop's state at every driver step.
    fn prediction(
        &self,
        step: Option<usize>,
        checkpoints: Option<&std::cell::RefCell<Vec<(Resume, P)>>>,
    ) -> Prediction {
        let names = kept_columns(&self.spec);
        let keep: Vec<&str> = names.iter().map(String::as_str).collect();
        let record = |r: &Resume, p: &P| {
            if let Some(c) = checkpoints {
                c.borrow_mut().push((r.clone(), p.clone()));
            }
        };
        let options = RunOptions {
            checkpoint: checkpoints.map(|_| &record as &dyn Fn(&Resume, &P)),
            ..self.options(step, &keep)
        };
        let mut plant = self.plant.clone();
        let out = run_with(&self.spec, &mut plant, &options);
        prediction(&self.spec, out.result, &out.min_clearance_time)
    }

    fn assess(&self) -> Assessment {
        let checkpoints = std::cell::RefCell::new(Vec::new());
        let driver = self.prediction(None, Some(&checkpoints));
        let checkpoints = checkpoints.into_inner();
        let ideal = self.prediction(Some(0), None);
        let capable = driver.collision.is_none();
        let ts = self.input.snapshot.sample_time;
        let (intervene_by, search) = match &driver.collision {
            None => (None, None),
            Some(c) => match last_step_before(c.time, ts) {
                // In contact at once: nothing can avoid.
                None => (Some(0.0), None),
                Some(last) => {
                    let coarse = (COARSE_STEP / ts).round().max(1.0) as usize;
                    let (k, runs, non_monotone) =
                        latest_safe_step(last, coarse, ideal.collision.is_none(), |k| {
                            match checkpoints.get(k) {
                                Some(c) => self.avoids_from(c),
                                None => self.avoids(k),
                            }
                        });
                    (
                        Some(k.map_or(0.0, |k| k as f64 * ts)),
                        Some(Search {
                            runs,
                            coarse_step: coarse as f64 * ts,
                            non_monotone,
                        }),
                    )
                }
            },
        };
        Assessment {
            capable,
            driver,
            ideal,
            intervene_by,
            search,
            takeover_driver: self.takeover,
        }
    }
}

/// Run `f` with a predictor on the input's plant; the vehicle parameters' problems
/// otherwise.
fn with_predictor<T>(
    input: &AssessmentInput,
    f: impl PredictorUser<Output = T>,
) -> Result<T, Vec<FieldError>> {
    let spec = scenario(input);
    let takeover = takeover_driver(&input.snapshot.driver);
    let e = &input.snapshot.ego;
    let (u, v) = body_velocity(input);
    // The controls held into the snapshot, for the accelerations the driver sees at its
    // first step: the snapshot's road-wheel angle and the speed controller's feed-forward
    // torque at the snapshot's speed (drag and rolling resistance, no error yet).
    let held = |b: crate::model::types::BicycleParameters| {
        let c = &spec.speed_control;
        let force = 0.5 * b.drag_coefficient * u * u + 0.01 * b.mass * 9.81;
        crate::model::plant::Controls {
            road_wheel_angle: e.steering_angle,
            drive_torque: (force * c.wheel_radius).max(0.0),
            brake_torque: 0.0,
        }
    };
    Ok(match spec.plant {
        PlantKind::SingleTrack => {
            let p = single_track_parameters(&spec.vehicle)?;
            let controls = held(p.bicycle());
            let plant = SingleTrack::new(p, e.position, e.yaw, u)
                .with_motion(u, v, e.yaw_rate)
                .with_controls(controls);
            f.call(&Predictor {
                input,
                timeline: ObstacleTimeline::new(&spec),
                spec,
                plant,
                takeover,
            })
        }
        PlantKind::FourteenDof => {
            let p = fourteen_dof_parameters(&spec.vehicle)?;
            let controls = held(p.bicycle());
            // The states a snapshot does not carry (roll, pitch, heave, wheel hop and
            // spin) at their quasi-steady equilibrium with the measured ones.
            let plant = Vehicle::new(p, e.position, e.yaw, u)
                .with_motion(u, v, e.yaw_rate)
                .with_quasi_steady(&controls);
            f.call(&Predictor {
                input,
                timeline: ObstacleTimeline::new(&spec),
                spec,
                plant,
                takeover,
            })
        }
    })
}

/// What is done with a predictor, whichever its plant type.
trait PredictorUser {
    type Output;
    fn call<P: Plant + Clone + 'static>(self, p: &Predictor<'_, P>) -> Self::Output;
}

fn prediction(spec: &ResolvedScenario, run: RunResult, times: &[f64]) -> Prediction {
    let ids = spec
        .obstacles
        .iter()
        .map(|o| &o.id)
        .chain(spec.road_edges.iter().map(|e| &e.id));
    let clearances = ids
        .zip(times)
        .map(|(id, time)| Clearance {
            id: id.clone(),
            distance: run
                .summary
                .min_clearance
                .get(id)
                .copied()
                .unwrap_or(f64::INFINITY),
            time: *time,
        })
        .collect();
    let col = |name: &str| run.trace.column(name).unwrap_or(&[]);
    let (t, x, y, yaw, speed, delta) = (
        col("t"),
        col("x"),
        col("y"),
        col("yaw"),
        col("longitudinal_speed"),
        col("steering_angle"),
    );
    let trajectory = (0..t
        .len()
        .min(x.len())
        .min(y.len())
        .min(yaw.len())
        .min(speed.len())
        .min(delta.len()))
        .map(|i| Sample {
            t: t[i],
            x: x[i],
            y: y[i],
            yaw: yaw[i],
            speed: speed[i],
            steering_angle: delta[i],
        })
        .collect();
    Prediction {
        collision: run.summary.collision.clone(),
        clearances,
        trajectory,
        run,
    }
}

/// The latest driver step k in `0..=last` whose takeover avoids, by the coarse scan and the
/// bracket's bisection of the module's documentation; `safe0` is the takeover at 0 (the
/// ideal driver's outcome). `None` when no scanned step avoids.
pub fn latest_safe_step(
    last: usize,
    coarse: usize,
    safe0: bool,
    mut avoids: impl FnMut(usize) -> bool,
) -> (Option<usize>, usize, bool) {
    let coarse = coarse.max(1);
    let mut runs = 0;
    // The coarse grid 0, c, 2c, …, and `last` itself.
    let mut grid: Vec<usize> = (0..=last).step_by(coarse).collect();
    if grid.last() != Some(&last) {
        grid.push(last);
    }
    let mut outcomes = Vec::with_capacity(grid.len());
    for &k in &grid {
        let safe = if k == 0 {
            safe0
        } else {
            runs += 1;
            avoids(k)
        };
        outcomes.push(safe);
    }
    let non_monotone = outcomes.windows(2).any(|w| !w[0] && w[1]);
    let Some(j) = outcomes.iter().rposition(|s| *s) else {
        return (None, runs, non_monotone);
    };
    if j + 1 == grid.len() {
        // The last step before the collision avoids.
        return (Some(last), runs, non_monotone);
    }
    // grid[j] avoids, grid[j + 1] does not: bisect.
    let (mut lo, mut hi) = (grid[j], grid[j + 1]);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        runs += 1;
        if avoids(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (Some(lo), runs, non_monotone)
}

/// The last driver step before a collision at `time`: takeovers from the step at or after
/// the collision come too late.
pub fn last_step_before(time: f64, sample_time: f64) -> Option<usize> {
    // Step k acts at k·T_s; it can act when k·T_s < time.
    let k = (time / sample_time - 1e-9).ceil() as i64 - 1;
    (k >= 0).then_some(k as usize)
}

/// Assess `input`; the problems of its plant's parameters or its horizon otherwise.
pub fn assess(input: &AssessmentInput) -> Result<Assessment, Vec<FieldError>> {
    let problems = problems(input.horizon);
    if !problems.is_empty() {
        return Err(problems);
    }
    struct Assess;
    impl PredictorUser for Assess {
        type Output = Assessment;
        fn call<P: Plant + Clone + 'static>(self, p: &Predictor<'_, P>) -> Assessment {
            p.assess()
        }
    }
    with_predictor(input, Assess)
}

/// Whether a takeover at driver step `k` (t = k·T_s) avoids every collision, simulated from
/// the snapshot on (not from a checkpoint): one point of the search, for checks against
/// brute force.
pub fn takeover_avoids(input: &AssessmentInput, k: usize) -> Result<bool, Vec<FieldError>> {
    struct Avoids(usize);
    impl PredictorUser for Avoids {
        type Output = bool;
        fn call<P: Plant + Clone + 'static>(self, p: &Predictor<'_, P>) -> bool {
            p.avoids(self.0)
        }
    }
    with_predictor(input, Avoids(k))
}

/// The minimum clearances of a prediction by id.
pub fn clearances_by_id(p: &Prediction) -> BTreeMap<String, f64> {
    p.clearances
        .iter()
        .map(|c| (c.id.clone(), c.distance))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::scenario::spec::ScenarioSpec;
    use crate::model::scenario::{RunResult, simulate};
    use crate::model::single_track::SingleTrackParameters;
    use crate::model::snapshot::{EgoState, ObstacleState, RoadEdge};
    use crate::model::types::{DriverPreset, Side, Vec2};

    /// A kerb 2.5 m to the left of a straight road, a car on the right drifting toward
    /// the ego (at constant velocity, or with `ay` a constant lateral acceleration), the
    /// ego at 72 km/h: the README's snapshot as a scene.
    fn scene(plant: &str, driver: &str, vy: f64, ay: f64) -> ResolvedScenario {
        let spec = serde_json::json!({
            "plant": plant,
            "duration": 5.0,
            "driver": {"preset": driver},
            "ego": {"speed_kmh": 72.0},
            "road_edges": [
                {"id": "kerb", "points": [[-50.0, 2.5], [600.0, 2.5]], "side": "left"},
                {"id": "verge", "points": [[-50.0, -7.0], [600.0, -7.0]], "side": "right"}
            ],
            "obstacles": [{
                "id": "car", "length": 4.4, "width": 1.7,
                "trajectory": {"type": "constant_acceleration", "position": [3.0, -3.2],
                               "velocity": [20.0, vy], "acceleration": [0.0, ay]}
            }]
        });
        ScenarioSpec::from_json(&spec.to_string())
            .and_then(|s| s.resolve())
            .expect("the test scene is valid")
    }

    /// The snapshot of `run` at its driver step `k`, as a client measuring it would send.
    fn snapshot_at(spec: &ResolvedScenario, run: &RunResult, k: usize) -> Snapshot {
        let col = |name: &str| run.trace.column(name).expect("a trace column")[k];
        let t = col("t");
        let steering = if k == 0 {
            0.0
        } else {
            run.trace.column("steering_angle").expect("steering")[k - 1]
        };
        let (vehicle, length, width) = match spec.plant {
            PlantKind::SingleTrack => {
                let p = SingleTrackParameters::sedan();
                (p.bicycle(), p.length, p.width)
            }
            PlantKind::FourteenDof => {
                let p = crate::model::vehicle::VehicleParameters::sedan();
                (p.bicycle(), p.length, p.width)
            }
        };
        Snapshot {
            ego: EgoState {
                position: Vec2::new(col("x"), col("y")),
                yaw: col("yaw"),
                velocity: Vec2::new(col("vx"), col("vy")),
                acceleration: Some(Vec2::new(col("ax"), col("ay"))),
                yaw_rate: col("yaw_rate"),
                yaw_acceleration: Some(col("yaw_acceleration")),
                steering_angle: steering,
                length,
                width,
                vehicle,
            },
            obstacles: spec
                .obstacles
                .iter()
                .map(|o| {
                    let m = o.trajectory.state(t);
                    ObstacleState {
                        id: o.id.clone(),
                        position: m.position,
                        yaw: m.yaw,
                        velocity: m.velocity,
                        acceleration: m.acceleration,
                        yaw_rate: m.yaw_rate,
                        yaw_acceleration: m.yaw_acceleration,
                        length: o.length,
                        width: o.width,
                    }
                })
                .collect(),
            road_edges: spec.road_edges.iter().map(RoadEdge::from).collect(),
            driver: spec.driver,
            sample_time: spec.sample_time,
            road_edge_method: spec.road_edge_method,
        }
    }

    /// Largest differences between a run and the assessments from its steps `steps`:
    /// (collision time, clearance), asserting the same collision or none.
    fn compare(spec: &ResolvedScenario, steps: &[usize]) -> (f64, f64) {
        let mut plant = crate::model::scenario::build_plant(spec).expect("a plant");
        let out = run_with(spec, plant.as_mut(), &RunOptions::default());
        let run = out.result;
        let ts = spec.sample_time;
        let (mut dt_max, mut dc_max) = (0.0_f64, 0.0_f64);
        for &k in steps {
            let t0 = k as f64 * ts;
            if run.summary.final_time <= t0 {
                continue;
            }
            let input = AssessmentInput {
                snapshot: snapshot_at(spec, &run, k),
                horizon: spec.duration - t0,
                plant: spec.plant,
            };
            let a = assess(&input).expect("assessable");
            match (&run.summary.collision, &a.driver.collision) {
                (None, None) => {}
                (Some(r), Some(p)) => {
                    assert_eq!(r.object, p.object, "step {k}");
                    dt_max = dt_max.max((r.time - (t0 + p.time)).abs());
                }
                (r, p) => panic!("step {k}: the run {r:?}, the assessment {p:?}"),
            }
            for (c, when) in a.driver.clearances.iter().zip(&out.min_clearance_time) {
                // Only the minima the run reached after the snapshot are the assessment's.
                if *when >= t0 {
                    let d = run.summary.min_clearance[&c.id];
                    if (d - c.distance).abs() > 0.01 {
                        eprintln!(
                            "step {k}: {} run {d} at {when}, assessment {} at {}",
                            c.id,
                            c.distance,
                            t0 + c.time
                        );
                    }
                    dc_max = dc_max.max((d - c.distance).abs());
                }
            }
        }
        (dt_max, dc_max)
    }

    #[test]
    fn the_assessment_predicts_the_runs_own_outcome_on_the_single_track() {
        let mut collided = 0;
        for (driver, vy, ay) in [
            ("ideal", 0.0, 0.0),
            ("ideal", 1.0, 0.0),
            ("ideal", 2.0, 0.0),
            ("table4_driver_1", 1.0, 0.0),
            ("table4_driver_1", 1.5, 0.3),
            ("table4_driver_2", 2.0, 0.0),
        ] {
            let parked_x = vy;
            let spec = scene("single_track", driver, vy, ay);
            let run = simulate(&spec).expect("runs");
            collided += usize::from(run.summary.collided);
            let (dt, dc) = compare(&spec, &[0, 5, 12, 24, 30, 40]);
            let ts = spec.sample_time;
            assert!(
                dt <= ts,
                "{driver} {parked_x}: collision time off by {dt} s"
            );
            assert!(dc <= 0.01, "{driver} {parked_x}: clearance off by {dc} m");
        }
        assert!(
            collided > 0 && collided < 6,
            "both outcomes are covered ({collided})"
        );
    }

    #[test]
    fn the_assessment_predicts_the_runs_own_outcome_on_the_14_dof_within_measured_bounds() {
        // From the start and mid-manoeuvre. The 14-DOF's roll, pitch, heave, wheel hop and
        // spin are not in a snapshot: the assessment puts them at their quasi-steady
        // equilibrium, the run has them lagging it, and the speed controller's target is
        // the snapshot's speed, not the run's initial one. The bounds are the differences
        // measured (docs/assessment.md); the rate-capped drivers keep within one sample,
        // the uncapped ideal driver amplifies them (see the next test).
        let steps = [0, 5, 12, 24, 30, 40];
        for (driver, vy, dt_bound, dc_bound) in [
            ("table4_driver_1", 1.0, 1.0 / 24.0, 0.01),
            ("table4_driver_2", 2.0, 1.0 / 24.0, 0.07),
            ("table4_driver_1", 1.5, 0.1, 0.15),
            ("ideal", 1.5, 0.4, 0.6),
        ] {
            let spec = scene("fourteen_dof", driver, vy, 0.0);
            let (dt, dc) = compare(&spec, &steps);
            eprintln!("14-DOF {driver} {vy}: collision time off by {dt} s, clearance {dc} m");
            assert!(
                dt <= dt_bound,
                "{driver} {vy}: collision time off by {dt} s"
            );
            assert!(dc <= dc_bound, "{driver} {vy}: clearance off by {dc} m");
        }
    }

    #[test]
    fn with_the_runs_own_hidden_state_the_14_dof_assessment_is_the_run() {
        // The residual above is the unmeasured state, not the prediction: given the run's
        // own 14-DOF state at step k (every wheel and body state) and the run's speed
        // target, the assessment of the rate-capped driver reproduces the run.
        use std::cell::RefCell;
        let spec = scene("fourteen_dof", "table4_driver_1", 1.5, 0.0);
        let p = fourteen_dof_parameters(&spec.vehicle).expect("the sedan");
        let mut plant = Vehicle::new(p, spec.ego.position, spec.ego.yaw, spec.speed());
        let states: RefCell<Vec<Vehicle>> = RefCell::new(Vec::new());
        let record = |_: &Resume, v: &Vehicle| states.borrow_mut().push(v.clone());
        let out = run_with(
            &spec,
            &mut plant,
            &RunOptions {
                checkpoint: Some(&record),
                ..RunOptions::default()
            },
        );
        let run = out.result;
        let states = states.into_inner();
        let hit = run.summary.collision.clone().expect("this scene collides");
        for k in [5, 12, 24, 30] {
            let t0 = k as f64 * spec.sample_time;
            let input = AssessmentInput {
                snapshot: snapshot_at(&spec, &run, k),
                horizon: spec.duration - t0,
                plant: spec.plant,
            };
            let mut own = scenario(&input);
            own.ego.speed_kmh = spec.ego.speed_kmh;
            let predictor = Predictor {
                input: &input,
                timeline: ObstacleTimeline::new(&own),
                spec: own,
                plant: states[k].clone(),
                takeover: takeover_driver(&input.snapshot.driver),
            };
            let p = predictor.prediction(None, None);
            let c = p.collision.expect("the same collision");
            assert_eq!(c.object, hit.object);
            assert!(
                (t0 + c.time - hit.time).abs() <= spec.sample_time,
                "step {k}: {} against {}",
                t0 + c.time,
                hit.time
            );
        }
    }

    fn input_of(spec: &ResolvedScenario, k: usize, horizon: f64) -> AssessmentInput {
        let run = simulate(spec).expect("runs");
        AssessmentInput {
            snapshot: snapshot_at(spec, &run, k),
            horizon,
            plant: spec.plant,
        }
    }

    /// The tight gap (§3.1) on the single track with `driver`, and its snapshot at step `k`.
    fn tight_gap_input(driver: &str, gap: f64, k: usize) -> AssessmentInput {
        let spec = ScenarioSpec::from_json(
            &serde_json::json!({"builtin": "tight_gap", "gap": gap, "speed_kmh": 90.0,
                                "plant": "single_track", "driver": {"preset": driver}})
            .to_string(),
        )
        .and_then(|s| s.resolve())
        .expect("valid");
        input_of(&spec, k, 4.0)
    }

    /// Brute force over every takeover step of an input; returns whether the search's
    /// answer was later than now.
    fn check_against_brute_force(input: &AssessmentInput, what: &str) -> bool {
        let a = assess(input).expect("assessable");
        let Some(c) = &a.driver.collision else {
            assert_eq!(a.intervene_by, None);
            return false;
        };
        let ts = input.snapshot.sample_time;
        let last = last_step_before(c.time, ts).expect("a step before");
        let outcomes: Vec<bool> = (0..=last)
            .map(|k| takeover_avoids(input, k).expect("runs"))
            .collect();
        assert_eq!(outcomes[0], a.ideal.collision.is_none(), "{what}");
        let latest = outcomes.iter().rposition(|s| *s);
        let monotone = outcomes.windows(2).all(|w| w[0] || !w[1]);
        let found = a.intervene_by.expect("a collision gives an answer");
        eprintln!(
            "{what}: collision {c:?}, found {found}, outcomes {:?}",
            outcomes.iter().map(|s| u8::from(*s)).collect::<Vec<_>>()
        );
        if monotone {
            assert_eq!(found, latest.map_or(0.0, |k| k as f64 * ts), "{what}");
        } else {
            let k = (found / ts).round() as usize;
            assert!(
                outcomes[k] || found == 0.0,
                "{what}: {found} s does not avoid"
            );
        }
        found > 0.0
    }

    #[test]
    fn intervene_by_agrees_with_brute_force_on_the_tight_gap() {
        let mut interior = 0;
        for driver in ["table4_driver_1", "table4_driver_2", "table4_driver_3"] {
            for gap in [0.1, 0.3] {
                for k in [36, 48] {
                    let input = tight_gap_input(driver, gap, k);
                    interior += usize::from(check_against_brute_force(
                        &input,
                        &format!("{driver} gap {gap} step {k}"),
                    ));
                }
            }
        }
        assert!(interior > 0, "some case has a takeover later than now");
    }

    #[test]
    fn intervene_by_agrees_with_brute_force_over_the_takeover_times() {
        let mut interior = 0;
        for (driver, vy, ay) in [
            ("table4_driver_1", 1.0, 0.0),
            ("table4_driver_1", 1.5, 0.0),
            ("table4_driver_1", 2.5, 0.0),
            ("table4_driver_2", 1.5, 0.0),
            ("table4_driver_2", 1.0, 0.5),
            ("table4_driver_3", 2.0, 0.0),
            ("table4_driver_3", 0.5, 0.5),
        ] {
            let (parked_x, crossing) = (vy, ay);
            let spec = scene("single_track", driver, vy, ay);
            let input = input_of(&spec, 0, 4.0);
            let a = assess(&input).expect("assessable");
            let Some(c) = &a.driver.collision else {
                assert_eq!(a.intervene_by, None);
                continue;
            };
            let ts = input.snapshot.sample_time;
            let last = last_step_before(c.time, ts).expect("a step before");
            let outcomes: Vec<bool> = (0..=last)
                .map(|k| takeover_avoids(&input, k).expect("runs"))
                .collect();
            assert_eq!(outcomes[0], a.ideal.collision.is_none());
            let latest = outcomes.iter().rposition(|s| *s);
            let monotone = outcomes.windows(2).all(|w| w[0] || !w[1]);
            eprintln!(
                "{driver} {parked_x} {crossing:?}: collision {c:?}, ideal {:?}, found {:?}, outcomes {:?}",
                a.ideal.collision,
                a.intervene_by,
                outcomes.iter().map(|s| u8::from(*s)).collect::<Vec<_>>()
            );
            let found = a.intervene_by.expect("a collision gives an answer");
            if monotone {
                assert_eq!(
                    found,
                    latest.map_or(0.0, |k| k as f64 * ts),
                    "{driver} {parked_x}"
                );
            } else {
                // The answer is a simulated takeover time that avoids.
                let k = (found / ts).round() as usize;
                assert!(outcomes[k], "{driver} {parked_x}: {found} s does not avoid");
            }
            if found > 0.0 {
                interior += 1;
            }
        }
        // In these scenes even the ideal driver hits the drifting car (the kerb leaves no
        // room): every answer is 0, checked against the brute force all the same.
        let _ = interior;
    }

    #[test]
    fn the_coarse_scan_and_bisection_find_the_last_switch() {
        // Synthetic outcomes: safe until 37 (monotone), and a non-monotone one.
        let (k, runs, nm) = latest_safe_step(90, 12, true, |k| k <= 37);
        assert_eq!((k, nm), (Some(37), false));
        assert!(runs <= 8 + 4, "{runs} runs");
        let (k, _, nm) = latest_safe_step(90, 12, false, |k| (40..=50).contains(&k));
        assert_eq!((k, nm), (Some(50), true));
        let (k, _, _) = latest_safe_step(90, 12, false, |_| false);
        assert_eq!(k, None);
        let (k, _, _) = latest_safe_step(5, 12, true, |_| true);
        assert_eq!(k, Some(5));
        assert_eq!(last_step_before(0.1, 0.05), Some(1));
        assert_eq!(last_step_before(0.11, 0.05), Some(2));
        assert_eq!(last_step_before(0.01, 0.05), Some(0));
    }

    /// y → −y of a snapshot.
    fn mirrored(s: &Snapshot) -> Snapshot {
        let m = |v: Vec2| Vec2::new(v.x, -v.y);
        let mut out = s.clone();
        out.ego.position = m(s.ego.position);
        out.ego.velocity = m(s.ego.velocity);
        out.ego.acceleration = s.ego.acceleration.map(m);
        out.ego.yaw_acceleration = s.ego.yaw_acceleration.map(|a| -a);
        out.ego.yaw = -s.ego.yaw;
        out.ego.yaw_rate = -s.ego.yaw_rate;
        out.ego.steering_angle = -s.ego.steering_angle;
        for o in &mut out.obstacles {
            o.position = m(o.position);
            o.velocity = m(o.velocity);
            o.acceleration = m(o.acceleration);
            o.yaw = -o.yaw;
            o.yaw_rate = -o.yaw_rate;
            o.yaw_acceleration = -o.yaw_acceleration;
        }
        for e in &mut out.road_edges {
            e.points = e.points.iter().map(|p| m(*p)).collect();
            e.side = e.side.map(|s| match s {
                Side::Left => Side::Right,
                Side::Right => Side::Left,
            });
        }
        out
    }

    #[test]
    fn a_mirrored_scene_has_the_mirrored_assessment() {
        let spec = scene("single_track", "table4_driver_1", 1.5, 0.3);
        let input = input_of(&spec, 10, 4.0);
        let flipped = AssessmentInput {
            snapshot: mirrored(&input.snapshot),
            ..input.clone()
        };
        let (a, b) = (assess(&input).expect("ok"), assess(&flipped).expect("ok"));
        assert_eq!(a.intervene_by, b.intervene_by);
        assert_eq!(
            a.driver.collision.as_ref().map(|c| &c.object),
            b.driver.collision.as_ref().map(|c| &c.object)
        );
        for (p, q) in a.driver.clearances.iter().zip(&b.driver.clearances) {
            assert!((p.distance - q.distance).abs() < 1e-6, "{p:?} {q:?}");
        }
        for (p, q) in a.driver.trajectory.iter().zip(&b.driver.trajectory) {
            assert!(
                (p.y + q.y).abs() < 1e-9 && (p.steering_angle + q.steering_angle).abs() < 1e-12
            );
        }
    }

    #[test]
    fn bad_horizons_are_refused_at_the_horizon() {
        let spec = scene("single_track", "ideal", 1.0, 0.0);
        let mut input = input_of(&spec, 0, 4.0);
        for h in [0.0, -1.0, 10.5, f64::NAN] {
            input.horizon = h;
            let e = assess(&input).expect_err("refused");
            assert_eq!(e[0].pointer, "/horizon");
        }
        input.horizon = MAX_HORIZON;
        assert!(assess(&input).is_ok());
        // The ideal driver is also who takes over.
        assert_eq!(
            takeover_driver(&DriverPreset::Table4Driver1.parameters()),
            DriverParameters {
                preview_time: DriverPreset::Table4Driver1.parameters().preview_time,
                ..DriverParameters::ideal()
            }
        );
    }
}
