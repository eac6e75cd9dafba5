//! Time integration of the 14-DOF equations.
//!
//! The default is ROS2, the two-stage Rosenbrock–W method of Verwer, Spee, Blom and
//! Hundsdorfer (SIAM J. Sci. Comput. 20, 1999), with γ = 1 + 1/√2:
//!
//! ```text
//! (I − γ·h·J)·k1 = f(y_n)
//! (I − γ·h·J)·k2 = f(y_n + h·k1) − 2·k1
//! y_n+1 = y_n + 3/2·h·k1 + 1/2·h·k2
//! ```
//!
//! It is second order for any matrix J (a W-method), and L-stable when J is the exact
//! Jacobian. J here is diagonal and acts on the four wheel slips only: the wheel-spin modes
//! (rate s = (R²·∂F_x/∂κ/|v_x| + …)/I_w, time constant 5 ms at 80 km/h and 1.3 ms at
//! 20 km/h for the sedan) are the only stiff ones. The linear solves are then four
//! divisions, and every other state sees Heun's method (k2 + 2·k1 = f(y_n + h·k1) there).
//! The wheel-hop modes (12 Hz, damping ratio 0.37) and the body modes are resolved
//! explicitly at steps of a few milliseconds.
//!
//! A partial J costs accuracy: the W-method's error terms in J·A do not cancel when J leaves
//! out the slips' coupling to the body. Measured on the 10 s step steer at 80 km/h, 5 ms,
//! J = −s on the slips gave 2.4 cm of position error against RK4 at 0.1 ms, J = 0 (Heun)
//! 1.8e-5 m. So J takes only the excess J_ii = −max(0, s − 1/h): zero (Heun, accurate)
//! wherever Heun resolves the mode (h·s ≤ 1, which holds above about 75 km/h at 5 ms), and
//! the stiff excess at low speed, where it keeps the step stable (the scalar stability
//! function stays below 1 in modulus for every h·s ≥ 0 with this choice).
//!
//! Classical RK4 is kept as the reference and for comparison: it needs four evaluations
//! per step and a step of about 1 ms or less at low speed to keep the wheel spin stable.
//!
//! Error of the default (ROS2, 5 ms) against the same run at 0.5 ms, and of RK4 at 1 ms, on
//! a 10 s manoeuvre are asserted in `tests/vehicle.rs` (`integrator_error_against_finer_step`)
//! and listed in the module documentation of [`super`].

use serde::{Deserialize, Serialize};

use super::dynamics::{Inputs, Model, N, SPIN, State, U};

/// The largest internal step of the default integrator, s.
pub const DEFAULT_MAX_STEP: f64 = 0.005;

/// γ of ROS2, 1 + 1/√2.
const GAMMA: f64 = 1.0 + std::f64::consts::FRAC_1_SQRT_2;

/// How [`super::Vehicle`] advances in time. `step(controls, dt)` splits `dt` into equal
/// internal steps no longer than `max_step`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "method", deny_unknown_fields)]
pub enum Integrator {
    /// ROS2 with the wheel spins implicit (see the module). The default, at 5 ms.
    Ros2 {
        /// Largest internal step, s.
        max_step: f64,
    },
    /// Classical fourth-order Runge–Kutta, fully explicit.
    Rk4 {
        /// Largest internal step, s.
        max_step: f64,
    },
}

impl Default for Integrator {
    fn default() -> Self {
        Self::Ros2 {
            max_step: DEFAULT_MAX_STEP,
        }
    }
}

impl Integrator {
    /// The largest internal step, s.
    pub fn max_step(&self) -> f64 {
        match *self {
            Self::Ros2 { max_step } | Self::Rk4 { max_step } => max_step,
        }
    }

    /// Number of equal internal steps for an interval `dt` (at least one).
    pub(crate) fn substeps(&self, dt: f64) -> usize {
        let n = (dt / self.max_step() - 1e-9).ceil();
        if n.is_finite() && n >= 1.0 {
            n as usize
        } else {
            1
        }
    }

    /// Advances `y` by one step `h` with the inputs held.
    #[inline]
    pub(crate) fn advance(&self, model: &Model, y: &mut State, input: &Inputs, h: f64) {
        match self {
            Self::Ros2 { .. } => ros2(model, y, input, h, model.wheel_radius()),
            Self::Rk4 { .. } => rk4(model, y, input, h),
        }
    }
}

/// One ROS2 step with the diagonal wheel-spin Jacobian, in slip coordinates.
///
/// The method runs on the variables z = (…, u, …, σ_i) with σ_i = R·ω_i − u, the slip
/// speed of wheel i, instead of ω_i (a linear change of variables, under which a W-method
/// is the same method with J transformed). The reason: in ω the stiff mode tracks a moving
/// target (ω follows u/R as the car speeds up or slows down), and a W-method whose J lacks
/// the ω–u coupling tracks it with the wrong lag: a free-rolling car then decelerated 2 %
/// too slowly at 5 ms, as if the wheels' inertia were larger. In σ the target (κ·u) is
/// nearly constant, and the diagonal J = −stiffness_i is the slip mode's own.
/// Stage rates convert as k_σ = R·k_ω − k_u and back as k_ω = (k_σ + k_u)/R.
#[inline]
fn ros2(model: &Model, y: &mut State, input: &Inputs, h: f64, radius: f64) {
    let e1 = model.rates(y, input);
    let mut k1 = e1.dx;
    // (I − γ·h·J)⁻¹ is the identity except on the four slips, where J_ii = −stiffness_i.
    let mut scale = [1.0; 4];
    let mut k1_slip = [0.0; 4];
    for i in 0..4 {
        // Only the part of the stiffness beyond what the explicit stage resolves (h·s > 1)
        // goes into J: see the module on why a partial J costs accuracy.
        let implicit = (h * e1.spin_stiffness[i] - 1.0).max(0.0);
        scale[i] = 1.0 / (1.0 + GAMMA * implicit);
        k1_slip[i] = (radius * k1[SPIN + i] - k1[U]) * scale[i];
        k1[SPIN + i] = (k1_slip[i] + k1[U]) / radius;
    }
    let mut y2 = *y;
    for j in 0..N {
        y2[j] += h * k1[j];
    }
    let f2 = model.rates(&y2, input).dx;
    let mut k2 = [0.0; N];
    for j in 0..N {
        k2[j] = f2[j] - 2.0 * k1[j];
    }
    for i in 0..4 {
        let slip = (radius * f2[SPIN + i] - f2[U] - 2.0 * k1_slip[i]) * scale[i];
        k2[SPIN + i] = (slip + k2[U]) / radius;
    }
    for j in 0..N {
        y[j] += h * (1.5 * k1[j] + 0.5 * k2[j]);
    }
}

/// One classical RK4 step.
#[inline]
fn rk4(model: &Model, y: &mut State, input: &Inputs, h: f64) {
    let k1 = model.rates(y, input).dx;
    let mut t = *y;
    for j in 0..N {
        t[j] = y[j] + 0.5 * h * k1[j];
    }
    let k2 = model.rates(&t, input).dx;
    for j in 0..N {
        t[j] = y[j] + 0.5 * h * k2[j];
    }
    let k3 = model.rates(&t, input).dx;
    for j in 0..N {
        t[j] = y[j] + h * k3[j];
    }
    let k4 = model.rates(&t, input).dx;
    for j in 0..N {
        y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
}
