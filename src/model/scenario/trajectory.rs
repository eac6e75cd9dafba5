//! Obstacle trajectories with analytic derivatives: constant velocity, the sigmoid paths of
//! the paper (eq. 47, Table 2) and timed waypoints.

use serde::{Deserialize, Serialize};

use crate::model::types::Vec2;

/// The sigmoid of the paper, sig(t, a, b) = 1 / (1 + e^{−a(t−b)}) (eq. 47).
pub fn sig(t: f64, a: f64, b: f64) -> f64 {
    1.0 / (1.0 + (-a * (t - b)).exp())
}

/// sig and its first three derivatives in t: s' = a·s(1−s), s'' = a²·s(1−s)(1−2s),
/// s''' = a³·s(1−s)(1−6s+6s²).
fn sig_derivatives(t: f64, a: f64, b: f64) -> [f64; 4] {
    let s = sig(t, a, b);
    let q = s * (1.0 - s);
    [
        s,
        a * q,
        a * a * q * (1.0 - 2.0 * s),
        a * a * a * q * (1.0 - 6.0 * s + 6.0 * s * s),
    ]
}

/// How an obstacle moves. Positions are the rectangle's centre, world frame.
///
/// In a spec it is written internally tagged, `{"type": "sigmoid", ...}`, through
/// [`tagged`]; the derives here are the externally tagged form used underneath, which keeps
/// the path of an error inside a variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Trajectory {
    /// p(t) = position + velocity·t.
    ConstantVelocity {
        /// Position at t = 0, m (`[x, y]` or `{x, y}`).
        #[serde(deserialize_with = "super::point::one")]
        position: Vec2,
        /// Velocity, m/s.
        #[serde(default = "zero_vec")]
        velocity: Vec2,
        /// Fixed yaw, rad; absent: along the velocity (0 when standing).
        #[serde(default)]
        yaw: Option<f64>,
    },
    /// p(t) = start + velocity·t + amplitude·sig(t, rate, midpoint) (the form of Table 2,
    /// eq. 47).
    Sigmoid {
        /// Position at t = 0 without the sigmoid term, m (`[x, y]` or `{x, y}`).
        #[serde(deserialize_with = "super::point::one")]
        start: Vec2,
        /// Velocity of the base motion, m/s.
        #[serde(default = "zero_vec")]
        velocity: Vec2,
        /// Displacement the sigmoid adds from t = −∞ to +∞, m.
        amplitude: Vec2,
        /// The sigmoid's a of eq. 47, 1/s.
        rate: f64,
        /// The sigmoid's b of eq. 47 (time of the half-way point), s.
        midpoint: f64,
        /// Fixed yaw, rad; absent: along the path.
        #[serde(default)]
        yaw: Option<f64>,
    },
    /// A C¹ path through timed waypoints (cubic Hermite with Catmull-Rom tangents), held at
    /// the end tangents' constant velocity outside the time span.
    Waypoints {
        /// At least two points with strictly increasing times.
        points: Vec<Waypoint>,
        /// Fixed yaw, rad; absent: along the path.
        #[serde(default)]
        yaw: Option<f64>,
    },
}

/// Serde adapters writing a [`Trajectory`] as `{"type": variant, ...fields}`; use with
/// `#[serde(with = "tagged")]`. Errors inside keep their JSON pointer.
pub mod tagged {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use serde_json::{Map, Value};

    use super::Trajectory;
    use crate::model::scenario::spec::{from_value_at, marked_error};

    /// Write `{"type": variant, ...}`.
    pub fn serialize<S: Serializer>(t: &Trajectory, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::Error;
        let v = serde_json::to_value(t).map_err(S::Error::custom)?;
        let Value::Object(outer) = v else {
            return Err(S::Error::custom("trajectory is not an object"));
        };
        let mut out = Map::new();
        for (name, inner) in outer {
            out.insert("type".into(), Value::String(name));
            if let Value::Object(fields) = inner {
                out.extend(fields);
            }
        }
        Value::Object(out).serialize(s)
    }

    /// Read `{"type": variant, ...}`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Trajectory, D::Error> {
        use serde::de::Error;
        let v = Value::deserialize(d)?;
        let Value::Object(mut m) = v else {
            return Err(D::Error::custom("a trajectory must be an object"));
        };
        let name = match m.remove("type") {
            Some(Value::String(n)) => n,
            _ => {
                return Err(D::Error::custom(marked_error(
                    "/type",
                    "missing: constant_velocity, sigmoid or waypoints",
                )));
            }
        };
        let mut ext = Map::new();
        ext.insert(name, Value::Object(m));
        from_value_at::<Trajectory>(Value::Object(ext), "").map_err(|e| {
            let pointer = if e.pointer.is_empty() {
                "/type"
            } else {
                &e.pointer
            };
            D::Error::custom(marked_error(pointer, &e.message))
        })
    }
}

fn zero_vec() -> Vec2 {
    Vec2::zeros()
}

/// One timed waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time, s.
    pub t: f64,
    /// Centre position, m (`[x, y]` or `{x, y}`).
    #[serde(deserialize_with = "super::point::one")]
    pub position: Vec2,
}

/// An obstacle's planar motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Centre position, m.
    pub position: Vec2,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// Acceleration, m/s².
    pub acceleration: Vec2,
    /// Yaw, rad.
    pub yaw: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Yaw acceleration, rad/s².
    pub yaw_acceleration: f64,
}

impl Trajectory {
    /// Position and its first three time derivatives at `t`.
    fn derivatives(&self, t: f64) -> [Vec2; 4] {
        match self {
            Trajectory::ConstantVelocity {
                position, velocity, ..
            } => [
                position + velocity * t,
                *velocity,
                Vec2::zeros(),
                Vec2::zeros(),
            ],
            Trajectory::Sigmoid {
                start,
                velocity,
                amplitude,
                rate,
                midpoint,
                ..
            } => {
                let s = sig_derivatives(t, *rate, *midpoint);
                [
                    start + velocity * t + amplitude * s[0],
                    velocity + amplitude * s[1],
                    amplitude * s[2],
                    amplitude * s[3],
                ]
            }
            Trajectory::Waypoints { points, .. } => hermite(points, t),
        }
    }

    fn fixed_yaw(&self) -> Option<f64> {
        match self {
            Trajectory::ConstantVelocity { yaw, .. }
            | Trajectory::Sigmoid { yaw, .. }
            | Trajectory::Waypoints { yaw, .. } => *yaw,
        }
    }

    /// The state at `t`, with the yaw along the path unless fixed:
    /// ψ = atan2(ẏ, ẋ), ψ̇ = N/Q with N = ẋÿ − ẏẍ, Q = ẋ² + ẏ², and
    /// ψ̈ = (Ṅ·Q − N·Q̇)/Q² with Ṅ = ẋ·y⃛ − ẏ·x⃛ (the ẍÿ terms cancel), Q̇ = 2(ẋẍ + ẏÿ).
    pub fn state(&self, t: f64) -> MotionState {
        let [p, v, a, j] = self.derivatives(t);
        let (yaw, yaw_rate, yaw_acceleration) = match self.fixed_yaw() {
            Some(yaw) => (yaw, 0.0, 0.0),
            None => {
                let q = v.norm_squared();
                if q < 1e-12 {
                    (0.0, 0.0, 0.0)
                } else {
                    let n = v.x * a.y - v.y * a.x;
                    let n_dot = v.x * j.y - v.y * j.x;
                    let q_dot = 2.0 * (v.x * a.x + v.y * a.y);
                    (v.y.atan2(v.x), n / q, (n_dot * q - n * q_dot) / (q * q))
                }
            }
        };
        MotionState {
            position: p,
            velocity: v,
            acceleration: a,
            yaw,
            yaw_rate,
            yaw_acceleration,
        }
    }

    /// Problems with the trajectory's numbers, as (relative JSON pointer, message).
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let finite = |v: &Vec2| v.x.is_finite() && v.y.is_finite();
        match self {
            Trajectory::ConstantVelocity {
                position, velocity, ..
            } => {
                if !finite(position) {
                    out.push(("/position".into(), "must be finite".into()));
                }
                if !finite(velocity) {
                    out.push(("/velocity".into(), "must be finite".into()));
                }
            }
            Trajectory::Sigmoid {
                start,
                velocity,
                amplitude,
                rate,
                midpoint,
                ..
            } => {
                for (name, v) in [
                    ("start", start),
                    ("velocity", velocity),
                    ("amplitude", amplitude),
                ] {
                    if !finite(v) {
                        out.push((format!("/{name}"), "must be finite".into()));
                    }
                }
                if !(rate.is_finite() && *rate > 0.0) {
                    out.push(("/rate".into(), "must be a positive number".into()));
                }
                if !midpoint.is_finite() {
                    out.push(("/midpoint".into(), "must be finite".into()));
                }
            }
            Trajectory::Waypoints { points, .. } => {
                if points.len() < 2 {
                    out.push(("/points".into(), "needs at least two waypoints".into()));
                }
                for (i, w) in points.iter().enumerate() {
                    if !(w.t.is_finite() && finite(&w.position)) {
                        out.push((format!("/points/{i}"), "must be finite".into()));
                    }
                    if i > 0 && (w.t.is_nan() || w.t <= points[i - 1].t) {
                        out.push((format!("/points/{i}/t"), "times must increase".into()));
                    }
                }
            }
        }
        if let Some(yaw) = self.fixed_yaw()
            && !yaw.is_finite()
        {
            out.push(("/yaw".into(), "must be finite".into()));
        }
        out
    }
}

/// Catmull-Rom tangents (one-sided at the ends) and the cubic Hermite basis.
fn hermite(points: &[Waypoint], t: f64) -> [Vec2; 4] {
    let n = points.len();
    if n == 0 {
        return [Vec2::zeros(); 4];
    }
    if n == 1 {
        return [
            points[0].position,
            Vec2::zeros(),
            Vec2::zeros(),
            Vec2::zeros(),
        ];
    }
    let tangent = |i: usize| -> Vec2 {
        let (a, b) = if i == 0 {
            (0, 1)
        } else if i == n - 1 {
            (n - 2, n - 1)
        } else {
            (i - 1, i + 1)
        };
        (points[b].position - points[a].position) / (points[b].t - points[a].t)
    };
    if t <= points[0].t {
        let v = tangent(0);
        return [
            points[0].position + v * (t - points[0].t),
            v,
            Vec2::zeros(),
            Vec2::zeros(),
        ];
    }
    if t >= points[n - 1].t {
        let v = tangent(n - 1);
        return [
            points[n - 1].position + v * (t - points[n - 1].t),
            v,
            Vec2::zeros(),
            Vec2::zeros(),
        ];
    }
    let i = points
        .partition_point(|w| w.t <= t)
        .saturating_sub(1)
        .min(n - 2);
    let (p0, p1) = (points[i].position, points[i + 1].position);
    let h = points[i + 1].t - points[i].t;
    let (m0, m1) = (tangent(i) * h, tangent(i + 1) * h);
    let s = (t - points[i].t) / h;
    let (s2, s3) = (s * s, s * s * s);
    // Basis h00 = 2s³−3s²+1, h10 = s³−2s²+s, h01 = −2s³+3s², h11 = s³−s², in s = (t−t_i)/h.
    let pos = p0 * (2.0 * s3 - 3.0 * s2 + 1.0)
        + m0 * (s3 - 2.0 * s2 + s)
        + p1 * (-2.0 * s3 + 3.0 * s2)
        + m1 * (s3 - s2);
    let d1 = p0 * (6.0 * s2 - 6.0 * s)
        + m0 * (3.0 * s2 - 4.0 * s + 1.0)
        + p1 * (-6.0 * s2 + 6.0 * s)
        + m1 * (3.0 * s2 - 2.0 * s);
    let d2 = p0 * (12.0 * s - 6.0)
        + m0 * (6.0 * s - 4.0)
        + p1 * (-12.0 * s + 6.0)
        + m1 * (6.0 * s - 2.0);
    let d3 = p0 * 12.0 + m0 * 6.0 - p1 * 12.0 + m1 * 6.0;
    [pos, d1 / h, d2 / (h * h), d3 / (h * h * h)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_fd(tr: &Trajectory, t: f64) {
        let h = 1e-5;
        let (a, b, c) = (tr.state(t - h), tr.state(t), tr.state(t + h));
        let dv = (c.position - a.position) / (2.0 * h);
        let da = (c.velocity - a.velocity) / (2.0 * h);
        let dr = (c.yaw - a.yaw) / (2.0 * h);
        let drr = (c.yaw_rate - a.yaw_rate) / (2.0 * h);
        assert!(
            (dv - b.velocity).norm() < 1e-6 * (1.0 + b.velocity.norm()),
            "{dv} {}",
            b.velocity
        );
        assert!((da - b.acceleration).norm() < 1e-5 * (1.0 + b.acceleration.norm()));
        assert!((dr - b.yaw_rate).abs() < 1e-6 * (1.0 + b.yaw_rate.abs()));
        assert!((drr - b.yaw_acceleration).abs() < 1e-4 * (1.0 + b.yaw_acceleration.abs()));
    }

    #[test]
    fn sigmoid_derivatives_match_finite_differences() {
        let tr = Trajectory::Sigmoid {
            start: Vec2::new(-2.0, -6.0),
            velocity: Vec2::new(22.0, 0.0),
            amplitude: Vec2::new(2.3, 7.0),
            rate: 4.55,
            midpoint: 6.1,
            yaw: None,
        };
        for t in [0.0, 5.5, 6.0, 6.1, 6.4, 7.0, 9.0] {
            check_fd(&tr, t);
        }
    }

    #[test]
    fn waypoint_derivatives_match_finite_differences_inside_segments() {
        let tr = Trajectory::Waypoints {
            points: vec![
                Waypoint {
                    t: 0.0,
                    position: Vec2::new(0.0, 0.0),
                },
                Waypoint {
                    t: 1.0,
                    position: Vec2::new(10.0, 1.0),
                },
                Waypoint {
                    t: 2.5,
                    position: Vec2::new(25.0, -1.0),
                },
                Waypoint {
                    t: 4.0,
                    position: Vec2::new(40.0, 0.0),
                },
            ],
            yaw: None,
        };
        for t in [0.3, 0.7, 1.6, 2.2, 3.3] {
            check_fd(&tr, t);
        }
        // Passes through its points.
        assert!((tr.state(2.5).position - Vec2::new(25.0, -1.0)).norm() < 1e-12);
    }
}
