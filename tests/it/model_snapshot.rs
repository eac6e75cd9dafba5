//! The snapshot model (paper §2) against closed-form cases, symmetries, finite differences
//! and parry's time of impact.

use approx::assert_relative_eq;
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query::{self, ShapeCastOptions};
use parry2d_f64::shape::Cuboid;
use proptest::prelude::*;
use tdsteer::model::snapshot::{
    EgoState, Evaluation, ObjectEvaluation, ObstacleState, RoadEdge, Snapshot, evaluate,
};
use tdsteer::model::types::{
    BicycleParameters, DriverParameters, ObjectKind, RoadEdgeMethod, SEDAN_LENGTH, SEDAN_WIDTH,
    Side, Vec2,
};

fn v(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// The sedan at the origin heading +x at `speed`, with zero acceleration given.
fn ego(speed: f64) -> EgoState {
    EgoState {
        position: Vec2::zeros(),
        yaw: 0.0,
        velocity: v(speed, 0.0),
        acceleration: Some(Vec2::zeros()),
        yaw_rate: 0.0,
        yaw_acceleration: Some(0.0),
        steering_angle: 0.0,
        length: SEDAN_LENGTH,
        width: SEDAN_WIDTH,
        vehicle: BicycleParameters::sedan(),
    }
}

fn obstacle(id: &str, position: Vec2, velocity: Vec2) -> ObstacleState {
    ObstacleState {
        id: id.to_owned(),
        position,
        yaw: 0.0,
        velocity,
        acceleration: Vec2::zeros(),
        yaw_rate: 0.0,
        yaw_acceleration: 0.0,
        length: 3.6,
        width: 1.6,
    }
}

fn snapshot(ego: EgoState, obstacles: Vec<ObstacleState>, road_edges: Vec<RoadEdge>) -> Snapshot {
    Snapshot {
        ego,
        obstacles,
        road_edges,
        driver: DriverParameters::ideal(),
        sample_time: 1.0 / 24.0,
        road_edge_method: RoadEdgeMethod::Perpendicular,
    }
}

fn only(e: &Evaluation) -> &ObjectEvaluation {
    assert_eq!(e.objects.len(), 1);
    &e.objects[0]
}

/// Obstacle centre 30 m ahead: its rear (28.2 m) is 26 m from the ego's front (2.2 m).
#[test]
fn stationary_obstacle_ahead_has_the_closed_form_demand() {
    let e = evaluate(&snapshot(
        ego(20.0),
        vec![obstacle("car", v(30.0, 0.0), Vec2::zeros())],
        vec![],
    ));
    let o = only(&e);
    assert_eq!(o.kind, ObjectKind::Obstacle);
    assert_relative_eq!(o.demand, 1.0 / 1.3, max_relative = 1e-12);
    assert_eq!(o.capability, 0.0);
    assert_relative_eq!(o.task_difficulty, o.demand, max_relative = 1e-12);
    assert_relative_eq!(o.ttc.expect("closing"), 1.3, max_relative = 1e-12);
    assert!(o.tta.is_none());
    assert_relative_eq!(o.distance, 26.0, max_relative = 1e-12);
    assert_relative_eq!(o.closing_speed, 20.0, max_relative = 1e-12);
    let cp = o.collision_point.expect("collision point");
    // Parallel edges in contact: the middle of the 1.6 m overlap, on the centreline.
    assert_relative_eq!(cp.ego.x, 2.2, epsilon = 1e-12);
    assert!(cp.ego.y.abs() < 1e-12);
    assert_relative_eq!(cp.target.x, 28.2, epsilon = 1e-12);
    // Head-on, straight: steering does not move the point along R to first order.
    assert!(o.gain.is_none());
    assert_eq!(e.steering_change, 0.0);
}

#[test]
fn braking_gives_the_closed_form_time_to_avoidance() {
    let mut braking = ego(20.0);
    braking.acceleration = Some(v(-5.0, 0.0));
    let e = evaluate(&snapshot(
        braking,
        vec![obstacle("car", v(30.0, 0.0), Vec2::zeros())],
        vec![],
    ));
    let o = only(&e);
    // TTA = −Ṡ/S̈ = 20/5 s.
    assert_relative_eq!(o.tta.expect("decelerating"), 4.0, max_relative = 1e-12);
    assert_relative_eq!(o.capability, 0.25, max_relative = 1e-12);
    assert_relative_eq!(o.task_difficulty, 1.0 / 1.3 - 0.25, max_relative = 1e-12);
}

#[test]
fn obstacle_moving_away_has_no_demand_and_no_steering() {
    let e = evaluate(&snapshot(
        ego(20.0),
        vec![obstacle("car", v(30.0, -0.4), v(25.0, 0.0))],
        vec![],
    ));
    let o = only(&e);
    assert_eq!(o.demand, 0.0);
    assert_eq!(o.capability, 0.0);
    assert!(o.collision_point.is_none() && o.gain.is_none() && o.ttc.is_none());
    assert_relative_eq!(o.distance, 26.0, max_relative = 1e-9);
    assert_eq!(o.closing_speed, 0.0);
    assert_eq!(e.steering_change, 0.0);
    assert_eq!(e.steering_angle, 0.0);
    assert!(e.most_demanding_left.is_none() && e.most_demanding_right.is_none());
}

#[test]
fn obstacle_closing_from_the_right_steers_left() {
    for acceleration in [Some(Vec2::zeros()), None] {
        let mut ego = ego(20.0);
        ego.acceleration = acceleration;
        ego.yaw_acceleration = acceleration.map(|_| 0.0);
        let e = evaluate(&snapshot(
            ego,
            vec![obstacle("right", v(0.5, -3.0), v(20.0, 2.0))],
            vec![],
        ));
        let o = only(&e);
        assert_eq!(o.side, Side::Right);
        // Ego's right side y = −0.85, obstacle's left side y = −2.2, closing at 2 m/s.
        assert_relative_eq!(o.distance, 1.35, max_relative = 1e-9);
        assert_relative_eq!(o.demand, 2.0 / 1.35, max_relative = 1e-9);
        assert!(o.gain.expect("regular gain") > 0.0);
        assert!(o.steering_change > 0.0, "{o:?}");
        assert!(e.steering_change > 0.0 && e.steering_angle > 0.0);
        assert_eq!(e.most_demanding_right.as_deref(), Some("right"));
        assert!(e.most_demanding_left.is_none());
    }
}

fn straight_edge(y: f64) -> RoadEdge {
    RoadEdge {
        id: "edge".to_owned(),
        points: vec![v(-100.0, y), v(50.0, y), v(300.0, y)],
        side: None,
    }
}

/// Heading 3° toward a left edge 3 m away: the perpendicular foot steers right; the paper's
/// literal rays meet the edge far ahead, the yaw term dominates eq. 33 and the gain steers
/// left, into the edge (NOTES.md, "Road edges").
#[test]
fn shallow_approach_to_a_left_edge_steers_right_only_with_the_perpendicular_method() {
    let angle = 3f64.to_radians();
    let mut ego = ego(20.0);
    ego.yaw = angle;
    ego.velocity = v(20.0 * angle.cos(), 20.0 * angle.sin());
    let mut s = snapshot(ego, vec![], vec![straight_edge(3.0)]);

    let perp = evaluate(&s);
    let o = only(&perp);
    assert_eq!(o.side, Side::Left);
    assert_eq!(o.kind, ObjectKind::RoadEdge);
    let fl = perp.objects[0].collision_point.expect("point").ego;
    assert!(fl.x > 2.0 && fl.y > 0.9, "front-left vertex: {fl:?}");
    // Lateral time to crossing: D = v_n / S.
    assert_relative_eq!(
        o.demand,
        20.0 * angle.sin() / (3.0 - fl.y),
        max_relative = 1e-9
    );
    assert!(
        o.steering_change < 0.0 && perp.steering_change < 0.0,
        "{o:?}"
    );
    assert_eq!(perp.most_demanding_left.as_deref(), Some("edge"));

    s.road_edge_method = RoadEdgeMethod::Rays;
    let rays = evaluate(&s);
    let r = only(&rays);
    assert!(r.demand > 0.0);
    assert!(r.distance > 30.0, "the ray meets the edge far ahead: {r:?}");
    assert!(r.gain.expect("regular gain") > 0.0, "wrong-way gain: {r:?}");
    // A left object's request to steer left is dropped: the rays method does not avoid.
    assert_eq!(rays.steering_change, 0.0);
}

/// Left edge on a right-hand circle (centre (0, −34), radius 37), the car parallel to it,
/// drifting left at 0.5 m/s and accelerating right at 15 m/s². The foot slides along the edge,
/// so R = S·n̂, Ṙ = −v_n·n̂ and R̈·R = −S(a·n̂ + v_t²κ) with κ = 1/37 toward the centre, on the
/// car's side; by eq. 11 C = −(a·n̂ + v_t²κ)/v_n. A straight edge parallel to the car ties the
/// front and rear left corners: the middle of the side, and C = −a·n̂/v_n = 15/0.5.
#[test]
fn curved_edge_adds_the_centripetal_term() {
    let (radius, centre) = (37.0, v(0.0, -34.0));
    let points: Vec<Vec2> = (-40..=40)
        .rev()
        .map(|k| {
            let a = std::f64::consts::FRAC_PI_2 + f64::from(k).to_radians() * 0.5;
            centre + v(a.cos(), a.sin()) * radius
        })
        .collect();
    let mut ego = ego(20.0);
    ego.velocity = v(20.0, 0.5);
    let a = v(0.0, -15.0);
    ego.acceleration = Some(a);
    let curved = RoadEdge {
        id: "outer".to_owned(),
        points,
        side: None,
    };
    let e = evaluate(&snapshot(ego.clone(), vec![], vec![curved]));
    let o = only(&e);
    assert_eq!(o.side, Side::Left);
    let cp = o.collision_point.expect("approaching");
    // The chord's sagitta for 0.5° steps is 37·(1 − cos 0.25°) ≈ 3.5e-4 m.
    assert!(((cp.target - centre).norm() - radius).abs() < 4e-4);
    let n = (cp.target - cp.ego) / o.distance;
    let (v_n, v_t) = (ego.velocity.dot(&n), ego.velocity.dot(&v(n.y, -n.x)));
    assert_relative_eq!(o.demand, v_n / o.distance, max_relative = 1e-9);
    let expected = -(a.dot(&n) + v_t * v_t / radius) / v_n;
    assert_relative_eq!(o.capability, expected, max_relative = 2e-3);

    let e = evaluate(&snapshot(ego, vec![], vec![straight_edge(3.0)]));
    let o = only(&e);
    let cp = o.collision_point.expect("approaching");
    assert!(
        cp.ego.x.abs() < 1e-9 && (cp.ego.y - 0.85).abs() < 1e-12,
        "{cp:?}"
    );
    assert_relative_eq!(o.capability, 15.0 / 0.5, max_relative = 1e-12);
    assert!(expected < 15.0 / 0.5 - 10.0);
}

/// dC/dδ = (∂h/∂δ·R)/(Ṙ·R) = 1/K_s (eqs. 11, 25, 31): a central difference of the capability
/// over the steering angle, with the ego's accelerations from the bicycle model.
#[test]
fn gain_is_the_inverse_steering_derivative_of_capability() {
    let make = |delta: f64| {
        let mut e = ego(20.0);
        e.acceleration = None;
        e.yaw_acceleration = None;
        e.yaw_rate = 0.05;
        e.velocity = v(20.0, -0.3);
        e.steering_angle = delta;
        snapshot(
            e,
            vec![obstacle("right", v(0.7, -3.2), v(21.0, 1.5))],
            vec![],
        )
    };
    let delta = 0.03;
    let h = 1e-6;
    let at = |d: f64| evaluate(&make(d)).objects[0].clone();
    let o = at(delta);
    let k = o.gain.expect("regular gain");
    let (cp, cm) = (at(delta + h), at(delta - h));
    assert!(cm.capability > 0.0 && cp.capability > 0.0, "{o:?}");
    let dc = (cp.capability - cm.capability) / (2.0 * h);
    assert_relative_eq!(dc, 1.0 / k, max_relative = 1e-6);
}

#[test]
fn most_demanding_objects_and_side_combination() {
    let e = evaluate(&snapshot(
        ego(20.0),
        vec![
            obstacle("near-right", v(0.5, -3.0), v(20.0, 2.0)),
            obstacle("far-right", v(0.0, -6.0), v(20.0, 2.0)),
            obstacle("left", v(0.0, 3.2), v(20.0, -1.0)),
        ],
        vec![],
    ));
    let ch: Vec<f64> = e.objects.iter().map(|o| o.steering_change).collect();
    assert!(ch[0] > 0.0 && ch[1] > 0.0 && ch[2] < 0.0, "{ch:?}");
    let expected = ch[0].max(ch[1]) + ch[2];
    assert_relative_eq!(e.steering_change, expected, max_relative = 1e-12);
    assert_eq!(e.most_demanding_left.as_deref(), Some("left"));

    // The driver's rate cap (eq. 49) bounds the combined change.
    let mut s = snapshot(
        ego(20.0),
        vec![obstacle("near-right", v(0.5, -3.0), v(20.0, 2.0))],
        vec![],
    );
    s.driver.max_steering_wheel_rate = Some(1.0);
    let capped = evaluate(&s);
    assert_relative_eq!(
        capped.steering_change,
        1.0 / 16.0 / 24.0,
        max_relative = 1e-12
    );
}

#[test]
fn non_finite_input_does_not_panic_or_leak() {
    let mut s = snapshot(
        ego(20.0),
        vec![
            obstacle("nan", v(f64::NAN, 0.0), Vec2::zeros()),
            obstacle("ok", v(30.0, 0.0), Vec2::zeros()),
        ],
        vec![RoadEdge {
            id: "inf".to_owned(),
            points: vec![v(0.0, 3.0), v(f64::INFINITY, 3.0)],
            side: None,
        }],
    );
    let e = evaluate(&s);
    assert_all_finite(&e);
    assert_eq!(e.objects[0].demand, 0.0);
    assert!(e.objects[1].demand > 0.0);
    s.ego.velocity = v(f64::NAN, 1.0);
    s.ego.steering_angle = f64::INFINITY;
    s.sample_time = f64::NAN;
    s.driver.max_steering_wheel_rate = Some(f64::INFINITY);
    let e = evaluate(&s);
    assert_all_finite(&e);
    assert_eq!(e.steering_change, 0.0);
}

fn assert_all_finite(e: &Evaluation) {
    assert!(e.steering_change.is_finite() && e.steering_angle.is_finite());
    for o in &e.objects {
        let opts = [o.ttc, o.tta, o.gain];
        assert!(
            [
                o.demand,
                o.capability,
                o.task_difficulty,
                o.steering_change,
                o.distance,
                o.closing_speed
            ]
            .iter()
            .chain(opts.iter().flatten())
            .all(|x| x.is_finite()),
            "{o:?}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// Properties

fn arb_vec(r: f64) -> impl Strategy<Value = Vec2> {
    (-r..r, -r..r).prop_map(|(x, y)| v(x, y))
}

prop_compose! {
    fn arb_obstacle(i: usize)(
        position in arb_vec(20.0),
        yaw in -3.2..3.2f64,
        velocity in arb_vec(25.0),
        acceleration in arb_vec(6.0),
        yaw_rate in -0.8..0.8f64,
        yaw_acceleration in -1.0..1.0f64,
        length in 1.5..9.0f64,
        width in 0.4..2.6f64,
    ) -> ObstacleState {
        ObstacleState { id: format!("o{i}"), position, yaw, velocity, acceleration, yaw_rate,
            yaw_acceleration, length, width }
    }
}

prop_compose! {
    fn arb_edge(i: usize)(
        start in arb_vec(30.0),
        steps in prop::collection::vec((2.0..40.0f64, -0.6..0.6f64), 1..5),
        heading in -3.2..3.2f64,
        side in prop::option::of(prop_oneof![Just(Side::Left), Just(Side::Right)]),
    ) -> RoadEdge {
        let mut points = vec![start];
        let (mut p, mut h) = (start, heading);
        for (len, turn) in steps {
            h += turn;
            p += v(h.cos(), h.sin()) * len;
            points.push(p);
        }
        RoadEdge { id: format!("e{i}"), points, side }
    }
}

prop_compose! {
    fn arb_snapshot()(
        yaw in -0.6..0.6f64,
        speed in 0.0..35.0f64,
        slip in -1.5..1.5f64,
        acc in prop::option::of(arb_vec(6.0)),
        yaw_rate in -0.6..0.6f64,
        yaw_acc in prop::option::of(-1.0..1.0f64),
        steering_angle in -0.3..0.3f64,
        o0 in arb_obstacle(0), o1 in arb_obstacle(1), o2 in arb_obstacle(2),
        n_obstacles in 0usize..=3,
        e0 in arb_edge(0), e1 in arb_edge(1),
        n_edges in 0usize..=2,
        rays in any::<bool>(),
        k_sen in -1.0..2.0f64,
        td_min in 0.0..0.5f64,
        rate in prop::option::of(0.5..10.0f64),
    ) -> Snapshot {
        let (s, c) = yaw.sin_cos();
        let velocity = v(c * speed - s * slip, s * speed + c * slip);
        let ego = EgoState { yaw, velocity, acceleration: acc, yaw_rate, yaw_acceleration: yaw_acc,
            steering_angle, ..ego(0.0) };
        let mut obstacles = vec![o0, o1, o2];
        obstacles.truncate(n_obstacles);
        let mut road_edges = vec![e0, e1];
        road_edges.truncate(n_edges);
        Snapshot {
            ego, obstacles, road_edges,
            driver: DriverParameters { sensitivity_gain: k_sen, min_difficulty: td_min,
                max_steering_wheel_rate: rate, preview_time: 0.0 },
            sample_time: 1.0 / 24.0,
            road_edge_method: if rays { RoadEdgeMethod::Rays } else { RoadEdgeMethod::Perpendicular },
        }
    }
}

fn mirror_v(p: Vec2) -> Vec2 {
    v(p.x, -p.y)
}

/// The scene reflected in the x axis.
fn mirror(s: &Snapshot) -> Snapshot {
    let mut m = s.clone();
    let e = &mut m.ego;
    e.position = mirror_v(e.position);
    e.yaw = -e.yaw;
    e.velocity = mirror_v(e.velocity);
    e.acceleration = e.acceleration.map(mirror_v);
    e.yaw_rate = -e.yaw_rate;
    e.yaw_acceleration = e.yaw_acceleration.map(|a| -a);
    e.steering_angle = -e.steering_angle;
    for o in &mut m.obstacles {
        o.position = mirror_v(o.position);
        o.yaw = -o.yaw;
        o.velocity = mirror_v(o.velocity);
        o.acceleration = mirror_v(o.acceleration);
        o.yaw_rate = -o.yaw_rate;
        o.yaw_acceleration = -o.yaw_acceleration;
    }
    for r in &mut m.road_edges {
        r.points.iter_mut().for_each(|p| *p = mirror_v(*p));
        r.side = r.side.map(|s| match s {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        });
    }
    m
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn outputs_are_finite_and_non_negative(s in arb_snapshot()) {
        let e = evaluate(&s);
        assert_all_finite(&e);
        prop_assert_eq!(e.objects.len(), s.obstacles.len() + s.road_edges.len());
        for o in &e.objects {
            prop_assert!(o.demand >= 0.0 && o.capability >= 0.0 && o.task_difficulty >= 0.0);
            prop_assert!(close(o.task_difficulty, (o.demand - o.capability).max(0.0)));
            prop_assert!(o.distance >= 0.0);
        }
        prop_assert!(e.steering_angle.abs() <= s.ego.vehicle.max_road_wheel_angle + 1e-15);
    }

    #[test]
    fn mirroring_the_scene_negates_every_steering_change(s in arb_snapshot()) {
        let (a, b) = (evaluate(&s), evaluate(&mirror(&s)));
        prop_assert!(close(a.steering_change, -b.steering_change), "{} vs {}", a.steering_change, b.steering_change);
        prop_assert!(close(a.steering_angle, -b.steering_angle));
        prop_assert_eq!(&a.most_demanding_left, &b.most_demanding_right);
        prop_assert_eq!(&a.most_demanding_right, &b.most_demanding_left);
        for (x, y) in a.objects.iter().zip(&b.objects) {
            prop_assert!(close(x.steering_change, -y.steering_change), "{:?}\n{:?}", x, y);
            prop_assert!(close(x.demand, y.demand) && close(x.capability, y.capability));
            prop_assert_ne!(x.side, y.side);
        }
    }

    /// For non-rotating rectangles at constant velocity D = 1/TTC is exactly the inverse
    /// time of first contact: parry's `cast_shapes` is the oracle.
    #[test]
    fn demand_is_the_inverse_time_of_impact(
        ego_yaw in -3.2..3.2f64,
        ego_vel in arb_vec(30.0),
        o in arb_obstacle(0),
        time_to_meet in 0.5..10.0f64,
        miss in arb_vec(4.0),
        aim in any::<bool>(),
    ) {
        let mut s = snapshot(EgoState { yaw: ego_yaw, velocity: ego_vel, ..ego(0.0) }, vec![], vec![]);
        // Most cases on a course toward the ego (centres meeting after `time_to_meet`, give or
        // take `miss`), so that both hits and near misses are exercised.
        let velocity = if aim { ego_vel - (o.position + miss) / time_to_meet } else { o.velocity };
        let o = ObstacleState { velocity, acceleration: Vec2::zeros(), yaw_rate: 0.0,
            yaw_acceleration: 0.0, ..o };
        let pose = |p: Vec2, yaw: f64| Pose::new(Vector::new(p.x, p.y), yaw);
        let (pe, po) = (pose(Vec2::zeros(), ego_yaw), pose(o.position, o.yaw));
        let ce = Cuboid::new(Vector::new(SEDAN_LENGTH / 2.0, SEDAN_WIDTH / 2.0));
        let co = Cuboid::new(Vector::new(o.length / 2.0, o.width / 2.0));
        let gap = query::distance(&pe, &ce, &po, &co).expect("cuboids").distance;
        prop_assume!(gap > 0.05);
        let hit = query::cast_shapes(
            &pe, Vector::new(ego_vel.x, ego_vel.y), &ce,
            &po, Vector::new(o.velocity.x, o.velocity.y), &co,
            ShapeCastOptions::default(),
        ).expect("cuboids");
        s.obstacles.push(o);
        let d = evaluate(&s).objects[0].demand;
        match hit {
            Some(h) => prop_assert!((d * h.time_of_impact - 1.0).abs() < 1e-6,
                "D = {}, 1/toi = {}", d, 1.0 / h.time_of_impact),
            None => prop_assert_eq!(d, 0.0),
        }
    }
}

/// Table 2's bus at 80 km/h in one snapshot (docs/fidelity.md, §3.2): the ego, turned 3°
/// to the right and moving left at 1 m/s, sweeps the rear of its left side up to a bus's
/// rear corner. The ray from that corner wins (0.27 m against 0.46 m from the front-left
/// corner), and its foot on the ego's side lies behind the centre of percussion
/// x_s = −J/(m·l_f): there steering left moves the point right, so the gain asks for a left
/// steer, which eq. 45 drops for a left object. The driver does nothing while TD > 0.
#[test]
fn a_left_contact_behind_the_centre_of_percussion_asks_for_a_dropped_left_steer() {
    let mut e = ego(20.0);
    e.yaw = -0.05;
    e.velocity = v(20.0, 1.0);
    // 8.6 × 2.5 m, rear end at x = −1.6, lower side at y = 1.2.
    let mut bus = obstacle("bus", v(2.7, 2.45), v(20.0, 0.0));
    bus.length = 8.6;
    bus.width = 2.5;
    let ev = evaluate(&snapshot(e.clone(), vec![bus], vec![]));
    let o = only(&ev);
    assert_eq!(o.side, Side::Left);
    let cp = o
        .collision_point
        .expect("the bus's corner ray enters the ego");
    assert_relative_eq!(cp.target.x, -1.6, epsilon = 1e-12);
    assert_relative_eq!(cp.target.y, 1.2, epsilon = 1e-12);
    let body_x = (cp.ego - e.position).dot(&v(e.yaw.cos(), e.yaw.sin()));
    let x_s = -e.vehicle.yaw_inertia / (e.vehicle.mass * e.vehicle.cg_to_front);
    assert!(
        body_x < x_s,
        "foot at {body_x} m, centre of percussion {x_s} m"
    );
    // Translating: D = 1/TTC along the centres' relative velocity (0, 1) m/s, C = 0.
    assert_relative_eq!(o.demand, 1.0 / o.distance, max_relative = 1e-9);
    assert!(o.task_difficulty > 3.0, "{o:?}");
    assert!(o.gain.expect("regular gain") > 0.0, "{o:?}");
    assert!(o.steering_change > 0.0, "{o:?}");
    assert_eq!(ev.steering_change, 0.0);
    assert_eq!(ev.most_demanding_left.as_deref(), Some("bus"));
}
