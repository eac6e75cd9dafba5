//! One evaluation of a traffic snapshot: the collision avoidance algorithm of §2.4, steps 1–8.
//!
//! INTERFACE FIXED BY THE LEAD: the types and the signature of [`evaluate`] are used by the
//! service and the scenario engine. Add fields freely; rename none without telling the lead.

use serde::{Deserialize, Serialize};

use super::types::{BicycleParameters, DriverParameters, ObjectKind, RoadEdgeMethod, Side, Vec2};

/// The ego vehicle at the instant of the snapshot. `position` is the centre of mass and the
/// centre of the rectangle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    pub position: Vec2,
    pub yaw: f64,
    /// Velocity of the centre of mass, world frame, m/s.
    pub velocity: Vec2,
    /// Acceleration of the centre of mass, world frame, m/s²; `None`: from the bicycle model.
    pub acceleration: Option<Vec2>,
    pub yaw_rate: f64,
    /// Yaw acceleration, rad/s²; `None`: from the bicycle model (eq. 21).
    pub yaw_acceleration: Option<f64>,
    /// Road-wheel steering angle δ, rad.
    pub steering_angle: f64,
    pub length: f64,
    pub width: f64,
    pub vehicle: BicycleParameters,
}

/// A rectangular obstacle (another vehicle), with its planar motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleState {
    pub id: String,
    /// Centre of the rectangle, world frame.
    pub position: Vec2,
    pub yaw: f64,
    pub velocity: Vec2,
    pub acceleration: Vec2,
    pub yaw_rate: f64,
    pub yaw_acceleration: f64,
    pub length: f64,
    pub width: f64,
}

/// A road edge: a polyline of at least two points, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadEdge {
    pub id: String,
    pub points: Vec<Vec2>,
    /// Which side of the ego the edge is on; `None`: by the side of its nearest point.
    pub side: Option<Side>,
}

/// Everything the model needs for one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub ego: EgoState,
    pub obstacles: Vec<ObstacleState>,
    pub road_edges: Vec<RoadEdge>,
    pub driver: DriverParameters,
    /// Driver sample time T_s for the rate cap (eq. 49), s.
    pub sample_time: f64,
    pub road_edge_method: RoadEdgeMethod,
}

/// The pair of most likely collision points, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionPoint {
    /// The point P on the ego.
    pub ego: Vec2,
    /// The point C on the obstacle or the road edge.
    pub target: Vec2,
}

/// The evaluation of one obstacle or road edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectEvaluation {
    pub id: String,
    pub kind: ObjectKind,
    pub side: Side,
    /// Task demand D = 1/TTC (eq. 9), 1/s.
    pub demand: f64,
    /// Capability C = 1/TTA (eq. 11), 1/s.
    pub capability: f64,
    /// Task difficulty TD = max(0, D − C) (eq. 30), 1/s.
    pub task_difficulty: f64,
    /// Time to collision (eq. 2), s; `None` when infinite.
    pub ttc: Option<f64>,
    /// Time to avoidance (eq. 5), s; `None` when infinite.
    pub tta: Option<f64>,
    /// Steering gain K_s (eq. 31), rad·s; `None` where D = 0.
    pub gain: Option<f64>,
    /// Per-object Δδ_i = K_sen·K_s·(TD − TD_min)⁺ (eqs. 32, 48), rad, uncapped.
    pub steering_change: f64,
    /// The most likely collision points; `None` when there are none.
    pub collision_point: Option<CollisionPoint>,
    /// S = |R_rel| (eq. 7), m.
    pub distance: f64,
    /// −Ṡ (eq. 8), m/s; positive when closing.
    pub closing_speed: f64,
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Δδ after the per-side combination (eq. 45) and the rate cap (eq. 49), rad.
    pub steering_change: f64,
    /// δ + Δδ (eq. 46) limited to the vehicle's `max_road_wheel_angle`, rad.
    pub steering_angle: f64,
    pub most_demanding_left: Option<String>,
    pub most_demanding_right: Option<String>,
    /// One entry per obstacle, then one per road edge, in input order.
    pub objects: Vec<ObjectEvaluation>,
}

/// Evaluate a snapshot (paper §2.4, steps 1–8). Never returns NaN or infinity in a number.
pub fn evaluate(snapshot: &Snapshot) -> Evaluation {
    // PLACEHOLDER until the snapshot-model work lands: no objects evaluated, no steering.
    Evaluation {
        steering_change: 0.0,
        steering_angle: snapshot.ego.steering_angle,
        most_demanding_left: None,
        most_demanding_right: None,
        objects: Vec::new(),
    }
}
