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
    /// The extrapolation of a measured state (an assessment's obstacles,
    /// [`crate::model::assess`]): the velocity turns at the constant rate `yaw_rate` ω while
    /// its rotating-frame part grows linearly, v(t) = e^{iωt}·(v₀ + b·t) in complex notation
    /// with b = a₀ − iω·v₀, so that v(0) = v₀ and v̇(0) = a₀ (constant acceleration for
    /// ω = 0; constant speed on a circle of radius |v₀|/ω for a₀ = iω·v₀, the centripetal
    /// acceleration alone). The yaw is `yaw` + ω·t.
    ConstantAcceleration {
        /// Position at t = 0, m (`[x, y]` or `{x, y}`).
        #[serde(deserialize_with = "super::point::one")]
        position: Vec2,
        /// Velocity at t = 0, m/s.
        #[serde(default = "zero_vec")]
        velocity: Vec2,
        /// Acceleration at t = 0, m/s².
        #[serde(default = "zero_vec")]
        acceleration: Vec2,
        /// Yaw rate ω, rad/s (default 0).
        #[serde(default)]
        yaw_rate: f64,
        /// Yaw at t = 0, rad; absent: along the velocity (0 when standing).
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
            Trajectory::ConstantAcceleration {
                position,
                velocity,
                acceleration,
                yaw_rate,
                ..
            } => turning(*position, *velocity, *acceleration, *yaw_rate, t),
        }
    }

    fn fixed_yaw(&self) -> Option<f64> {
        match self {
            Trajectory::ConstantVelocity { yaw, .. }
            | Trajectory::Sigmoid { yaw, .. }
            | Trajectory::Waypoints { yaw, .. }
            | Trajectory::ConstantAcceleration { yaw, .. } => *yaw,
        }
    }

    /// The state at `t`, with the yaw along the path unless fixed:
    /// ψ = atan2(ẏ, ẋ), ψ̇ = N/Q with N = ẋÿ − ẏẍ, Q = ẋ² + ẏ², and
    /// ψ̈ = (Ṅ·Q − N·Q̇)/Q² with Ṅ = ẋ·y⃛ − ẏ·x⃛ (the ẍÿ terms cancel), Q̇ = 2(ẋẍ + ẏÿ).
    pub fn state(&self, t: f64) -> MotionState {
        let [p, v, a, j] = self.derivatives(t);
        let (yaw, yaw_rate, yaw_acceleration) = match (self, self.fixed_yaw()) {
            (
                Trajectory::ConstantAcceleration {
                    yaw_rate: w,
                    yaw: Some(yaw),
                    ..
                },
                _,
            ) => (yaw + w * t, *w, 0.0),
            (_, Some(yaw)) => (yaw, 0.0, 0.0),
            (_, None) => {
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
            Trajectory::ConstantAcceleration {
                position,
                velocity,
                acceleration,
                yaw_rate,
                ..
            } => {
                for (name, v) in [
                    ("position", position),
                    ("velocity", velocity),
                    ("acceleration", acceleration),
                ] {
                    if !finite(v) {
                        out.push((format!("/{name}"), "must be finite".into()));
                    }
                }
                if !yaw_rate.is_finite() {
                    out.push(("/yaw_rate".into(), "must be finite".into()));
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

/// Position and its first three derivatives of [`Trajectory::ConstantAcceleration`], in
/// complex notation (x + iy): with z = e^{iωt} and b = a₀ − iω·v₀,
/// v = z·(v₀ + b·t), a = z·(iω·(v₀ + b·t) + b), j = z·(−ω²·(v₀ + b·t) + 2iω·b) and
/// p = p₀ + v₀·E₁ + b·E₂, E₁ = ∫₀ᵗ e^{iωs} ds, E₂ = ∫₀ᵗ s·e^{iωs} ds. The integrals are
/// summed as power series for |ωt| < 1 (where the closed forms cancel), else
/// E₁ = (z − 1)/(iω), E₂ = t·z/(iω) + (z − 1)/ω².
fn turning(p0: Vec2, v0: Vec2, a0: Vec2, w: f64, t: f64) -> [Vec2; 4] {
    use nalgebra::Complex;
    let c = |v: Vec2| Complex::new(v.x, v.y);
    let back = |z: Complex<f64>| Vec2::new(z.re, z.im);
    let i = Complex::new(0.0, 1.0);
    let (v0c, a0c) = (c(v0), c(a0));
    let b = a0c - i * w * v0c;
    let z = Complex::new(0.0, w * t).exp();
    let x = w * t;
    let (e1, e2) = if x.abs() < 1.0 {
        let (e1, e2) = integral_series(x);
        (e1 * t, e2 * t * t)
    } else {
        let e1 = (z - 1.0) / (i * w);
        (e1, z * t / (i * w) + (z - 1.0) / (w * w))
    };
    let u = v0c + b * t;
    [
        p0 + back(v0c * e1 + b * e2),
        back(z * u),
        back(z * (i * w * u + b)),
        back(z * (-(w * w) * u + i * 2.0 * w * b)),
    ]
}

/// Σₙ (ix)ⁿ/(n+1)! and Σₙ (ix)ⁿ/(n!·(n+2)) for |x| < 1, the series of [`turning`]'s E₁/t and
/// E₂/t²; 20 terms: 1/20! < 1e-18.
///
/// Term n is real for even n and imaginary for odd n, and each is smaller than the one two
/// before it (the ratios are x²/((n+2)(n+3)) and x²/((n+1)(n+4)), at most x²/4). Once two terms in a row leave both sums bit for
/// bit unchanged, so would every later one (rounding to nearest is monotone: a smaller
/// addend of an unchanged part rounds away too), so the loop stops there with the 20-term
/// sums exactly: after a few terms for small x.
fn integral_series(x: f64) -> (nalgebra::Complex<f64>, nalgebra::Complex<f64>) {
    use nalgebra::Complex;
    let i = Complex::new(0.0, 1.0);
    let (mut e1, mut e2) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
    let mut power_over_factorial = Complex::new(1.0, 0.0); // (ix)ⁿ/n!
    let mut unchanged = 0;
    for n in 0..20 {
        let nf = n as f64;
        let next1 = e1 + power_over_factorial / (nf + 1.0);
        let next2 = e2 + power_over_factorial / (nf + 2.0);
        unchanged = if next1 == e1 && next2 == e2 {
            unchanged + 1
        } else {
            0
        };
        (e1, e2) = (next1, next2);
        if unchanged == 2 {
            break;
        }
        power_over_factorial *= i * x / (nf + 1.0);
    }
    (e1, e2)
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

    fn turning_case(w: f64, a0: Vec2) -> Trajectory {
        Trajectory::ConstantAcceleration {
            position: Vec2::new(3.0, -2.0),
            velocity: Vec2::new(20.0, 1.5),
            acceleration: a0,
            yaw_rate: w,
            yaw: None,
        }
    }

    /// The series stops early only where the remaining terms cannot change a bit: the
    /// same sums as all 20 terms, compared bit for bit over |x| < 1.
    #[test]
    fn the_integral_series_stops_early_with_the_twenty_term_sums() {
        use nalgebra::Complex;
        let full = |x: f64| {
            let i = Complex::new(0.0, 1.0);
            let (mut e1, mut e2) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
            let mut p = Complex::new(1.0, 0.0);
            for n in 0..20 {
                let nf = n as f64;
                e1 += p / (nf + 1.0);
                e2 += p / (nf + 2.0);
                p *= i * x / (nf + 1.0);
            }
            (e1, e2)
        };
        let mut xs = vec![0.0, -0.0, 1e-300, 1e-12, 1e-7, 0.999_999, -0.999_999];
        xs.extend((-20_000..20_000).map(|k| f64::from(k) * 4.99e-5));
        xs.extend((1..300).map(|k| 0.9f64.powi(k)));
        for x in xs {
            let (a1, a2) = integral_series(x);
            let (b1, b2) = full(x);
            for (a, b) in [
                (a1.re, b1.re),
                (a1.im, b1.im),
                (a2.re, b2.re),
                (a2.im, b2.im),
            ] {
                assert_eq!(a.to_bits(), b.to_bits(), "x {x}: {a} against {b}");
            }
        }
    }

    #[test]
    fn constant_acceleration_derivatives_match_finite_differences() {
        // Both branches of the integrals: the series (|ωt| < 1) and the closed forms.
        for w in [0.0, 1e-7, 0.05, -0.3, 0.9, 2.5] {
            let tr = turning_case(w, Vec2::new(0.7, -1.1));
            for t in [0.0, 0.2, 0.39, 0.41, 1.0, 3.7] {
                check_fd(&tr, t);
            }
        }
    }

    #[test]
    fn constant_acceleration_limits_are_the_closed_forms() {
        // ω = 0: p₀ + v₀t + ½a₀t².
        let a0 = Vec2::new(0.7, -1.1);
        let tr = turning_case(0.0, a0);
        for t in [0.5, 2.0, 4.0] {
            let expected = Vec2::new(3.0, -2.0) + Vec2::new(20.0, 1.5) * t + a0 * (0.5 * t * t);
            assert!((tr.state(t).position - expected).norm() < 1e-9);
            assert!((tr.state(t).acceleration - a0).norm() < 1e-12);
        }
        // The centripetal acceleration alone (a₀ = iω·v₀): a circle of radius |v₀|/ω at
        // constant speed, the yaw turning at ω; on both sides of the series' bound.
        for w in [0.2, -0.45] {
            let v0 = Vec2::new(20.0, 1.5);
            let tr = turning_case(w, Vec2::new(-w * v0.y, w * v0.x));
            let r = v0.norm() / w.abs();
            // The centre: from p₀, r to the left of v₀ for ω > 0.
            let n = Vec2::new(-v0.y, v0.x) / v0.norm() * (r * w.signum());
            let centre = Vec2::new(3.0, -2.0) + n;
            for t in [0.0, 1.0, 2.2, 5.0, 9.0] {
                let m = tr.state(t);
                assert!(
                    ((m.position - centre).norm() - r).abs() < 1e-9,
                    "w {w} t {t}"
                );
                assert!((m.velocity.norm() - v0.norm()).abs() < 1e-9);
                assert!((m.yaw_rate - w).abs() < 1e-9);
            }
        }
        // Continuity across the series' bound |ωt| = 1.
        let tr = turning_case(0.5, Vec2::new(0.3, 0.2));
        let (a, b) = (tr.state(2.0 - 1e-9), tr.state(2.0 + 1e-9));
        assert!((a.position - b.position).norm() < 1e-7);
        // A fixed yaw turns with the yaw rate.
        let fixed = Trajectory::ConstantAcceleration {
            position: Vec2::zeros(),
            velocity: Vec2::new(10.0, 0.0),
            acceleration: Vec2::zeros(),
            yaw_rate: 0.1,
            yaw: Some(0.3),
        };
        assert!((fixed.state(2.0).yaw - 0.5).abs() < 1e-12);
        assert_eq!(fixed.state(2.0).yaw_rate, 0.1);
    }

    #[test]
    fn constant_acceleration_restarted_later_is_the_same_motion() {
        let tr = turning_case(0.35, Vec2::new(0.7, -1.1));
        let later = crate::model::scenario::replay::shifted(&tr, 1.7);
        for t in [0.0, 0.8, 3.0] {
            let (a, b) = (tr.state(1.7 + t), later.state(t));
            assert!((a.position - b.position).norm() < 1e-9);
            assert!((a.velocity - b.velocity).norm() < 1e-9);
        }
    }
}
