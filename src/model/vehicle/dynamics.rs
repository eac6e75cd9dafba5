//! The 14-DOF equations of motion: state layout, derived constants and the right-hand side.
//!
//! Degrees of freedom: the sprung body's planar x, y, yaw ψ (through the body-frame
//! velocities u, v and the yaw rate r), heave z, roll φ and pitch θ; the four unsprung
//! masses' hop z_u,i; the four wheel spins ω_i. Vertical positions are deviations from the
//! static equilibrium, so the zero state is the car settled on its springs.
//!
//! Frames and signs: body frame x forward, y left, z up. Roll φ is a rotation about +x
//! (the right side goes down: positive in a left turn); pitch θ about +y (the nose goes
//! down: positive under braking). Corner i's body point moves up by z + y_i·φ − x_i·θ.
//!
//! Equations (small roll and pitch angles; roll and pitch axes on the ground, below the
//! sprung centre of mass at height h, as in CommonRoad's data):
//! - planar, about the whole car's centre of mass: m·(u̇ − v·r) + m_s·h·θ̈ = ΣF_x − ½c_d·u|u|,
//!   m·(v̇ + u·r) − m_s·h·φ̈ = ΣF_y, I_z·ṙ = Σ(x_i·F_y,i − y_i·F_x,i);
//! - roll: (I_x + m_s·h²)·φ̈ − m_s·h·(v̇ + u·r) = m_s·g·h·φ + Σ y_i·ΔF_s,i;
//! - pitch: (I_y + m_s·h²)·θ̈ + m_s·h·(u̇ − v·r) = m_s·g·h·θ − Σ x_i·ΔF_s,i;
//! - heave: m_s·z̈ = Σ ΔF_s,i; hop: m_u·z̈_u,i = ΔF_z,i − ΔF_s,i;
//! - spin: I_w·ω̇_i = T_drive,i − (T_brake,i + f_r·F_z,i·R)·sgn ω_i − R·F_x,i.
//!
//! Derivation of the roll pair: the sprung centre of mass sits h above the roll axis, so
//! its lateral acceleration is a_y − h·φ̈ (a_y = v̇ + u·r of the axis point). Newton on the
//! whole car gives the first; the sprung body's moment balance about its own centre of mass,
//! with the joint force m_s·(a_y − h·φ̈) acting h below it, gives
//! I_x·φ̈ = h·m_s·(a_y − h·φ̈) + m_s·g·h·φ + Σ y_i·ΔF_s,i, which is the second. Pitch is the
//! same with x for y and the opposite sign of the lever (a nose-down pitch moves the centre
//! of mass forward). Each pair is a constant 2×2 system, inverted once.
//!
//! Left out: the unsprung masses' own share of the load transfer (they move with the body in
//! plan; 4 % of the lateral transfer for the sedan), roll and pitch of the planar reference
//! point (the sprung centre of mass sways a few centimetres about it), camber, aligning
//! torque, tire lag (relaxation length) and Ackermann geometry.

use crate::model::plant::TireState;

use super::parameters::{GRAVITY, VehicleParameters};
use super::tire::{self, TireCoefficients};

/// Length of the state vector.
pub(crate) const N: usize = 24;
/// The state vector.
pub(crate) type State = [f64; N];

/// World x of the centre of mass, m.
pub(crate) const X: usize = 0;
/// World y of the centre of mass, m.
pub(crate) const Y: usize = 1;
/// Yaw ψ, rad.
pub(crate) const YAW: usize = 2;
/// Body-frame longitudinal speed u, m/s.
pub(crate) const U: usize = 3;
/// Body-frame lateral speed v, m/s.
pub(crate) const V: usize = 4;
/// Yaw rate r, rad/s.
pub(crate) const R: usize = 5;
/// Heave z of the sprung centre of mass from equilibrium, m.
pub(crate) const Z: usize = 6;
/// Heave rate ż, m/s.
pub(crate) const ZD: usize = 7;
/// Roll φ, rad.
pub(crate) const ROLL: usize = 8;
/// Roll rate φ̇, rad/s.
pub(crate) const ROLL_RATE: usize = 9;
/// Pitch θ, rad.
pub(crate) const PITCH: usize = 10;
/// Pitch rate θ̇, rad/s.
pub(crate) const PITCH_RATE: usize = 11;
/// First of the four wheel-hop displacements z_u,i from equilibrium, m.
pub(crate) const HOP: usize = 12;
/// First of the four wheel-hop rates ż_u,i, m/s.
pub(crate) const HOP_RATE: usize = 16;
/// First of the four wheel spins ω_i, rad/s.
pub(crate) const SPIN: usize = 20;

/// Below this wheel speed the slips are divided by it instead, m/s (keeps them finite when
/// standing still).
const SLIP_SPEED_FLOOR: f64 = 1.0;
/// Spin rate over which the brake and rolling-resistance torques change sign, rad/s.
const SPIN_SIGN_WIDTH: f64 = 0.01;

/// What the equations need per step: road-wheel angle and per-wheel torques.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Inputs {
    /// Road-wheel angle δ of both front wheels, rad (already clipped).
    pub delta: f64,
    /// sin δ and cos δ, computed once per step.
    pub sin_cos_delta: (f64, f64),
    /// Drive torque of each wheel, N·m.
    pub drive: [f64; 4],
    /// Brake torque of each wheel, N·m (≥ 0).
    pub brake: [f64; 4],
}

/// Constants derived once from the parameters.
#[derive(Debug, Clone)]
pub(crate) struct Model {
    sprung_mass: f64,
    yaw_inertia: f64,
    /// m_s·g·h.
    gravity_moment: f64,
    /// Inverse of [[m, m_s·h], [m_s·h, I_y + m_s·h²]] (longitudinal–pitch).
    pitch_inverse: [[f64; 2]; 2],
    /// Inverse of [[m, −m_s·h], [−m_s·h, I_x + m_s·h²]] (lateral–roll).
    roll_inverse: [[f64; 2]; 2],
    /// Tire contact points from the whole car's centre of mass, body frame, m.
    tire_x: [f64; 4],
    tire_y: [f64; 4],
    /// Suspension points from the sprung centre of mass, body frame, m.
    spring_x: [f64; 4],
    spring_y: [f64; 4],
    spring_rate: [f64; 4],
    damping_rate: [f64; 4],
    /// Anti-roll bar stiffness over track², front and rear axle, N/m.
    bar_rate: [f64; 2],
    unsprung_mass: [f64; 4],
    tire_vertical_stiffness: f64,
    static_load: [f64; 4],
    tires: [TireCoefficients; 2],
    wheel_radius: f64,
    wheel_inertia: f64,
    half_drag: f64,
    rolling_resistance: f64,
}

/// The right-hand side at one state, with what the outputs and the integrator need.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Evaluation {
    /// Time derivative of the state.
    pub dx: State,
    /// −∂ω̇_i/∂ω_i ≥ 0 for each wheel, 1/s: the stiff wheel-spin modes.
    pub spin_stiffness: [f64; 4],
    /// The four tires.
    pub tires: [TireState; 4],
    /// Body-frame acceleration (u̇ − v·r, v̇ + u·r) of the centre of mass, m/s².
    pub acceleration: [f64; 2],
}

fn inverse2(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ]
}

impl Model {
    /// Derives the constants of the equations from (validated) parameters.
    pub(crate) fn new(p: &VehicleParameters) -> Self {
        let m = p.mass;
        let m_s = p.sprung_mass();
        let h = p.sprung_cg_height;
        let mh = m_s * h;
        let (l_f, l_r) = p.cg_to_axles();
        let (a, b) = (p.sprung_cg_to_front_axle, p.sprung_cg_to_rear_axle);
        let (tf, tr) = (0.5 * p.track_front, 0.5 * p.track_rear);
        Self {
            sprung_mass: m_s,
            yaw_inertia: p.yaw_inertia,
            gravity_moment: mh * GRAVITY,
            pitch_inverse: inverse2([[m, mh], [mh, p.pitch_inertia + mh * h]]),
            roll_inverse: inverse2([[m, -mh], [-mh, p.roll_inertia + mh * h]]),
            tire_x: [l_f, l_f, -l_r, -l_r],
            tire_y: [tf, -tf, tr, -tr],
            spring_x: [a, a, -b, -b],
            spring_y: [tf, -tf, tr, -tr],
            spring_rate: [
                p.spring_rate_front,
                p.spring_rate_front,
                p.spring_rate_rear,
                p.spring_rate_rear,
            ],
            damping_rate: [
                p.damping_rate_front,
                p.damping_rate_front,
                p.damping_rate_rear,
                p.damping_rate_rear,
            ],
            bar_rate: [
                p.anti_roll_stiffness_front / p.track_front.powi(2),
                p.anti_roll_stiffness_rear / p.track_rear.powi(2),
            ],
            unsprung_mass: [
                p.unsprung_mass_front,
                p.unsprung_mass_front,
                p.unsprung_mass_rear,
                p.unsprung_mass_rear,
            ],
            tire_vertical_stiffness: p.tire_vertical_stiffness,
            static_load: p.static_wheel_loads(),
            tires: [p.tire_coefficients(true), p.tire_coefficients(false)],
            wheel_radius: p.wheel_radius,
            wheel_inertia: p.wheel_inertia,
            half_drag: 0.5 * p.drag_coefficient,
            rolling_resistance: p.rolling_resistance,
        }
    }

    /// The right-hand side of the 14-DOF equations (see the module) at state `x`.
    #[inline]
    pub(crate) fn evaluate(&self, x: &State, input: &Inputs) -> Evaluation {
        self.evaluate_with::<true>(x, input)
    }

    /// The right-hand side alone, for the integrator's stages: `tires` is left at its
    /// default (saves an arctangent per wheel).
    #[inline]
    pub(crate) fn rates(&self, x: &State, input: &Inputs) -> Evaluation {
        self.evaluate_with::<false>(x, input)
    }

    #[inline(always)]
    fn evaluate_with<const TIRES: bool>(&self, x: &State, input: &Inputs) -> Evaluation {
        let (u, v, r) = (x[U], x[V], x[R]);
        let (phi, theta) = (x[ROLL], x[PITCH]);
        let mut dx = [0.0; N];
        let (sin_yaw, cos_yaw) = x[YAW].sin_cos();
        dx[X] = cos_yaw * u - sin_yaw * v;
        dx[Y] = sin_yaw * u + cos_yaw * v;
        dx[YAW] = r;

        // Suspension: ΔF_s,i = k·(z_u − z_b) + c·(ż_u − ż_b) is the change of the upward
        // force on the body from its static value; the bar adds ∓K/t²·(body roll − axle roll
        // difference) on the left/right corner.
        let mut spring = [0.0; 4];
        let mut body = [0.0; 4];
        for i in 0..4 {
            let zb = x[Z] + self.spring_y[i] * phi - self.spring_x[i] * theta;
            let zbd = x[ZD] + self.spring_y[i] * x[ROLL_RATE] - self.spring_x[i] * x[PITCH_RATE];
            body[i] = zb;
            spring[i] = self.spring_rate[i] * (x[HOP + i] - zb)
                + self.damping_rate[i] * (x[HOP_RATE + i] - zbd);
        }
        for axle in 0..2 {
            let (l, rt) = (2 * axle, 2 * axle + 1);
            let twist = (body[l] - body[rt]) - (x[HOP + l] - x[HOP + rt]);
            let f = self.bar_rate[axle] * twist;
            spring[l] -= f;
            spring[rt] += f;
        }

        let (sin_d, cos_d) = input.sin_cos_delta;
        let mut fx_sum = 0.0;
        let mut fy_sum = 0.0;
        let mut mz = 0.0;
        let mut heave_force = 0.0;
        let mut roll_moment = 0.0;
        let mut pitch_moment = 0.0;
        let mut spin_stiffness = [0.0; 4];
        let mut tires = [TireState::default(); 4];
        let rw = self.wheel_radius;
        for i in 0..4 {
            // Normal load from the tire's deflection; a lifted wheel carries nothing.
            let fz = (self.static_load[i] - self.tire_vertical_stiffness * x[HOP + i]).max(0.0);
            dx[HOP + i] = x[HOP_RATE + i];
            dx[HOP_RATE + i] = (fz - self.static_load[i] - spring[i]) / self.unsprung_mass[i];
            heave_force += spring[i];
            roll_moment += self.spring_y[i] * spring[i];
            pitch_moment += self.spring_x[i] * spring[i];

            // Contact-point velocity in the body frame, then in the wheel frame.
            let vxc = u - self.tire_y[i] * r;
            let vyc = v + self.tire_x[i] * r;
            let (s, c) = if i < 2 { (sin_d, cos_d) } else { (0.0, 1.0) };
            let vxw = c * vxc + s * vyc;
            let vyw = -s * vxc + c * vyc;
            let den = vxw.abs().max(SLIP_SPEED_FLOOR);
            let omega = x[SPIN + i];
            // κ = (R·ω − v_x)/|v_x|, tan α = −v_y/|v_x| (α > 0 pushes the car left).
            let kappa = (rw * omega - vxw) / den;
            let tan_alpha = -vyw / den;
            let f = tire::forces(&self.tires[i / 2], fz, kappa, tan_alpha);
            let fxb = c * f.longitudinal - s * f.lateral;
            let fyb = s * f.longitudinal + c * f.lateral;
            fx_sum += fxb;
            fy_sum += fyb;
            mz += self.tire_x[i] * fyb - self.tire_y[i] * fxb;

            // Brake and rolling resistance oppose the spin through a smooth sign
            // sgn ω ≈ ω/(|ω| + w), whose slope w/(|ω| + w)² joins the stiffness.
            let resist = input.brake[i] + self.rolling_resistance * fz * rw;
            let q = 1.0 / (omega.abs() + SPIN_SIGN_WIDTH);
            let sign = omega * q;
            let dsign = SPIN_SIGN_WIDTH * q * q;
            dx[SPIN + i] =
                (input.drive[i] - resist * sign - rw * f.longitudinal) / self.wheel_inertia;
            // −∂ω̇/∂ω = (R·∂F_x/∂κ·R/|v_x| + resist·∂sgn/∂ω)/I_w, kept ≥ 0 (past the force
            // peak the slope turns negative; the implicit step then just does not damp).
            spin_stiffness[i] = ((rw * rw * f.longitudinal_slope / den).max(0.0) + resist * dsign)
                / self.wheel_inertia;

            if TIRES {
                tires[i] = TireState {
                    slip_angle: tan_alpha.atan(),
                    slip_ratio: kappa,
                    longitudinal_force: f.longitudinal,
                    lateral_force: f.lateral,
                    normal_load: fz,
                };
            }
        }

        let drag = self.half_drag * u * u.abs();
        let gm = self.gravity_moment;
        // Longitudinal–pitch and lateral–roll pairs (see the module for the derivation).
        let p_rhs = [fx_sum - drag, gm * theta - pitch_moment];
        let ax = self.pitch_inverse[0][0] * p_rhs[0] + self.pitch_inverse[0][1] * p_rhs[1];
        let theta_dd = self.pitch_inverse[1][0] * p_rhs[0] + self.pitch_inverse[1][1] * p_rhs[1];
        let r_rhs = [fy_sum, gm * phi + roll_moment];
        let ay = self.roll_inverse[0][0] * r_rhs[0] + self.roll_inverse[0][1] * r_rhs[1];
        let phi_dd = self.roll_inverse[1][0] * r_rhs[0] + self.roll_inverse[1][1] * r_rhs[1];

        dx[U] = ax + v * r;
        dx[V] = ay - u * r;
        dx[R] = mz / self.yaw_inertia;
        dx[Z] = x[ZD];
        dx[ZD] = heave_force / self.sprung_mass;
        dx[ROLL] = x[ROLL_RATE];
        dx[ROLL_RATE] = phi_dd;
        dx[PITCH] = x[PITCH_RATE];
        dx[PITCH_RATE] = theta_dd;
        Evaluation {
            dx,
            spin_stiffness,
            tires,
            acceleration: [ax, ay],
        }
    }

    /// Effective rolling radius of the wheels, m.
    pub(crate) fn wheel_radius(&self) -> f64 {
        self.wheel_radius
    }
}
