//! Road-edge preview (issue 12; not in the paper): where the ego's front vertices will be
//! T_p seconds ahead on its predicted path.
//!
//! The paper's §2 driver judges a road edge only at the ego's own vertices; with the
//! perpendicular edge model (NOTES.md, "Road edges") that is a time to lane crossing, which
//! on entering a curve grows with the heading error already built up and comes too late for
//! a driver with a threshold TD_min (docs/fidelity.md, §4.3). The paper's drivers "see the
//! road edges several seconds before turning" (§4.3). A human driver with preview time T_p
//! also judges the edge at the two front vertices carried T_p ahead.
//!
//! # The predicted path
//! The prediction holds the body-frame velocity (u, v) and the yaw rate r for T_p: the
//! rigid motion of constant twist, in which the centre of mass runs on a circle of
//! curvature r/|v| (the yaw rate over the speed) and every body point rotates by φ = r·T_p
//! about the instantaneous centre of rotation. In the current body frame the centre of mass
//! moves to
//!   c(T_p) = ∫₀^{T_p} Rot(r·s)·(u, v) ds = (u·S − v·K, u·K + v·S),
//!   S = sin φ / r,  K = (1 − cos φ)/r  (S → T_p, K → r·T_p²/2 as r → 0),
//! and the body point q = (a_vp, b_vp) to c(T_p) + Rot(φ)·q. For r = 0 this is q + T_p·(u, v):
//! the vertex carried u·T_p straight ahead (and v·T_p sideways).
//!
//! # The preview point as a body-fixed point
//! The preview point q_p = c(T_p) + Rot(φ)·q is then treated as a point of the ego's body at
//! that body offset, now: its velocity and acceleration are the rigid body's at q_p
//! (eq. 19: v_P = v + r × q_p, a_P = a + ṙ × q_p − r²·q_p), and its ∂h/∂δ is eq. 33 with the
//! lever arm (a_vp, b_vp) = q_p (the prediction depends on the state (u, v, r), not on δ, so
//! ∂q_p/∂δ = 0 and ∂h/∂δ at q_p is the bicycle model's at that fixed offset). Its collision
//! point on the edge is the sliding perpendicular foot, exactly as for the vertices. The
//! preview point lies u·T_p ahead, so its lever arm makes ∂h/∂δ grow with the yaw term
//! a_vp·∂g/∂δ: a steering change moves the preview point sideways through the yaw it makes,
//! which is how a driver looking ahead steers.
//!
//! With T_p = 0 no preview candidate is formed (not a duplicate of the vertex): the answer is
//! the §2 driver's bit for bit.

use super::bicycle::BodyState;
use super::types::Vec2;

/// Below this |φ| = |r·T_p| the series of sin φ/φ and (1 − cos φ)/φ are used, rad.
const SMALL_ANGLE: f64 = 1e-4;

/// (S, K) = (sin φ / r, (1 − cos φ)/r) with φ = r·t, continuous at r = 0 (S = t, K = 0).
fn arc_factors(r: f64, t: f64) -> (f64, f64) {
    let phi = r * t;
    if phi.abs() < SMALL_ANGLE {
        // sin φ/φ = 1 − φ²/6 + …, (1 − cos φ)/φ = φ/2 − φ³/24 + …
        let p2 = phi * phi;
        (t * (1.0 - p2 / 6.0), t * phi * (0.5 - p2 / 24.0))
    } else {
        (phi.sin() / r, (1.0 - phi.cos()) / r)
    }
}

/// The body point `point_body` after `preview_time` seconds of the constant-twist motion of
/// `body`, in the current body frame (module doc): c(T_p) + Rot(r·T_p)·q, m.
pub fn predicted_body_point(body: &BodyState, point_body: Vec2, preview_time: f64) -> Vec2 {
    let [p] = predicted_body_points(body, [point_body], preview_time);
    p
}

/// [`predicted_body_point`] of several body points of the same motion, its trigonometry
/// (c(T_p) and Rot(φ)) taken once for all of them; each point bit for bit the one
/// [`predicted_body_point`] gives.
pub fn predicted_body_points<const N: usize>(
    body: &BodyState,
    points_body: [Vec2; N],
    preview_time: f64,
) -> [Vec2; N] {
    let (s, k) = arc_factors(body.r, preview_time);
    let centre = Vec2::new(body.u * s - body.v * k, body.u * k + body.v * s);
    let (sin_phi, cos_phi) = (body.r * preview_time).sin_cos();
    points_body.map(|q| {
        let rotated = Vec2::new(q.x * cos_phi - q.y * sin_phi, q.x * sin_phi + q.y * cos_phi);
        centre + rotated
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form against a fine explicit integration of the constant-twist motion.
    #[test]
    fn prediction_matches_integrated_constant_twist_motion() {
        let cases = [
            (16.7, -0.3, 0.49, 1.0),
            (10.0, 0.2, -0.8, 1.5),
            (25.0, 0.0, 0.0, 0.7),
            (20.0, 0.1, 1e-7, 2.0),
        ];
        let q = Vec2::new(2.2, 0.85);
        for (u, v, r, t) in cases {
            let body = BodyState { u, v, r };
            let n = 200_000;
            let h = t / n as f64;
            // Midpoint rule on the heading: position of the centre in the initial frame.
            let mut c = Vec2::zeros();
            for i in 0..n {
                let psi = r * (i as f64 + 0.5) * h;
                let (s, co) = psi.sin_cos();
                c += Vec2::new(u * co - v * s, u * s + v * co) * h;
            }
            let (s, co) = (r * t).sin_cos();
            let expect = c + Vec2::new(q.x * co - q.y * s, q.x * s + q.y * co);
            let got = predicted_body_point(&body, q, t);
            assert!((got - expect).norm() < 1e-8, "{got:?} vs {expect:?}");
        }
    }

    #[test]
    fn straight_running_carries_the_point_ahead_and_circles_keep_their_radius() {
        let q = Vec2::new(2.2, -0.85);
        let body = BodyState {
            u: 20.0,
            v: 0.0,
            r: 0.0,
        };
        let p = predicted_body_point(&body, q, 1.0);
        assert!((p - Vec2::new(22.2, -0.85)).norm() < 1e-12);
        // On a circle about the instantaneous centre (0, u/r) every point keeps its radius.
        let body = BodyState {
            u: 16.0,
            v: 0.0,
            r: 0.5,
        };
        let icr = Vec2::new(0.0, body.u / body.r);
        let p = predicted_body_point(&body, q, 1.3);
        assert!(((p - icr).norm() - (q - icr).norm()).abs() < 1e-9);
        // Mirror y → −y (v, r, b flip) mirrors the prediction.
        let m = BodyState {
            u: 16.0,
            v: 0.0,
            r: -0.5,
        };
        let pm = predicted_body_point(&m, Vec2::new(q.x, -q.y), 1.3);
        assert!((pm - Vec2::new(p.x, -p.y)).norm() < 1e-12);
        // Zero preview: the point itself.
        assert_eq!(predicted_body_point(&body, q, 0.0), q);
    }

    #[test]
    fn small_angle_series_is_continuous_with_the_closed_form() {
        let t = 1.0;
        for r in [0.99e-4, 1.01e-4, -0.99e-4, -1.01e-4] {
            let (s, k) = arc_factors(r, t);
            let phi: f64 = r * t;
            assert!((s - phi.sin() / r).abs() < 1e-12);
            assert!((k - (1.0 - phi.cos()) / r).abs() < 1e-10);
        }
    }

    // ------------------------------------------------------------ in the snapshot model

    use crate::model::snapshot::{EdgeCandidate, EgoState, RoadEdge, Snapshot, evaluate};
    use crate::model::types::{
        BicycleParameters, DriverParameters, RoadEdgeMethod, SEDAN_LENGTH, SEDAN_WIDTH, Side,
    };

    /// The right (outer) edge of a left turn: straight at y = −4 to x = 10, then an arc of
    /// radius 38 about (10, 34) through 60°.
    fn outer_edge() -> RoadEdge {
        let mut points = vec![Vec2::new(-50.0, -4.0)];
        for i in 0..=120 {
            let a = (i as f64 * 0.5).to_radians();
            points.push(Vec2::new(10.0 + 38.0 * a.sin(), 34.0 - 38.0 * a.cos()));
        }
        RoadEdge {
            id: "outer".into(),
            points,
            side: Some(Side::Right),
        }
    }

    /// The ego on the straight, at 60 km/h, accelerations from the bicycle model.
    fn scene(preview_time: f64, steering_angle: f64) -> Snapshot {
        Snapshot {
            ego: EgoState {
                position: Vec2::zeros(),
                yaw: 0.0,
                velocity: Vec2::new(16.7, -0.2),
                acceleration: None,
                yaw_rate: 0.05,
                yaw_acceleration: None,
                steering_angle,
                length: SEDAN_LENGTH,
                width: SEDAN_WIDTH,
                vehicle: BicycleParameters::sedan(),
            },
            obstacles: Vec::new(),
            road_edges: vec![outer_edge()],
            driver: DriverParameters {
                preview_time,
                ..DriverParameters::ideal()
            },
            sample_time: 1.0 / 24.0,
            road_edge_method: RoadEdgeMethod::Perpendicular,
        }
    }

    fn mirror(s: &Snapshot) -> Snapshot {
        let m = |p: Vec2| Vec2::new(p.x, -p.y);
        let mut out = s.clone();
        let e = &mut out.ego;
        e.position = m(e.position);
        e.yaw = -e.yaw;
        e.velocity = m(e.velocity);
        e.yaw_rate = -e.yaw_rate;
        e.steering_angle = -e.steering_angle;
        for r in &mut out.road_edges {
            r.points.iter_mut().for_each(|p| *p = m(*p));
            r.side = Some(Side::Left);
        }
        out
    }

    /// Before the arc the vertices run parallel to the straight edge (no demand); the
    /// preview point, 1 s ahead, is over the arc and asks to steer left.
    #[test]
    fn the_preview_point_sees_the_turn_before_the_vertices_do() {
        let without = evaluate(&scene(0.0, 0.0));
        let o = &without.objects[0];
        assert_ne!(o.edge_candidate, Some(EdgeCandidate::Preview));
        let with = evaluate(&scene(1.0, 0.0));
        let p = &with.objects[0];
        assert_eq!(p.edge_candidate, Some(EdgeCandidate::Preview), "{p:?}");
        assert!(p.demand > o.demand + 0.2, "{p:?} vs {o:?}");
        assert!(with.steering_change > 0.0, "steers left: {with:?}");
        // The collision point's ego end is the predicted front-right vertex, ≈ 16.7 m ahead.
        let cp = p.collision_point.expect("a point");
        assert!((cp.ego.x - 18.9).abs() < 0.3, "{cp:?}");
    }

    /// dC/dδ = (∂h/∂δ·R)/(Ṙ·R) = 1/K_s at the preview point's body offset (eqs. 11, 25,
    /// 31, 33): a central difference of the capability over δ, accelerations from the
    /// bicycle model.
    #[test]
    fn preview_gain_is_the_inverse_steering_derivative_of_capability() {
        let delta = 0.02;
        let h = 1e-6;
        let at = |d: f64| evaluate(&scene(1.0, d)).objects[0].clone();
        let o = at(delta);
        assert_eq!(o.edge_candidate, Some(EdgeCandidate::Preview));
        let k = o.gain.expect("regular gain");
        let (cp, cm) = (at(delta + h), at(delta - h));
        assert_eq!(cp.collision_point, o.collision_point);
        let dc = (cp.capability - cm.capability) / (2.0 * h);
        assert!(
            (dc * k - 1.0).abs() < 1e-6,
            "dC/dδ {dc} vs 1/K_s {}",
            1.0 / k
        );
        // The lever arm is the preview point's: the derivative there differs from the
        // front vertex's (the yaw term a_vp·∂g/∂δ grows with a_vp).
        let v0 = evaluate(&scene(0.0, delta)).objects[0].clone();
        assert!(v0.gain.is_none_or(|g| (g - k).abs() > 1e-3 * k.abs()));
    }

    #[test]
    fn mirrored_scene_steers_the_other_way() {
        for t in [0.8, 1.0, 1.5] {
            let s = scene(t, 0.01);
            let (a, b) = (evaluate(&s), evaluate(&mirror(&s)));
            assert!(a.steering_change > 0.0);
            assert!(
                (a.steering_change + b.steering_change).abs() < 1e-9 * a.steering_change.abs(),
                "{t}: {} vs {}",
                a.steering_change,
                b.steering_change
            );
            assert_eq!(a.objects[0].edge_candidate, b.objects[0].edge_candidate);
            assert!((a.objects[0].demand - b.objects[0].demand).abs() < 1e-9);
        }
    }

    /// T_p = 0 forms no preview candidate; a vanishing T_p puts the preview points on the
    /// front vertices, so the answer is continuous in T_p at 0.
    #[test]
    fn zero_preview_is_the_paper_driver_and_the_limit_is_continuous() {
        let zero = evaluate(&scene(0.0, 0.01));
        let ideal = evaluate(&Snapshot {
            driver: DriverParameters::ideal(),
            ..scene(0.0, 0.01)
        });
        assert_eq!(zero, ideal);
        let tiny = evaluate(&scene(1e-9, 0.01));
        assert!((tiny.steering_change - zero.steering_change).abs() < 1e-7);
        assert!((tiny.objects[0].demand - zero.objects[0].demand).abs() < 1e-6);
        // The literal rays take no preview.
        let mut rays = scene(1.0, 0.01);
        rays.road_edge_method = RoadEdgeMethod::Rays;
        let r = evaluate(&rays);
        assert_ne!(r.objects[0].edge_candidate, Some(EdgeCandidate::Preview));
    }
}
