//! One evaluation of a traffic snapshot: the collision avoidance algorithm of §2.4, steps 1–8.
//!
//! INTERFACE FIXED BY THE LEAD: the types and the signature of [`evaluate`] are used by the
//! service and the scenario engine. Add fields freely; rename none without telling the lead.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use super::bicycle::{self, BodyState};
use super::geometry::{
    self, IndexedPolyline, Rectangle, RigidMotion, TIE_TOLERANCE, body_from_world, is_finite, perp,
    world_from_body,
};
use super::preview;
use super::steering::{self, SideContribution};
use super::task_difficulty::{self as td, RelativeKinematics};
use super::types::{BicycleParameters, DriverParameters, ObjectKind, RoadEdgeMethod, Side, Vec2};

/// The ego vehicle at the instant of the snapshot. `position` is the centre of mass and the
/// centre of the rectangle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    pub position: Vec2,
    pub yaw: f64,
    /// Velocity of the centre of mass, world frame, m/s.
    pub velocity: Vec2,
    /// Acceleration of the centre of mass, world frame, m/s²; `None`: from the bicycle model.
    pub acceleration: Option<Vec2>,
    pub yaw_rate: f64,
    /// Yaw acceleration, rad/s²; `None`: from the bicycle model (eq. 21).
    pub yaw_acceleration: Option<f64>,
    /// Road-wheel steering angle δ, rad.
    pub steering_angle: f64,
    pub length: f64,
    pub width: f64,
    pub vehicle: BicycleParameters,
}

/// A rectangular obstacle (another vehicle), with its planar motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleState {
    pub id: String,
    /// Centre of the rectangle, world frame.
    pub position: Vec2,
    pub yaw: f64,
    pub velocity: Vec2,
    pub acceleration: Vec2,
    pub yaw_rate: f64,
    pub yaw_acceleration: f64,
    pub length: f64,
    pub width: f64,
}

/// A road edge: a polyline of at least two points, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadEdge {
    pub id: String,
    pub points: Vec<Vec2>,
    /// Which side of the ego the edge is on; `None`: by the side of its nearest point.
    pub side: Option<Side>,
}

/// Everything the model needs for one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub ego: EgoState,
    pub obstacles: Vec<ObstacleState>,
    pub road_edges: Vec<RoadEdge>,
    pub driver: DriverParameters,
    /// Driver sample time T_s for the rate cap (eq. 49), s.
    pub sample_time: f64,
    pub road_edge_method: RoadEdgeMethod,
}

/// The pair of most likely collision points, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionPoint {
    /// The point P on the ego.
    pub ego: Vec2,
    /// The point C on the obstacle or the road edge.
    pub target: Vec2,
}

/// The evaluation of one obstacle or road edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectEvaluation {
    pub id: String,
    pub kind: ObjectKind,
    pub side: Side,
    /// Task demand D = 1/TTC (eq. 9), 1/s.
    pub demand: f64,
    /// Capability C = 1/TTA (eq. 11), 1/s.
    pub capability: f64,
    /// Task difficulty TD = max(0, D − C) (eq. 30), 1/s.
    pub task_difficulty: f64,
    /// Time to collision (eq. 2), s; `None` when infinite.
    pub ttc: Option<f64>,
    /// Time to avoidance (eq. 5), s; `None` when infinite.
    pub tta: Option<f64>,
    /// Steering gain K_s (eq. 31), rad·s; `None` where D = 0.
    pub gain: Option<f64>,
    /// Per-object Δδ_i = K_sen·K_s·(TD − TD_min)⁺ (eqs. 32, 48), rad, uncapped.
    pub steering_change: f64,
    /// The most likely collision points; `None` when there are none.
    pub collision_point: Option<CollisionPoint>,
    /// S = |R_rel| (eq. 7), m.
    pub distance: f64,
    /// −Ṡ (eq. 8), m/s; positive when closing.
    pub closing_speed: f64,
    /// For a road edge with a collision point: which candidate won (a vertex, the middle of
    /// a side, or a preview point); `None` for obstacles and without a collision point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge_candidate: Option<EdgeCandidate>,
}

/// Which ego point's candidate gave a road edge's collision point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeCandidate {
    /// One of the four vertices of the ego's rectangle.
    Vertex,
    /// The middle of a side parallel to the edge (tied vertices).
    SideMidpoint,
    /// A front vertex carried T_p ahead on the predicted path ([`super::preview`]).
    Preview,
}

impl EdgeCandidate {
    /// A number for the trace's `edge_candidate_<id>` column: 0 no collision point, 1 a
    /// vertex, 2 the middle of a side, 3 a preview point.
    pub fn code(candidate: Option<EdgeCandidate>) -> f64 {
        match candidate {
            None => 0.0,
            Some(EdgeCandidate::Vertex) => 1.0,
            Some(EdgeCandidate::SideMidpoint) => 2.0,
            Some(EdgeCandidate::Preview) => 3.0,
        }
    }
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Δδ after the per-side combination (eq. 45) and the rate cap (eq. 49), rad.
    pub steering_change: f64,
    /// δ + Δδ (eq. 46) limited to the vehicle's `max_road_wheel_angle`, rad.
    pub steering_angle: f64,
    pub most_demanding_left: Option<String>,
    pub most_demanding_right: Option<String>,
    /// One entry per obstacle, then one per road edge, in input order.
    pub objects: Vec<ObjectEvaluation>,
}

/// The ego as the model sees it: its rectangle, its motion (with the acceleration completed
/// by the bicycle model where the snapshot lacks it) and its body-frame state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoKinematics {
    /// The footprint, centred on the centre of mass.
    pub rectangle: Rectangle,
    /// Velocity, acceleration, yaw rate and yaw acceleration of the centre of mass.
    pub motion: RigidMotion,
    /// (u, v, r) in the body frame, for the bicycle model.
    pub body: BodyState,
}

impl EgoKinematics {
    /// From the snapshot's ego; a missing acceleration or yaw acceleration comes from the
    /// bicycle model at the current steering angle (eqs. 20–21): world acceleration =
    /// world_from_body · f(Z, δ), yaw acceleration g(Z, δ).
    pub fn new(ego: &EgoState) -> Self {
        let rectangle = Rectangle::new(ego.position, ego.yaw, ego.length, ego.width);
        let vb = body_from_world(ego.velocity, ego.yaw);
        let body = BodyState {
            u: vb.x,
            v: vb.y,
            r: ego.yaw_rate,
        };
        let model = (ego.acceleration.is_none() || ego.yaw_acceleration.is_none())
            .then(|| bicycle::accelerations(&ego.vehicle, &body, ego.steering_angle));
        let acceleration = ego
            .acceleration
            .or_else(|| model.map(|m| world_from_body(m.f, ego.yaw)))
            .unwrap_or_else(Vec2::zeros);
        let yaw_acceleration = ego.yaw_acceleration.or(model.map(|m| m.g)).unwrap_or(0.0);
        Self {
            rectangle,
            motion: RigidMotion {
                centre: ego.position,
                velocity: ego.velocity,
                acceleration,
                yaw_rate: ego.yaw_rate,
                yaw_acceleration,
            },
            body,
        }
    }

    fn is_finite(&self) -> bool {
        let m = &self.motion;
        self.rectangle.is_finite()
            && is_finite(m.velocity)
            && is_finite(m.acceleration)
            && m.yaw_rate.is_finite()
            && m.yaw_acceleration.is_finite()
    }
}

/// The side of the ego a world point is on: y in the ego's body frame ≥ 0 → left (§2.4).
pub fn side_of(ego: &Rectangle, point: Vec2) -> Side {
    if ego.body_point(point).y >= 0.0 {
        Side::Left
    } else {
        Side::Right
    }
}

/// The quantities of one candidate pair of collision points (eqs. 9–14).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    ego_point: Vec2,
    target_point: Vec2,
    kin: RelativeKinematics,
    demand: f64,
    /// For road edges: which ego point this is; `None` for obstacles.
    edge_candidate: Option<EdgeCandidate>,
}

impl Candidate {
    fn new(ego_point: Vec2, target_point: Vec2, kin: RelativeKinematics) -> Self {
        Self {
            ego_point,
            target_point,
            kin,
            demand: td::task_demand(&kin),
            edge_candidate: None,
        }
    }

    /// This candidate labelled as a road edge's `source`.
    fn labelled(self, source: EdgeCandidate) -> Self {
        Self {
            edge_candidate: Some(source),
            ..self
        }
    }
}

/// An evaluation with no collision point: D = C = TD = 0, no gain, no steering.
fn empty_evaluation(id: &str, kind: ObjectKind, side: Side, distance: f64) -> ObjectEvaluation {
    ObjectEvaluation {
        id: id.to_owned(),
        kind,
        side,
        demand: 0.0,
        capability: 0.0,
        task_difficulty: 0.0,
        ttc: None,
        tta: None,
        gain: None,
        steering_change: 0.0,
        collision_point: None,
        distance: if distance.is_finite() { distance } else { 0.0 },
        closing_speed: 0.0,
        edge_candidate: None,
    }
}

/// Steps 3–6 of §2.4 for one pair of collision points: D, C, TD (eqs. 9, 11, 30), the gain
/// (eqs. 31, 33 with R_rel in the vehicle frame) and Δδ_i (eqs. 32, 48).
fn evaluate_candidate(
    id: &str,
    kind: ObjectKind,
    side: Side,
    cand: &Candidate,
    ego: &EgoKinematics,
    ego_state: &EgoState,
    driver: &DriverParameters,
) -> ObjectEvaluation {
    let kin = &cand.kin;
    let demand = cand.demand;
    let capability = td::capability(kin);
    let difficulty = td::task_difficulty(demand, capability);
    let gain = if demand > 0.0 {
        let p = &ego_state.vehicle;
        let point_body = ego.rectangle.body_point(cand.ego_point);
        let r_body = body_from_world(kin.position, ego_state.yaw);
        let dh = bicycle::point_acceleration_steering_derivative(
            p,
            &ego.body,
            ego_state.steering_angle,
            point_body,
        );
        steering::steering_gain(
            kin.velocity.dot(&kin.position),
            dh.dot(&r_body),
            dh.norm() * r_body.norm(),
        )
    } else {
        None
    };
    let change = steering::object_steering_change(
        gain,
        difficulty,
        driver,
        ego_state.vehicle.max_road_wheel_angle,
    );
    let distance = kin.distance();
    ObjectEvaluation {
        id: id.to_owned(),
        kind,
        side,
        demand,
        capability,
        task_difficulty: difficulty,
        ttc: td::time_to_collision(kin),
        tta: td::time_to_avoidance(kin),
        gain,
        steering_change: change,
        collision_point: Some(CollisionPoint {
            ego: cand.ego_point,
            target: cand.target_point,
        }),
        distance,
        closing_speed: -kin.distance_rate(),
        edge_candidate: cand.edge_candidate,
    }
}

/// The motion of an obstacle as a rigid body.
fn obstacle_motion(o: &ObstacleState) -> RigidMotion {
    RigidMotion {
        centre: o.position,
        velocity: o.velocity,
        acceleration: o.acceleration,
        yaw_rate: o.yaw_rate,
        yaw_acceleration: o.yaw_acceleration,
    }
}

fn obstacle_is_finite(o: &ObstacleState) -> bool {
    is_finite(o.position)
        && is_finite(o.velocity)
        && is_finite(o.acceleration)
        && [o.yaw, o.yaw_rate, o.yaw_acceleration, o.length, o.width]
            .iter()
            .all(|x| x.is_finite())
}

/// Evaluate one obstacle (§2.2): the ray contact along the relative velocity of the centres,
/// then eqs. 12–14 at those points. No contact: D = C = 0, no collision point, `distance` the
/// parry distance between the rectangles and `closing_speed` 0.
pub fn evaluate_obstacle(
    ego: &EgoKinematics,
    ego_state: &EgoState,
    obstacle: &ObstacleState,
    driver: &DriverParameters,
) -> ObjectEvaluation {
    let rect = Rectangle::new(
        obstacle.position,
        obstacle.yaw,
        obstacle.length,
        obstacle.width,
    );
    let finite = ego.is_finite() && obstacle_is_finite(obstacle);
    let side = if finite {
        side_of(&ego.rectangle, obstacle.position)
    } else {
        Side::Left
    };
    if !finite {
        return empty_evaluation(&obstacle.id, ObjectKind::Obstacle, side, 0.0);
    }
    let motion = obstacle_motion(obstacle);
    let Some(contact) =
        geometry::obstacle_contact(&ego.rectangle, ego.motion.velocity, &rect, motion.velocity)
    else {
        let distance = ego.rectangle.distance_to(&rect);
        return empty_evaluation(&obstacle.id, ObjectKind::Obstacle, side, distance);
    };
    let (p, c) = (contact.ego, contact.target);
    let kin = RelativeKinematics {
        position: c - p,
        velocity: motion.point_velocity(c) - ego.motion.point_velocity(p),
        acceleration: motion.point_acceleration(c) - ego.motion.point_acceleration(p),
    };
    let cand = Candidate::new(p, c, kin);
    evaluate_candidate(
        &obstacle.id,
        ObjectKind::Obstacle,
        side,
        &cand,
        ego,
        ego_state,
        driver,
    )
}

/// The perpendicular candidate of one ego point on a road edge: the foot Q of P on the edge,
/// sliding along the edge with P. Q's velocity is P's tangential velocity (v_P·t̂)t̂, so
/// Ṙ = (v_P·t̂)t̂ − v_P; its acceleration is (a_P·t̂)t̂ plus the centripetal v_t²·κ toward the
/// centre of curvature, κ·perp(t̂) with κ signed positive to the left of the polyline, so
/// R̈ = (a_P·t̂)t̂ + v_t²·κ·perp(t̂) − a_P. `None` when P lies beyond the edge's ends.
/// R is unsigned: a vertex already across the edge sees the edge behind it, moving away
/// (D = 0); the crossing itself is the closed loop's collision check, not the model's.
fn perpendicular_candidate(
    edge: &IndexedPolyline<'_>,
    ego: &EgoKinematics,
    p: Vec2,
) -> Option<Candidate> {
    let points = edge.points();
    let foot = edge.nearest(p)?;
    if foot.beyond_end {
        return None;
    }
    let t = foot.tangent;
    let v_p = ego.motion.point_velocity(p);
    let a_p = ego.motion.point_acceleration(p);
    let v_t = v_p.dot(&t);
    let kappa = geometry::polyline_curvature(points, &foot);
    let kin = RelativeKinematics {
        position: foot.point - p,
        velocity: t * v_t - v_p,
        acceleration: t * a_p.dot(&t) + perp(t) * (v_t * v_t * kappa) - a_p,
    };
    Some(Candidate::new(p, foot.point, kin))
}

/// The road-edge preview points of a driver with preview time `preview_time` > 0
/// ([`super::preview`]), world frame: the two front vertices (right, then left) carried T_p
/// ahead along the ego's predicted circular path (constant body velocity and yaw rate).
/// `None` for T_p ≤ 0 (or not finite): the §2 driver, unchanged. They depend on the ego
/// alone, so an evaluation finds them once for all its road edges.
fn preview_points(ego: &EgoKinematics, preview_time: f64) -> Option<[Vec2; 2]> {
    if !(preview_time.is_finite() && preview_time > 0.0) {
        return None;
    }
    let r = &ego.rectangle;
    let (a, b) = (r.half_length, r.half_width);
    let q_p = preview::predicted_body_points(
        &ego.body,
        [Vec2::new(a, -b), Vec2::new(a, b)],
        preview_time,
    );
    Some(q_p.map(|q| r.centre + world_from_body(q, r.yaw)))
}

/// The road-edge preview candidates on one edge of the points of [`preview_points`], each
/// treated as a point fixed to the ego's body at its offset — velocity and acceleration of
/// eq. 19 there, the lever arm of eq. 33 there (in [`evaluate_candidate`], from the world
/// point) — with the sliding perpendicular foot of [`perpendicular_candidate`].
/// `[None, None]` without preview points.
fn preview_candidates(
    edge: &IndexedPolyline<'_>,
    ego: &EgoKinematics,
    preview: Option<[Vec2; 2]>,
) -> [Option<Candidate>; 2] {
    let Some(points) = preview else {
        return [None, None];
    };
    points
        .map(|p| perpendicular_candidate(edge, ego, p).map(|c| c.labelled(EdgeCandidate::Preview)))
}

/// The paper's literal road-edge candidate of one ego point (§2.2): the ray from P along the
/// ego's direction of travel (its centre-of-mass velocity) meets the fixed edge at C, so
/// Ṙ = −v_P and R̈ = −a_P.
fn ray_candidate(points: &[Vec2], ego: &EgoKinematics, p: Vec2) -> Option<Candidate> {
    let v = ego.motion.velocity;
    let speed = v.norm();
    if speed.partial_cmp(&0.0) != Some(Ordering::Greater) {
        return None;
    }
    let (c, _) = geometry::ray_polyline_hit(points, p, v / speed)?;
    let kin = RelativeKinematics {
        position: c - p,
        velocity: -ego.motion.point_velocity(p),
        acceleration: -ego.motion.point_acceleration(p),
    };
    Some(Candidate::new(p, c, kin))
}

/// Evaluate one road edge: each ego vertex's candidate by `method`, the largest demand wins;
/// with the perpendicular method a tie (a side parallel to a straight edge) is resolved by
/// the candidate of the midpoint of the tied vertices when that midpoint ties as well. No approaching vertex: D = C = 0, no
/// collision point, `distance` the parry distance between the ego and the polyline.
pub fn evaluate_road_edge(
    ego: &EgoKinematics,
    ego_state: &EgoState,
    edge: &RoadEdge,
    method: RoadEdgeMethod,
    driver: &DriverParameters,
) -> ObjectEvaluation {
    let indexed = IndexedPolyline::new(&edge.points);
    let preview = preview_points(ego, driver.preview_time);
    evaluate_indexed_road_edge(ego, ego_state, edge, &indexed, method, driver, preview)
}

/// [`evaluate_road_edge`] with the edge's polyline already indexed (`indexed` must index
/// `edge.points`) and the driver's [`preview_points`] already found.
fn evaluate_indexed_road_edge(
    ego: &EgoKinematics,
    ego_state: &EgoState,
    edge: &RoadEdge,
    indexed: &IndexedPolyline<'_>,
    method: RoadEdgeMethod,
    driver: &DriverParameters,
    preview: Option<[Vec2; 2]>,
) -> ObjectEvaluation {
    let points = edge.points.as_slice();
    // The edge's own finiteness was found once, when it was indexed.
    let finite = ego.is_finite() && indexed.all_finite();
    let nearest_side = || {
        indexed
            .nearest(ego.rectangle.centre)
            .map_or(Side::Left, |f| side_of(&ego.rectangle, f.point))
    };
    let side = edge
        .side
        .unwrap_or_else(|| if finite { nearest_side() } else { Side::Left });
    if !finite {
        return empty_evaluation(&edge.id, ObjectKind::RoadEdge, side, 0.0);
    }
    let candidate = |p: Vec2| match method {
        RoadEdgeMethod::Perpendicular => perpendicular_candidate(indexed, ego, p),
        RoadEdgeMethod::Rays => ray_candidate(points, ego, p),
    };
    let vertices = ego.rectangle.vertices();
    // The four vertices, then (perpendicular method, T_p > 0) the two preview points.
    let mut cands: [Option<Candidate>; 6] = [None; 6];
    for (slot, &p) in cands.iter_mut().zip(&vertices) {
        *slot = candidate(p).map(|c| c.labelled(EdgeCandidate::Vertex));
    }
    if method == RoadEdgeMethod::Perpendicular {
        let [a, b] = preview_candidates(indexed, ego, preview);
        cands[4] = a;
        cands[5] = b;
    }
    let best = cands
        .iter()
        .flatten()
        .map(|c| c.demand)
        .fold(0.0_f64, f64::max);
    // `best` folds from 0 with f64::max, which skips NaN.
    if best <= 0.0 {
        let distance = indexed.distance_to_rectangle(&ego.rectangle);
        return empty_evaluation(&edge.id, ObjectKind::RoadEdge, side, distance);
    }
    let tol = TIE_TOLERANCE * best;
    let mut tied = cands
        .iter()
        .flatten()
        .filter(|c| (c.demand - best).abs() <= tol);
    let first = *tied.next().expect("the best candidate is tied with itself");
    let vertex = |c: &Candidate| c.edge_candidate == Some(EdgeCandidate::Vertex);
    let chosen = match (method, tied.next()) {
        // Adjacent vertices of one side tie when it is parallel to the edge: use the middle
        // of that side (the midpoint of the tied contact segment). Preview points are
        // never merged with vertices.
        (RoadEdgeMethod::Perpendicular, Some(second)) if vertex(&first) && vertex(second) => {
            // Only a true contact segment: the midpoint must tie too (on a curved edge two
            // corners may tie while the middle of the side is farther away).
            perpendicular_candidate(indexed, ego, (first.ego_point + second.ego_point) * 0.5)
                .filter(|c| (c.demand - best).abs() <= tol)
                .map_or(first, |c| c.labelled(EdgeCandidate::SideMidpoint))
        }
        _ => first,
    };
    evaluate_candidate(
        &edge.id,
        ObjectKind::RoadEdge,
        side,
        &chosen,
        ego,
        ego_state,
        driver,
    )
}

/// Replace a non-finite number by 0 (a last line of defence: no NaN or infinity leaves the
/// model).
fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// Evaluate a snapshot (paper §2.4, steps 1–8). Never returns NaN or infinity in a number.
///
/// Each obstacle and road edge is evaluated on its own ([`evaluate_obstacle`],
/// [`evaluate_road_edge`]); their steering changes are combined by side (eq. 45), capped by
/// the driver's rate (eq. 49) and added to the current angle (eq. 46) within the vehicle's
/// road-wheel limit. Objects with non-finite inputs (or all of them, when the ego's are not
/// finite) are reported with no demand and no steering.
pub fn evaluate(snapshot: &Snapshot) -> Evaluation {
    evaluate_with_edges(snapshot, &PreparedEdges::new(&snapshot.road_edges))
}

/// Road edges with their polylines indexed ([`IndexedPolyline`]) once, for many evaluations
/// against the same edges (a replay, a fit): building the index is linear in the points,
/// each query then about log n ([`IndexedPolyline`]'s tree).
#[derive(Debug, Clone)]
pub struct PreparedEdges<'a> {
    edges: &'a [RoadEdge],
    indexes: Vec<IndexedPolyline<'a>>,
}

impl<'a> PreparedEdges<'a> {
    /// Index `edges`.
    pub fn new(edges: &'a [RoadEdge]) -> Self {
        Self {
            edges,
            indexes: edges
                .iter()
                .map(|e| IndexedPolyline::new(&e.points))
                .collect(),
        }
    }

    /// The edges.
    pub fn edges(&self) -> &'a [RoadEdge] {
        self.edges
    }
}

/// [`evaluate`] against prepared road edges: the snapshot's own `road_edges` are ignored and
/// `edges` stand in for them (same result as [`evaluate`] on the snapshot with
/// `road_edges` = `edges.edges()`).
pub fn evaluate_with_edges(snapshot: &Snapshot, edges: &PreparedEdges<'_>) -> Evaluation {
    let ego_state = &snapshot.ego;
    let ego = EgoKinematics::new(ego_state);
    let driver = &snapshot.driver;
    let mut objects = Vec::with_capacity(snapshot.obstacles.len() + edges.edges.len());
    for o in &snapshot.obstacles {
        objects.push(evaluate_obstacle(&ego, ego_state, o, driver));
    }
    // Only the perpendicular method has preview candidates.
    let preview =
        if edges.edges.is_empty() || snapshot.road_edge_method != RoadEdgeMethod::Perpendicular {
            None
        } else {
            preview_points(&ego, driver.preview_time)
        };
    for (e, indexed) in edges.edges.iter().zip(&edges.indexes) {
        objects.push(evaluate_indexed_road_edge(
            &ego,
            ego_state,
            e,
            indexed,
            snapshot.road_edge_method,
            driver,
            preview,
        ));
    }
    for o in &mut objects {
        o.demand = finite_or_zero(o.demand);
        o.capability = finite_or_zero(o.capability);
        o.task_difficulty = finite_or_zero(o.task_difficulty);
        o.steering_change = finite_or_zero(o.steering_change);
        o.distance = finite_or_zero(o.distance);
        o.closing_speed = finite_or_zero(o.closing_speed);
        o.ttc = o.ttc.filter(|x| x.is_finite());
        o.tta = o.tta.filter(|x| x.is_finite());
        o.gain = o.gain.filter(|x| x.is_finite());
        if o.collision_point
            .is_some_and(|c| !is_finite(c.ego) || !is_finite(c.target))
        {
            o.collision_point = None;
        }
    }
    let combined = steering::combine_sides(objects.iter().map(|o| SideContribution {
        side: o.side,
        steering_change: o.steering_change,
        demand: o.demand,
    }));
    let vehicle = &ego_state.vehicle;
    let change = finite_or_zero(steering::rate_cap(
        combined.steering_change,
        driver.max_steering_wheel_rate,
        vehicle.steering_ratio,
        snapshot.sample_time,
    ));
    let steering_angle = finite_or_zero(steering::new_steering_angle(
        finite_or_zero(ego_state.steering_angle),
        change,
        vehicle.max_road_wheel_angle,
    ));
    let name = |i: Option<usize>| i.map(|i| objects[i].id.clone());
    Evaluation {
        steering_change: change,
        steering_angle,
        most_demanding_left: name(combined.most_demanding_left),
        most_demanding_right: name(combined.most_demanding_right),
        objects,
    }
}
