//! Task demand, capability and task difficulty of one pair of collision points
//! (paper §2.1–2.3, eqs. 1–11 and 30).
//!
//! With S = |R_rel| (eq. 7), Ṡ = Ṙ·R/S (eq. 8) and, differentiating eq. 8 again,
//! S̈ = (Ṙ·Ṙ + R̈·R)/S − (Ṙ·R)²/S³ (eq. 10). The demand is D = −Ṡ/S and the capability
//! C = −S̈/Ṡ; eq. 11 is that ratio written with the vectors:
//! C = −(Ṙ·Ṙ + R̈·R)/(Ṙ·R) − D.

use std::cmp::Ordering;

use super::geometry::cross;
use super::types::Vec2;

/// Largest demand or capability the model reports, 1/s (a time to collision of 1 ms). The
/// exact value is unbounded as the points touch; the bound keeps every output finite.
pub const MAX_RATE: f64 = 1.0e3;

/// Relative position, velocity and acceleration of the collision points, C − P
/// (eqs. 12–14), in any one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativeKinematics {
    /// R_rel, m.
    pub position: Vec2,
    /// Ṙ_rel, m/s.
    pub velocity: Vec2,
    /// R̈_rel, m/s².
    pub acceleration: Vec2,
}

impl RelativeKinematics {
    /// S = |R_rel| (eq. 7), m.
    pub fn distance(&self) -> f64 {
        self.position.norm()
    }

    /// Ṡ = Ṙ·R/S (eq. 8), m/s; 0 when S = 0.
    pub fn distance_rate(&self) -> f64 {
        let s = self.distance();
        if s > 0.0 {
            self.velocity.dot(&self.position) / s
        } else {
            0.0
        }
    }

    /// S̈ (eq. 10), m/s²; 0 when S = 0.
    pub fn distance_acceleration(&self) -> f64 {
        let s = self.distance();
        if s.partial_cmp(&0.0) != Some(Ordering::Greater) {
            return 0.0;
        }
        // (Ṙ·Ṙ)/S − (Ṙ·R)²/S³ = (Ṙ × R)²/S³ (Lagrange's identity), without cancellation.
        let cr = cross(self.velocity, self.position);
        cr * cr / (s * s * s) + self.acceleration.dot(&self.position) / s
    }

    /// `true` when every component is finite.
    pub fn is_finite(&self) -> bool {
        [self.position, self.velocity, self.acceleration]
            .iter()
            .all(|v| v.x.is_finite() && v.y.is_finite())
    }
}

/// D without the bound; 0 unless closing.
fn raw_demand(k: &RelativeKinematics) -> f64 {
    let rv = k.velocity.dot(&k.position);
    let rr = k.position.norm_squared();
    if rv < 0.0 && rr > 0.0 { -rv / rr } else { 0.0 }
}

/// Task demand D = 1/TTC = −Ṙ·R/(R·R) when Ṙ·R < 0, else 0 (eqs. 1, 9), 1/s, bounded by
/// [`MAX_RATE`]. Points that already touch (R = 0) give 0: the direction is undefined.
pub fn task_demand(k: &RelativeKinematics) -> f64 {
    let d = raw_demand(k);
    if d.is_finite() { d.min(MAX_RATE) } else { 0.0 }
}

/// Capability C = 1/TTA (eqs. 6, 11), 1/s: max(0, −(Ṙ·Ṙ + R̈·R)/(Ṙ·R) − D) when D > 0, else
/// 0; bounded by [`MAX_RATE`].
pub fn capability(k: &RelativeKinematics) -> f64 {
    let d = raw_demand(k);
    if d.partial_cmp(&0.0) != Some(Ordering::Greater) || !d.is_finite() {
        return 0.0;
    }
    // Eq. 11 as written cancels two large terms (Ṙ·Ṙ/(Ṙ·R) and D) and leaves round-off where
    // the answer is exactly 0. With |Ṙ|²|R|² − (Ṙ·R)² = (Ṙ × R)² (Lagrange's identity in the
    // plane) the same quantity is C = −((Ṙ × R)²/(R·R) + R̈·R)/(Ṙ·R), free of cancellation.
    let rv = k.velocity.dot(&k.position);
    let cr = cross(k.velocity, k.position);
    let c = -(cr * cr / k.position.norm_squared() + k.acceleration.dot(&k.position)) / rv;
    if c.is_finite() {
        c.clamp(0.0, MAX_RATE)
    } else {
        0.0
    }
}

/// Task difficulty TD = max(0, D − C) (eq. 30), 1/s.
pub fn task_difficulty(demand: f64, capability: f64) -> f64 {
    let td = demand - capability;
    if td > 0.0 { td } else { 0.0 }
}

/// Time to collision TTC = −S/Ṡ when Ṡ < 0 (eq. 2), s; `None` when infinite.
pub fn time_to_collision(k: &RelativeKinematics) -> Option<f64> {
    let d = raw_demand(k);
    (d > 0.0 && d.is_finite()).then(|| 1.0 / d)
}

/// Time to avoidance TTA = −Ṡ/S̈ when S̈ > 0 (eq. 5), s, reported only while closing
/// (Ṡ < 0, where C is defined); `None` otherwise.
pub fn time_to_avoidance(k: &RelativeKinematics) -> Option<f64> {
    let sd = k.distance_rate();
    let sdd = k.distance_acceleration();
    let tta = -sd / sdd;
    (sd < 0.0 && sdd > 0.0 && tta.is_finite()).then_some(tta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn k(r: (f64, f64), v: (f64, f64), a: (f64, f64)) -> RelativeKinematics {
        RelativeKinematics {
            position: Vec2::new(r.0, r.1),
            velocity: Vec2::new(v.0, v.1),
            acceleration: Vec2::new(a.0, a.1),
        }
    }

    #[test]
    fn capability_is_the_inverse_of_time_to_avoidance() {
        // A skewed case with every term non-zero: eq. 11 must equal −S̈/Ṡ from eqs. 8 and 10.
        let kin = k((12.0, -3.0), (-9.0, 1.5), (2.0, 1.0));
        let c = capability(&kin);
        let tta = time_to_avoidance(&kin).expect("decelerating approach");
        assert!(c > 0.0);
        assert_relative_eq!(c, 1.0 / tta, max_relative = 1e-12);
        assert_relative_eq!(
            task_demand(&kin),
            -kin.distance_rate() / kin.distance(),
            max_relative = 1e-12
        );
    }

    #[test]
    fn distance_derivatives_match_finite_differences() {
        // R(t) = R + Ṙ t + ½ R̈ t²: S(t) differentiated numerically.
        let kin = k((7.0, 2.0), (-3.0, 0.5), (0.4, -1.1));
        let s =
            |t: f64| (kin.position + kin.velocity * t + kin.acceleration * (0.5 * t * t)).norm();
        let h = 1e-4;
        assert_relative_eq!(
            kin.distance_rate(),
            (s(h) - s(-h)) / (2.0 * h),
            max_relative = 1e-7
        );
        assert_relative_eq!(
            kin.distance_acceleration(),
            (s(h) - 2.0 * s(0.0) + s(-h)) / (h * h),
            max_relative = 1e-5
        );
    }

    #[test]
    fn moving_away_or_touching_has_no_demand() {
        assert_eq!(task_demand(&k((10.0, 0.0), (1.0, 0.0), (0.0, 0.0))), 0.0);
        assert_eq!(capability(&k((10.0, 0.0), (1.0, 0.0), (-5.0, 0.0))), 0.0);
        assert_eq!(task_demand(&k((0.0, 0.0), (-1.0, 0.0), (0.0, 0.0))), 0.0);
        assert!(time_to_collision(&k((10.0, 0.0), (1.0, 0.0), (0.0, 0.0))).is_none());
        assert_eq!(
            task_demand(&k((1e-9, 0.0), (-1e9, 0.0), (0.0, 0.0))),
            MAX_RATE
        );
        assert_eq!(task_difficulty(0.2, 0.5), 0.0);
        assert_relative_eq!(task_difficulty(0.5, 0.2), 0.3);
    }
}
