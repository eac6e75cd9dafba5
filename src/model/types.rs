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

/// The human parameters of §4.1 (eqs. 48–49) and the road-edge preview time. The ideal
/// driver has K_sen = 1, TD_min = 0, no rate limit and no preview.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriverParameters {
    /// Sensitivity gain K_sen (eq. 48), dimensionless.
    pub sensitivity_gain: f64,
    /// Minimum noticeable difficulty TD_min (eq. 48), 1/s.
    pub min_difficulty: f64,
    /// Maximum steering-wheel rate δ̇_max (eq. 49), rad/s of steering-wheel angle; `None`
    /// for no limit.
    pub max_steering_wheel_rate: Option<f64>,
    /// Road-edge preview time T_p, s (not in the paper; issue 12): besides its four
    /// vertices, the driver judges each road edge at its two front vertices carried
    /// u·T_p ahead along its predicted circular path (`crate::model::preview`). 0, the
    /// default: no preview, the paper's §2 driver exactly.
    #[serde(default)]
    pub preview_time: f64,
}

/// The largest accepted preview time, s: beyond it the predicted circle of constant yaw
/// rate says nothing of the road the driver will meet.
pub const MAX_PREVIEW_TIME: f64 = 5.0;

/// The declared preview time of the human drivers of §4.3, s: "all drivers can see the
/// road edges several seconds before turning". The single-track prototype of PREVIEW.md
/// passes the paper's turn at 30–60 km/h for T_p 0.75–1.5 s with every Table 4 driver; on
/// the 14-DOF (tire lag, roll) 1.0 s lets drivers 1 and 2 reach the outer edge at 59–60
/// km/h and 1.25–1.5 s pass them all to 62 km/h (docs/fidelity.md). 1.25 s is inside both
/// bands, about 21 m ahead at 60 km/h (0.6 rad of the 34 m arc).
pub const DECLARED_PREVIEW_TIME: f64 = 1.25;

/// A named driver of the paper with its declared preview time ([`DriverParameters::preset`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverPreset {
    /// The ideal driver of §3 (K_sen 1, TD_min 0, no rate cap) with the declared preview.
    Ideal,
    /// Table 4, driver 1: K_sen 0.73, TD_min 0.52 1/s, δ̇_max 101°/s.
    Table4Driver1,
    /// Table 4, driver 2: K_sen 1.23, TD_min 0.71 1/s, δ̇_max 121°/s.
    Table4Driver2,
    /// Table 4, driver 3: K_sen 0.92, TD_min 0.05 1/s, δ̇_max 141°/s.
    Table4Driver3,
}

/// The presets' names, as specs and requests spell them.
pub const DRIVER_PRESET_NAMES: [&str; 4] = [
    "ideal",
    "table4_driver_1",
    "table4_driver_2",
    "table4_driver_3",
];

impl DriverPreset {
    /// Every preset, in the order of [`DRIVER_PRESET_NAMES`].
    pub const ALL: [DriverPreset; 4] = [
        DriverPreset::Ideal,
        DriverPreset::Table4Driver1,
        DriverPreset::Table4Driver2,
        DriverPreset::Table4Driver3,
    ];

    /// The preset of this name, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        DRIVER_PRESET_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Self::ALL[i])
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        DRIVER_PRESET_NAMES[self as usize]
    }

    /// Its parameters (Table 4 of §4.3, δ̇_max converted to rad/s) with
    /// [`DECLARED_PREVIEW_TIME`].
    pub fn parameters(self) -> DriverParameters {
        let human = |k: f64, td: f64, rate_deg_s: f64| DriverParameters {
            sensitivity_gain: k,
            min_difficulty: td,
            max_steering_wheel_rate: Some(rate_deg_s.to_radians()),
            preview_time: DECLARED_PREVIEW_TIME,
        };
        match self {
            DriverPreset::Ideal => DriverParameters {
                preview_time: DECLARED_PREVIEW_TIME,
                ..DriverParameters::ideal()
            },
            DriverPreset::Table4Driver1 => human(0.73, 0.52, 101.0),
            DriverPreset::Table4Driver2 => human(1.23, 0.71, 121.0),
            DriverPreset::Table4Driver3 => human(0.92, 0.05, 141.0),
        }
    }
}

impl DriverParameters {
    /// The ideal driver of the paper's simulations (§3): K_sen = 1, TD_min = 0, no cap,
    /// no preview.
    pub fn ideal() -> Self {
        Self {
            sensitivity_gain: 1.0,
            min_difficulty: 0.0,
            max_steering_wheel_rate: None,
            preview_time: 0.0,
        }
    }

    /// A named preset's parameters ([`DriverPreset`]).
    pub fn preset(preset: DriverPreset) -> Self {
        preset.parameters()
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
