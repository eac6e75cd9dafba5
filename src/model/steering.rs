//! The steering gain and the driver's steering change (paper eqs. 29–33, 45–49).
//!
//! Derivation of the gain (eqs. 15–29, re-derived because eqs. 16 and 26 mix Ṙ·Ṙ and Ṙ·R̈,
//! NOTES.md error 3): with V = ½D² and Ḋ = D(D − C) (eq. 4), V̇ = D²(D − C). A steering change
//! Δδ changes the ego point's acceleration by ∂h/∂δ·Δδ (eq. 25), so R̈·R by −(∂h/∂δ·R)Δδ and,
//! by eq. 11, C by (∂h/∂δ·R)Δδ/(Ṙ·R). V̇ ≤ 0 then needs
//! D − C − (∂h/∂δ·R)/(Ṙ·R)·Δδ ≤ 0, whose smallest solution is Δδ = K_s·(D − C) with
//! K_s = (Ṙ·R)/(∂h/∂δ·R) (eqs. 29, 31): R, not Ṙ, in the denominator (NOTES.md error 2).

use std::cmp::Ordering;

use super::types::{DriverParameters, Side};

/// |∂h/∂δ·R| below this fraction of |∂h/∂δ|·|R| counts as singular: the steering does not
/// move the collision point along R to first order, and the gain is reported as `None`.
pub const SINGULAR_COSINE: f64 = 1e-3;

/// A single object's steering change is bounded by this multiple of the vehicle's largest
/// road-wheel angle: one full swing from one lock to the other.
pub const MAX_OBJECT_CHANGE_FACTOR: f64 = 2.0;

/// Steering gain K_s = (Ṙ·R)/(∂h/∂δ·R) (eq. 31), rad·s.
///
/// `rel_velocity_dot_position` is Ṙ·R; `sensitivity_dot_position` is ∂h/∂δ·R (eq. 33) and
/// `sensitivity_norm_times_distance` is |∂h/∂δ|·|R|, the scale of the singularity test.
/// `None` when singular (|∂h/∂δ·R| < [`SINGULAR_COSINE`]·|∂h/∂δ|·|R|) or not finite.
pub fn steering_gain(
    rel_velocity_dot_position: f64,
    sensitivity_dot_position: f64,
    sensitivity_norm_times_distance: f64,
) -> Option<f64> {
    let tol = SINGULAR_COSINE * sensitivity_norm_times_distance.abs();
    if sensitivity_dot_position.abs().partial_cmp(&tol) != Some(Ordering::Greater) {
        return None;
    }
    let k = rel_velocity_dot_position / sensitivity_dot_position;
    k.is_finite().then_some(k)
}

/// Per-object steering change Δδ_i = K_sen·K_s·(TD − TD_min)⁺ (eqs. 32, 48), rad, bounded by
/// ±[`MAX_OBJECT_CHANGE_FACTOR`]·`max_road_wheel_angle`; 0 without a gain.
pub fn object_steering_change(
    gain: Option<f64>,
    task_difficulty: f64,
    driver: &DriverParameters,
    max_road_wheel_angle: f64,
) -> f64 {
    let Some(k) = gain else { return 0.0 };
    let excess = task_difficulty - driver.min_difficulty;
    if excess.partial_cmp(&0.0) != Some(Ordering::Greater) {
        return 0.0;
    }
    let change = driver.sensitivity_gain * k * excess;
    let bound = MAX_OBJECT_CHANGE_FACTOR * max_road_wheel_angle.abs();
    if !change.is_finite() {
        return 0.0;
    }
    if bound.is_finite() {
        change.max(-bound).min(bound)
    } else {
        change
    }
}

/// One object's part in the combination of eq. 45.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideContribution {
    /// The side of the ego the object is on.
    pub side: Side,
    /// Its steering change Δδ_i, rad.
    pub steering_change: f64,
    /// Its demand D_i, 1/s (picks the most demanding object when no change is taken).
    pub demand: f64,
}

/// The result of [`combine_sides`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideCombination {
    /// Δδ = max over right objects of max(0, Δδ_i) + min over left objects of min(0, Δδ_i), rad.
    pub steering_change: f64,
    /// Index of the most demanding left object, if any.
    pub most_demanding_left: Option<usize>,
    /// Index of the most demanding right object, if any.
    pub most_demanding_right: Option<usize>,
}

/// Combine the objects by side (eq. 45, as §2.4's text reads it; NOTES.md "Eq. 45"): right
/// objects may only steer left (max(0, Δδ_i)), left objects only right (min(0, Δδ_i)); the
/// largest request on each side is taken. The most demanding object of a side is the one
/// whose request was taken or, when that side's requests are all zero, the one with the
/// largest demand > 0.
pub fn combine_sides<I>(contributions: I) -> SideCombination
where
    I: IntoIterator<Item = SideContribution>,
{
    // (best change magnitude, its index), (best demand, its index), per side.
    let mut taken = [(0.0_f64, None::<usize>); 2];
    let mut demanding = [(0.0_f64, None::<usize>); 2];
    for (i, c) in contributions.into_iter().enumerate() {
        let (slot, request) = match c.side {
            Side::Left => (0, -c.steering_change),
            Side::Right => (1, c.steering_change),
        };
        if request.is_finite() && request > taken[slot].0 {
            taken[slot] = (request, Some(i));
        }
        if c.demand.is_finite() && c.demand > demanding[slot].0 {
            demanding[slot] = (c.demand, Some(i));
        }
    }
    SideCombination {
        steering_change: taken[1].0 - taken[0].0,
        most_demanding_left: taken[0].1.or(demanding[0].1),
        most_demanding_right: taken[1].1.or(demanding[1].1),
    }
}

/// The driver's rate limit |Δδ| ≤ δ̇_max/steering_ratio·T_s (eq. 49), rad of road-wheel
/// angle. `None`, or a non-finite or negative bound, means no limit.
pub fn rate_cap(
    steering_change: f64,
    max_steering_wheel_rate: Option<f64>,
    steering_ratio: f64,
    sample_time: f64,
) -> f64 {
    let Some(rate) = max_steering_wheel_rate else {
        return steering_change;
    };
    let cap = rate / steering_ratio * sample_time;
    if cap.is_finite() && cap >= 0.0 {
        steering_change.max(-cap).min(cap)
    } else {
        steering_change
    }
}

/// The new road-wheel angle δ + Δδ (eq. 46), limited to ±`max_road_wheel_angle`.
pub fn new_steering_angle(
    steering_angle: f64,
    steering_change: f64,
    max_road_wheel_angle: f64,
) -> f64 {
    let a = steering_angle + steering_change;
    let m = max_road_wheel_angle.abs();
    if m.is_finite() { a.max(-m).min(m) } else { a }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(side: Side, change: f64, demand: f64) -> SideContribution {
        SideContribution {
            side,
            steering_change: change,
            demand,
        }
    }

    #[test]
    fn sides_drop_requests_toward_the_object() {
        let r = combine_sides([
            c(Side::Right, 0.05, 1.0),
            c(Side::Right, 0.08, 0.5),
            c(Side::Right, -0.2, 3.0),
            c(Side::Left, -0.03, 0.7),
            c(Side::Left, 0.4, 2.0),
        ]);
        assert!((r.steering_change - (0.08 - 0.03)).abs() < 1e-15);
        assert_eq!(r.most_demanding_right, Some(1));
        assert_eq!(r.most_demanding_left, Some(3));
        // A side with only dropped requests reports its largest demand.
        let r = combine_sides([c(Side::Left, 0.4, 2.0), c(Side::Left, 0.0, 0.0)]);
        assert_eq!(r.steering_change, 0.0);
        assert_eq!(r.most_demanding_left, Some(0));
        assert_eq!(r.most_demanding_right, None);
    }

    #[test]
    fn rate_cap_and_angle_limit() {
        // 400°/s at the wheel, ratio 16, 1/24 s: 1.0417° of road wheel per sample.
        let cap = 400f64.to_radians() / 16.0 / 24.0;
        assert!((rate_cap(0.5, Some(400f64.to_radians()), 16.0, 1.0 / 24.0) - cap).abs() < 1e-15);
        assert!((rate_cap(-0.5, Some(400f64.to_radians()), 16.0, 1.0 / 24.0) + cap).abs() < 1e-15);
        assert_eq!(rate_cap(0.5, None, 16.0, 1.0 / 24.0), 0.5);
        assert_eq!(rate_cap(0.5, Some(f64::NAN), 16.0, 1.0 / 24.0), 0.5);
        assert_eq!(new_steering_angle(0.5, 0.3, 0.6), 0.6);
        assert_eq!(new_steering_angle(-0.5, -0.3, 0.6), -0.6);
    }

    #[test]
    fn gain_guard_and_change_bound() {
        assert_eq!(steering_gain(-10.0, 1e-6, 100.0), None);
        assert_eq!(steering_gain(-10.0, -5.0, 100.0), Some(2.0));
        let d = DriverParameters::ideal();
        assert_eq!(object_steering_change(Some(1e6), 1.0, &d, 0.6), 1.2);
        assert_eq!(object_steering_change(None, 1.0, &d, 0.6), 0.0);
        let human = DriverParameters {
            sensitivity_gain: 0.5,
            min_difficulty: 0.2,
            max_steering_wheel_rate: None,
            preview_time: 0.0,
        };
        assert!((object_steering_change(Some(0.1), 1.0, &human, 0.6) - 0.04).abs() < 1e-15);
        assert_eq!(object_steering_change(Some(0.1), 0.1, &human, 0.6), 0.0);
    }
}
