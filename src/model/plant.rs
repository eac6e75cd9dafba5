//! The vehicle a scenario drives: the interface between the closed loop and a vehicle model.
//!
//! INTERFACE FIXED BY THE LEAD. The 14-DOF model (`vehicle`) implements it; so may simpler
//! plants (a nonlinear single track) for comparison and tests.

use serde::{Deserialize, Serialize};

use super::types::{BicycleParameters, Vec2};

/// What the plant is asked to do over one step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Controls {
    /// Road-wheel steering angle δ, rad (front wheels; the plant may apply Ackermann).
    pub road_wheel_angle: f64,
    /// Total drive torque at the driven wheels, N·m (≥ 0).
    pub drive_torque: f64,
    /// Total brake torque over the four wheels, N·m (≥ 0).
    pub brake_torque: f64,
}

/// Planar kinematics of the sprung body's centre of mass, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    pub position: Vec2,
    /// Yaw, rad, unwrapped (continuous, not reduced to ±π).
    pub yaw: f64,
    pub velocity: Vec2,
    pub acceleration: Vec2,
    pub yaw_rate: f64,
    pub yaw_acceleration: f64,
}

impl Kinematics {
    /// Acceleration across the body's x axis (y in the body frame), m/s².
    pub fn lateral_acceleration(&self) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        -s * self.acceleration.x + c * self.acceleration.y
    }
    /// Speed along the body's x axis, m/s.
    pub fn longitudinal_speed(&self) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        c * self.velocity.x + s * self.velocity.y
    }
}

/// One tire's state, for traces (Fig. 14).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TireState {
    /// Slip angle α, rad (positive when the tire pushes the car to the left).
    pub slip_angle: f64,
    /// Longitudinal slip ratio κ.
    pub slip_ratio: f64,
    /// Longitudinal force in the wheel frame, N.
    pub longitudinal_force: f64,
    /// Lateral force in the wheel frame, N.
    pub lateral_force: f64,
    /// Normal load, N.
    pub normal_load: f64,
}

/// Index of the tires in [`Plant::tires`]: front-left, front-right, rear-left, rear-right.
pub const TIRE_NAMES: [&str; 4] = ["front_left", "front_right", "rear_left", "rear_right"];

/// A vehicle model that can be stepped in time.
pub trait Plant: Send {
    /// Advance by `dt` seconds with the controls held. The plant may sub-step internally.
    fn step(&mut self, controls: &Controls, dt: f64);
    /// The centre of mass's planar kinematics now.
    fn kinematics(&self) -> Kinematics;
    /// The four tires (FL, FR, RL, RR); a single-track plant repeats its axle values.
    fn tires(&self) -> [TireState; 4];
    /// The equivalent bicycle parameters, for the driver's steering gain (eqs. 34–44).
    fn bicycle_parameters(&self) -> BicycleParameters;
    /// The footprint (length, width), m.
    fn footprint(&self) -> (f64, f64);
    /// Roll and pitch of the sprung body, rad (0 for a planar plant).
    fn roll_pitch(&self) -> (f64, f64) {
        (0.0, 0.0)
    }
}
