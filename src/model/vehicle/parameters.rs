//! Parameters of the 14-DOF vehicle, the documented sedan preset and their validation.
//!
//! The sedan is CommonRoad's vehicle 2 (a BMW 320i; M. Althoff et al., "CommonRoad vehicle
//! models", `parameters_vehicle2`, BSD licence), whose values come from a DOT/NHTSA data set
//! in US customary units. Each value below carries the source's figure, its unit and the
//! conversion, so a reader can check it; where a value is changed or added, the comment says
//! why.

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::tire::{self, TireCoefficients};
use crate::model::types::{BicycleParameters, SEDAN_LENGTH, SEDAN_WIDTH};

/// Gravitational acceleration used throughout the vehicle model, m/s² (CommonRoad's value).
pub const GRAVITY: f64 = 9.81;

// Exact conversions of the US customary units of CommonRoad's source data.
/// One slug (lbf·s²/ft) in kg; also one lbf/ft in N/m and one lbf·s/ft in N·s/m.
const SLUG: f64 = 14.593_902_937_206_4;
/// One foot in metres.
const FOOT: f64 = 0.3048;
/// One lbf·ft·s² (slug·ft²) in kg·m²; also one ft·lbf in N·m.
const SLUG_FT2: f64 = 1.355_817_948_331_4;

/// Every parameter of the 14-DOF vehicle. SI units, radians; per-corner values are for one
/// corner (one wheel), per-axle values say so.
///
/// Deserialising fills absent fields from [`VehicleParameters::sedan`], so a scenario can
/// override single fields by name (`{"mass": 1600}`); unknown names are rejected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParameters {
    /// Total mass m (sprung body and the four unsprung corners), kg.
    pub mass: f64,
    /// Unsprung mass of one front corner (wheel, hub, brake, part of the links), kg.
    pub unsprung_mass_front: f64,
    /// Unsprung mass of one rear corner, kg.
    pub unsprung_mass_rear: f64,
    /// Yaw moment of inertia of the whole vehicle about its centre of mass, kg·m².
    pub yaw_inertia: f64,
    /// Roll moment of inertia of the sprung body about its own centre of mass, kg·m².
    pub roll_inertia: f64,
    /// Pitch moment of inertia of the sprung body about its own centre of mass, kg·m².
    pub pitch_inertia: f64,
    /// Distance a from the sprung body's centre of mass to the front axle, m.
    pub sprung_cg_to_front_axle: f64,
    /// Distance b from the sprung body's centre of mass to the rear axle, m.
    pub sprung_cg_to_rear_axle: f64,
    /// Height h of the sprung body's centre of mass above the roll and pitch axes, which
    /// lie on the ground (CommonRoad's roll-axis heights are zero), m.
    pub sprung_cg_height: f64,
    /// Front track width (between the tire contact centres), m.
    pub track_front: f64,
    /// Rear track width, m.
    pub track_rear: f64,
    /// Suspension spring rate of one front corner, at the wheel, N/m.
    pub spring_rate_front: f64,
    /// Suspension spring rate of one rear corner, N/m.
    pub spring_rate_rear: f64,
    /// Suspension damping rate of one front corner, N·s/m.
    pub damping_rate_front: f64,
    /// Suspension damping rate of one rear corner, N·s/m.
    pub damping_rate_rear: f64,
    /// Roll stiffness of the front anti-roll bar (per axle, on top of the springs), N·m/rad.
    pub anti_roll_stiffness_front: f64,
    /// Roll stiffness of the rear anti-roll bar, N·m/rad.
    pub anti_roll_stiffness_rear: f64,
    /// Vertical stiffness of one tire, N/m.
    pub tire_vertical_stiffness: f64,
    /// Effective rolling radius R_e of the wheels, m.
    pub wheel_radius: f64,
    /// Spin moment of inertia I_w of one wheel, kg·m².
    pub wheel_inertia: f64,
    /// Drag coefficient c_d = ρ·C_d·A, kg/m; the drag force is ½·c_d·v².
    pub drag_coefficient: f64,
    /// Rolling-resistance coefficient f_r: a resisting torque f_r·F_z·R_e at each wheel.
    pub rolling_resistance: f64,
    /// Tire–road friction coefficient μ: the peak of both |F_x|/F_z and |F_y|/F_z.
    pub friction_coefficient: f64,
    /// Longitudinal slip stiffness per unit load, K_x/F_z (Pacejka's p_Kx1), dimensionless.
    pub tire_slip_stiffness_per_load: f64,
    /// Cornering stiffness per unit load at vanishing load, c_α0, 1/rad. The cornering
    /// stiffness of one tire is K_y = c_α0·F_z / (1 + (F_z/F_zs)²) (see [`tire`]).
    pub tire_cornering_stiffness_per_load: f64,
    /// Load scale F_zs of the cornering stiffness's degression with load, N.
    pub tire_cornering_load_scale: f64,
    /// Multiplier of the front tires' cornering stiffness, dimensionless (1 = the tire alone).
    pub cornering_stiffness_scale_front: f64,
    /// Multiplier of the rear tires' cornering stiffness, dimensionless.
    pub cornering_stiffness_scale_rear: f64,
    /// Magic-formula shape factor C of the longitudinal force (p_Cx1), > 1.
    pub tire_shape_longitudinal: f64,
    /// Magic-formula curvature factor E of the longitudinal force (p_Ex1), < 1.
    pub tire_curvature_longitudinal: f64,
    /// Magic-formula shape factor C of the lateral force (p_Cy1), > 1.
    pub tire_shape_lateral: f64,
    /// Magic-formula curvature factor E of the lateral force (p_Ey1), < 1.
    pub tire_curvature_lateral: f64,
    /// Share of the drive torque that goes to the front axle, in [0, 1] (0: rear drive).
    pub drive_front_fraction: f64,
    /// Share of the brake torque that goes to the front axle, in [0, 1].
    pub brake_front_fraction: f64,
    /// Steering-wheel angle over road-wheel angle, dimensionless.
    pub steering_ratio: f64,
    /// Largest road-wheel angle magnitude, rad; larger requests are clipped.
    pub max_road_wheel_angle: f64,
    /// Length of the footprint rectangle, m.
    pub length: f64,
    /// Width of the footprint rectangle, m.
    pub width: f64,
}

impl Default for VehicleParameters {
    fn default() -> Self {
        Self::sedan()
    }
}

impl VehicleParameters {
    /// The documented sedan: CommonRoad's BMW 320i (vehicle 2), rear-wheel drive, on the
    /// paper's 4.4 m × 1.7 m footprint (§3.1). Source values and conversions beside each.
    pub fn sedan() -> Self {
        Self {
            // MASS 74.91452 slug = 1093.3 kg.
            mass: 74.914_52 * SLUG,
            // UMASSF 4.371153 slug per axle (CommonRoad's m = m_s + m_uf + m_ur), halved per
            // corner: 31.9 kg.
            unsprung_mass_front: 4.371_153 * SLUG / 2.0,
            // UMASSR 4.371153 slug per axle, halved: 31.9 kg.
            unsprung_mass_rear: 4.371_153 * SLUG / 2.0,
            // IZZ 1321.416 slug·ft² = 1791.6 kg·m². CommonRoad's single-track models use it as
            // the whole car's yaw inertia; so do we.
            yaw_inertia: 1321.416 * SLUG_FT2,
            // IXS 152.871 slug·ft² = 207.3 kg·m².
            roll_inertia: 152.871 * SLUG_FT2,
            // IYS 1154.888 slug·ft² = 1565.8 kg·m².
            pitch_inertia: 1154.888 * SLUG_FT2,
            // LENA 3.793293 ft = 1.156 m.
            sprung_cg_to_front_axle: 3.793_293 * FOOT,
            // LENB 4.667707 ft = 1.423 m.
            sprung_cg_to_rear_axle: 4.667_707 * FOOT,
            // HS 2.01355 ft = 0.614 m above the ground; HRAF = HRAR = 0 (axes on the ground).
            sprung_cg_height: 2.013_55 * FOOT,
            // TRWF 4.55 ft = 1.387 m.
            track_front: 4.55 * FOOT,
            // TRWB 4.475 ft = 1.364 m.
            track_rear: 4.475 * FOOT,
            // KSF 1675 lbf/ft = 24.4 kN/m (per corner in CommonRoad's multi-body model).
            spring_rate_front: 1675.0 * SLUG,
            // KSR 1345 lbf/ft = 19.6 kN/m.
            spring_rate_rear: 1345.0 * SLUG,
            // KSDF 122.3966 lbf·s/ft = 1786 N·s/m.
            damping_rate_front: 122.3966 * SLUG,
            // KSDR 112.9981 lbf·s/ft = 1649 N·s/m.
            damping_rate_rear: 112.9981 * SLUG,
            // KTSF −5100.155 ft·lbf/rad = −6915 N·m/rad; CommonRoad writes the auxiliary roll
            // stiffness negative (its sign convention for a restoring moment); we store the
            // magnitude.
            anti_roll_stiffness_front: 5100.155 * SLUG_FT2,
            // KTSR −1949.82 ft·lbf/rad = −2644 N·m/rad, magnitude.
            anti_roll_stiffness_rear: 1949.82 * SLUG_FT2,
            // TSPRINGR 10842.89 lbf/ft = 158.2 kN/m.
            tire_vertical_stiffness: 10_842.89 * SLUG,
            // R_w 0.344 m (ADAMS rolling radius, CommonRoad).
            wheel_radius: 0.344,
            // I_y_w 1.7 kg·m² (CommonRoad).
            wheel_inertia: 1.7,
            // Not in CommonRoad: 1.2 kg/m³ · C_d 0.30 · A 2.2 m² = 0.79 kg/m, the value of
            // `BicycleParameters::sedan`.
            drag_coefficient: 0.79,
            // Not in CommonRoad: a usual passenger-car tire on asphalt, 0.010.
            rolling_resistance: 0.010,
            // CommonRoad's tire peaks at p_Dx1 = 1.17 and p_Dy1 = 1.05; we use one μ for
            // both, the road's, default 1.0 (the paper's friction).
            friction_coefficient: 1.0,
            // p_Kx1 = 22.303 (CommonRoad, from the ADAMS handbook).
            tire_slip_stiffness_per_load: 22.303,
            // CommonRoad's K_y = |p_Ky1|·F_z with p_Ky1 = −21.92 is proportional to load,
            // which makes identical tires neutral-steering (its understeer gradient is zero).
            // We add the usual degression with load, K_y = c_α0·F_z/(1 + (F_z/F_zs)²) (the
            // magic formula's p_Ky1·F_z0·sin(2·atan(F_z/(p_Ky2·F_z0))), since
            // sin(2·atan x) = 2x/(1 + x²)), with F_zs = 6 kN and c_α0 = 26.4 /rad so that
            // K_y/F_z = 21.92 /rad at the mean static load of 2.68 kN: the source's stiffness
            // where the car sits.
            tire_cornering_stiffness_per_load: 26.4,
            tire_cornering_load_scale: 6000.0,
            // Not in CommonRoad: 0.8 on the front tires stands for the compliance steer and
            // aligning torque this model leaves out, and gives the sedan an understeer
            // gradient of about 1.5 mrad/(m/s²) (0.8°/g of road-wheel angle, from `bicycle()`),
            // a mild, usual value for a sedan.
            cornering_stiffness_scale_front: 0.8,
            cornering_stiffness_scale_rear: 1.0,
            // p_Cx1 = 1.6411, p_Ex1 = 0.46403 (CommonRoad).
            tire_shape_longitudinal: 1.6411,
            tire_curvature_longitudinal: 0.464_03,
            // p_Cy1 = 1.3507, p_Ey1 = −0.0074722 (CommonRoad).
            tire_shape_lateral: 1.3507,
            tire_curvature_lateral: -0.007_472_2,
            // T_se = 0 (CommonRoad): all engine torque to the rear axle, a rear-drive car.
            drive_front_fraction: 0.0,
            // T_sb = 0.66 (CommonRoad): two thirds of the brake torque on the front axle.
            brake_front_fraction: 0.66,
            // The paper's ratio (§3.1).
            steering_ratio: 16.0,
            // 0.6 rad, as `BicycleParameters::sedan` (CommonRoad allows 1.066 rad).
            max_road_wheel_angle: 0.6,
            // The paper's sedan (§3.1); CommonRoad's car is 4.508 m × 1.610 m.
            length: SEDAN_LENGTH,
            width: SEDAN_WIDTH,
        }
    }

    /// Sprung mass m_s = m − 2·(m_uf + m_ur), kg.
    pub fn sprung_mass(&self) -> f64 {
        self.mass - 2.0 * (self.unsprung_mass_front + self.unsprung_mass_rear)
    }

    /// Wheelbase L = a + b, m.
    pub fn wheelbase(&self) -> f64 {
        self.sprung_cg_to_front_axle + self.sprung_cg_to_rear_axle
    }

    /// Distances (l_f, l_r) from the whole car's centre of mass to the front and rear axle, m.
    ///
    /// The unsprung masses sit on the axles, so the centre of mass lies at
    /// l_f = (m_s·a + 2·m_ur·L)/m behind the front axle.
    pub fn cg_to_axles(&self) -> (f64, f64) {
        let l = self.wheelbase();
        let l_f = (self.sprung_mass() * self.sprung_cg_to_front_axle
            + 2.0 * self.unsprung_mass_rear * l)
            / self.mass;
        (l_f, l - l_f)
    }

    /// Static normal loads of the four tires (FL, FR, RL, RR) on flat ground, N. They sum to
    /// m·g: the sprung weight splits over the axles by the lever rule about its own centre
    /// of mass, each corner adds its unsprung weight.
    pub fn static_wheel_loads(&self) -> [f64; 4] {
        let [fs_f, _, fs_r, _] = self.static_spring_loads();
        let f = fs_f + self.unsprung_mass_front * GRAVITY;
        let r = fs_r + self.unsprung_mass_rear * GRAVITY;
        [f, f, r, r]
    }

    /// Static suspension forces of the four corners (FL, FR, RL, RR), N: the sprung weight
    /// split by the lever rule, m_s·g·b/(2L) per front corner and m_s·g·a/(2L) per rear.
    pub fn static_spring_loads(&self) -> [f64; 4] {
        let w = self.sprung_mass() * GRAVITY / (2.0 * self.wheelbase());
        let f = w * self.sprung_cg_to_rear_axle;
        let r = w * self.sprung_cg_to_front_axle;
        [f, f, r, r]
    }

    /// The tire coefficients of the front (`front = true`) or rear tires.
    pub fn tire_coefficients(&self, front: bool) -> TireCoefficients {
        TireCoefficients {
            friction: self.friction_coefficient,
            slip_stiffness_per_load: self.tire_slip_stiffness_per_load,
            cornering_stiffness_per_load: self.tire_cornering_stiffness_per_load
                * if front {
                    self.cornering_stiffness_scale_front
                } else {
                    self.cornering_stiffness_scale_rear
                },
            cornering_load_scale: self.tire_cornering_load_scale,
            shape_longitudinal: self.tire_shape_longitudinal,
            curvature_longitudinal: self.tire_curvature_longitudinal,
            shape_lateral: self.tire_shape_lateral,
            curvature_lateral: self.tire_curvature_lateral,
        }
    }

    /// The equivalent single-track (bicycle) parameters, for the driver's steering gain
    /// (paper eqs. 34–44): total mass, yaw inertia, l_f and l_r of the whole car's centre of
    /// mass, each axle's cornering stiffness as the slope ∂F_y/∂α at α = 0 of the tire model
    /// at static load times two (both tires of the axle), c_d, the steering ratio and the
    /// road-wheel angle limit.
    pub fn bicycle(&self) -> BicycleParameters {
        let (l_f, l_r) = self.cg_to_axles();
        let loads = self.static_wheel_loads();
        BicycleParameters {
            mass: self.mass,
            yaw_inertia: self.yaw_inertia,
            cg_to_front: l_f,
            cg_to_rear: l_r,
            front_cornering_stiffness: 2.0
                * tire::cornering_stiffness(&self.tire_coefficients(true), loads[0]),
            rear_cornering_stiffness: 2.0
                * tire::cornering_stiffness(&self.tire_coefficients(false), loads[2]),
            drag_coefficient: self.drag_coefficient,
            steering_ratio: self.steering_ratio,
            max_road_wheel_angle: self.max_road_wheel_angle,
        }
    }

    /// Checks every field; the error names each bad one with the reason.
    pub fn validate(&self) -> Result<(), VehicleError> {
        let mut bad = Vec::new();
        fn check(
            bad: &mut Vec<InvalidParameter>,
            field: &'static str,
            ok: bool,
            reason: &'static str,
        ) {
            if !ok {
                bad.push(InvalidParameter { field, reason });
            }
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        let fraction = |x: f64| x.is_finite() && (0.0..=1.0).contains(&x);
        const POS: &str = "must be positive and finite";
        const NON_NEG: &str = "must be non-negative and finite";
        const FRAC: &str = "must lie in [0, 1]";
        for (field, value) in [
            ("mass", self.mass),
            ("unsprung_mass_front", self.unsprung_mass_front),
            ("unsprung_mass_rear", self.unsprung_mass_rear),
            ("yaw_inertia", self.yaw_inertia),
            ("roll_inertia", self.roll_inertia),
            ("pitch_inertia", self.pitch_inertia),
            ("sprung_cg_to_front_axle", self.sprung_cg_to_front_axle),
            ("sprung_cg_to_rear_axle", self.sprung_cg_to_rear_axle),
            ("sprung_cg_height", self.sprung_cg_height),
            ("track_front", self.track_front),
            ("track_rear", self.track_rear),
            ("spring_rate_front", self.spring_rate_front),
            ("spring_rate_rear", self.spring_rate_rear),
            ("tire_vertical_stiffness", self.tire_vertical_stiffness),
            ("wheel_radius", self.wheel_radius),
            ("wheel_inertia", self.wheel_inertia),
            ("friction_coefficient", self.friction_coefficient),
            (
                "tire_slip_stiffness_per_load",
                self.tire_slip_stiffness_per_load,
            ),
            (
                "tire_cornering_stiffness_per_load",
                self.tire_cornering_stiffness_per_load,
            ),
            ("tire_cornering_load_scale", self.tire_cornering_load_scale),
            (
                "cornering_stiffness_scale_front",
                self.cornering_stiffness_scale_front,
            ),
            (
                "cornering_stiffness_scale_rear",
                self.cornering_stiffness_scale_rear,
            ),
            ("steering_ratio", self.steering_ratio),
            ("length", self.length),
            ("width", self.width),
        ] {
            check(&mut bad, field, positive(value), POS);
        }
        for (field, value) in [
            ("damping_rate_front", self.damping_rate_front),
            ("damping_rate_rear", self.damping_rate_rear),
            ("anti_roll_stiffness_front", self.anti_roll_stiffness_front),
            ("anti_roll_stiffness_rear", self.anti_roll_stiffness_rear),
            ("drag_coefficient", self.drag_coefficient),
            ("rolling_resistance", self.rolling_resistance),
        ] {
            check(&mut bad, field, non_negative(value), NON_NEG);
        }
        check(
            &mut bad,
            "drive_front_fraction",
            fraction(self.drive_front_fraction),
            FRAC,
        );
        check(
            &mut bad,
            "brake_front_fraction",
            fraction(self.brake_front_fraction),
            FRAC,
        );
        // The magic formula has a peak only for C > 1, and is monotone before it for E < 1.
        for (field, value) in [
            ("tire_shape_longitudinal", self.tire_shape_longitudinal),
            ("tire_shape_lateral", self.tire_shape_lateral),
        ] {
            check(
                &mut bad,
                field,
                value.is_finite() && value > 1.0 && value < 2.0,
                "must lie in (1, 2) for the force to peak and not reverse",
            );
        }
        for (field, value) in [
            (
                "tire_curvature_longitudinal",
                self.tire_curvature_longitudinal,
            ),
            ("tire_curvature_lateral", self.tire_curvature_lateral),
        ] {
            check(
                &mut bad,
                field,
                value.is_finite() && value < 1.0,
                "must be below 1",
            );
        }
        check(
            &mut bad,
            "max_road_wheel_angle",
            positive(self.max_road_wheel_angle)
                && self.max_road_wheel_angle < std::f64::consts::FRAC_PI_2,
            "must lie in (0, π/2)",
        );
        if positive(self.mass) && self.sprung_mass() <= 0.0 {
            check(
                &mut bad,
                "mass",
                false,
                "must exceed the four unsprung masses (2·(m_uf + m_ur))",
            );
        }
        // The body must stand up: the springs' and bars' roll stiffness must beat the
        // gravity moment m_s·g·h per radian of roll (the roll equation's negative stiffness).
        let roll_stiffness = 0.5 * self.spring_rate_front * self.track_front.powi(2)
            + 0.5 * self.spring_rate_rear * self.track_rear.powi(2)
            + self.anti_roll_stiffness_front
            + self.anti_roll_stiffness_rear;
        if bad.is_empty() && roll_stiffness <= self.sprung_mass() * GRAVITY * self.sprung_cg_height
        {
            check(
                &mut bad,
                "sprung_cg_height",
                false,
                "too high for the roll stiffness: the body would roll over at rest",
            );
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(VehicleError::InvalidParameters(bad))
        }
    }
}

/// One bad field of [`VehicleParameters`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidParameter {
    /// The field's name, as in the serialised form.
    pub field: &'static str,
    /// What is wrong with its value.
    pub reason: &'static str,
}

impl fmt::Display for InvalidParameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}", self.field, self.reason)
    }
}

/// Why a vehicle cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum VehicleError {
    /// One or more parameters are out of range; each is listed.
    #[error("invalid vehicle parameters: {}", join(.0))]
    InvalidParameters(Vec<InvalidParameter>),
}

impl VehicleError {
    /// The names of the bad fields.
    pub fn fields(&self) -> Vec<&'static str> {
        match self {
            Self::InvalidParameters(list) => list.iter().map(|p| p.field).collect(),
        }
    }
}

fn join(list: &[InvalidParameter]) -> String {
    list.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}
