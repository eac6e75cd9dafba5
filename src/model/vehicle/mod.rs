//! The 14-DOF vehicle: the plant the paper's driver steers (§3).
//!
//! A sprung body with six degrees of freedom (x, y, z, roll, pitch, yaw), four unsprung
//! masses that hop on the tires' vertical stiffness, and four spinning wheels, on a flat
//! road. Suspension springs and dampers per corner and anti-roll bars per axle carry the
//! load transfer; nonlinear tires with combined slip ([`tire`]) saturate at the friction
//! limit. Equations in [`dynamics`](self#equations), integrator in [`integrator`].
//!
//! Inputs ([`Controls`]): the road-wheel angle δ of both front wheels (parallel steering:
//! at the paper's radii, R ≥ 30 m, Ackermann's toe difference L·t/R² is under 0.004 rad),
//! clipped to ±`max_road_wheel_angle`; the drive torque split by `drive_front_fraction`
//! (the sedan is rear-wheel drive) and equally across each axle; the brake torque split by
//! `brake_front_fraction` (0.66 front for the sedan) and equally across each axle.
//!
//! # Equations
//! See the `dynamics` module source: planar motion about the whole car's centre of mass,
//! roll and pitch of the sprung body about axes on the ground coupled with the lateral and
//! longitudinal motion, heave, wheel hop and wheel spin.
//!
//! # Integrator accuracy and cost
//! Position error after a 10 s step steer at 80 km/h (δ = 0.02 rad from t = 1 s, 208 m of
//! curved path), against a 10× finer step (first row, asserted in `tests/vehicle.rs`,
//! `integrator_error_against_finer_step`, outer step 10 ms) or against RK4 at 0.1 ms (the
//! others; the driver's outer step 1/24 s, so ROS2 runs 9 sub-steps of 4.63 ms):
//!
//! | integrator, internal step | evaluations per 10 s | position error after 10 s |
//! |---|---|---|
//! | ROS2, 5 ms (default) vs ROS2, 0.5 ms | 4 000 | 2.2e-4 m |
//! | ROS2, 4.63 ms (default at 1/24 s) | 4 320 | 8.7e-6 m |
//! | ROS2, 2.5 ms | 8 000 | 4.5e-6 m |
//! | RK4, 1 ms (the baseline) | 40 000 | 1.4e-10 m |
//! | ROS2 with J = −s on every slip (rejected), 4.63 ms | 4 320 | 2.4e-2 m |
//!
//! RK4 is the more accurate per step at speed, but unstable at 5 ms below about 27 km/h (the
//! wheel-spin rate grows as 1/speed); ROS2 stays stable there (`default_step_is_stable_at_low_speed`).

mod dynamics;
pub mod integrator;
mod parameters;
pub mod tire;

pub use integrator::{DEFAULT_MAX_STEP, Integrator};
pub use parameters::{GRAVITY, InvalidParameter, VehicleError, VehicleParameters};

use dynamics::{Evaluation, Inputs, Model, State};

use crate::model::plant::{Controls, Kinematics, Plant, TireState};
use crate::model::types::{BicycleParameters, Vec2};

/// The 14-DOF vehicle with its state; implements [`Plant`].
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: VehicleParameters,
    model: Model,
    integrator: Integrator,
    state: State,
    /// The right-hand side at the current state with the last controls, for the outputs.
    current: Evaluation,
}

impl Vehicle {
    /// Settled on its springs (static equilibrium), moving straight at `speed` along `yaw`.
    ///
    /// The wheels spin at the rate that makes their force balance the rolling resistance.
    /// `params` should have passed [`VehicleParameters::validate`] (see [`Vehicle::try_new`]);
    /// out-of-range values give non-physical motion, not a panic.
    pub fn new(params: VehicleParameters, position: Vec2, yaw: f64, speed: f64) -> Self {
        let model = Model::new(&params);
        let mut state = [0.0; dynamics::N];
        state[dynamics::X] = position.x;
        state[dynamics::Y] = position.y;
        state[dynamics::YAW] = yaw;
        state[dynamics::U] = speed;
        // Free rolling: R·F_x = −f_r·F_z·R, so in the linear range κ = −f_r/(K_x/F_z) (with
        // the sign of the motion); the wheel spins at ω = u·(1 + κ)/R.
        let kappa = -params.rolling_resistance / params.tire_slip_stiffness_per_load;
        for i in 0..4 {
            state[dynamics::SPIN + i] = speed * (1.0 + kappa) / params.wheel_radius;
        }
        let current = model.evaluate(&state, &Self::inputs(&params, &Controls::default()));
        Self {
            params,
            model,
            integrator: Integrator::default(),
            state,
            current,
        }
    }

    /// As [`Vehicle::new`], after validating the parameters.
    pub fn try_new(
        params: VehicleParameters,
        position: Vec2,
        yaw: f64,
        speed: f64,
    ) -> Result<Self, VehicleError> {
        params.validate()?;
        Ok(Self::new(params, position, yaw, speed))
    }

    /// The same vehicle moving at body-frame velocity (`u`, `v`) with yaw rate `r` (rad/s),
    /// its wheels free rolling at `u` as in [`Vehicle::new`]; the body stays settled on its
    /// springs (no roll, pitch or load transfer: the snapshot that gives the planar state
    /// does not give those).
    pub fn with_motion(mut self, u: f64, v: f64, r: f64) -> Self {
        let p = &self.params;
        let kappa = -p.rolling_resistance / p.tire_slip_stiffness_per_load;
        self.state[dynamics::U] = u;
        self.state[dynamics::V] = v;
        self.state[dynamics::R] = r;
        for i in 0..4 {
            self.state[dynamics::SPIN + i] = u * (1.0 + kappa) / p.wheel_radius;
        }
        self.current = self.model.evaluate(
            &self.state,
            &Self::inputs(&self.params, &Controls::default()),
        );
        self
    }

    /// The same vehicle with the states a snapshot does not measure (heave, roll, pitch,
    /// the four wheel hops, their rates, and the four wheel spins) at their quasi-steady
    /// equilibrium under `controls`, the measured planar state (x, y, ψ, u, v, r) held.
    ///
    /// The equilibrium is where those states' own equations (the module's, see
    /// [`dynamics`](self#equations)) are at rest: every vertical rate zero (ż = φ̇ = θ̇ =
    /// ż_u,i = 0) and
    /// - roll: 0 = m_s·g·h·φ + Σ y_i·ΔF_s,i + m_s·h·a_y (φ̈ = 0 in the roll equation, so
    ///   the whole car's m·a_y = ΣF_y): for linear springs φ = m_s·h·a_y / (K_φ − m_s·g·h),
    ///   K_φ the roll stiffness of the springs and bars in series with the tires;
    /// - pitch: 0 = m_s·g·h·θ − Σ x_i·ΔF_s,i − m_s·h·a_x, likewise with the pitch stiffness;
    /// - heave and hop: Σ ΔF_s,i = 0 and each tire's load change ΔF_z,i = ΔF_s,i (the
    ///   load transfer carried through each corner's spring to its tire);
    /// - spin: I_w·ω̇_i = 0, R·F_x,i(κ_i) = T_drive,i − (T_brake,i + f_r·F_z,i·R)·sgn ω_i,
    ///   the slip κ_i that carries the corner's share of the torques.
    ///
    /// a_x, a_y are the body-frame accelerations the tires give at that state (the loads
    /// change the nonlinear tires' forces, so the point is found by Newton's method on the
    /// eleven positions with a finite-difference Jacobian, from the current state). It is
    /// exact in a steady turn at constant speed; in a transient the real roll and pitch lag
    /// their equilibrium by the body modes' dynamics, which a snapshot does not give
    /// (docs/assessment.md measures what that leaves).
    pub fn with_quasi_steady(mut self, controls: &Controls) -> Self {
        let input = Self::inputs(&self.params, controls);
        // The positions solved for, and each one's residual: the rate that must vanish.
        let unknowns: [usize; 11] = [
            dynamics::Z,
            dynamics::ROLL,
            dynamics::PITCH,
            dynamics::HOP,
            dynamics::HOP + 1,
            dynamics::HOP + 2,
            dynamics::HOP + 3,
            dynamics::SPIN,
            dynamics::SPIN + 1,
            dynamics::SPIN + 2,
            dynamics::SPIN + 3,
        ];
        let residuals: [usize; 11] = [
            dynamics::ZD,
            dynamics::ROLL_RATE,
            dynamics::PITCH_RATE,
            dynamics::HOP_RATE,
            dynamics::HOP_RATE + 1,
            dynamics::HOP_RATE + 2,
            dynamics::HOP_RATE + 3,
            dynamics::SPIN,
            dynamics::SPIN + 1,
            dynamics::SPIN + 2,
            dynamics::SPIN + 3,
        ];
        // The first seven residuals are the vertical rates (ż, φ̇, θ̇, ż_u,i): zero at rest.
        for i in &residuals[..7] {
            self.state[*i] = 0.0;
        }
        let residual = |x: &State| -> nalgebra::SVector<f64, 11> {
            let dx = self.model.rates(x, &input).dx;
            nalgebra::SVector::<f64, 11>::from_fn(|i, _| dx[residuals[i]])
        };
        // Finite-difference increments: 1 µm or 1 µrad, 1 mrad/s of spin.
        let increment = |k: usize| if k >= dynamics::SPIN { 1e-3 } else { 1e-6 };
        let mut x = self.state;
        for _ in 0..8 {
            let f0 = residual(&x);
            let mut jacobian = nalgebra::SMatrix::<f64, 11, 11>::zeros();
            for (j, &k) in unknowns.iter().enumerate() {
                let mut xp = x;
                xp[k] += increment(k);
                jacobian.set_column(j, &((residual(&xp) - f0) / increment(k)));
            }
            let Some(step) = jacobian.lu().solve(&(-f0)) else {
                break;
            };
            let mut next = x;
            for (j, &k) in unknowns.iter().enumerate() {
                next[k] += step[j];
            }
            if !next.iter().all(|v| v.is_finite()) {
                break;
            }
            x = next;
            let converged = unknowns
                .iter()
                .enumerate()
                .all(|(j, &k)| step[j].abs() <= 1e-3 * increment(k));
            if converged {
                break;
            }
        }
        self.state = x;
        self.current = self.model.evaluate(&self.state, &input);
        self
    }

    /// The same vehicle as if `controls` had been applied last (the outputs, accelerations
    /// among them, are evaluated under the last controls).
    pub fn with_controls(mut self, controls: Controls) -> Self {
        self.current = self
            .model
            .evaluate(&self.state, &Self::inputs(&self.params, &controls));
        self
    }

    /// The same vehicle advanced by `integrator` from now on.
    pub fn with_integrator(mut self, integrator: Integrator) -> Self {
        self.integrator = integrator;
        self
    }

    /// The integrator in use.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The parameters.
    pub fn params(&self) -> &VehicleParameters {
        &self.params
    }

    /// Lateral acceleration of the centre of mass in the body frame, v̇ + u·r, m/s²
    /// (positive to the left).
    pub fn lateral_acceleration(&self) -> f64 {
        self.current.acceleration[1]
    }

    /// Longitudinal acceleration of the centre of mass in the body frame, u̇ − v·r, m/s².
    pub fn longitudinal_acceleration(&self) -> f64 {
        self.current.acceleration[0]
    }

    /// Normal loads of the tires, FL, FR, RL, RR, N.
    pub fn wheel_loads(&self) -> [f64; 4] {
        self.current.tires.map(|t| t.normal_load)
    }

    /// Spin rates of the wheels, FL, FR, RL, RR, rad/s.
    pub fn wheel_spins(&self) -> [f64; 4] {
        let mut w = [0.0; 4];
        w.copy_from_slice(&self.state[dynamics::SPIN..dynamics::SPIN + 4]);
        w
    }

    /// Body-frame velocity (u, v) of the centre of mass, m/s.
    pub fn body_velocity(&self) -> (f64, f64) {
        (self.state[dynamics::U], self.state[dynamics::V])
    }

    /// Heave of the sprung centre of mass from static equilibrium, m (positive up).
    pub fn heave(&self) -> f64 {
        self.state[dynamics::Z]
    }

    /// Road-wheel angle, per-wheel drive and brake torques from the controls.
    fn inputs(p: &VehicleParameters, c: &Controls) -> Inputs {
        let delta = c
            .road_wheel_angle
            .clamp(-p.max_road_wheel_angle, p.max_road_wheel_angle);
        let drive = c.drive_torque.max(0.0);
        let brake = c.brake_torque.max(0.0);
        let df = 0.5 * drive * p.drive_front_fraction;
        let dr = 0.5 * drive * (1.0 - p.drive_front_fraction);
        let bf = 0.5 * brake * p.brake_front_fraction;
        let br = 0.5 * brake * (1.0 - p.brake_front_fraction);
        // A NaN request steers straight rather than poisoning the state.
        let delta = if delta.is_finite() { delta } else { 0.0 };
        Inputs {
            delta,
            sin_cos_delta: delta.sin_cos(),
            drive: [df, df, dr, dr].map(|t| if t.is_finite() { t } else { 0.0 }),
            brake: [bf, bf, br, br].map(|t| if t.is_finite() { t } else { 0.0 }),
        }
    }
}

impl Plant for Vehicle {
    fn step(&mut self, controls: &Controls, dt: f64) {
        let input = Self::inputs(&self.params, controls);
        if dt.is_finite() && dt > 0.0 {
            let n = self.integrator.substeps(dt);
            let h = dt / n as f64;
            for _ in 0..n {
                self.integrator
                    .advance(&self.model, &mut self.state, &input, h);
            }
        }
        self.current = self.model.evaluate(&self.state, &input);
    }

    fn kinematics(&self) -> Kinematics {
        let s = &self.state;
        let (sin, cos) = s[dynamics::YAW].sin_cos();
        let to_world = |x: f64, y: f64| Vec2::new(cos * x - sin * y, sin * x + cos * y);
        let [ax, ay] = self.current.acceleration;
        Kinematics {
            position: Vec2::new(s[dynamics::X], s[dynamics::Y]),
            yaw: s[dynamics::YAW],
            velocity: to_world(s[dynamics::U], s[dynamics::V]),
            acceleration: to_world(ax, ay),
            yaw_rate: s[dynamics::R],
            yaw_acceleration: self.current.dx[dynamics::R],
        }
    }

    fn tires(&self) -> [TireState; 4] {
        self.current.tires
    }

    fn bicycle_parameters(&self) -> BicycleParameters {
        self.params.bicycle()
    }

    fn footprint(&self) -> (f64, f64) {
        (self.params.length, self.params.width)
    }

    /// Roll (positive: right side down) and pitch (positive: nose down) of the sprung body.
    fn roll_pitch(&self) -> (f64, f64) {
        (self.state[dynamics::ROLL], self.state[dynamics::PITCH])
    }
}
