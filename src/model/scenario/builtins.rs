//! The paper's scenarios as built-ins: the tight gap (§3.1, Table 1), the four obstacles
//! (§3.2, Table 2), the 90° turn (§4.3) and an open-loop step steer.
//!
//! Each built-in expands into a [`CustomScene`]; its parameters all have documented
//! defaults, listed by [`list_builtins`].

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::spec::{
    CustomScene, EdgeSpec, EgoSpec, FieldError, ObstacleSpec, SteeringProfile, from_value_all,
};
use super::trajectory::Trajectory;
use crate::model::types::{SEDAN_LENGTH, SEDAN_WIDTH, Side, Vec2};

/// A built-in scenario with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "builtin", rename_all = "snake_case")]
pub enum Builtin {
    /// §3.1: a sedan closes in from the right, leaving `gap` beside the road edge.
    TightGap(TightGap),
    /// §3.2, Table 2: bus, motorcycle, sedan and van around the ego.
    MultiObstacle(MultiObstacle),
    /// §4.3: a 90° left turn on an 8 m road.
    NinetyDegreeTurn(NinetyDegreeTurn),
    /// Open loop: a ramp to a road-wheel angle, held; free-rolling.
    StepSteer(StepSteer),
}

/// What a built-in expands to.
#[derive(Debug, Clone, PartialEq)]
pub struct Expanded {
    /// The scene.
    pub scene: CustomScene,
    /// Default duration, s.
    pub duration: f64,
    /// Default of `hold_speed`.
    pub hold_speed: bool,
}

/// The names of the built-ins.
pub const BUILTIN_NAMES: [&str; 4] = [
    "tight_gap",
    "multi_obstacle",
    "ninety_degree_turn",
    "step_steer",
];

impl Builtin {
    /// Read a built-in's parameters (the spec without `builtin` and the settings).
    pub fn from_params(name: &str, params: Map<String, Value>) -> Result<Self, Vec<FieldError>> {
        let v = Value::Object(params);
        Ok(match name {
            "tight_gap" => Builtin::TightGap(from_value_all(v, "")?),
            "multi_obstacle" => Builtin::MultiObstacle(from_value_all(v, "")?),
            "ninety_degree_turn" => Builtin::NinetyDegreeTurn(from_value_all(v, "")?),
            "step_steer" => Builtin::StepSteer(from_value_all(v, "")?),
            other => {
                return Err(vec![FieldError::new(
                    "/builtin",
                    format!(
                        "unknown built-in {other:?}; expected one of {}",
                        BUILTIN_NAMES.join(", ")
                    ),
                )]);
            }
        })
    }

    /// The built-in's name.
    pub fn name(&self) -> &'static str {
        match self {
            Builtin::TightGap(_) => "tight_gap",
            Builtin::MultiObstacle(_) => "multi_obstacle",
            Builtin::NinetyDegreeTurn(_) => "ninety_degree_turn",
            Builtin::StepSteer(_) => "step_steer",
        }
    }

    /// `{"builtin": name, ...parameters}`.
    pub fn to_params(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(m)) => m,
            _ => Map::new(),
        }
    }

    /// Problems with the parameters, pointers at the spec's top level.
    pub fn problems(&self) -> Vec<FieldError> {
        let positive: Vec<(&str, f64)> = match self {
            Builtin::TightGap(p) => vec![
                ("speed_kmh", p.speed_kmh),
                ("gap", p.gap),
                ("dx", p.dx),
                ("lateral_separation", p.lateral_separation),
                ("obstacle_length", p.obstacle_length),
                ("obstacle_width", p.obstacle_width),
                ("ego_width", p.ego_width),
            ],
            Builtin::MultiObstacle(p) => {
                vec![("speed_kmh", p.speed_kmh), ("ego_length", p.ego_length)]
            }
            Builtin::NinetyDegreeTurn(p) => vec![
                ("speed_kmh", p.speed_kmh),
                ("straight_length", p.straight_length),
                ("inner_radius", p.inner_radius),
                ("outer_radius", p.outer_radius),
                ("exit_length", p.exit_length),
                ("arc_step_deg", p.arc_step_deg),
            ],
            Builtin::StepSteer(p) => vec![("speed_kmh", p.speed_kmh)],
        };
        let mut out: Vec<FieldError> = positive
            .into_iter()
            .filter(|(_, v)| !(v.is_finite() && *v > 0.0))
            .map(|(n, v)| FieldError::new(format!("/{n}"), format!("must be positive, got {v}")))
            .collect();
        match self {
            Builtin::TightGap(p) => {
                if !(p.sigmoid_threshold > 0.0 && p.sigmoid_threshold < 0.5) {
                    out.push(FieldError::new(
                        "/sigmoid_threshold",
                        "must be within (0, 0.5)",
                    ));
                }
                for (n, v) in [
                    ("edge_offset", p.edge_offset),
                    ("lead_in", p.lead_in),
                    ("settle_time", p.settle_time),
                ] {
                    if !(v.is_finite() && v >= 0.0) {
                        out.push(FieldError::new(format!("/{n}"), "must be non-negative"));
                    }
                }
                if !p.longitudinal_offset.is_finite() {
                    out.push(FieldError::new("/longitudinal_offset", "must be finite"));
                }
            }
            Builtin::NinetyDegreeTurn(p) => {
                if p.outer_radius.is_nan() || p.outer_radius <= p.inner_radius {
                    out.push(FieldError::new(
                        "/outer_radius",
                        "must be larger than inner_radius",
                    ));
                }
                if !(MIN_ARC_STEP_DEG..=10.0).contains(&p.arc_step_deg) {
                    out.push(FieldError::new(
                        "/arc_step_deg",
                        format!("must be within [{MIN_ARC_STEP_DEG}, 10] degrees"),
                    ));
                }
            }
            Builtin::StepSteer(p) => {
                if !(p.start_time >= 0.0 && p.ramp_time >= 0.0) {
                    out.push(FieldError::new("/start_time", "times must be non-negative"));
                }
                if p.road_wheel_angle_deg.is_nan() || p.road_wheel_angle_deg.abs() > 35.0 {
                    out.push(FieldError::new(
                        "/road_wheel_angle_deg",
                        "within ±35 degrees",
                    ));
                }
            }
            Builtin::MultiObstacle(_) => {}
        }
        out
    }

    /// The scene this built-in describes.
    pub fn expand(&self) -> Expanded {
        match self {
            Builtin::TightGap(p) => p.expand(),
            Builtin::MultiObstacle(p) => p.expand(),
            Builtin::NinetyDegreeTurn(p) => p.expand(),
            Builtin::StepSteer(p) => p.expand(),
        }
    }
}

/// §3.1, the tight gap. The ego (1.7 m wide) drives at y = 0; the road edge is on its left;
/// a 3.6 × 1.6 m sedan drives alongside on the right at the same speed and closes in along a
/// sigmoid until only `gap` is left between it and the ego pressed against the edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TightGap {
    /// Gap left for the ego, m: the obstacle ends with its left side at the edge minus
    /// (ego width + gap). Default 0.2.
    pub gap: f64,
    /// Longitudinal distance over which the sigmoid goes from `sigmoid_threshold` to
    /// 1 − `sigmoid_threshold`, m. Default 50.
    pub dx: f64,
    /// Speed of the ego and the obstacle, km/h. Default 110.
    pub speed_kmh: f64,
    /// Lateral distance from the ego's left side to the road edge, m. Default 1.5.
    pub edge_offset: f64,
    /// Initial lateral distance, centre to centre, from the ego to the obstacle (on the
    /// right), m. Default 5.
    pub lateral_separation: f64,
    /// Initial distance of the obstacle's centre ahead of the ego's, m. Default 0.
    pub longitudinal_offset: f64,
    /// The sigmoid is read as going from this fraction to 1 minus it over `dx`. Default 0.05.
    pub sigmoid_threshold: f64,
    /// Time from the start to the sigmoid reaching `sigmoid_threshold`, s. Default 2.
    pub lead_in: f64,
    /// Time the run goes on after the sigmoid reaches 1 − `sigmoid_threshold`, s. Default 3.
    pub settle_time: f64,
    /// Obstacle length, m. Default 3.6.
    pub obstacle_length: f64,
    /// Obstacle width, m. Default 1.6.
    pub obstacle_width: f64,
    /// Ego width used to place the edge and the obstacle, m. Default 1.7.
    pub ego_width: f64,
}

impl Default for TightGap {
    fn default() -> Self {
        Self {
            gap: 0.2,
            dx: 50.0,
            speed_kmh: 110.0,
            edge_offset: 1.5,
            lateral_separation: 5.0,
            longitudinal_offset: 0.0,
            sigmoid_threshold: 0.05,
            lead_in: 2.0,
            settle_time: 3.0,
            obstacle_length: 3.6,
            obstacle_width: 1.6,
            ego_width: SEDAN_WIDTH,
        }
    }
}

impl TightGap {
    /// y of the road edge, m.
    pub fn edge_y(&self) -> f64 {
        0.5 * self.ego_width + self.edge_offset
    }

    /// Final y of the obstacle's centre, m.
    pub fn final_obstacle_y(&self) -> f64 {
        self.edge_y() - (self.ego_width + self.gap) - 0.5 * self.obstacle_width
    }

    /// The sigmoid's rate a (1/s) and midpoint b (s) of eq. 47 in time: sig goes from p to
    /// 1 − p over the time dx/v, so a·(dx/v)/2 = ln((1 − p)/p).
    pub fn sigmoid_in_time(&self) -> (f64, f64) {
        let v = self.speed_kmh / 3.6;
        let p = self.sigmoid_threshold;
        let span = self.dx / v;
        let a = 2.0 * ((1.0 - p) / p).ln() / span;
        (a, self.lead_in + 0.5 * span)
    }

    fn expand(&self) -> Expanded {
        let v = self.speed_kmh / 3.6;
        let duration = self.lead_in + self.dx / v + self.settle_time;
        let (rate, midpoint) = self.sigmoid_in_time();
        let y0 = -self.lateral_separation;
        let y1 = self.final_obstacle_y();
        let edge_y = self.edge_y();
        let x_end = v * duration + 100.0;
        Expanded {
            scene: CustomScene {
                ego: EgoSpec {
                    position: Vec2::zeros(),
                    yaw: 0.0,
                    speed_kmh: self.speed_kmh,
                },
                road_edges: vec![EdgeSpec {
                    id: Some("road_edge".into()),
                    points: vec![Vec2::new(-50.0, edge_y), Vec2::new(x_end, edge_y)],
                    side: Some(Side::Left),
                }],
                obstacles: vec![ObstacleSpec {
                    id: Some("sedan".into()),
                    length: self.obstacle_length,
                    width: self.obstacle_width,
                    trajectory: Trajectory::Sigmoid {
                        start: Vec2::new(self.longitudinal_offset, y0),
                        velocity: Vec2::new(v, 0.0),
                        amplitude: Vec2::new(0.0, y1 - y0),
                        rate,
                        midpoint,
                        yaw: None,
                    },
                    follows_ego: false,
                }],
                steering: None,
            },
            duration,
            hold_speed: true,
        }
    }
}

/// How x_V of Table 2 is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum XvReading {
    /// x_V is the ego's rear bumper (feasible; NOTES.md). The default.
    RearBumper,
    /// x_V is the ego's centre (infeasible: the sedan and the van end overlapping it).
    Centre,
}

/// How x_V(t) of Table 2 moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum XvMotion {
    /// x_V(t) is the simulated ego's x ("the horizontal location of the vehicle"): the
    /// obstacles keep Table 2's places relative to the ego however it slows along x while
    /// it steers. The default.
    Simulated,
    /// x_V(t) = x_V(0) + v·t, the ego's nominal position at its held speed: the obstacles'
    /// paths are fixed in advance, and the ego falls behind them by the x it loses to its
    /// heading while it steers (0.16 m by 6.25 s at 80 km/h).
    Nominal,
}

/// §3.2, Table 2: four obstacles around the ego at about 80 km/h. Obstacle positions are
/// their centres; x_V(t) follows `x_v_motion` (default: the simulated ego). y is taken literally from Table 2 with y to the left: the bus starts on the
/// left (y = 5), the van on the left (y = 6, ending at 3.4), the sedan on the right (y = −6,
/// ending at 1, behind the ego) and the motorcycle on the right (y = −5, ending at 1.6 beside
/// the ego's front). The text's sides (van and sedan right, bus and motorcycle left)
/// contradict Table 2 for the van and the motorcycle; Table 2 is what is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiObstacle {
    /// Ego speed, km/h. Default 80.
    pub speed_kmh: f64,
    /// The reading of x_V. Default `rear_bumper`.
    pub x_v: XvReading,
    /// Ego length used for the rear-bumper reading, m. Default 4.4.
    pub ego_length: f64,
    /// How x_V moves. Default `simulated`.
    pub x_v_motion: XvMotion,
}

/// Default duration of `multi_obstacle`, s (the sigmoids are centred at 6.1 s).
pub const MULTI_OBSTACLE_DURATION: f64 = 12.0;

impl Default for MultiObstacle {
    fn default() -> Self {
        Self {
            speed_kmh: 80.0,
            x_v: XvReading::RearBumper,
            ego_length: SEDAN_LENGTH,
            x_v_motion: XvMotion::Simulated,
        }
    }
}

/// Table 2's rows: id, length, width, x offset, y at t = −∞, sigmoid amplitude (x, y),
/// sigmoid (a, b).
type Table2Row = (&'static str, f64, f64, f64, f64, f64, f64, f64, f64);
const TABLE2: [Table2Row; 4] = [
    ("bus", 8.6, 2.5, 5.0, 5.0, 0.0, 0.0, 1.0, 0.0),
    ("motorcycle", 1.6, 0.4, 2.0, -5.0, 2.3, 6.6, 4.34, 6.1),
    ("sedan", 3.6, 1.6, -2.0, -6.0, 0.0, 7.0, 4.55, 6.1),
    ("van", 5.5, 2.2, -1.0, 6.0, -2.25, -2.6, 4.55, 6.1),
];

impl MultiObstacle {
    /// x_V(0), m (the ego starts with its centre at the origin).
    pub fn x_v0(&self) -> f64 {
        match self.x_v {
            XvReading::RearBumper => -0.5 * self.ego_length,
            XvReading::Centre => 0.0,
        }
    }

    fn expand(&self) -> Expanded {
        let v = self.speed_kmh / 3.6;
        let x_v0 = self.x_v0();
        let obstacles = TABLE2
            .iter()
            .map(|&(id, length, width, x0, y0, ax, ay, a, b)| ObstacleSpec {
                id: Some(id.into()),
                length,
                width,
                trajectory: if ax == 0.0 && ay == 0.0 {
                    Trajectory::ConstantVelocity {
                        position: Vec2::new(x0 + x_v0, y0),
                        velocity: Vec2::new(v, 0.0),
                        yaw: None,
                    }
                } else {
                    Trajectory::Sigmoid {
                        start: Vec2::new(x0 + x_v0, y0),
                        velocity: Vec2::new(v, 0.0),
                        amplitude: Vec2::new(ax, ay),
                        rate: a,
                        midpoint: b,
                        yaw: None,
                    }
                },
                follows_ego: self.x_v_motion == XvMotion::Simulated,
            })
            .collect();
        Expanded {
            scene: CustomScene {
                ego: EgoSpec {
                    position: Vec2::zeros(),
                    yaw: 0.0,
                    speed_kmh: self.speed_kmh,
                },
                road_edges: Vec::new(),
                obstacles,
                steering: None,
            },
            duration: MULTI_OBSTACLE_DURATION,
            hold_speed: true,
        }
    }
}

/// Finest arc step of `ninety_degree_turn`, degrees: 9,000 segments per arc, which keeps
/// each edge within the custom scene's `MAX_EDGE_POINTS`. A finer step would make the
/// expansion itself (before any other check) allocate without bound.
pub const MIN_ARC_STEP_DEG: f64 = 0.01;

/// §4.3: a straight of `straight_length`, a 90° left turn between radii `inner_radius` and
/// `outer_radius` (road width = their difference), then a straight exit. Both edges are
/// obstacles, sampled every `arc_step_deg` on the arcs. The ego starts on the centreline at
/// the origin heading +x; the turn's centre is at (straight_length, centreline radius).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NinetyDegreeTurn {
    /// Ego speed, km/h. Default 60.
    pub speed_kmh: f64,
    /// Straight before the turn, m. Default 200.
    pub straight_length: f64,
    /// Inner (left) edge radius, m. Default 30.
    pub inner_radius: f64,
    /// Outer (right) edge radius, m. Default 38.
    pub outer_radius: f64,
    /// Straight after the turn, m. Default 100.
    pub exit_length: f64,
    /// Edges start this far behind the ego, m. Default 20.
    pub lead_length: f64,
    /// Angular sampling of the arcs, degrees. Default 0.5.
    pub arc_step_deg: f64,
    /// Distance driven after the turn by the default duration, m. Default 40.
    pub exit_run: f64,
}

impl Default for NinetyDegreeTurn {
    fn default() -> Self {
        Self {
            speed_kmh: 60.0,
            straight_length: 200.0,
            inner_radius: 30.0,
            outer_radius: 38.0,
            exit_length: 100.0,
            lead_length: 20.0,
            arc_step_deg: 0.5,
            exit_run: 40.0,
        }
    }
}

impl NinetyDegreeTurn {
    /// Radius of the centreline, m.
    pub fn centre_radius(&self) -> f64 {
        0.5 * (self.inner_radius + self.outer_radius)
    }

    /// Centre of the turn, world frame.
    pub fn turn_centre(&self) -> Vec2 {
        Vec2::new(self.straight_length, self.centre_radius())
    }

    fn edge(&self, radius: f64) -> Vec<Vec2> {
        let c = self.turn_centre();
        let y = c.y - radius;
        let mut pts = vec![Vec2::new(-self.lead_length, y)];
        let n = (90.0 / self.arc_step_deg).ceil().max(1.0) as usize;
        for i in 0..=n {
            let phi = std::f64::consts::FRAC_PI_2 * i as f64 / n as f64;
            pts.push(Vec2::new(
                c.x + radius * phi.sin(),
                c.y - radius * phi.cos(),
            ));
        }
        pts.push(Vec2::new(c.x + radius, c.y + self.exit_length));
        pts
    }

    fn expand(&self) -> Expanded {
        let v = self.speed_kmh / 3.6;
        let path = self.straight_length
            + self.centre_radius() * std::f64::consts::FRAC_PI_2
            + self.exit_run;
        Expanded {
            scene: CustomScene {
                ego: EgoSpec {
                    position: Vec2::zeros(),
                    yaw: 0.0,
                    speed_kmh: self.speed_kmh,
                },
                road_edges: vec![
                    EdgeSpec {
                        id: Some("inner_edge".into()),
                        points: self.edge(self.inner_radius),
                        side: Some(Side::Left),
                    },
                    EdgeSpec {
                        id: Some("outer_edge".into()),
                        points: self.edge(self.outer_radius),
                        side: Some(Side::Right),
                    },
                ],
                obstacles: Vec::new(),
                steering: None,
            },
            duration: path / v,
            hold_speed: true,
        }
    }
}

/// Open-loop step steer: straight for `start_time`, a ramp over `ramp_time` to
/// `road_wheel_angle_deg`, held. Free-rolling unless `hold_speed` is asked; 6.2 s by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepSteer {
    /// Initial speed, km/h. Default 80.
    pub speed_kmh: f64,
    /// Final road-wheel angle, degrees (positive: left). Default 2.
    pub road_wheel_angle_deg: f64,
    /// Time the ramp starts, s. Default 2.
    pub start_time: f64,
    /// Ramp duration, s. Default 0.2.
    pub ramp_time: f64,
}

impl Default for StepSteer {
    fn default() -> Self {
        Self {
            speed_kmh: 80.0,
            road_wheel_angle_deg: 2.0,
            start_time: 2.0,
            ramp_time: 0.2,
        }
    }
}

impl StepSteer {
    fn expand(&self) -> Expanded {
        Expanded {
            scene: CustomScene {
                ego: EgoSpec {
                    position: Vec2::zeros(),
                    yaw: 0.0,
                    speed_kmh: self.speed_kmh,
                },
                road_edges: Vec::new(),
                obstacles: Vec::new(),
                steering: Some(SteeringProfile::Step {
                    start: self.start_time,
                    ramp_time: self.ramp_time,
                    road_wheel_angle_deg: self.road_wheel_angle_deg,
                }),
            },
            duration: 6.2,
            hold_speed: false,
        }
    }
}

/// One parameter of a built-in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterInfo {
    /// Field name in the spec.
    pub name: String,
    /// Default value.
    pub default: Value,
    /// Meaning and unit.
    pub doc: String,
}

/// A built-in with its parameters, for `scenario list` and the HTTP API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BuiltinInfo {
    /// Name (`builtin` in a spec).
    pub name: String,
    /// What it is.
    pub doc: String,
    /// Its parameters and their defaults.
    pub parameters: Vec<ParameterInfo>,
}

/// Parameter docs, by built-in and field; the defaults come from the `Default` impls.
const PARAM_DOCS: &[(&str, &str, &str)] = &[
    (
        "tight_gap",
        "gap",
        "gap left beside the ego pressed against the edge, m",
    ),
    (
        "tight_gap",
        "dx",
        "distance over which the sigmoid goes from threshold to 1 - threshold, m",
    ),
    (
        "tight_gap",
        "speed_kmh",
        "speed of the ego and of the obstacle, km/h",
    ),
    (
        "tight_gap",
        "edge_offset",
        "road edge distance from the ego's left side, m",
    ),
    (
        "tight_gap",
        "lateral_separation",
        "initial centre-to-centre lateral distance to the obstacle, m",
    ),
    (
        "tight_gap",
        "longitudinal_offset",
        "initial distance of the obstacle's centre ahead of the ego's, m",
    ),
    (
        "tight_gap",
        "sigmoid_threshold",
        "fraction of the lateral motion at the start (and left at the end) of dx",
    ),
    (
        "tight_gap",
        "lead_in",
        "time from the start until the sigmoid reaches the threshold, s",
    ),
    (
        "tight_gap",
        "settle_time",
        "time the run continues after the lateral motion ends, s",
    ),
    ("tight_gap", "obstacle_length", "obstacle length, m"),
    ("tight_gap", "obstacle_width", "obstacle width, m"),
    (
        "tight_gap",
        "ego_width",
        "ego width used to place the edge and the obstacle, m",
    ),
    ("multi_obstacle", "speed_kmh", "ego speed, km/h"),
    (
        "multi_obstacle",
        "x_v",
        "reading of Table 2's x_V: rear_bumper (feasible) or centre",
    ),
    (
        "multi_obstacle",
        "ego_length",
        "ego length for the rear-bumper reading, m",
    ),
    (
        "multi_obstacle",
        "x_v_motion",
        "how x_V(t) moves: simulated (the ego's own x) or nominal (x_V(0) + v*t)",
    ),
    ("ninety_degree_turn", "speed_kmh", "ego speed, km/h"),
    (
        "ninety_degree_turn",
        "straight_length",
        "straight before the turn, m",
    ),
    (
        "ninety_degree_turn",
        "inner_radius",
        "inner (left) edge radius, m",
    ),
    (
        "ninety_degree_turn",
        "outer_radius",
        "outer (right) edge radius, m",
    ),
    (
        "ninety_degree_turn",
        "exit_length",
        "straight after the turn, m",
    ),
    (
        "ninety_degree_turn",
        "lead_length",
        "edges start this far behind the ego, m",
    ),
    (
        "ninety_degree_turn",
        "arc_step_deg",
        "angular sampling of the arcs, degrees",
    ),
    (
        "ninety_degree_turn",
        "exit_run",
        "distance driven after the turn by the default duration, m",
    ),
    ("step_steer", "speed_kmh", "initial speed, km/h"),
    (
        "step_steer",
        "road_wheel_angle_deg",
        "final road-wheel angle, degrees (positive: left)",
    ),
    ("step_steer", "start_time", "time the ramp starts, s"),
    ("step_steer", "ramp_time", "duration of the ramp, s"),
];

/// Every built-in with its parameters, defaults and doc.
pub fn list_builtins() -> Vec<BuiltinInfo> {
    let all = [
        (
            Builtin::TightGap(TightGap::default()),
            "Paper §3.1 (Table 1): road edge on the left, a 3.6 x 1.6 m sedan on the right closing in along a sigmoid until only `gap` is left.",
        ),
        (
            Builtin::MultiObstacle(MultiObstacle::default()),
            "Paper §3.2 (Table 2): bus, motorcycle, sedan and van moving around the ego; x_V read as the ego's rear bumper.",
        ),
        (
            Builtin::NinetyDegreeTurn(NinetyDegreeTurn::default()),
            "Paper §4.3: 8 m wide road, 200 m straight, 90-degree left turn of radii 30/38 m, straight exit.",
        ),
        (
            Builtin::StepSteer(StepSteer::default()),
            "Open loop: straight, then a ramp to a road-wheel angle, held; free-rolling; 6.2 s.",
        ),
    ];
    all.into_iter()
        .map(|(b, doc)| {
            let name = b.name();
            let parameters = b
                .to_params()
                .into_iter()
                .filter(|(k, _)| k != "builtin")
                .map(|(k, default)| ParameterInfo {
                    doc: PARAM_DOCS
                        .iter()
                        .find(|(n, f, _)| *n == name && *f == k)
                        .map(|(_, _, d)| d.to_string())
                        .unwrap_or_default(),
                    name: k,
                    default,
                })
                .collect();
            BuiltinInfo {
                name: name.to_string(),
                doc: doc.to_string(),
                parameters,
            }
        })
        .collect()
}
