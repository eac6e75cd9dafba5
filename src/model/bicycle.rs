//! The planar bicycle model behind the steering gain (paper eqs. 20–23, 34–44).
//!
//! Body frame: x forward, y left, δ counter-clockwise. The paper's eqs. 40–43 write the front
//! lateral force as C_f·(β_f − δ), which contradicts this frame (NOTES.md error 1). Here the
//! slip angle is α_f = δ − β_f and the lateral force F_f = C_f·α_f, so a left steer pushes the
//! car left. Tangential (drive/brake) tire forces are neglected, as the paper allows.
//!
//! With F_f = C_f(δ − β_f), F_r = −C_r·β_r and drag ½·c_d·u²:
//!   f_x = (−F_f sin δ − ½ c_d u²)/m,   f_y = (F_f cos δ + F_r)/m,
//!   g   = (l_f F_f cos δ − l_r F_r)/J,
//! and, with ∂F_f/∂δ = C_f (β_f does not depend on δ),
//!   ∂f_x/∂δ = −C_f (sin δ + (δ − β_f) cos δ)/m,
//!   ∂f_y/∂δ =  C_f (cos δ − (δ − β_f) sin δ)/m,
//!   ∂g/∂δ   =  C_f l_f (cos δ − (δ − β_f) sin δ)/J.

use super::types::{BicycleParameters, Vec2};

/// Longitudinal speed below which the slip angles use this speed instead, m/s: the linear
/// tire model of eqs. 37–40 has no meaning at standstill and atan(·/u) would blow up.
pub const MIN_SLIP_SPEED: f64 = 0.5;

/// The planar state Z of eq. 20 without the yaw angle, body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Longitudinal speed u = ẋ_v, m/s.
    pub u: f64,
    /// Lateral speed v = ẏ_v, m/s.
    pub v: f64,
    /// Yaw rate r = ψ̇, rad/s.
    pub r: f64,
}

/// The accelerations of the bicycle model: f (eq. 20) and g (eq. 21).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyAccelerations {
    /// Acceleration of the centre of mass in the body frame, (u̇ − v·r, v̇ + u·r), m/s².
    pub f: Vec2,
    /// Yaw acceleration ψ̈, rad/s².
    pub g: f64,
}

fn slip_speed(u: f64) -> f64 {
    u.max(MIN_SLIP_SPEED)
}

/// Front slip angle of the velocity, β_f = atan((v + l_f r)/u) (eq. 44), rad.
pub fn front_velocity_angle(p: &BicycleParameters, s: &BodyState) -> f64 {
    ((s.v + p.cg_to_front * s.r) / slip_speed(s.u)).atan()
}

/// Rear slip angle of the velocity, β_r = atan((v − l_r r)/u), rad.
pub fn rear_velocity_angle(p: &BicycleParameters, s: &BodyState) -> f64 {
    ((s.v - p.cg_to_rear * s.r) / slip_speed(s.u)).atan()
}

/// f(Z, δ) and g(Z, δ) (eqs. 20–21 with eqs. 34–40 as corrected in the module doc).
pub fn accelerations(p: &BicycleParameters, s: &BodyState, delta: f64) -> BodyAccelerations {
    let beta_f = front_velocity_angle(p, s);
    let beta_r = rear_velocity_angle(p, s);
    let f_front = p.front_cornering_stiffness * (delta - beta_f);
    let f_rear = -p.rear_cornering_stiffness * beta_r;
    let (sd, cd) = delta.sin_cos();
    let drag = 0.5 * p.drag_coefficient * s.u * s.u.abs();
    BodyAccelerations {
        f: Vec2::new(
            (-f_front * sd - drag) / p.mass,
            (f_front * cd + f_rear) / p.mass,
        ),
        g: (p.cg_to_front * f_front * cd - p.cg_to_rear * f_rear) / p.yaw_inertia,
    }
}

/// Acceleration h of the body point at `point_body` = (a_vp, b_vp), body frame (eq. 23):
/// h = f + (−a, −b)·r² + (−b, a)·g.
pub fn point_acceleration(
    p: &BicycleParameters,
    s: &BodyState,
    delta: f64,
    point_body: Vec2,
) -> Vec2 {
    let acc = accelerations(p, s, delta);
    acc.f - point_body * (s.r * s.r) + Vec2::new(-point_body.y, point_body.x) * acc.g
}

/// ∂h/∂δ of the body point at `point_body`, body frame (eqs. 33, 41–43 with the corrected
/// signs of the module doc): (∂f_x/∂δ − b ∂g/∂δ, ∂f_y/∂δ + a ∂g/∂δ).
pub fn point_acceleration_steering_derivative(
    p: &BicycleParameters,
    s: &BodyState,
    delta: f64,
    point_body: Vec2,
) -> Vec2 {
    let alpha = delta - front_velocity_angle(p, s);
    let (sd, cd) = delta.sin_cos();
    let c_f = p.front_cornering_stiffness;
    let lateral = cd - alpha * sd;
    let dfx = -c_f * (sd + alpha * cd) / p.mass;
    let dfy = c_f * lateral / p.mass;
    let dg = c_f * p.cg_to_front * lateral / p.yaw_inertia;
    Vec2::new(dfx - point_body.y * dg, dfy + point_body.x * dg)
}

/// The body point where ∂h_y/∂δ vanishes at δ = β_f: a_vp = −J/(m·l_f), m (NOTES.md,
/// "Singular gain").
pub fn singular_longitudinal_offset(p: &BicycleParameters) -> f64 {
    -p.yaw_inertia / (p.mass * p.cg_to_front)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn steering_derivative_matches_central_difference() {
        let p = BicycleParameters::sedan();
        let states = [
            BodyState {
                u: 20.0,
                v: 0.0,
                r: 0.0,
            },
            BodyState {
                u: 25.0,
                v: -0.7,
                r: 0.3,
            },
            BodyState {
                u: 8.0,
                v: 0.4,
                r: -0.5,
            },
        ];
        let points = [
            Vec2::new(2.2, 0.85),
            Vec2::new(-2.2, -0.85),
            Vec2::new(0.3, -0.2),
        ];
        let h = 1e-6;
        for s in &states {
            for &pt in &points {
                for &delta in &[0.0, 0.05, -0.3] {
                    let an = point_acceleration_steering_derivative(&p, s, delta, pt);
                    let fd = (point_acceleration(&p, s, delta + h, pt)
                        - point_acceleration(&p, s, delta - h, pt))
                        / (2.0 * h);
                    let scale = an.norm().max(1.0);
                    assert!((an - fd).norm() / scale < 1e-7, "{an:?} vs {fd:?}");
                }
            }
        }
    }

    #[test]
    fn left_steer_pushes_left_and_yaws_left() {
        let p = BicycleParameters::sedan();
        let s = BodyState {
            u: 20.0,
            v: 0.0,
            r: 0.0,
        };
        let a = accelerations(&p, &s, 0.02);
        assert!(a.f.y > 0.0 && a.g > 0.0);
        // Straight running: only drag.
        let a0 = accelerations(&p, &s, 0.0);
        assert_relative_eq!(
            a0.f.x,
            -0.5 * p.drag_coefficient * 400.0 / p.mass,
            max_relative = 1e-12
        );
        assert_eq!(a0.f.y, 0.0);
    }

    #[test]
    fn lateral_sensitivity_vanishes_at_the_singular_point() {
        let p = BicycleParameters::sedan();
        let s = BodyState {
            u: 20.0,
            v: 0.0,
            r: 0.0,
        };
        let a = singular_longitudinal_offset(&p);
        let d = point_acceleration_steering_derivative(&p, &s, 0.0, Vec2::new(a, 0.0));
        assert!(d.y.abs() < 1e-9, "{d:?}");
        let front = point_acceleration_steering_derivative(&p, &s, 0.0, Vec2::new(2.2, 0.0));
        assert!(front.y > 0.0);
    }
}
