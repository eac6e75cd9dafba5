//! A nonlinear single-track ("bicycle") plant: the prototype vehicle of NOTES.md.
//!
//! Planar, three degrees of freedom in the body frame (u, v, r) plus the world pose
//! (x, y, ψ). One tire per axle with a simplified magic formula
//! F_y = D·sin(C·atan(B·α)), D = μ·F_z, B chosen so that the slope at α = 0 equals the
//! axle's cornering stiffness; static normal loads (no load transfer); drag ½·c_d·u² and
//! rolling resistance. Integrated with classical RK4 at a fixed internal step.
//!
//! The equations are those of the paper's planar model (eqs. 20–21, 34–44) with the tire
//! force sign of NOTES.md error 1: F_y = C·(δ − β) for small slip, y to the left.

use serde::{Deserialize, Serialize};

use super::plant::{Controls, Kinematics, Plant, TireState};
use super::types::{BicycleParameters, SEDAN_LENGTH, SEDAN_WIDTH, Vec2};

/// Gravity, m/s².
const GRAVITY: f64 = 9.81;

/// Parameters of the [`SingleTrack`] plant. Every field has the sedan's value as default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SingleTrackParameters {
    /// Mass m, kg (default 1500).
    pub mass: f64,
    /// Yaw moment of inertia J, kg·m² (default 2500).
    pub yaw_inertia: f64,
    /// Centre of mass to front axle l_f, m (default 1.2).
    pub cg_to_front: f64,
    /// Centre of mass to rear axle l_r, m (default 1.4).
    pub cg_to_rear: f64,
    /// Front axle cornering stiffness, N/rad (default 120 000).
    pub front_cornering_stiffness: f64,
    /// Rear axle cornering stiffness, N/rad (default 135 000).
    pub rear_cornering_stiffness: f64,
    /// Tire–road friction coefficient μ (default 1.0).
    pub friction_coefficient: f64,
    /// Magic-formula shape factor C (default 1.3).
    pub shape_factor: f64,
    /// Aerodynamic drag coefficient c_d = ρ·C_d·A, kg/m (default 0.79; force ½·c_d·u²).
    pub drag_coefficient: f64,
    /// Rolling resistance coefficient (default 0.01; force coefficient × m·g).
    pub rolling_resistance: f64,
    /// Effective wheel radius turning torques into forces, m (default 0.31).
    pub wheel_radius: f64,
    /// Share of the brake torque on the front axle (default 0.6).
    pub brake_front_share: f64,
    /// Footprint length, m (default 4.4, the paper's sedan).
    pub length: f64,
    /// Footprint width, m (default 1.7, the paper's sedan).
    pub width: f64,
    /// Steering-wheel over road-wheel angle (default 16).
    pub steering_ratio: f64,
    /// Largest road-wheel angle magnitude, rad (default 0.6).
    pub max_road_wheel_angle: f64,
    /// Largest internal integration step, s (default 0.005).
    pub max_step: f64,
}

impl SingleTrackParameters {
    /// The NOTES.md prototype sedan (m 1500 kg, J 2500 kg·m², l_f 1.2 m, l_r 1.4 m,
    /// 120/135 kN/rad per axle, μ = 1).
    pub fn sedan() -> Self {
        let b = BicycleParameters::sedan();
        Self {
            mass: b.mass,
            yaw_inertia: b.yaw_inertia,
            cg_to_front: b.cg_to_front,
            cg_to_rear: b.cg_to_rear,
            front_cornering_stiffness: b.front_cornering_stiffness,
            rear_cornering_stiffness: b.rear_cornering_stiffness,
            friction_coefficient: 1.0,
            shape_factor: 1.3,
            drag_coefficient: b.drag_coefficient,
            rolling_resistance: 0.01,
            wheel_radius: 0.31,
            brake_front_share: 0.6,
            length: SEDAN_LENGTH,
            width: SEDAN_WIDTH,
            steering_ratio: b.steering_ratio,
            max_road_wheel_angle: b.max_road_wheel_angle,
            max_step: 0.005,
        }
    }

    /// Check that every parameter is physical; returns (field, message) pairs.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let positive = [
            ("mass", self.mass),
            ("yaw_inertia", self.yaw_inertia),
            ("cg_to_front", self.cg_to_front),
            ("cg_to_rear", self.cg_to_rear),
            ("front_cornering_stiffness", self.front_cornering_stiffness),
            ("rear_cornering_stiffness", self.rear_cornering_stiffness),
            ("friction_coefficient", self.friction_coefficient),
            ("shape_factor", self.shape_factor),
            ("wheel_radius", self.wheel_radius),
            ("length", self.length),
            ("width", self.width),
            ("steering_ratio", self.steering_ratio),
            ("max_road_wheel_angle", self.max_road_wheel_angle),
            ("max_step", self.max_step),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                out.push((name, format!("must be a positive number, got {value}")));
            }
        }
        for (name, value) in [
            ("drag_coefficient", self.drag_coefficient),
            ("rolling_resistance", self.rolling_resistance),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                out.push((name, format!("must be a non-negative number, got {value}")));
            }
        }
        if !(0.0..=1.0).contains(&self.brake_front_share) {
            out.push(("brake_front_share", "must be within [0, 1]".to_string()));
        }
        if !(self.shape_factor > 0.0 && self.shape_factor < 2.0) {
            out.push(("shape_factor", "must be within (0, 2)".to_string()));
        }
        out
    }

    /// The equivalent linear bicycle parameters (for the driver's gain, eqs. 34–44).
    pub fn bicycle(&self) -> BicycleParameters {
        BicycleParameters {
            mass: self.mass,
            yaw_inertia: self.yaw_inertia,
            cg_to_front: self.cg_to_front,
            cg_to_rear: self.cg_to_rear,
            front_cornering_stiffness: self.front_cornering_stiffness,
            rear_cornering_stiffness: self.rear_cornering_stiffness,
            drag_coefficient: self.drag_coefficient,
            steering_ratio: self.steering_ratio,
            max_road_wheel_angle: self.max_road_wheel_angle,
        }
    }

    /// Wheelbase l_f + l_r, m.
    pub fn wheelbase(&self) -> f64 {
        self.cg_to_front + self.cg_to_rear
    }

    /// Static axle loads (front, rear), N.
    pub fn axle_loads(&self) -> (f64, f64) {
        let w = self.mass * GRAVITY;
        let l = self.wheelbase();
        (w * self.cg_to_rear / l, w * self.cg_to_front / l)
    }

    /// Linear understeer gradient K = m/L·(l_r/C_f − l_f/C_r), rad/(m/s²).
    pub fn understeer_gradient(&self) -> f64 {
        self.mass / self.wheelbase()
            * (self.cg_to_rear / self.front_cornering_stiffness
                - self.cg_to_front / self.rear_cornering_stiffness)
    }

    /// Steady yaw rate of the linear single track at speed `u` and road-wheel angle `delta`:
    /// r = δ / (L/u + K·u), rad/s.
    pub fn linear_steady_yaw_rate(&self, u: f64, delta: f64) -> f64 {
        delta / (self.wheelbase() / u + self.understeer_gradient() * u)
    }
}

impl Default for SingleTrackParameters {
    fn default() -> Self {
        Self::sedan()
    }
}

/// State vector indices.
const X: usize = 0;
const Y: usize = 1;
const PSI: usize = 2;
const U: usize = 3;
const V: usize = 4;
const R: usize = 5;
type State = [f64; 6];

/// Forces of one evaluation of the right-hand side, for the tire report.
#[derive(Debug, Clone, Copy, Default)]
struct AxleForces {
    alpha_f: f64,
    alpha_r: f64,
    fy_f: f64,
    fy_r: f64,
    fx_f: f64,
    fx_r: f64,
}

/// What one set of controls fixes for every evaluation of a step: the road-wheel angle,
/// clamped to the vehicle's limit, with its sine and cosine (computed once a step rather
/// than at each of RK4's four evaluations).
#[derive(Debug, Clone, Copy)]
struct Steer {
    delta: f64,
    sin: f64,
    cos: f64,
}

/// One evaluation of the equations of motion at a state under some controls.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    /// The state's derivative.
    derivative: State,
    /// Body-frame accelerations (u̇ − v·r, v̇ + u·r) and ṙ.
    accelerations: [f64; 3],
    /// The axles' slip angles and forces.
    forces: AxleForces,
}

/// The nonlinear single-track plant.
#[derive(Debug, Clone)]
pub struct SingleTrack {
    params: SingleTrackParameters,
    state: State,
    last_controls: Controls,
    /// The equations at `state` under `last_controls`: what [`Plant::kinematics`] and
    /// [`Plant::tires`] report, evaluated once when either changes (as the 14-DOF keeps its
    /// `current`), where each query used to evaluate them again.
    current: Evaluation,
}

impl SingleTrack {
    /// A plant at `position` (centre of mass), heading `yaw`, driving straight at `speed` m/s.
    pub fn new(params: SingleTrackParameters, position: Vec2, yaw: f64, speed: f64) -> Self {
        let state = [position.x, position.y, yaw, speed, 0.0, 0.0];
        let last_controls = Controls::default();
        let mut car = Self {
            params,
            state,
            last_controls,
            current: Evaluation {
                derivative: [0.0; 6],
                accelerations: [0.0; 3],
                forces: AxleForces::default(),
            },
        };
        car.reevaluate();
        car
    }

    /// The same plant moving at body-frame velocity (`u`, `v`) with yaw rate `r` (rad/s):
    /// a measured state (an assessment starts from a snapshot, [`crate::model::assess`]).
    pub fn with_motion(mut self, u: f64, v: f64, r: f64) -> Self {
        self.state[U] = u;
        self.state[V] = v;
        self.state[R] = r;
        self.reevaluate();
        self
    }

    /// The same plant as if `controls` had been applied last (the accelerations
    /// [`Plant::kinematics`] reports are those under the last controls).
    pub fn with_controls(mut self, controls: Controls) -> Self {
        self.last_controls = controls;
        self.reevaluate();
        self
    }

    /// Evaluate the equations at the state under the last controls into `current`.
    fn reevaluate(&mut self) {
        let steer = self.steer(&self.last_controls);
        self.current = self.evaluate(&self.state, &self.last_controls, &steer);
    }

    /// The road-wheel angle `controls` command, within the vehicle's limit.
    fn steer(&self, controls: &Controls) -> Steer {
        let p = &self.params;
        let delta = controls
            .road_wheel_angle
            .clamp(-p.max_road_wheel_angle, p.max_road_wheel_angle);
        let (sin, cos) = delta.sin_cos();
        Steer { delta, sin, cos }
    }

    /// The parameters.
    pub fn parameters(&self) -> &SingleTrackParameters {
        &self.params
    }

    /// Magic-formula lateral force of one axle with normal load `fz` and stiffness `c`,
    /// with the peak reduced by a longitudinal force `fx` (friction ellipse).
    fn lateral_force(&self, alpha: f64, fz: f64, c: f64, fx: f64) -> f64 {
        let p = &self.params;
        let d_full = p.friction_coefficient * fz;
        // Friction ellipse: what longitudinal force uses is not available laterally; keep
        // at least 10% so the axle never loses all its lateral grip numerically.
        let d = (d_full * d_full - fx * fx)
            .max(0.01 * d_full * d_full)
            .sqrt();
        let shape = p.shape_factor;
        // Slope at α = 0 is B·C·D = c.
        let b = c / (shape * d);
        d * (shape * (b * alpha).atan()).sin()
    }

    fn forces(&self, s: &State, controls: &Controls, delta: f64) -> AxleForces {
        let p = &self.params;
        let u = s[U];
        // Below walking pace the slip angles are ill-defined; a floor keeps them finite.
        let u_eff = u.abs().max(1.0);
        let alpha_f = delta - (s[V] + p.cg_to_front * s[R]).atan2(u_eff);
        let alpha_r = -(s[V] - p.cg_to_rear * s[R]).atan2(u_eff);
        let (fz_f, fz_r) = p.axle_loads();
        let drive = controls.drive_torque.max(0.0) / p.wheel_radius;
        let brake = controls.brake_torque.max(0.0) / p.wheel_radius;
        // Brakes oppose motion and fade out below 0.1 m/s so the car does not reverse.
        let brake_sign = (u / 0.1).clamp(-1.0, 1.0);
        let fx_f = -brake * p.brake_front_share * brake_sign;
        let fx_r = drive - brake * (1.0 - p.brake_front_share) * brake_sign;
        let fx_f = fx_f.clamp(
            -p.friction_coefficient * fz_f,
            p.friction_coefficient * fz_f,
        );
        let fx_r = fx_r.clamp(
            -p.friction_coefficient * fz_r,
            p.friction_coefficient * fz_r,
        );
        AxleForces {
            alpha_f,
            alpha_r,
            fy_f: self.lateral_force(alpha_f, fz_f, p.front_cornering_stiffness, fx_f),
            fy_r: self.lateral_force(alpha_r, fz_r, p.rear_cornering_stiffness, fx_r),
            fx_f,
            fx_r,
        }
    }

    /// The state derivative, the body-frame accelerations (u̇ − v·r, v̇ + u·r) and ṙ, and
    /// the axles' forces at `s` under `controls` (`steer` their road-wheel angle).
    fn evaluate(&self, s: &State, controls: &Controls, steer: &Steer) -> Evaluation {
        let p = &self.params;
        let f = self.forces(s, controls, steer.delta);
        let (sd, cd) = (steer.sin, steer.cos);
        let u = s[U];
        let resist_sign = (u / 0.1).clamp(-1.0, 1.0);
        let resistance = (0.5 * p.drag_coefficient * u * u
            + p.rolling_resistance * p.mass * GRAVITY)
            * resist_sign;
        // Body frame: m·(u̇ − v·r) = ΣF_x, m·(v̇ + u·r) = ΣF_y, J·ṙ = l_f·F_y,f − l_r·F_y,r.
        let fx_total = f.fx_f * cd - f.fy_f * sd + f.fx_r - resistance;
        let fy_front = f.fx_f * sd + f.fy_f * cd;
        let fy_total = fy_front + f.fy_r;
        let ax_body = fx_total / p.mass;
        let ay_body = fy_total / p.mass;
        let r_dot = (p.cg_to_front * fy_front - p.cg_to_rear * f.fy_r) / p.yaw_inertia;
        let (sp, cp) = s[PSI].sin_cos();
        let mut d = [0.0; 6];
        d[X] = cp * u - sp * s[V];
        d[Y] = sp * u + cp * s[V];
        d[PSI] = s[R];
        d[U] = ax_body + s[V] * s[R];
        d[V] = ay_body - u * s[R];
        d[R] = r_dot;
        Evaluation {
            derivative: d,
            accelerations: [ax_body, ay_body, r_dot],
            forces: f,
        }
    }

    fn rk4(&self, s: &State, controls: &Controls, steer: &Steer, h: f64) -> State {
        let add = |a: &State, k: &State, w: f64| {
            let mut o = *a;
            for i in 0..6 {
                o[i] += w * k[i];
            }
            o
        };
        let d = |s: &State| self.evaluate(s, controls, steer).derivative;
        let k1 = d(s);
        let k2 = d(&add(s, &k1, 0.5 * h));
        let k3 = d(&add(s, &k2, 0.5 * h));
        let k4 = d(&add(s, &k3, h));
        let mut o = *s;
        for i in 0..6 {
            o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        o
    }
}

impl Plant for SingleTrack {
    fn step(&mut self, controls: &Controls, dt: f64) {
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        let n = (dt / self.params.max_step).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let steer = self.steer(controls);
        for _ in 0..n {
            self.state = self.rk4(&self.state, controls, &steer, h);
        }
        self.last_controls = *controls;
        self.current = self.evaluate(&self.state, controls, &steer);
    }

    fn kinematics(&self) -> Kinematics {
        let s = &self.state;
        let [ax_b, ay_b, r_dot] = self.current.accelerations;
        let (sp, cp) = s[PSI].sin_cos();
        Kinematics {
            position: Vec2::new(s[X], s[Y]),
            yaw: s[PSI],
            velocity: Vec2::new(cp * s[U] - sp * s[V], sp * s[U] + cp * s[V]),
            acceleration: Vec2::new(cp * ax_b - sp * ay_b, sp * ax_b + cp * ay_b),
            yaw_rate: s[R],
            yaw_acceleration: r_dot,
        }
    }

    /// The axle's slip angle on both tires of the axle, and half the axle's forces and load
    /// on each, so that the four tires sum to the axle totals.
    fn tires(&self) -> [TireState; 4] {
        let f = self.current.forces;
        let (fz_f, fz_r) = self.params.axle_loads();
        let front = TireState {
            slip_angle: f.alpha_f,
            slip_ratio: 0.0,
            longitudinal_force: 0.5 * f.fx_f,
            lateral_force: 0.5 * f.fy_f,
            normal_load: 0.5 * fz_f,
        };
        let rear = TireState {
            slip_angle: f.alpha_r,
            slip_ratio: 0.0,
            longitudinal_force: 0.5 * f.fx_r,
            lateral_force: 0.5 * f.fy_r,
            normal_load: 0.5 * fz_r,
        };
        [front, front, rear, rear]
    }

    fn bicycle_parameters(&self) -> BicycleParameters {
        self.params.bicycle()
    }

    fn footprint(&self) -> (f64, f64) {
        (self.params.length, self.params.width)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_slip_slope_equals_cornering_stiffness() {
        let p = SingleTrackParameters::sedan();
        let car = SingleTrack::new(p, Vec2::zeros(), 0.0, 20.0);
        let (fz_f, _) = p.axle_loads();
        let a = 1e-6;
        let slope = car.lateral_force(a, fz_f, p.front_cornering_stiffness, 0.0) / a;
        assert!((slope / p.front_cornering_stiffness - 1.0).abs() < 1e-6);
    }

    #[test]
    fn straight_run_stays_straight_and_slows_by_resistance() {
        let p = SingleTrackParameters::sedan();
        let mut car = SingleTrack::new(p, Vec2::new(1.0, 2.0), 0.3, 25.0);
        for _ in 0..100 {
            car.step(&Controls::default(), 0.01);
        }
        let k = car.kinematics();
        // Heading unchanged, motion along the heading, speed lost to drag and rolling.
        assert!((k.yaw - 0.3).abs() < 1e-12);
        assert!(k.yaw_rate.abs() < 1e-12);
        let lateral = -k.velocity.x * 0.3f64.sin() + k.velocity.y * 0.3f64.cos();
        assert!(lateral.abs() < 1e-9);
        let decel = 0.5 * p.drag_coefficient * 625.0 / p.mass + p.rolling_resistance * GRAVITY;
        let expected = 25.0 - decel * 1.0;
        assert!((k.longitudinal_speed() - expected).abs() < 0.01);
    }

    /// Drive `car` through `seconds` of a manoeuvre sampled at the driver's 24 Hz (the
    /// control held between samples, as in the closed loop) with collision-check chunks of
    /// ≤ 5 ms: the plant is stepped as [`crate::model::scenario`] steps it.
    fn drive(mut car: SingleTrack, seconds: f64, controls: impl Fn(f64) -> Controls) -> State {
        let ts: f64 = 1.0 / 24.0;
        let chunks = (ts / 0.005_f64).ceil() as usize;
        let h = ts / chunks as f64;
        let steps = (seconds / ts).round() as usize;
        for i in 0..steps {
            let c = controls(i as f64 * ts);
            for _ in 0..chunks {
                car.step(&c, h);
            }
        }
        car.state
    }

    /// The default internal step against a 20× finer one, in the manoeuvres an assessment
    /// and the scenarios drive: a steering sine near the friction limit at 90 km/h, and a
    /// full brake with steering from 30 km/h to a stop (the slip-angle floor of 1 m/s and
    /// the brake's fade below 0.1 m/s are the stiffest parts of the model). RK4's error
    /// falls as h⁴, so the default's error is the whole difference.
    #[test]
    fn the_default_step_converges_on_hard_manoeuvres() {
        let fine = SingleTrackParameters {
            max_step: SingleTrackParameters::sedan().max_step / 20.0,
            ..SingleTrackParameters::sedan()
        };
        let sine = |t: f64| Controls {
            road_wheel_angle: 0.08 * (std::f64::consts::TAU * 0.5 * t).sin(),
            ..Controls::default()
        };
        let brake = |t: f64| Controls {
            road_wheel_angle: 0.15 * (t / 2.0).min(1.0),
            brake_torque: 4500.0,
            ..Controls::default()
        };
        for (name, speed, seconds, controls) in [
            (
                "sine at 25 m/s",
                25.0,
                4.0,
                &sine as &dyn Fn(f64) -> Controls,
            ),
            ("brake from 8.3 m/s", 8.3, 4.0, &brake),
        ] {
            let run = |p: SingleTrackParameters| {
                drive(
                    SingleTrack::new(p, Vec2::zeros(), 0.0, speed),
                    seconds,
                    controls,
                )
            };
            let (a, b) = (run(SingleTrackParameters::sedan()), run(fine));
            let position = (a[X] - b[X]).hypot(a[Y] - b[Y]);
            let yaw = (a[PSI] - b[PSI]).abs();
            let speed = (a[U] - b[U]).abs() + (a[V] - b[V]).abs();
            eprintln!(
                "{name}: position {position:.3e} m, yaw {yaw:.3e} rad, speed {speed:.3e} m/s, final u {:.3}",
                b[U]
            );
            assert!(position < 1e-4, "{name}: position off by {position} m");
            assert!(yaw < 1e-5, "{name}: yaw off by {yaw} rad");
        }
    }
}
