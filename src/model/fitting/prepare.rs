//! From a log at its own rate to the driver's grid t₀ + k·T_s: which steering angle a row
//! holds ([`SteeringTiming`]), the accelerations a log without `ax`, `ay`,
//! `yaw_acceleration` implies ([`local_derivative`]), and the checks on a log's clock
//! ([`check_clock`]).
//!
//! # What the fit needs at grid point k
//! The state at t_k (linear interpolation of the rows about t_k; yaw unwrapped) and the
//! road-wheel angle in effect at t_k, δ_{k−1}: the regression reads Δδ = δ_k − δ_{k−1} as the
//! driver's response to the state at t_k seen with δ_{k−1} (eqs. 46, 48, 49). Over the open
//! interval (t_{k−1}, t_k) the angle in effect is the command of step k − 1 under either
//! convention:
//! - `commanded`: row t holds the command of the latest driver step at or before t (what a
//!   trace exports: row k is the command made at t_k);
//! - `measured`: row t holds the angle in effect at t, the command of the latest driver step
//!   strictly before t (a steering-angle sensor).
//!
//! The two differ only at the instants t_k themselves. So the angle at grid point k ≥ 1 is
//! the mean of the rows strictly inside (t_{k−1}, t_k), kept a quarter of the log's step
//! away from both ends so that 10% of timestamp jitter cannot move a row across a driver
//! step; a log without such a row (one row per driver step, 24 Hz for T_s = 1/24 s) takes
//! the row that holds on the interval's midpoint: the latest row at or before it when
//! commanded (row k − 1), the earliest at or after it when measured (row k). Grid point 0
//! takes the first row. The mean is also the least-squares estimate of the held angle from
//! the rows' noise: a 100 Hz log has about four rows in each 1/24 s step.
//!
//! A continuously varying angle (not held between driver steps) comes out as its mean over
//! the interval, i.e. near its value at t_k − T_s/2: half a step late for a measured angle,
//! half a step early for a commanded one. The grid starts at the log's first row, which must
//! therefore be at a driver step (the log's clock the driver's).

use serde::{Deserialize, Serialize};

use super::log::{Column, Log, LogError};

/// Which steering angle a log's rows hold (see the module documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SteeringTiming {
    /// Row t: the command of the latest driver step at or before t (a trace's rows).
    #[default]
    Commanded,
    /// Row t: the angle in effect at t, the command of the latest driver step strictly
    /// before t (a steering-angle sensor).
    Measured,
}

/// Where the accelerations the snapshots see come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccelerationSource {
    /// The log's `ax`, `ay`, `yaw_acceleration` columns.
    Logged,
    /// The local-polynomial derivative of the logged `vx`, `vy`, `yaw_rate`
    /// ([`local_derivative`]).
    Differentiated,
    /// The bicycle model's (eqs. 20–21): the log has neither the columns nor enough rows
    /// for the differentiator.
    BicycleModel,
}

/// Rows before the point in the local-polynomial differentiator: at least
/// [`MIN_HALF_WINDOW_ROWS`], and as many as cover [`HALF_WINDOW`] at the log's step (the
/// window is backward: see [`differentiated_acceleration`]).
pub const HALF_WINDOW: f64 = 0.04;
/// The fewest rows on each side of a point (a quadratic through three rows: the central
/// difference).
pub const MIN_HALF_WINDOW_ROWS: usize = 1;

/// The differentiator's half-window in rows for a log whose typical step is `step` s.
pub fn half_window_rows(step: f64) -> usize {
    if !(step > 0.0 && step.is_finite()) {
        return MIN_HALF_WINDOW_ROWS;
    }
    ((HALF_WINDOW / step).round() as usize).max(MIN_HALF_WINDOW_ROWS)
}

/// The first derivative at time `at` of the least-squares quadratic through the rows
/// `times[a..b]`, `values[a..b]` (a Savitzky–Golay filter of order 2 on the actual,
/// possibly irregular, times); `None` with fewer than 3 rows or a degenerate window.
///
/// // Why a quadratic: the derivative of a least-squares line over a symmetric window equals
/// // the quadratic's at its centre, but near the ends of a log the window is one-sided and
/// // the line's slope lags the curvature; the quadratic is exact there for signals up to
/// // second order. Times are taken relative to `at` and scaled by the window's span so the
/// // 3×3 normal equations stay well conditioned at 1 kHz.
pub fn local_derivative(times: &[f64], values: &[f64], at: f64) -> Option<f64> {
    let n = times.len().min(values.len());
    if n < 3 {
        return None;
    }
    let scale = (times[n - 1] - times[0]).max(f64::MIN_POSITIVE);
    // Σ uᵖ for p = 0..4 and Σ uᵖ·v for p = 0..2, u = (t − at)/scale.
    let mut s = [0.0f64; 5];
    let mut r = [0.0f64; 3];
    for (t, v) in times[..n].iter().zip(&values[..n]) {
        let u = (t - at) / scale;
        let mut p = 1.0;
        for (i, si) in s.iter_mut().enumerate() {
            *si += p;
            if i < 3 {
                r[i] += p * v;
            }
            p *= u;
        }
    }
    let m = nalgebra::Matrix3::new(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
    let rhs = nalgebra::Vector3::new(r[0], r[1], r[2]);
    let c = m.lu().solve(&rhs)?;
    let d = c[1] / scale;
    d.is_finite().then_some(d)
}

/// The accelerations `[ax, ay, yaw_acceleration]` at time `at` from the log's own motion:
/// [`local_derivative`] of `vx`, `vy`, `yaw_rate` over the rows from `half` rows before `at`
/// up to the row at `at` (at least three rows; forward at the log's start, where there is
/// no past). `None` when the log has fewer than `half` + 1 rows or three.
///
/// // Why backward: between driver steps the steering is held and the motion is smooth; at
/// // t_k the command changes and the acceleration with it. The driver at t_k saw the motion
/// // under the angle held before (a plant's acceleration at t_k⁻, what a trace logs), and a
/// // window ending at t_k fits that smooth piece; a centred one straddles the change and
/// // averages both sides (measured: K_sen −5% for Table 4's driver 3 at 100 Hz centred).
pub fn differentiated_acceleration(log: &Log, half: usize, at: f64) -> Option<[f64; 3]> {
    let n = log.len();
    let len = (half + 1).max(3);
    if n < len {
        return None;
    }
    let t = log.times();
    // The last row at or before `at` (a relative tolerance for grid times that round),
    // then `len` rows ending there.
    let tol = 1e-9 * at.abs().max(1.0);
    let end = t.partition_point(|&x| x <= at + tol).max(len);
    let start = end - len;
    let window = &t[start..end];
    let mut out = [0.0; 3];
    for (slot, column) in out
        .iter_mut()
        .zip([Column::Vx, Column::Vy, Column::YawRate])
    {
        *slot = local_derivative(window, &log.column(column)[start..end], at)?;
    }
    Some(out)
}

/// Fastest log rate the fit is documented for, Hz (faster logs are accepted).
pub const MAX_DOCUMENTED_RATE_HZ: f64 = 1000.0;
/// Timestamp jitter accepted, as a fraction of the log's step.
pub const JITTER: f64 = 0.10;

/// Check a log's clock against the driver's sample time `ts`: no step may exceed
/// T_s·(1 + 2.5·[`JITTER`]) (a log coarser than T_s cannot give the angle of every driver
/// step), and the mean step must be at most T_s·(1 + [`JITTER`]/10) (a log at 22 Hz for
/// T_s = 1/24 s has no gap, but fewer rows than driver steps). Errors name the row and
/// column `t` (the row of the first offending step; the last row for the mean).
/// Strictly increasing times are the parser's check.
pub fn check_clock(log: &Log, ts: f64) -> Result<(), LogError> {
    let t = log.times();
    let rate = 1.0 / ts;
    let limit = ts * (1.0 + 2.5 * JITTER);
    if let Some(i) = t.windows(2).position(|w| w[1] - w[0] > limit) {
        let step = t[i + 1] - t[i];
        return Err(LogError::at(
            i + 2,
            Column::T.name(),
            format!(
                "a step of {step:.4} s from the previous row ({:.1} Hz) is coarser than the \
                 driver's sample time T_s = {ts:.4} s: a log needs at least {rate:.1} Hz \
                 (one row per driver step, jitter up to {:.0}% of its step)",
                1.0 / step,
                JITTER * 100.0
            ),
        ));
    }
    let n = t.len();
    if n >= 2 {
        let mean = (t[n - 1] - t[0]) / (n - 1) as f64;
        if mean > ts * (1.0 + JITTER / 10.0) {
            return Err(LogError::at(
                n,
                Column::T.name(),
                format!(
                    "the log's mean step {mean:.4} s ({:.1} Hz over {} rows) is coarser than \
                     the driver's sample time T_s = {ts:.4} s: a log needs at least {rate:.1} Hz",
                    1.0 / mean,
                    n
                ),
            ));
        }
    }
    Ok(())
}

/// The log's typical step, s: the median of its row-to-row steps (0 for one row).
pub fn typical_step(log: &Log) -> f64 {
    let t = log.times();
    if t.len() < 2 {
        return 0.0;
    }
    // A median on a bounded sample of steps keeps this O(1) in memory for long logs.
    let stride = (t.len() / 4096).max(1);
    let mut steps: Vec<f64> = t.windows(2).step_by(stride).map(|w| w[1] - w[0]).collect();
    let mid = steps.len() / 2;
    steps.select_nth_unstable_by(mid, f64::total_cmp);
    steps[mid]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fitting::LogSample;

    #[test]
    fn the_local_derivative_is_exact_on_quadratics_with_irregular_times() {
        let times: Vec<f64> = (0..9)
            .map(|i| 0.01 * i as f64 + 0.001 * ((i * 7 % 5) as f64 - 2.0))
            .collect();
        let f = |t: f64| 3.0 - 2.0 * t + 40.0 * t * t;
        let values: Vec<f64> = times.iter().map(|&t| f(t)).collect();
        for at in [times[0], times[4], times[8], 0.037] {
            let d = local_derivative(&times, &values, at).expect("enough rows");
            assert!((d - (-2.0 + 80.0 * at)).abs() < 1e-9, "at {at}: {d}");
        }
        assert!(local_derivative(&times[..2], &values[..2], 0.0).is_none());
    }

    #[test]
    fn the_local_derivative_of_a_smooth_signal_has_the_filters_closed_form_bias() {
        // sin(3t) at 100 Hz, ±4 rows: on a symmetric grid u_i = i·h the least-squares slope
        // is f' + f'''·(Σu⁴/Σu²)/6 + O(h⁴) (the Taylor series' odd terms projected on u), so
        // the filter's bias at this window is known: 27·0.00118/6 ≈ 5.3e-3 here.
        let h = 0.01;
        let times: Vec<f64> = (0..9).map(|i| 1.0 + h * i as f64).collect();
        let values: Vec<f64> = times.iter().map(|t| (3.0 * t).sin()).collect();
        let t = times[4];
        let d = local_derivative(&times, &values, t).expect("enough rows");
        let (s2, s4): (f64, f64) = (-4..=4)
            .map(|i| (i as f64 * h).powi(2))
            .fold((0.0, 0.0), |(a, b), u2| (a + u2, b + u2 * u2));
        let expected = 3.0 * (3.0 * t).cos() - 27.0 * (3.0 * t).cos() * (s4 / s2) / 6.0;
        assert!((d - expected).abs() < 1e-5, "{d} vs {expected}");
        assert!(
            (d - 3.0 * (3.0 * t).cos()).abs() > 1e-3,
            "the bias is there"
        );
    }

    fn log(times: &[f64], angle: impl Fn(f64) -> f64) -> Log {
        Log::from_samples(times.iter().map(|&t| LogSample {
            t,
            x: 10.0 * t,
            y: 0.0,
            yaw: 0.0,
            vx: 10.0 + 0.5 * t,
            vy: 0.2 * t * t,
            yaw_rate: 0.1 * t,
            steering_wheel_angle: angle(t),
        }))
        .expect("valid")
    }

    #[test]
    fn differentiated_accelerations_recover_the_motion_and_need_enough_rows() {
        let times: Vec<f64> = (0..40).map(|i| 0.01 * i as f64).collect();
        let l = log(&times, |_| 0.0);
        let a = differentiated_acceleration(&l, 4, 0.2).expect("long enough");
        assert!((a[0] - 0.5).abs() < 1e-9 && (a[1] - 0.08).abs() < 1e-9);
        assert!((a[2] - 0.1).abs() < 1e-9);
        // The first row: a one-sided window, still exact on these quadratics.
        let a = differentiated_acceleration(&l, 4, 0.0).expect("long enough");
        assert!((a[1] - 0.0).abs() < 1e-9);
        let short = log(&times[..4], |_| 0.0);
        assert!(differentiated_acceleration(&short, 4, 0.02).is_none());
        assert_eq!(half_window_rows(0.01), 4);
        assert_eq!(half_window_rows(1.0 / 24.0), 1);
        assert_eq!(half_window_rows(0.001), 40);
    }

    #[test]
    fn the_clock_check_names_the_row_of_a_gap_and_a_slow_log() {
        let ts = 1.0 / 24.0;
        let ok: Vec<f64> = (0..50).map(|i| 0.01 * i as f64).collect();
        assert!(check_clock(&log(&ok, |_| 0.0), ts).is_ok());
        let mut gap = ok.clone();
        for t in &mut gap[20..] {
            *t += 0.1;
        }
        let e = check_clock(&log(&gap, |_| 0.0), ts).expect_err("a gap");
        assert_eq!((e.row, e.column.as_deref()), (Some(21), Some("t")));
        let slow: Vec<f64> = (0..50).map(|i| i as f64 / 22.0).collect();
        let e = check_clock(&log(&slow, |_| 0.0), ts).expect_err("22 Hz");
        assert_eq!((e.row, e.column.as_deref()), (Some(50), Some("t")));
        // 24 Hz with 10% jitter passes.
        let jittered: Vec<f64> = (0..50)
            .map(|i| (i as f64 + if i % 2 == 0 { 0.1 } else { -0.1 }) * ts)
            .collect();
        assert!(check_clock(&log(&jittered, |_| 0.0), ts).is_ok());
    }
}
