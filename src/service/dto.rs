//! The API's request and response bodies, their validation and their conversion to and from
//! the model's types. The model's `Vec2` is nalgebra; the API's `{x, y}` objects are [`Point`].

use std::collections::HashMap;

use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use utoipa::ToSchema;

use super::error::FieldError;
use crate::model::scenario::spec::{driver_preset, preview_time_problem};
use crate::model::snapshot::{
    EdgeCandidate, EgoState, Evaluation, ObjectEvaluation, ObstacleState, RoadEdge, Snapshot,
};
use crate::model::types::{
    BicycleParameters, DEFAULT_SAMPLE_TIME, DriverParameters, ObjectKind, RoadEdgeMethod,
    SEDAN_LENGTH, SEDAN_WIDTH, Side, Vec2,
};

/// Most obstacles in one snapshot.
pub const MAX_OBSTACLES: usize = 1000;
/// Most road edges in one snapshot.
pub const MAX_ROAD_EDGES: usize = 100;
/// Most points in one road edge.
pub const MAX_ROAD_EDGE_POINTS: usize = 10_000;
/// Longest id or session name, bytes.
pub const MAX_ID_BYTES: usize = 200;
/// Largest magnitude of any number in a snapshot. Positions of a million kilometres and
/// speeds far past any vehicle's pass; beyond, squares in the model approach overflow.
pub const MAX_MAGNITUDE: f64 = 1e9;

/// A plane vector `{x, y}`, world frame: m, m/s or m/s² by context.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// Forward component.
    pub x: f64,
    /// Leftward component.
    pub y: f64,
}

impl From<Point> for Vec2 {
    fn from(p: Point) -> Self {
        Vec2::new(p.x, p.y)
    }
}

impl From<Vec2> for Point {
    fn from(v: Vec2) -> Self {
        Self { x: v.x, y: v.y }
    }
}

/// Which side of the ego an object is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SideDto {
    /// +y of the ego.
    Left,
    /// −y of the ego.
    Right,
}

impl From<SideDto> for Side {
    fn from(s: SideDto) -> Self {
        match s {
            SideDto::Left => Side::Left,
            SideDto::Right => Side::Right,
        }
    }
}

impl From<Side> for SideDto {
    fn from(s: Side) -> Self {
        match s {
            Side::Left => SideDto::Left,
            Side::Right => SideDto::Right,
        }
    }
}

/// What an evaluated object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKindDto {
    /// A rectangular obstacle.
    Obstacle,
    /// A road-edge polyline.
    RoadEdge,
}

impl From<ObjectKind> for ObjectKindDto {
    fn from(k: ObjectKind) -> Self {
        match k {
            ObjectKind::Obstacle => ObjectKindDto::Obstacle,
            ObjectKind::RoadEdge => ObjectKindDto::RoadEdge,
        }
    }
}

/// How the collision point on a road edge is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RoadEdgeMethodDto {
    /// Perpendicular feet of the ego's vertices (the default).
    Perpendicular,
    /// The paper's rays along the direction of travel (§2.2).
    Rays,
}

impl From<RoadEdgeMethodDto> for RoadEdgeMethod {
    fn from(m: RoadEdgeMethodDto) -> Self {
        match m {
            RoadEdgeMethodDto::Perpendicular => RoadEdgeMethod::Perpendicular,
            RoadEdgeMethodDto::Rays => RoadEdgeMethod::Rays,
        }
    }
}

/// Bicycle-model parameters of the ego; every omitted field takes the documented sedan's
/// value (`BicycleParameters::sedan()`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VehicleDto {
    /// Mass m, kg (sedan 1500).
    pub mass: Option<f64>,
    /// Yaw moment of inertia J, kg·m² (sedan 2500).
    pub yaw_inertia: Option<f64>,
    /// Centre of mass to front axle l_f, m (sedan 1.2).
    pub cg_to_front: Option<f64>,
    /// Centre of mass to rear axle l_r, m (sedan 1.4).
    pub cg_to_rear: Option<f64>,
    /// Front axle cornering stiffness C_f, N/rad per axle (sedan 120000).
    pub front_cornering_stiffness: Option<f64>,
    /// Rear axle cornering stiffness C_r, N/rad per axle (sedan 135000).
    pub rear_cornering_stiffness: Option<f64>,
    /// Drag coefficient c_d = ρ·C_d·A of eq. 34, kg/m (sedan 0.79).
    pub drag_coefficient: Option<f64>,
    /// Steering-wheel angle over road-wheel angle (sedan 16).
    pub steering_ratio: Option<f64>,
    /// Largest road-wheel angle magnitude, rad (sedan 0.6).
    pub max_road_wheel_angle: Option<f64>,
}

/// The ego vehicle, world frame. `position` is the centre of mass and of the rectangle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EgoDto {
    /// Centre of mass, m.
    pub position: Point,
    /// Heading, rad, counter-clockwise from +x.
    pub yaw: f64,
    /// Velocity of the centre of mass, m/s.
    pub velocity: Point,
    /// Acceleration of the centre of mass, m/s²; omitted: from the bicycle model.
    #[serde(default)]
    pub acceleration: Option<Point>,
    /// Yaw rate, rad/s (default 0).
    #[serde(default)]
    pub yaw_rate: Option<f64>,
    /// Yaw acceleration, rad/s²; omitted: from the bicycle model (eq. 21).
    #[serde(default)]
    pub yaw_acceleration: Option<f64>,
    /// Road-wheel steering angle δ, rad (default 0).
    #[serde(default)]
    pub steering_angle: Option<f64>,
    /// Length of the rectangle, m (default 4.4).
    #[serde(default)]
    pub length: Option<f64>,
    /// Width of the rectangle, m (default 1.7).
    #[serde(default)]
    pub width: Option<f64>,
    /// Bicycle-model parameters; omitted fields: the sedan's.
    #[serde(default)]
    pub vehicle: Option<VehicleDto>,
}

/// A rectangular obstacle with its planar motion, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObstacleDto {
    /// Unique among the snapshot's obstacles and road edges.
    pub id: String,
    /// Centre of the rectangle, m.
    pub position: Point,
    /// Heading, rad.
    pub yaw: f64,
    /// Velocity, m/s.
    pub velocity: Point,
    /// Acceleration, m/s² (default 0).
    #[serde(default)]
    pub acceleration: Option<Point>,
    /// Yaw rate, rad/s (default 0).
    #[serde(default)]
    pub yaw_rate: Option<f64>,
    /// Yaw acceleration, rad/s² (default 0).
    #[serde(default)]
    pub yaw_acceleration: Option<f64>,
    /// Length, m.
    pub length: f64,
    /// Width, m.
    pub width: f64,
}

/// A road edge: a polyline of at least two points, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RoadEdgeDto {
    /// Unique among the snapshot's obstacles and road edges.
    pub id: String,
    /// The vertices, m; at least 2.
    pub points: Vec<Point>,
    /// Which side of the ego the edge is on; omitted: by its nearest point.
    #[serde(default)]
    pub side: Option<SideDto>,
}

/// The human parameters (eqs. 48–49) and the preview time; omitted fields: the preset's, or
/// without a preset the ideal driver's.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DriverDto {
    /// A named driver whose parameters the other fields override: `ideal`,
    /// `table4_driver_1`, `table4_driver_2`, `table4_driver_3` (Table 4 of §4.3, each with
    /// the declared preview time 1.25 s).
    #[serde(default)]
    pub preset: Option<String>,
    /// Sensitivity gain K_sen, dimensionless (default 1).
    pub sensitivity_gain: Option<f64>,
    /// Minimum noticeable difficulty TD_min, 1/s (default 0).
    pub min_difficulty: Option<f64>,
    /// Maximum steering-wheel rate, rad/s of steering-wheel angle (default: no cap).
    pub max_steering_wheel_rate: Option<f64>,
    /// Road-edge preview time T_p, s, within [0, 5] (default 0: the paper's §2 driver).
    #[serde(default)]
    pub preview_time: Option<f64>,
}

/// Body of `POST /v1/snapshots/evaluate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluateRequest {
    /// Groups the evaluations of one drive.
    #[serde(default)]
    pub session: Option<String>,
    /// Seconds within the session; orders the session's evaluations.
    #[serde(default)]
    pub time: Option<f64>,
    /// Driver sample time T_s for the rate cap (eq. 49), s (default 1/24).
    #[serde(default)]
    pub sample_time: Option<f64>,
    /// `false` evaluates without storing (default `true`).
    #[serde(default)]
    pub store: Option<bool>,
    /// How road-edge collision points are found (default `perpendicular`).
    #[serde(default)]
    pub road_edge_method: Option<RoadEdgeMethodDto>,
    /// The ego vehicle.
    pub ego: EgoDto,
    /// Obstacles, at most 1000.
    #[serde(default)]
    pub obstacles: Vec<ObstacleDto>,
    /// Road edges, at most 100 of at most 10000 points each.
    #[serde(default)]
    pub road_edges: Vec<RoadEdgeDto>,
    /// The driver (default: ideal).
    #[serde(default)]
    pub driver: Option<DriverDto>,
    /// A stored driver profile whose current parameters drive (instead of `driver`).
    #[serde(default)]
    pub driver_id: Option<String>,
}

/// Collects the validation errors of one request with their JSON pointers.
#[derive(Debug, Default)]
struct Checker {
    errors: Vec<FieldError>,
}

impl Checker {
    fn fail(&mut self, pointer: impl Into<String>, detail: impl Into<String>) {
        self.errors.push(FieldError::new(pointer, detail));
    }

    /// Any number: bounded magnitude (JSON has no NaN or infinity, so it is finite).
    fn number(&mut self, pointer: impl FnOnce() -> String, v: f64) -> bool {
        if !v.is_finite() || v.abs() > MAX_MAGNITUDE {
            self.fail(
                pointer(),
                format!("must be finite with magnitude at most {MAX_MAGNITUDE:e}"),
            );
            return false;
        }
        true
    }

    /// Both components of `p`; the pointer is built only for an error.
    fn point(&mut self, pointer: impl Fn() -> String, p: &Point) {
        self.number(|| format!("{}/x", pointer()), p.x);
        self.number(|| format!("{}/y", pointer()), p.y);
    }

    fn positive(&mut self, pointer: impl Fn() -> String, v: f64) {
        if self.number(&pointer, v) && v <= 0.0 {
            self.fail(pointer(), "must be positive");
        }
    }

    fn non_negative(&mut self, pointer: impl Fn() -> String, v: f64) {
        if self.number(&pointer, v) && v < 0.0 {
            self.fail(pointer(), "must not be negative");
        }
    }

    fn id(&mut self, pointer: String, id: &str) {
        if id.is_empty() {
            self.fail(pointer, "must not be empty");
        } else if id.len() > MAX_ID_BYTES {
            self.fail(pointer, format!("must be at most {MAX_ID_BYTES} bytes"));
        }
    }

    /// Each given value of `values` as any number, at `{base}/{name}`.
    fn optional_numbers(&mut self, base: &str, values: &[(&str, Option<f64>)]) {
        for &(name, v) in values {
            if let Some(v) = v {
                self.number(|| format!("{base}/{name}"), v);
            }
        }
    }

    /// A pose and its motion under `base`: position, yaw, velocity, the acceleration when
    /// given, then the optional `rates` in order.
    fn motion(
        &mut self,
        base: &str,
        (position, yaw, velocity): (&Point, f64, &Point),
        acceleration: Option<&Point>,
        rates: &[(&str, Option<f64>)],
    ) {
        self.point(|| format!("{base}/position"), position);
        self.number(|| format!("{base}/yaw"), yaw);
        self.point(|| format!("{base}/velocity"), velocity);
        if let Some(a) = acceleration {
            self.point(|| format!("{base}/acceleration"), a);
        }
        self.optional_numbers(base, rates);
    }

    /// Whether a collection of `n` items (`what`) at `pointer` holds at most `max`; one
    /// error for the collection when not.
    fn at_most(&mut self, pointer: &str, what: &str, n: usize, max: usize) -> bool {
        if n > max {
            self.fail(pointer, format!("at most {max} {what}, found {n}"));
            return false;
        }
        true
    }

    /// An object's id: a valid id, and unique across obstacles and road edges (the
    /// response and `most_demanding` name objects by id). `seen` maps each id to the
    /// pointer of its first use.
    fn object_id<'a>(&mut self, seen: &mut HashMap<&'a str, String>, pointer: String, id: &'a str) {
        self.id(pointer.clone(), id);
        if let Some(first) = seen.get(id) {
            self.fail(pointer, format!("duplicate id {id:?}, first at {first}"));
        } else {
            seen.insert(id, pointer);
        }
    }
}

impl VehicleDto {
    /// These parameters, each omitted one taken from `defaults`.
    fn over(&self, defaults: BicycleParameters) -> BicycleParameters {
        let d = defaults;
        BicycleParameters {
            mass: self.mass.unwrap_or(d.mass),
            yaw_inertia: self.yaw_inertia.unwrap_or(d.yaw_inertia),
            cg_to_front: self.cg_to_front.unwrap_or(d.cg_to_front),
            cg_to_rear: self.cg_to_rear.unwrap_or(d.cg_to_rear),
            front_cornering_stiffness: self
                .front_cornering_stiffness
                .unwrap_or(d.front_cornering_stiffness),
            rear_cornering_stiffness: self
                .rear_cornering_stiffness
                .unwrap_or(d.rear_cornering_stiffness),
            drag_coefficient: self.drag_coefficient.unwrap_or(d.drag_coefficient),
            steering_ratio: self.steering_ratio.unwrap_or(d.steering_ratio),
            max_road_wheel_angle: self.max_road_wheel_angle.unwrap_or(d.max_road_wheel_angle),
        }
    }
}

impl DriverDto {
    /// These parameters, each omitted one taken from `defaults`.
    fn over(&self, defaults: DriverParameters) -> DriverParameters {
        DriverParameters {
            sensitivity_gain: self.sensitivity_gain.unwrap_or(defaults.sensitivity_gain),
            min_difficulty: self.min_difficulty.unwrap_or(defaults.min_difficulty),
            max_steering_wheel_rate: self
                .max_steering_wheel_rate
                .or(defaults.max_steering_wheel_rate),
            preview_time: self.preview_time.unwrap_or(defaults.preview_time),
        }
    }
}

/// A request that passed validation: the model's snapshot and what the service keeps.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidRequest {
    /// The snapshot handed to the model.
    pub snapshot: Snapshot,
    /// The drive this evaluation belongs to.
    pub session: Option<String>,
    /// Seconds within the session.
    pub time: Option<f64>,
    /// Whether to store the evaluation.
    pub store: bool,
}

impl EvaluateRequest {
    /// Check every field and build the model's snapshot; on failure, every offending field
    /// with its JSON pointer.
    pub fn validate(&self) -> Result<ValidRequest, Vec<FieldError>> {
        let mut c = Checker::default();

        if let Some(session) = &self.session {
            c.id("/session".to_owned(), session);
        }
        if let Some(t) = self.time {
            c.number(|| "/time".to_owned(), t);
        }
        if let Some(ts) = self.sample_time {
            c.positive(|| "/sample_time".to_owned(), ts);
        }

        let ego = &self.ego;
        c.motion(
            "/ego",
            (&ego.position, ego.yaw, &ego.velocity),
            ego.acceleration.as_ref(),
            &[
                ("yaw_rate", ego.yaw_rate),
                ("yaw_acceleration", ego.yaw_acceleration),
                ("steering_angle", ego.steering_angle),
            ],
        );
        for (name, v) in [("length", ego.length), ("width", ego.width)] {
            if let Some(v) = v {
                c.positive(|| format!("/ego/{name}"), v);
            }
        }
        let params = ego
            .vehicle
            .as_ref()
            .map_or_else(BicycleParameters::sedan, |v| {
                v.over(BicycleParameters::sedan())
            });
        for (name, v) in [
            ("mass", params.mass),
            ("yaw_inertia", params.yaw_inertia),
            ("cg_to_front", params.cg_to_front),
            ("cg_to_rear", params.cg_to_rear),
            (
                "front_cornering_stiffness",
                params.front_cornering_stiffness,
            ),
            ("rear_cornering_stiffness", params.rear_cornering_stiffness),
            ("steering_ratio", params.steering_ratio),
            ("max_road_wheel_angle", params.max_road_wheel_angle),
        ] {
            c.positive(|| format!("/ego/vehicle/{name}"), v);
        }
        c.non_negative(
            || "/ego/vehicle/drag_coefficient".to_owned(),
            params.drag_coefficient,
        );
        if params.max_road_wheel_angle >= std::f64::consts::FRAC_PI_2 {
            c.fail(
                "/ego/vehicle/max_road_wheel_angle",
                "must be less than π/2 rad",
            );
        }

        let mut seen: HashMap<&str, String> = HashMap::new();
        if c.at_most(
            "/obstacles",
            "obstacles",
            self.obstacles.len(),
            MAX_OBSTACLES,
        ) {
            for (i, o) in self.obstacles.iter().enumerate() {
                let base = format!("/obstacles/{i}");
                c.object_id(&mut seen, format!("{base}/id"), &o.id);
                c.motion(
                    &base,
                    (&o.position, o.yaw, &o.velocity),
                    o.acceleration.as_ref(),
                    &[
                        ("yaw_rate", o.yaw_rate),
                        ("yaw_acceleration", o.yaw_acceleration),
                    ],
                );
                c.positive(|| format!("{base}/length"), o.length);
                c.positive(|| format!("{base}/width"), o.width);
            }
        }
        let edges = self.road_edges.len();
        if c.at_most("/road_edges", "road edges", edges, MAX_ROAD_EDGES) {
            for (i, e) in self.road_edges.iter().enumerate() {
                let base = format!("/road_edges/{i}");
                c.object_id(&mut seen, format!("{base}/id"), &e.id);
                let points = format!("{base}/points");
                let n = e.points.len();
                if n < 2 {
                    c.fail(
                        points,
                        format!("a road edge needs at least 2 points, found {n}"),
                    );
                } else if c.at_most(&points, "points", n, MAX_ROAD_EDGE_POINTS) {
                    for (j, p) in e.points.iter().enumerate() {
                        c.point(|| format!("{points}/{j}"), p);
                    }
                }
            }
        }

        let driver = match &self.driver {
            None => DriverParameters::ideal(),
            Some(d) => {
                let base = match d.preset.as_deref() {
                    None => DriverParameters::ideal(),
                    Some(name) => driver_preset(name, "/driver/preset").unwrap_or_else(|e| {
                        c.fail(e.pointer, e.message);
                        DriverParameters::ideal()
                    }),
                };
                d.over(base)
            }
        };
        if let Some(m) = preview_time_problem(driver.preview_time) {
            c.fail("/driver/preview_time", m);
        }
        c.non_negative(
            || "/driver/sensitivity_gain".to_owned(),
            driver.sensitivity_gain,
        );
        c.non_negative(
            || "/driver/min_difficulty".to_owned(),
            driver.min_difficulty,
        );
        if let Some(rate) = driver.max_steering_wheel_rate {
            c.positive(|| "/driver/max_steering_wheel_rate".to_owned(), rate);
        }

        if !c.errors.is_empty() {
            return Err(c.errors);
        }

        let snapshot = Snapshot {
            ego: EgoState {
                position: ego.position.into(),
                yaw: ego.yaw,
                velocity: ego.velocity.into(),
                acceleration: ego.acceleration.map(Vec2::from),
                yaw_rate: ego.yaw_rate.unwrap_or(0.0),
                yaw_acceleration: ego.yaw_acceleration,
                steering_angle: ego.steering_angle.unwrap_or(0.0),
                length: ego.length.unwrap_or(SEDAN_LENGTH),
                width: ego.width.unwrap_or(SEDAN_WIDTH),
                vehicle: params,
            },
            obstacles: self
                .obstacles
                .iter()
                .map(|o| ObstacleState {
                    id: o.id.clone(),
                    position: o.position.into(),
                    yaw: o.yaw,
                    velocity: o.velocity.into(),
                    acceleration: o.acceleration.map_or_else(Vec2::zeros, Vec2::from),
                    yaw_rate: o.yaw_rate.unwrap_or(0.0),
                    yaw_acceleration: o.yaw_acceleration.unwrap_or(0.0),
                    length: o.length,
                    width: o.width,
                })
                .collect(),
            road_edges: self
                .road_edges
                .iter()
                .map(|e| RoadEdge {
                    id: e.id.clone(),
                    points: e.points.iter().copied().map(Vec2::from).collect(),
                    side: e.side.map(Side::from),
                })
                .collect(),
            driver,
            sample_time: self.sample_time.unwrap_or(DEFAULT_SAMPLE_TIME),
            road_edge_method: self.road_edge_method.map(Into::into).unwrap_or_default(),
        };
        Ok(ValidRequest {
            snapshot,
            session: self.session.clone(),
            time: self.time,
            store: self.store.unwrap_or(true),
        })
    }
}

/// The pair of most likely collision points, world frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CollisionPointDto {
    /// The point P on the ego.
    pub ego: Point,
    /// The point C on the obstacle or the road edge.
    pub target: Point,
}

/// The evaluation of one obstacle or road edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ObjectResult {
    /// The object's id from the request.
    pub id: String,
    /// Obstacle or road edge.
    pub kind: ObjectKindDto,
    /// Which side of the ego it is on.
    pub side: SideDto,
    /// Task demand D = 1/TTC (eq. 9), 1/s.
    pub demand: f64,
    /// Capability C = 1/TTA (eq. 11), 1/s.
    pub capability: f64,
    /// Task difficulty TD = max(0, D − C) (eq. 30), 1/s.
    pub task_difficulty: f64,
    /// Time to collision (eq. 2), s; null when infinite.
    pub ttc: Option<f64>,
    /// Time to avoidance (eq. 5), s; null when infinite.
    pub tta: Option<f64>,
    /// Steering gain K_s (eq. 31), rad·s; null where D = 0.
    pub gain: Option<f64>,
    /// This object's road-wheel steering change before combination and cap, rad.
    pub steering_change: f64,
    /// The most likely collision points; null when there are none.
    pub collision_point: Option<CollisionPointDto>,
    /// Distance between the collision points S (eq. 7), m.
    pub distance: f64,
    /// Closing speed −Ṡ (eq. 8), m/s; positive when closing.
    pub closing_speed: f64,
    /// Road edges with a collision point: which ego point's candidate won; absent for
    /// obstacles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge_candidate: Option<EdgeCandidateDto>,
}

/// Which ego point gave a road edge's collision point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EdgeCandidateDto {
    /// A vertex of the ego's rectangle.
    Vertex,
    /// The middle of a side parallel to the edge.
    SideMidpoint,
    /// A front vertex carried `preview_time` ahead on the predicted path.
    Preview,
}

impl From<EdgeCandidate> for EdgeCandidateDto {
    fn from(c: EdgeCandidate) -> Self {
        match c {
            EdgeCandidate::Vertex => Self::Vertex,
            EdgeCandidate::SideMidpoint => Self::SideMidpoint,
            EdgeCandidate::Preview => Self::Preview,
        }
    }
}

/// The ids of the most demanding object on each side (null when none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MostDemanding {
    /// Left side.
    pub left: Option<String>,
    /// Right side.
    pub right: Option<String>,
}

/// Body of a successful `POST /v1/snapshots/evaluate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EvaluateResponse {
    /// Id of the stored evaluation; null when not stored.
    pub id: Option<String>,
    /// Version of the model that evaluated the snapshot.
    pub model_version: String,
    /// Road-wheel steering change Δδ after the combination of sides and the rate cap, rad.
    pub steering_change: f64,
    /// Road-wheel steering angle δ + Δδ after the wheel limit, rad.
    pub steering_angle: f64,
    /// The most demanding object on each side.
    pub most_demanding: MostDemanding,
    /// One entry per obstacle, then one per road edge, in request order.
    pub obstacles: Vec<ObjectResult>,
}

/// `Some(v)` only for finite `v`: the API's null stands for infinity or absence.
fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|v| v.is_finite())
}

impl From<&ObjectEvaluation> for ObjectResult {
    fn from(o: &ObjectEvaluation) -> Self {
        Self {
            id: o.id.clone(),
            kind: o.kind.into(),
            side: o.side.into(),
            demand: o.demand,
            capability: o.capability,
            task_difficulty: o.task_difficulty,
            ttc: finite(o.ttc),
            tta: finite(o.tta),
            gain: finite(o.gain),
            steering_change: o.steering_change,
            collision_point: o.collision_point.map(|cp| CollisionPointDto {
                ego: cp.ego.into(),
                target: cp.target.into(),
            }),
            distance: o.distance,
            closing_speed: o.closing_speed,
            edge_candidate: o.edge_candidate.map(Into::into),
        }
    }
}

impl EvaluateResponse {
    /// The response for a model evaluation, stored under `id` if any.
    pub fn from_evaluation(id: Option<String>, evaluation: &Evaluation) -> Self {
        Self {
            id,
            model_version: crate::model::MODEL_VERSION.to_owned(),
            steering_change: evaluation.steering_change,
            steering_angle: evaluation.steering_angle,
            most_demanding: MostDemanding {
                left: evaluation.most_demanding_left.clone(),
                right: evaluation.most_demanding_right.clone(),
            },
            obstacles: evaluation.objects.iter().map(ObjectResult::from).collect(),
        }
    }
}

/// A stored evaluation, as read back.
#[derive(Debug, Serialize, ToSchema)]
pub struct StoredEvaluation {
    /// The evaluation's id.
    pub id: String,
    /// The drive it belongs to.
    pub session: Option<String>,
    /// Seconds within the session.
    pub time: Option<f64>,
    /// When it was stored, RFC 3339 UTC.
    pub created_at: String,
    /// Version of the model that evaluated it.
    pub model_version: String,
    /// The request body exactly as posted; for a body posted in another encoding (an OSI
    /// GroundTruth, a stream's message), the JSON snapshot it was mapped to and evaluated as.
    #[schema(value_type = Object)]
    pub request: Box<RawValue>,
    /// The media type of the body as posted when `request` is a mapping of it (null for a
    /// JSON snapshot posted as such); `?original=true` returns those bytes.
    pub original_media_type: Option<String>,
    /// The response exactly as returned.
    #[schema(value_type = EvaluateResponse)]
    pub response: Box<RawValue>,
}

/// `GET /v1/evaluations/{id}` in JSON: the stored evaluation, or with `original=true` a JSON
/// snapshot exactly as it was posted. A schema only: the handler writes either body itself.
#[derive(Debug, Serialize, ToSchema)]
#[serde(untagged)]
#[allow(dead_code)] // never built: it documents the two shapes of one answer
pub enum EvaluationRead {
    /// Without `original=true`.
    Stored(StoredEvaluation),
    /// With `original=true`, for a snapshot posted as JSON.
    Original(Box<EvaluateRequest>),
}

/// One page of a session's evaluations, in time order.
#[derive(Debug, Serialize, ToSchema)]
pub struct EvaluationPage {
    /// The session.
    pub session: String,
    /// The evaluations of this page.
    pub evaluations: Vec<StoredEvaluation>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn errors(body: serde_json::Value) -> Vec<(String, String)> {
        let request: EvaluateRequest = serde_json::from_value(body).expect("the shape is valid");
        request
            .validate()
            .expect_err("invalid on purpose")
            .into_iter()
            .map(|e| (e.pointer, e.detail))
            .collect()
    }

    fn pair(pointer: &str, detail: &str) -> (String, String) {
        (pointer.to_owned(), detail.to_owned())
    }

    #[test]
    fn every_invalid_field_is_listed_in_request_order() {
        let p = |x: f64, y: f64| json!({"x": x, "y": y});
        let obstacle = |id: &str| {
            json!({"id": id, "position": p(10.0, 0.0), "yaw": 0.0, "velocity": p(0.0, 0.0),
                   "length": 4.0, "width": 2.0})
        };
        let mut first = obstacle("a");
        first["length"] = json!(0.0);
        let mut second = obstacle("a");
        second["yaw_acceleration"] = json!(2e9);
        second["width"] = json!(-1.0);
        let found = errors(json!({
            "session": "",
            "time": 2e9,
            "sample_time": 0.0,
            "ego": {
                "position": p(2e9, 0.0), "yaw": 0.0, "velocity": p(0.0, -2e9),
                "acceleration": p(3e9, 0.0), "yaw_rate": 1e10, "steering_angle": -1e10,
                "length": 0.0, "width": -1.0,
                "vehicle": {"mass": -1.0, "drag_coefficient": -0.1, "max_road_wheel_angle": 2.0}
            },
            "obstacles": [first, second],
            "road_edges": [
                {"id": "a", "points": [p(0.0, 5.0)]},
                {"id": "", "points": [p(0.0, -5.0), p(1e10, -5.0)]}
            ],
            "driver": {"sensitivity_gain": -1.0, "max_steering_wheel_rate": 0.0}
        }));
        let magnitude = "must be finite with magnitude at most 1e9";
        let expected = vec![
            pair("/session", "must not be empty"),
            pair("/time", magnitude),
            pair("/sample_time", "must be positive"),
            pair("/ego/position/x", magnitude),
            pair("/ego/velocity/y", magnitude),
            pair("/ego/acceleration/x", magnitude),
            pair("/ego/yaw_rate", magnitude),
            pair("/ego/steering_angle", magnitude),
            pair("/ego/length", "must be positive"),
            pair("/ego/width", "must be positive"),
            pair("/ego/vehicle/mass", "must be positive"),
            pair("/ego/vehicle/drag_coefficient", "must not be negative"),
            pair(
                "/ego/vehicle/max_road_wheel_angle",
                "must be less than π/2 rad",
            ),
            pair("/obstacles/0/length", "must be positive"),
            pair(
                "/obstacles/1/id",
                "duplicate id \"a\", first at /obstacles/0/id",
            ),
            pair("/obstacles/1/yaw_acceleration", magnitude),
            pair("/obstacles/1/width", "must be positive"),
            pair(
                "/road_edges/0/id",
                "duplicate id \"a\", first at /obstacles/0/id",
            ),
            pair(
                "/road_edges/0/points",
                "a road edge needs at least 2 points, found 1",
            ),
            pair("/road_edges/1/id", "must not be empty"),
            pair("/road_edges/1/points/1/x", magnitude),
            pair("/driver/sensitivity_gain", "must not be negative"),
            pair("/driver/max_steering_wheel_rate", "must be positive"),
        ];
        assert_eq!(found, expected);
    }

    #[test]
    fn collections_over_their_bounds_are_one_error_each() {
        let obstacle = json!({"id": "o", "position": {"x": 10.0, "y": 0.0}, "yaw": 0.0,
                              "velocity": {"x": 0.0, "y": 0.0}, "length": 4.0, "width": 2.0});
        let edge = json!({"id": "e", "points": [{"x": 0.0, "y": 5.0}, {"x": 1.0, "y": 5.0}]});
        let long_edge = json!({"id": "long",
            "points": vec![json!({"x": 0.0, "y": 5.0}); MAX_ROAD_EDGE_POINTS + 1]});
        let mut body = json!({
            "ego": {"position": {"x": 0.0, "y": 0.0}, "yaw": 0.0, "velocity": {"x": 1.0, "y": 0.0},
                    "vehicle": {"max_road_wheel_angle": 1.6}},
            "obstacles": vec![obstacle; MAX_OBSTACLES + 1],
            "road_edges": [long_edge],
        });
        assert_eq!(
            errors(body.clone()),
            vec![
                pair(
                    "/ego/vehicle/max_road_wheel_angle",
                    "must be less than π/2 rad"
                ),
                pair("/obstacles", "at most 1000 obstacles, found 1001"),
                pair("/road_edges/0/points", "at most 10000 points, found 10001"),
            ]
        );
        body["obstacles"] = json!([]);
        body["road_edges"] = json!(vec![edge; MAX_ROAD_EDGES + 1]);
        assert_eq!(
            errors(body)[1..],
            [pair("/road_edges", "at most 100 road edges, found 101")]
        );
    }
}
