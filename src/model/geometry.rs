//! Rectangles, road edges and the most likely collision points (paper §2.2, Fig. 1, eqs. 12–14).
//!
//! Everything is in the world frame (x forward, y left, yaw counter-clockwise) unless a name
//! says `body`. The ray queries are written out here rather than taken from parry because the
//! model needs the *entering* crossing of each vertex ray with each edge (a vertex already
//! inside the other shape must not report its exit point) together with the edge it crossed;
//! parry is used for the distances between shapes, and as the oracle in the tests.

use std::cmp::Ordering;

use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::{Cuboid, Segment};

use super::types::Vec2;

/// Relative tolerance under which two times of collision (or two demands) count as tied.
pub const TIE_TOLERANCE: f64 = 1e-9;

/// z component of the cross product a × b.
#[inline]
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// The vector turned by +90° (counter-clockwise): ω × r for a unit yaw rate.
#[inline]
pub fn perp(a: Vec2) -> Vec2 {
    Vec2::new(-a.y, a.x)
}

/// `v` expressed in the world frame, given in a frame rotated by `yaw`.
#[inline]
pub fn world_from_body(v: Vec2, yaw: f64) -> Vec2 {
    let (s, c) = yaw.sin_cos();
    Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// `v` expressed in a frame rotated by `yaw`, given in the world frame.
#[inline]
pub fn body_from_world(v: Vec2, yaw: f64) -> Vec2 {
    let (s, c) = yaw.sin_cos();
    Vec2::new(c * v.x + s * v.y, -s * v.x + c * v.y)
}

/// `true` when both components are finite.
#[inline]
pub fn is_finite(v: Vec2) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

/// A rectangle in the world frame: the footprint of the ego or of an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rectangle {
    /// Centre, world frame, m.
    pub centre: Vec2,
    /// Yaw of the long axis, rad.
    pub yaw: f64,
    /// Half of the length (along the body x axis), m.
    pub half_length: f64,
    /// Half of the width (along the body y axis), m.
    pub half_width: f64,
}

impl Rectangle {
    /// A rectangle from its centre, yaw, length and width. Negative sizes are taken by
    /// magnitude.
    pub fn new(centre: Vec2, yaw: f64, length: f64, width: f64) -> Self {
        Self {
            centre,
            yaw,
            half_length: 0.5 * length.abs(),
            half_width: 0.5 * width.abs(),
        }
    }

    /// The vertices in counter-clockwise order: front-right, front-left, rear-left, rear-right.
    pub fn vertices(&self) -> [Vec2; 4] {
        let (a, b) = (self.half_length, self.half_width);
        [
            Vec2::new(a, -b),
            Vec2::new(a, b),
            Vec2::new(-a, b),
            Vec2::new(-a, -b),
        ]
        .map(|p| self.centre + world_from_body(p, self.yaw))
    }

    /// A world point in the rectangle's body frame (the paper's a, b of eq. 12).
    pub fn body_point(&self, world: Vec2) -> Vec2 {
        body_from_world(world - self.centre, self.yaw)
    }

    /// `true` when every number of the rectangle is finite.
    pub fn is_finite(&self) -> bool {
        is_finite(self.centre)
            && self.yaw.is_finite()
            && self.half_length.is_finite()
            && self.half_width.is_finite()
    }

    /// The parry shape and pose of the rectangle.
    pub fn parry(&self) -> (Pose, Cuboid) {
        (
            Pose::new(Vector::new(self.centre.x, self.centre.y), self.yaw),
            Cuboid::new(Vector::new(self.half_length, self.half_width)),
        )
    }

    /// Euclidean distance to another rectangle (0 when they touch or overlap), by parry.
    pub fn distance_to(&self, other: &Rectangle) -> f64 {
        let (p1, s1) = self.parry();
        let (p2, s2) = other.parry();
        query::distance(&p1, &s1, &p2, &s2).map_or(f64::INFINITY, |d| d.distance)
    }

    /// Euclidean distance to the segment `a`–`b`, by parry.
    pub fn distance_to_segment(&self, a: Vec2, b: Vec2) -> f64 {
        let (p1, s1) = self.parry();
        let seg = Segment::new(Vector::new(a.x, a.y), Vector::new(b.x, b.y));
        query::distance(&p1, &s1, &Pose::IDENTITY, &seg).map_or(f64::INFINITY, |d| d.distance)
    }

    /// Euclidean distance to a polyline (infinity for fewer than two points).
    pub fn distance_to_polyline(&self, points: &[Vec2]) -> f64 {
        points
            .windows(2)
            .map(|w| self.distance_to_segment(w[0], w[1]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// The planar motion of a rigid body: what eqs. 13–14 need to move a body-fixed point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidMotion {
    /// The reference point (centre of mass / centre of the rectangle), world frame, m.
    pub centre: Vec2,
    /// Velocity of the reference point, m/s.
    pub velocity: Vec2,
    /// Acceleration of the reference point, m/s².
    pub acceleration: Vec2,
    /// Yaw rate ω, rad/s.
    pub yaw_rate: f64,
    /// Yaw acceleration α, rad/s².
    pub yaw_acceleration: f64,
}

impl RigidMotion {
    /// Velocity of the body-fixed point now at `p`: v + ω × r (eq. 13; the paper's rotation
    /// derivative matrix times (a, b) is ω × r written in components).
    #[inline]
    pub fn point_velocity(&self, p: Vec2) -> Vec2 {
        self.velocity + perp(p - self.centre) * self.yaw_rate
    }

    /// Acceleration of the body-fixed point now at `p`: a − ω²·r + α × r (eq. 14).
    #[inline]
    pub fn point_acceleration(&self, p: Vec2) -> Vec2 {
        let r = p - self.centre;
        self.acceleration - r * (self.yaw_rate * self.yaw_rate) + perp(r) * self.yaw_acceleration
    }
}

/// A pair of most likely collision points found by the rays of Fig. 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayContact {
    /// The point P on the ego, world frame.
    pub ego: Vec2,
    /// The point C on the target, world frame.
    pub target: Vec2,
    /// The ray parameter: the time of collision along the ray, s (obstacles), or the
    /// distance along the unit ray, m (road-edge rays).
    pub time: f64,
}

/// Time at which the ray `origin + t·dir` enters a convex counter-clockwise polygon through
/// its edge `a → b` (t ≥ 0), or `None`. Entering means moving against the edge's outward
/// normal (e_y, −e_x).
#[inline]
fn entering_time(origin: Vec2, dir: Vec2, a: Vec2, b: Vec2) -> Option<f64> {
    let e = b - a;
    // cross(dir, e) = dir · (e_y, −e_x) = dir · outward normal.
    let denom = cross(dir, e);
    if denom.partial_cmp(&0.0) != Some(Ordering::Less) {
        return None;
    }
    // origin + t·dir = a + s·e: cross with e gives t, cross with dir gives s.
    let w = a - origin;
    let t = cross(w, e) / denom;
    let s = cross(w, dir) / denom;
    let len_tol = 1e-12;
    if t >= 0.0 && (-len_tol..=1.0 + len_tol).contains(&s) {
        Some(t)
    } else {
        None
    }
}

/// Up to eight candidate contacts with their times, with no allocation.
struct Candidates {
    items: [RayContact; 8],
    len: usize,
}

impl Candidates {
    fn new() -> Self {
        Self {
            items: [RayContact {
                ego: Vec2::zeros(),
                target: Vec2::zeros(),
                time: 0.0,
            }; 8],
            len: 0,
        }
    }

    fn push(&mut self, c: RayContact) {
        if self.len < self.items.len() {
            self.items[self.len] = c;
            self.len += 1;
        }
    }

    fn as_slice(&self) -> &[RayContact] {
        &self.items[..self.len]
    }
}

/// Merge tied candidates: the midpoint of the tied contact segment. At the first contact of
/// two convex shapes their intersection is convex (a point or a segment), so the tied ego
/// points lie on one segment and its midpoint is on both boundaries; the two points farthest
/// apart are that segment's ends.
fn merge_ties(cands: &[RayContact], time_of: impl Fn(&RayContact) -> f64, best: f64) -> RayContact {
    let tol = TIE_TOLERANCE * best.abs().max(1.0);
    let mut first: Option<RayContact> = None;
    let mut ends: Option<(RayContact, RayContact, f64)> = None;
    for (i, ci) in cands.iter().enumerate() {
        if (time_of(ci) - best).abs() > tol {
            continue;
        }
        if first.is_none() {
            first = Some(*ci);
        }
        for cj in &cands[i + 1..] {
            if (time_of(cj) - best).abs() > tol {
                continue;
            }
            let d = (ci.ego - cj.ego).norm_squared();
            if ends.is_none_or(|(_, _, dmax)| d > dmax) {
                ends = Some((*ci, *cj, d));
            }
        }
    }
    match (ends, first) {
        (Some((a, b, d)), _) if d > 0.0 => RayContact {
            ego: (a.ego + b.ego) * 0.5,
            target: (a.target + b.target) * 0.5,
            time: 0.5 * (a.time + b.time),
        },
        (_, Some(f)) => f,
        // Unreachable with a non-empty candidate list; a harmless fallback otherwise.
        _ => cands[0],
    }
}

/// The most likely collision points of two rectangles (§2.2, Fig. 1): rays from the ego's
/// vertices along v_ego − v_obs against the obstacle's edges, and from the obstacle's vertices
/// along v_obs − v_ego against the ego's edges; the shortest time wins, ties are resolved by
/// the midpoint of the tied contact segment. `None` when no ray enters the other shape (the
/// shapes do not meet at constant velocity, or the relative velocity is zero).
pub fn obstacle_contact(
    ego: &Rectangle,
    ego_velocity: Vec2,
    obstacle: &Rectangle,
    obstacle_velocity: Vec2,
) -> Option<RayContact> {
    let d = ego_velocity - obstacle_velocity;
    if !is_finite(d) || d.norm_squared() == 0.0 {
        return None;
    }
    let ev = ego.vertices();
    let ov = obstacle.vertices();
    let mut cands = Candidates::new();
    for &p in &ev {
        let mut best: Option<f64> = None;
        for k in 0..4 {
            if let Some(t) = entering_time(p, d, ov[k], ov[(k + 1) % 4]) {
                best = Some(best.map_or(t, |b: f64| b.min(t)));
            }
        }
        if let Some(t) = best {
            cands.push(RayContact {
                ego: p,
                target: p + d * t,
                time: t,
            });
        }
    }
    for &c in &ov {
        let mut best: Option<f64> = None;
        for k in 0..4 {
            if let Some(t) = entering_time(c, -d, ev[k], ev[(k + 1) % 4]) {
                best = Some(best.map_or(t, |b: f64| b.min(t)));
            }
        }
        if let Some(t) = best {
            cands.push(RayContact {
                ego: c - d * t,
                target: c,
                time: t,
            });
        }
    }
    let list = cands.as_slice();
    let best = list.iter().map(|c| c.time).fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        return None;
    }
    Some(merge_ties(list, |c| c.time, best))
}

/// The nearest point of a polyline to a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolylineFoot {
    /// The nearest point, world frame.
    pub point: Vec2,
    /// Index of the segment `points[segment]`–`points[segment + 1]` it lies on.
    pub segment: usize,
    /// Position along that segment, 0 at its start, 1 at its end.
    pub param: f64,
    /// Unit tangent of that segment, in the polyline's direction.
    pub tangent: Vec2,
    /// `true` when the nearest point is the polyline's first or last point and the query
    /// point lies beyond it (no perpendicular foot on the polyline).
    pub beyond_end: bool,
}

/// The nearest point of the polyline `points` to `p`; `None` for fewer than two distinct
/// points. Degenerate (zero-length) segments are skipped.
pub fn nearest_on_polyline(points: &[Vec2], p: Vec2) -> Option<PolylineFoot> {
    let n = points.len();
    let mut best: Option<(f64, PolylineFoot)> = None;
    for i in 0..n.saturating_sub(1) {
        let (a, b) = (points[i], points[i + 1]);
        let e = b - a;
        let len2 = e.norm_squared();
        if len2.partial_cmp(&1e-18) != Some(Ordering::Greater) {
            continue;
        }
        let raw = (p - a).dot(&e) / len2;
        let s = raw.clamp(0.0, 1.0);
        let q = a + e * s;
        let d2 = (p - q).norm_squared();
        let beyond_end = (i == 0 && raw < 0.0) || (i + 2 == n && raw > 1.0);
        if best.is_none_or(|(bd, _)| d2 < bd) {
            best = Some((
                d2,
                PolylineFoot {
                    point: q,
                    segment: i,
                    param: s,
                    tangent: e / len2.sqrt(),
                    beyond_end,
                },
            ));
        }
    }
    best.map(|(_, f)| f)
}

/// Signed curvature of the circle through three points, 1/m: positive when `a → b → c`
/// turns left (centre of curvature on the left), 0 for collinear or coincident points.
pub fn circumcircle_curvature(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    let den = (b - a).norm() * (c - b).norm() * (c - a).norm();
    if den.partial_cmp(&1e-18) != Some(Ordering::Greater) {
        return 0.0;
    }
    2.0 * cross(b - a, c - b) / den
}

/// Signed curvature κ of a polyline at a vertex, estimated by the circle through the vertex
/// and its neighbours; an end vertex takes its neighbour's value (0 for two points).
fn vertex_curvature(points: &[Vec2], i: usize) -> f64 {
    let n = points.len();
    if n < 3 {
        return 0.0;
    }
    let j = i.clamp(1, n - 2);
    circumcircle_curvature(points[j - 1], points[j], points[j + 1])
}

/// Signed curvature κ of the polyline at a foot (positive: centre of curvature on the left
/// of the polyline's direction), interpolated linearly between the segment's end vertices.
pub fn polyline_curvature(points: &[Vec2], foot: &PolylineFoot) -> f64 {
    let k0 = vertex_curvature(points, foot.segment);
    let k1 = vertex_curvature(points, foot.segment + 1);
    k0 + (k1 - k0) * foot.param
}

/// Smallest t ≥ 0 at which the ray `origin + t·dir` crosses the polyline (either way), with
/// the crossing point.
pub fn ray_polyline_hit(points: &[Vec2], origin: Vec2, dir: Vec2) -> Option<(Vec2, f64)> {
    let mut best: Option<f64> = None;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let e = b - a;
        let denom = cross(dir, e);
        if denom == 0.0 || !denom.is_finite() {
            continue;
        }
        let v = a - origin;
        let t = cross(v, e) / denom;
        let s = cross(v, dir) / denom;
        if t >= 0.0 && (0.0..=1.0).contains(&s) && best.is_none_or(|bt| t < bt) {
            best = Some(t);
        }
    }
    best.map(|t| (origin + dir * t, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn vertices_are_counter_clockwise_and_rotate_with_yaw() {
        let r = Rectangle::new(Vec2::new(1.0, 2.0), std::f64::consts::FRAC_PI_2, 4.0, 2.0);
        let v = r.vertices();
        // Front-right of a car pointing +y is at +x.
        assert_relative_eq!(v[0].x, 2.0, epsilon = 1e-12);
        assert_relative_eq!(v[0].y, 4.0, epsilon = 1e-12);
        let area2: f64 = (0..4).map(|k| cross(v[k], v[(k + 1) % 4])).sum();
        assert_relative_eq!(area2, 2.0 * 8.0, epsilon = 1e-9);
    }

    #[test]
    fn head_on_parallel_edges_tie_at_the_midpoint() {
        let ego = Rectangle::new(Vec2::zeros(), 0.0, 4.4, 1.7);
        let obs = Rectangle::new(Vec2::new(30.0, 0.3), 0.0, 3.6, 1.6);
        let c = obstacle_contact(&ego, Vec2::new(20.0, 0.0), &obs, Vec2::zeros())
            .expect("head-on contact");
        assert_relative_eq!(c.time, 26.0 / 20.0, epsilon = 1e-12);
        // Overlap of y ∈ [−0.85, 0.85] and [−0.5, 1.1] is [−0.5, 0.85]: midpoint 0.175.
        assert_relative_eq!(c.ego.y, 0.175, epsilon = 1e-12);
        assert_relative_eq!(c.ego.x, 2.2, epsilon = 1e-12);
        assert_relative_eq!(c.target.x, 28.2, epsilon = 1e-12);
    }

    #[test]
    fn separating_or_missing_gives_no_contact() {
        let ego = Rectangle::new(Vec2::zeros(), 0.0, 4.4, 1.7);
        let obs = Rectangle::new(Vec2::new(30.0, 0.0), 0.0, 3.6, 1.6);
        assert!(obstacle_contact(&ego, Vec2::new(20.0, 0.0), &obs, Vec2::new(25.0, 0.0)).is_none());
        let side = Rectangle::new(Vec2::new(30.0, 5.0), 0.0, 3.6, 1.6);
        assert!(obstacle_contact(&ego, Vec2::new(20.0, 0.0), &side, Vec2::zeros()).is_none());
    }

    #[test]
    fn circle_curvature_is_signed_and_exact() {
        let r = 34.0;
        let p = |a: f64| Vec2::new(r * a.cos(), r * a.sin());
        assert_relative_eq!(
            circumcircle_curvature(p(0.0), p(0.1), p(0.2)),
            1.0 / r,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            circumcircle_curvature(p(0.2), p(0.1), p(0.0)),
            -1.0 / r,
            epsilon = 1e-12
        );
    }

    #[test]
    fn nearest_point_flags_the_ends() {
        let pts = [
            Vec2::new(0.0, 3.0),
            Vec2::new(10.0, 3.0),
            Vec2::new(20.0, 3.0),
        ];
        let f = nearest_on_polyline(&pts, Vec2::new(12.0, 0.0)).expect("foot");
        assert_eq!(f.segment, 1);
        assert!(!f.beyond_end);
        assert_relative_eq!(f.point.x, 12.0, epsilon = 1e-12);
        let g = nearest_on_polyline(&pts, Vec2::new(25.0, 0.0)).expect("foot");
        assert!(g.beyond_end);
        let (q, t) = ray_polyline_hit(&pts, Vec2::zeros(), Vec2::new(1.0, 0.5)).expect("hit");
        assert_relative_eq!(t, 6.0, epsilon = 1e-12);
        assert_relative_eq!(q.x, 6.0, epsilon = 1e-12);
    }
}
