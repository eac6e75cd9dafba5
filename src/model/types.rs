//! Types shared by the snapshot model, the plants and the scenarios.
//!
//! World frame: x forward, y left, yaw counter-clockwise, SI units and radians. Every
//! vector here is in the world frame unless its name says otherwise.

use serde::{Deserialize, Serialize};

/// A plane vector in metres, metres per second or metres per second squared.
pub type Vec2 = nalgebra::Vector2<f64>;

/// Which side of the ego an object is on (paper §2.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// What an evaluated object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Obstacle,
    RoadEdge,
}

/// How the collision point on a road edge is found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoadEdgeMethod {
    /// The perpendicular foot of each ego vertex on the edge, sliding with the vertex: a
    /// lateral time-to-crossing (NOTES.md, "Road edges"). The default.
    #[default]
    Perpendicular,
    /// The paper's literal method (§2.2): rays from the ego's vertices along its direction
    /// of travel. Kept for comparison; it steers into the edge at shallow approach angles.
    Rays,
}

/// Bicycle-model parameters of the ego, used for the steering gain (eqs. 34–44) and for the
/// ego's acceleration when a snapshot does not give it (eqs. 20–21).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BicycleParameters {
    /// Mass m, kg.
    pub mass: f64,
    /// Yaw moment of inertia J about the centre of mass, kg·m².
    pub yaw_inertia: f64,
    /// Distance l_f from the centre of mass to the front axle, m.
    pub cg_to_front: f64,
    /// Distance l_r from the centre of mass to the rear axle, m.
    pub cg_to_rear: f64,
    /// Front axle cornering stiffness C_f (both tires), N/rad.
    pub front_cornering_stiffness: f64,
    /// Rear axle cornering stiffness C_r (both tires), N/rad.
    pub rear_cornering_stiffness: f64,
    /// Drag coefficient c_d = ρ·C_d·A of eq. 34, kg/m (drag force ½·c_d·v²).
    pub drag_coefficient: f64,
    /// Steering-wheel angle over road-wheel angle.
    pub steering_ratio: f64,
    /// Largest road-wheel angle magnitude, rad.
    pub max_road_wheel_angle: f64,
}

impl BicycleParameters {
    /// The documented sedan: the single-track values of NOTES.md's prototype (m 1500 kg,
    /// J 2500 kg·m², l_f 1.2 m, l_r 1.4 m, 120/135 kN/rad per axle), c_d = 1.2 kg/m³ · 0.30 ·
    /// 2.2 m² ≈ 0.79 kg/m, the paper's steering ratio 16 (§3.1) and a 0.6 rad wheel limit.
    pub fn sedan() -> Self {
        Self {
            mass: 1500.0,
            yaw_inertia: 2500.0,
            cg_to_front: 1.2,
            cg_to_rear: 1.4,
            front_cornering_stiffness: 120_000.0,
            rear_cornering_stiffness: 135_000.0,
            drag_coefficient: 0.79,
            steering_ratio: 16.0,
            max_road_wheel_angle: 0.6,
        }
    }
}

/// The human parameters of §4.1 (eqs. 48–49). The ideal driver has K_sen = 1, TD_min = 0
/// and no rate limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriverParameters {
    /// Sensitivity gain K_sen (eq. 48), dimensionless.
    pub sensitivity_gain: f64,
    /// Minimum noticeable difficulty TD_min (eq. 48), 1/s.
    pub min_difficulty: f64,
    /// Maximum steering-wheel rate δ̇_max (eq. 49), rad/s of steering-wheel angle; `None`
    /// for no limit.
    pub max_steering_wheel_rate: Option<f64>,
}

impl DriverParameters {
    /// The ideal driver of the paper's simulations (§3): K_sen = 1, TD_min = 0, no cap.
    pub fn ideal() -> Self {
        Self {
            sensitivity_gain: 1.0,
            min_difficulty: 0.0,
            max_steering_wheel_rate: None,
        }
    }
}

impl Default for DriverParameters {
    fn default() -> Self {
        Self::ideal()
    }
}

/// The sedan's footprint of the paper (§3.1), m.
pub const SEDAN_LENGTH: f64 = 4.4;
/// The sedan's footprint of the paper (§3.1), m.
pub const SEDAN_WIDTH: f64 = 1.7;
/// The driver's sample time of the paper's simulations, s (Table 1).
pub const DEFAULT_SAMPLE_TIME: f64 = 1.0 / 24.0;
