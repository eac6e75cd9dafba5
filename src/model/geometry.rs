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
/// points. Degenerate (zero-length) segments are skipped. Linear in the points: a brute-force
/// scan, the reference for [`IndexedPolyline::nearest`].
pub fn nearest_on_polyline(points: &[Vec2], p: Vec2) -> Option<PolylineFoot> {
    let mut best: Option<(f64, SegmentHit)> = None;
    for i in 0..points.len().saturating_sub(1) {
        if let Some((d2, hit)) = segment_hit(points, i, p)
            && best.is_none_or(|(bd, _)| d2 < bd)
        {
            best = Some((d2, hit));
        }
    }
    best.map(|(_, h)| h.foot(points))
}

/// The nearest point of one segment to a query point, without the tangent and end flags
/// that only the winning segment's [`PolylineFoot`] needs (a square root and two divisions
/// a segment saved).
#[derive(Debug, Clone, Copy)]
struct SegmentHit {
    segment: usize,
    point: Vec2,
    /// The clamped position along the segment.
    param: f64,
    /// The unclamped one (below 0 or above 1 beyond the segment's ends).
    raw: f64,
}

impl SegmentHit {
    /// The foot on `points` (the polyline the hit was found on).
    fn foot(self, points: &[Vec2]) -> PolylineFoot {
        let i = self.segment;
        let n = points.len();
        let e = points[i + 1] - points[i];
        PolylineFoot {
            point: self.point,
            segment: i,
            param: self.param,
            tangent: e / e.norm_squared().sqrt(),
            beyond_end: (i == 0 && self.raw < 0.0) || (i + 2 == n && self.raw > 1.0),
        }
    }
}

/// The best segment so far of [`IndexedPolyline::nearest`]'s descent: a [`SegmentHit`] with its
/// squared distance, infinite (and `segment` `usize::MAX`) before the first segment.
#[derive(Debug, Clone, Copy)]
struct Nearest {
    d2: f64,
    segment: usize,
    point: Vec2,
    param: f64,
    raw: f64,
}

impl Nearest {
    fn none() -> Self {
        Self {
            d2: f64::INFINITY,
            segment: usize::MAX,
            point: Vec2::zeros(),
            param: 0.0,
            raw: 0.0,
        }
    }

    /// The hit, `None` before the first segment.
    fn hit(self) -> Option<SegmentHit> {
        (self.segment != usize::MAX).then_some(SegmentHit {
            segment: self.segment,
            point: self.point,
            param: self.param,
            raw: self.raw,
        })
    }
}

/// The nearest point to `p` of segment `i` of `points` with its squared distance; `None` for
/// a degenerate (zero-length) segment.
#[inline]
fn segment_hit(points: &[Vec2], i: usize, p: Vec2) -> Option<(f64, SegmentHit)> {
    let (a, b) = (points[i], points[i + 1]);
    let e = b - a;
    let len2 = e.norm_squared();
    if len2.partial_cmp(&1e-18) != Some(Ordering::Greater) {
        return None;
    }
    let raw = (p - a).dot(&e) / len2;
    let s = raw.clamp(0.0, 1.0);
    let q = a + e * s;
    let d2 = (p - q).norm_squared();
    Some((
        d2,
        SegmentHit {
            segment: i,
            point: q,
            param: s,
            raw,
        },
    ))
}

/// An axis-aligned box around a run of consecutive segments of a polyline: a node of
/// [`IndexedPolyline`]'s tree.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Node {
    min: Vec2,
    max: Vec2,
    /// The segments `first..end` (segment i joins points i and i + 1).
    first: usize,
    end: usize,
    /// The two halves of the run, as indices into the node list; `None` for a leaf, whose
    /// segments are scanned.
    children: Option<[usize; 2]>,
}

impl Node {
    /// Squared distance from `p` to the box (0 inside).
    #[inline]
    fn distance2(&self, p: Vec2) -> f64 {
        let dx = (self.min.x - p.x).max(p.x - self.max.x).max(0.0);
        let dy = (self.min.y - p.y).max(p.y - self.max.y).max(0.0);
        dx * dx + dy * dy
    }

    /// Squared distance from the box `[lo, hi]` to this one (0 when they overlap).
    #[inline]
    fn box_distance2(&self, lo: Vec2, hi: Vec2) -> f64 {
        let dx = (self.min.x - hi.x).max(lo.x - self.max.x).max(0.0);
        let dy = (self.min.y - hi.y).max(lo.y - self.max.y).max(0.0);
        dx * dx + dy * dy
    }
}

/// Most segments of a leaf of [`IndexedPolyline`]'s tree.
const LEAF_SEGMENTS: usize = 8;

/// Deepest a stack of the tree's descent can be. A step pops one node and pushes at most its
/// two children, one level down, so the stack holds at most one waiting sibling a level plus
/// the node in hand; a balanced tree over at most `usize::MAX` segments has fewer than 64
/// levels.
const STACK: usize = 64 + 2;

/// A polyline with a tree of axis-aligned boxes over runs of consecutive segments (each node
/// the two halves of its run, leaves of at most [`LEAF_SEGMENTS`] segments), for
/// nearest-point and distance queries that give exactly the brute-force results
/// ([`nearest_on_polyline`], [`Rectangle::distance_to_polyline`]) in about O(log n) instead
/// of O(n) for a query near the polyline (a road edge of 3,300 points: a few dozen boxes and
/// segments instead of 3,300 segments). Build it once per polyline and query it many times.
///
/// // Why the pruning is exact. The brute-force nearest point is the first segment (lowest
/// // index) with the least computed squared distance d²: the argmin of (d², index) in
/// // lexicographic order, which does not depend on the order of the scan. A run of segments
/// // may be skipped when every one of them has d² > the best d² found so far; the box's
/// // distance is a lower bound of the distance to any point of its segments. The computed
/// // foot q = a + e·s can lie outside the exact segment by rounding (about 1e-16 of the
/// // coordinates), so each leaf's box is padded by 1e-9·(1 + the largest |coordinate|), far
/// // above that rounding: a point of a segment is then at least the pad inside its box on
/// // the side facing p, and the computed d² strictly exceeds the computed box distance²
/// // whenever it is skipped. An inner node's box is the union of its children's, so its
/// // computed distance is at most theirs (the clamped differences are monotone in the box's
/// // bounds, in floating point too): skipping a node skips only what its leaves would skip.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexedPolyline<'a> {
    points: &'a [Vec2],
    /// The tree, its root first; empty for fewer than two points.
    nodes: Vec<Node>,
    /// Every coordinate finite and moderate: otherwise the queries fall back to the scans
    /// (NaN makes the bounds meaningless, and huge values overflow the squares).
    prunable: bool,
    /// Every coordinate finite.
    finite: bool,
}

/// A point whose squared distances cannot overflow and whose bounds are meaningful.
#[inline]
fn prunable(p: Vec2) -> bool {
    p.x.abs() < 1e100 && p.y.abs() < 1e100
}

/// Append the subtree over the segments `first..end` (non-empty) of `points` to `nodes`;
/// returns its root's index.
fn build_node(points: &[Vec2], first: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let index = nodes.len();
    if end - first <= LEAF_SEGMENTS {
        // Plain comparisons rather than f64::min/max, whose NaN handling costs a few
        // instructions each: a box of a polyline with a NaN is never pruned with
        // (`prunable`), and for numbers both give the same bounds up to the sign of a zero,
        // which no distance to a box sees.
        let (mut lo_x, mut lo_y) = (points[first].x, points[first].y);
        let (mut hi_x, mut hi_y) = (lo_x, lo_y);
        let mut scale = 0.0f64;
        for q in &points[first..=end] {
            lo_x = if q.x < lo_x { q.x } else { lo_x };
            lo_y = if q.y < lo_y { q.y } else { lo_y };
            hi_x = if q.x > hi_x { q.x } else { hi_x };
            hi_y = if q.y > hi_y { q.y } else { hi_y };
            let a = q.x.abs();
            let b = q.y.abs();
            scale = if a > scale { a } else { scale };
            scale = if b > scale { b } else { scale };
        }
        let (min, max) = (Vec2::new(lo_x, lo_y), Vec2::new(hi_x, hi_y));
        let pad = 1e-9 * (1.0 + scale);
        nodes.push(Node {
            min: min - Vec2::new(pad, pad),
            max: max + Vec2::new(pad, pad),
            first,
            end,
            children: None,
        });
        return index;
    }
    // A placeholder, filled once the children's boxes are known.
    nodes.push(Node {
        min: Vec2::zeros(),
        max: Vec2::zeros(),
        first,
        end,
        children: None,
    });
    let mid = first + (end - first) / 2;
    let a = build_node(points, first, mid, nodes);
    let b = build_node(points, mid, end, nodes);
    let (na, nb) = (nodes[a], nodes[b]);
    nodes[index] = Node {
        min: Vec2::new(na.min.x.min(nb.min.x), na.min.y.min(nb.min.y)),
        max: Vec2::new(na.max.x.max(nb.max.x), na.max.y.max(nb.max.y)),
        first,
        end,
        children: Some([a, b]),
    };
    index
}

impl<'a> IndexedPolyline<'a> {
    /// Index `points` (any number; fewer than two gives an empty index whose queries find
    /// nothing, like the brute-force ones).
    pub fn new(points: &'a [Vec2]) -> Self {
        let segments = points.len().saturating_sub(1);
        let mut nodes = Vec::with_capacity(2 * segments.div_ceil(LEAF_SEGMENTS));
        if segments > 0 {
            build_node(points, 0, segments, &mut nodes);
        }
        let all_prunable = points.iter().all(|q| prunable(*q));
        Self {
            points,
            nodes,
            prunable: all_prunable,
            // A prunable coordinate is finite: only a polyline that is not needs the scan.
            finite: all_prunable || points.iter().all(|q| is_finite(*q)),
        }
    }

    /// The polyline's points.
    pub fn points(&self) -> &'a [Vec2] {
        self.points
    }

    /// `true` when every point is finite (`points().iter().all(is_finite)`, found once when
    /// the index is built).
    pub fn all_finite(&self) -> bool {
        self.finite
    }

    /// The nearest point of the polyline to `p`: the same foot as [`nearest_on_polyline`]
    /// (bit for bit), found by a descent of the tree, the nearer half first, that skips every
    /// box farther than the best foot so far.
    pub fn nearest(&self, p: Vec2) -> Option<PolylineFoot> {
        if !(self.prunable && prunable(p)) {
            return nearest_on_polyline(self.points, p);
        }
        let root = self.nodes.first()?;
        let mut best = Nearest::none();
        self.descend(0, root.distance2(p), p, &mut best);
        best.hit().map(|h| h.foot(self.points))
    }

    /// The descent of [`IndexedPolyline::nearest`] below node `k`, whose box lies `d2` (squared)
    /// from `p`: skipped when that is beyond the best so far, a leaf scanned, an inner node's
    /// nearer half first. Recursive: the depth is the balanced tree's, under 64.
    fn descend(&self, k: usize, d2: f64, p: Vec2, best: &mut Nearest) {
        if d2 > best.d2 {
            return;
        }
        let node = &self.nodes[k];
        match node.children {
            None => self.scan(node.first, node.end, p, best),
            Some([a, b]) => {
                let (da, db) = (self.nodes[a].distance2(p), self.nodes[b].distance2(p));
                let (near, far) = if db < da {
                    ((b, db), (a, da))
                } else {
                    ((a, da), (b, db))
                };
                self.descend(near.0, near.1, p, best);
                self.descend(far.0, far.1, p, best);
            }
        }
    }

    /// Fold the segments `first..end` into `best`, the least (d², segment index): each
    /// segment's d² by the arithmetic of [`segment_hit`] (so bit for bit the brute-force
    /// scan's), its foot kept only when it improves.
    fn scan(&self, first: usize, end: usize, p: Vec2, best: &mut Nearest) {
        let mut a = self.points[first];
        for i in first..end {
            let b = self.points[i + 1];
            let e = b - a;
            let len2 = e.norm_squared();
            if len2.partial_cmp(&1e-18) == Some(Ordering::Greater) {
                let raw = (p - a).dot(&e) / len2;
                let s = raw.clamp(0.0, 1.0);
                let q = a + e * s;
                let d2 = (p - q).norm_squared();
                if d2 < best.d2 || (d2 == best.d2 && i < best.segment) {
                    *best = Nearest {
                        d2,
                        segment: i,
                        point: q,
                        param: s,
                        raw,
                    };
                }
            }
            a = b;
        }
    }

    /// Euclidean distance from `rect` to the polyline (infinity for fewer than two points): the
    /// same value as [`Rectangle::distance_to_polyline`], with the boxes (runs, and single
    /// segments) that lie farther from the rectangle's bounding box than the best distance so
    /// far skipped.
    pub fn distance_to_rectangle(&self, rect: &Rectangle) -> f64 {
        let v = rect.vertices();
        let lo = Vec2::new(
            v.iter().map(|q| q.x).fold(f64::INFINITY, f64::min),
            v.iter().map(|q| q.y).fold(f64::INFINITY, f64::min),
        );
        let hi = Vec2::new(
            v.iter().map(|q| q.x).fold(f64::NEG_INFINITY, f64::max),
            v.iter().map(|q| q.y).fold(f64::NEG_INFINITY, f64::max),
        );
        self.min_segment_distance(lo, hi, |a, b| rect.distance_to_segment(a, b))
            .unwrap_or_else(|| rect.distance_to_polyline(self.points))
    }

    /// The least `segment_distance(a, b)` over the polyline's segments a → b, for a shape
    /// that lies inside the axis-aligned box `[lo, hi]` and whose `segment_distance` is its
    /// Euclidean distance to a segment (infinity for fewer than two points). `None` when the
    /// tree cannot prune (a non-finite or huge coordinate): scan the segments instead.
    ///
    /// // The minimum of the per-segment distances does not depend on the order; a box is
    /// // skipped only when it lies more than 1e-6·(1 + best) m beyond the best distance from
    /// // the shape's bounding box. The distance from a shape to a segment is at least the
    /// // distance between their bounding boxes, so a skipped segment could have lowered the
    /// // minimum only by an error of `segment_distance` above 1e-6 m (parry's cuboid–segment
    /// // distance and the closed forms of the collision checks agree to 1e-9).
    pub fn min_segment_distance(
        &self,
        lo: Vec2,
        hi: Vec2,
        segment_distance: impl Fn(Vec2, Vec2) -> f64,
    ) -> Option<f64> {
        self.min_segment_distance_below(lo, hi, f64::INFINITY, |a, b, _| segment_distance(a, b))
    }

    /// [`IndexedPolyline::min_segment_distance`] for a caller that needs the distance only
    /// when it is below `bound` (a running minimum): the least of `bound` and the per-segment
    /// distances. The answer is the same value as `min(bound, min_segment_distance(…))`, bit
    /// for bit, but the descent starts with `bound` as its best so far and skips every box
    /// beyond it, so a shape far from its closest approach so far visits few boxes.
    /// `segment_distance(a, b, best)` is given the best so far and may answer any number
    /// ≥ `best` instead of the distance when it can show (a cheaper lower bound) that the
    /// distance is at least `best`; otherwise it answers the distance.
    ///
    /// // Why the value is the same. Let d be the unbounded minimum and s its segment. In
    /// // either descent the best so far never drops below d, and s's box lies no farther
    /// // than d (up to the rounding the margin covers), so s is never skipped; when s is
    /// // measured the best so far is above d (then the lower bound is at most d, and s's
    /// // distance is computed) or already d. So when d < bound both return d, the minimum
    /// // of computed values of which d is the least. When d ≥ bound, every number folded
    /// // in is ≥ bound, and the answer is `bound`.
    pub fn min_segment_distance_below(
        &self,
        lo: Vec2,
        hi: Vec2,
        bound: f64,
        segment_distance: impl Fn(Vec2, Vec2, f64) -> f64,
    ) -> Option<f64> {
        if !(self.prunable && prunable(lo) && prunable(hi)) {
            return None;
        }
        // A NaN bound bounds nothing.
        let bound = if bound.is_nan() { f64::INFINITY } else { bound };
        let Some(root) = self.nodes.first() else {
            return Some(bound);
        };
        // The squared margin: boxes are compared by their squared distances (no square
        // root, and the same order as the distances).
        let margin2 = |best: f64| {
            let m = best + 1e-6 * (1.0 + best);
            m * m
        };
        // One segment folded into `best`, skipped when its own box is beyond the margin.
        let fold = |best: f64, i: usize| {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let dx = (a.x.min(b.x) - hi.x).max(lo.x - a.x.max(b.x)).max(0.0);
            let dy = (a.y.min(b.y) - hi.y).max(lo.y - a.y.max(b.y)).max(0.0);
            if dx * dx + dy * dy > margin2(best) {
                best
            } else {
                best.min(segment_distance(a, b, best))
            }
        };
        let mut best = bound;
        let mut stack = [(0usize, 0.0f64); STACK];
        stack[0] = (0, root.box_distance2(lo, hi));
        let mut len = 1;
        while len > 0 {
            len -= 1;
            let (k, d2) = stack[len];
            if d2 > margin2(best) {
                continue;
            }
            let node = &self.nodes[k];
            match node.children {
                None => best = (node.first..node.end).fold(best, fold),
                Some([a, b]) => {
                    let da = self.nodes[a].box_distance2(lo, hi);
                    let db = self.nodes[b].box_distance2(lo, hi);
                    let (near, far) = if db < da {
                        ((b, db), (a, da))
                    } else {
                        ((a, da), (b, db))
                    };
                    stack[len] = far;
                    stack[len + 1] = near;
                    len += 2;
                }
            }
        }
        Some(best)
    }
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
    use proptest::prelude::Strategy;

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

    /// A random polyline: a walk of `n` points with steps of random length and heading,
    /// sometimes repeating a point (a degenerate segment).
    fn polyline_strategy() -> impl Strategy<Value = Vec<Vec2>> {
        (
            2usize..300,
            -500.0f64..500.0,
            -500.0f64..500.0,
            proptest::collection::vec((0.0f64..20.0, -3.2f64..3.2, 0u8..20), 300),
        )
            .prop_map(|(n, x0, y0, steps)| {
                let mut p = Vec2::new(x0, y0);
                let mut out = vec![p];
                for &(len, heading, repeat) in steps.iter().take(n - 1) {
                    if repeat != 0 {
                        p += Vec2::new(heading.cos(), heading.sin()) * len;
                    }
                    out.push(p);
                }
                out
            })
    }

    proptest::proptest! {
        #[test]
        fn indexed_nearest_point_is_the_brute_force_foot(
            points in polyline_strategy(),
            queries in proptest::collection::vec((-700.0f64..700.0, -700.0f64..700.0), 40),
        ) {
            let index = IndexedPolyline::new(&points);
            for (x, y) in queries {
                let p = Vec2::new(x, y);
                proptest::prop_assert_eq!(index.nearest(p), nearest_on_polyline(&points, p));
            }
            // Points on the polyline's own vertices and segment midpoints: exact ties.
            for w in points.windows(2) {
                for p in [w[0], (w[0] + w[1]) * 0.5] {
                    proptest::prop_assert_eq!(index.nearest(p), nearest_on_polyline(&points, p));
                }
            }
        }

        #[test]
        fn indexed_rectangle_distance_is_the_brute_force_distance(
            points in polyline_strategy(),
            rects in proptest::collection::vec(
                (-700.0f64..700.0, -700.0f64..700.0, -3.2f64..3.2, 0.5f64..6.0, 0.5f64..3.0),
                10,
            ),
        ) {
            let index = IndexedPolyline::new(&points);
            for (x, y, yaw, l, w) in rects {
                let r = Rectangle::new(Vec2::new(x, y), yaw, l, w);
                proptest::prop_assert_eq!(
                    index.distance_to_rectangle(&r),
                    r.distance_to_polyline(&points)
                );
            }
        }
    }

    /// A long polyline like a road edge: 1,000 to 5,000 points, steps of 0–30 m whose
    /// heading drifts (a winding road, some steps repeating a point), so that many boxes lie
    /// near each other and the descent's pruning is exercised.
    fn long_polyline_strategy() -> impl Strategy<Value = Vec<Vec2>> {
        (
            1000usize..5000,
            proptest::collection::vec((0.0f64..30.0, -0.3f64..0.3, 0u8..30), 5000),
        )
            .prop_map(|(n, steps)| {
                let mut p = Vec2::new(-1000.0, 250.0);
                let mut heading = 0.0f64;
                let mut out = vec![p];
                for &(len, turn, repeat) in steps.iter().take(n - 1) {
                    heading = (heading + turn).clamp(-1.3, 1.3);
                    if repeat != 0 {
                        p += Vec2::new(heading.cos(), heading.sin()) * len;
                    }
                    out.push(p);
                }
                out
            })
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn indexed_queries_match_the_brute_force_on_long_polylines(
            points in long_polyline_strategy(),
            near in proptest::collection::vec(
                (0usize..5000, -40.0f64..40.0, -40.0f64..40.0, -3.2f64..3.2),
                60,
            ),
        ) {
            let index = IndexedPolyline::new(&points);
            // Queries within 40 m of a point of the polyline, where the boxes overlap and
            // the pruning has to be exact, and a car there for the distance.
            for (k, (i, dx, dy, yaw)) in near.into_iter().enumerate() {
                let p = points[i % points.len()] + Vec2::new(dx, dy);
                proptest::prop_assert_eq!(index.nearest(p), nearest_on_polyline(&points, p));
                if k % 4 == 0 {
                    let r = Rectangle::new(p, yaw, 4.4, 1.7);
                    proptest::prop_assert_eq!(
                        index.distance_to_rectangle(&r),
                        r.distance_to_polyline(&points)
                    );
                }
            }
            // Exact ties on the vertices and midpoints of a stretch of the polyline.
            for w in points.windows(2).step_by(7) {
                for p in [w[0], (w[0] + w[1]) * 0.5] {
                    proptest::prop_assert_eq!(index.nearest(p), nearest_on_polyline(&points, p));
                }
            }
        }
    }

    #[test]
    fn indexed_queries_match_the_brute_force_on_the_turns_edges() {
        use crate::model::scenario::ScenarioSpec;
        let scenario = ScenarioSpec::from_value(serde_json::json!({
            "builtin": "ninety_degree_turn", "speed_kmh": 30.0, "exit_length": 300.0
        }))
        .and_then(|s| s.resolve())
        .expect("the built-in turn resolves");
        assert!(!scenario.road_edges.is_empty());
        for edge in &scenario.road_edges {
            let points = edge.points.as_slice();
            assert!(points.len() > 50, "a long polyline: {}", points.len());
            let index = IndexedPolyline::new(points);
            let (lo, hi) = points.iter().fold(
                (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY)),
                |(lo, hi), q| (lo.inf(q), hi.sup(q)),
            );
            // A 60 × 60 grid over the edge's box widened by 20 m, and a car on each point.
            let mut checked = 0;
            for i in 0..60 {
                for j in 0..60 {
                    let p = Vec2::new(
                        lo.x - 20.0 + (hi.x - lo.x + 40.0) * i as f64 / 59.0,
                        lo.y - 20.0 + (hi.y - lo.y + 40.0) * j as f64 / 59.0,
                    );
                    assert_eq!(index.nearest(p), nearest_on_polyline(points, p), "at {p:?}");
                    if (i + j) % 7 == 0 {
                        let r = Rectangle::new(p, 0.1 * i as f64, 4.4, 1.7);
                        assert_eq!(
                            index.distance_to_rectangle(&r),
                            r.distance_to_polyline(points)
                        );
                    }
                    checked += 1;
                }
            }
            assert_eq!(checked, 3600);
        }
    }

    #[test]
    fn indexed_queries_fall_back_on_non_finite_input() {
        let pts = [
            Vec2::new(0.0, 0.0),
            Vec2::new(f64::NAN, 1.0),
            Vec2::new(2.0, 0.0),
        ];
        let index = IndexedPolyline::new(&pts);
        let p = Vec2::new(1.0, -1.0);
        assert_eq!(
            format!("{:?}", index.nearest(p)),
            format!("{:?}", nearest_on_polyline(&pts, p))
        );
        let good = [Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0)];
        let index = IndexedPolyline::new(&good);
        let nan = Vec2::new(f64::NAN, 0.0);
        assert_eq!(
            format!("{:?}", index.nearest(nan)),
            format!("{:?}", nearest_on_polyline(&good, nan))
        );
        assert!(
            IndexedPolyline::new(&good[..1])
                .nearest(Vec2::zeros())
                .is_none()
        );
        assert_eq!(
            IndexedPolyline::new(&good[..1]).distance_to_rectangle(&Rectangle::new(
                Vec2::zeros(),
                0.0,
                1.0,
                1.0
            )),
            f64::INFINITY
        );
    }
}
