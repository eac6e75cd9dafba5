//! From a log at its own rate to the driver's grid t₀ + k·T_s: which steering angle a row
//! holds ([`SteeringTiming`]), the accelerations a log without `ax`, `ay`,
//! `yaw_acceleration` implies ([`differentiated_acceleration`]), the logged accelerations
//! at the driver's steps ([`held_value`]), and the checks on a log's clock ([`check_clock`]).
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

use super::log::{Column, Log, LogError, wrap_angle};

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
    /// ([`differentiated_acceleration`]).
    Differentiated,
    /// The bicycle model's (eqs. 20–21): the log has neither the columns nor enough rows
    /// for the differentiator.
    BicycleModel,
}

/// The rows of the differentiator's window before the point, in a log whose typical step is
/// `step` s for a driver at sample time `ts`: the rows of one held piece (see
/// [`held_piece`]) after its first, at least [`MIN_WINDOW_ROWS`] − 1.
pub fn window_rows_before(step: f64, ts: f64) -> usize {
    if !(step > 0.0 && step.is_finite() && ts > 0.0 && ts.is_finite()) {
        return MIN_WINDOW_ROWS - 1;
    }
    ((ts / step).round() as usize).max(MIN_WINDOW_ROWS - 1)
}

/// The fewest rows of a local quadratic (three: the one-sided difference).
pub const MIN_WINDOW_ROWS: usize = 3;

/// The rows of the held piece `[from, at]` (the driver step that ends at grid time `at`,
/// begun at the previous grid time `from`), as a range of row indices: the rows with
/// `from` ≤ t ≤ `at`, to a relative tolerance for grid times that round.
///
/// // Why the piece: the steering is held over (t_{k−1}, t_k) and changes at t_k, so the
/// // motion is smooth on the closed piece [t_{k−1}, t_k] (one-sided at its ends) and bends
/// // at both ends: the tires take up each new angle within a few hundredths of a second
/// // (the 14-DOF's relaxation length), so the accelerations turn at every driver step.
/// // The driver at t_k saw the motion at the end of this piece; a row after t_k is under the
/// // next command, a row before t_{k−1} under the one before. A 100 Hz log has four or five
/// // rows in a piece of 1/24 s, a 24 Hz log only its two ends.
pub fn held_piece(times: &[f64], from: f64, at: f64) -> std::ops::Range<usize> {
    HeldPieces::default().piece(times, from, at)
}

/// The tolerance on a grid time `x`, s, when deciding whether a row lies at it (grid times
/// are sums of T_s and round).
fn tolerance(x: f64) -> f64 {
    1e-9 * x.abs().max(1.0)
}

/// [`held_piece`] for a sequence of pieces whose `from` and `at` do not decrease (the
/// driver's grid, step after step): each row is passed over once, so a log's grid costs
/// O(rows + grid) instead of a binary search per point.
#[derive(Debug, Clone, Default)]
pub struct HeldPieces {
    start: usize,
    end: usize,
}

impl HeldPieces {
    /// The rows of `[from, at]`, as [`held_piece`] finds them.
    pub fn piece(&mut self, times: &[f64], from: f64, at: f64) -> std::ops::Range<usize> {
        let lo = from - tolerance(from);
        while self.start < times.len() && times[self.start] < lo {
            self.start += 1;
        }
        let hi = at + tolerance(at);
        self.end = self.end.max(self.start);
        while self.end < times.len() && times[self.end] <= hi {
            self.end += 1;
        }
        self.start..self.end
    }
}

/// The least-squares polynomial with `N` coefficients (degree `N` − 1) through the rows
/// `times`, `values` (a Savitzky–Golay filter on the actual, possibly irregular, times), as
/// its value and first derivative at time `at`; `None` with fewer than `N` rows or a
/// degenerate window. Times are taken relative to `at` and scaled by the window's span so
/// the normal equations stay well conditioned at 1 kHz.
fn local_polynomial<const N: usize>(times: &[f64], values: &[f64], at: f64) -> Option<[f64; 2]> {
    let n = times.len().min(values.len());
    if n < N || N < 2 {
        return None;
    }
    let scale = (times[n - 1] - times[0]).max(f64::MIN_POSITIVE);
    let mut m = [[0.0f64; N]; N];
    let mut rhs = [0.0f64; N];
    for (t, v) in times[..n].iter().zip(&values[..n]) {
        let u = (t - at) / scale;
        let mut powers = [0.0f64; N];
        let mut p = 1.0;
        for slot in &mut powers {
            *slot = p;
            p *= u;
        }
        for i in 0..N {
            rhs[i] += powers[i] * v;
            for j in 0..N {
                m[i][j] += powers[i] * powers[j];
            }
        }
    }
    let c = solve_small(m, rhs)?;
    let out = [c[0], c[1] / scale];
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// `m`·x = `rhs` by Gaussian elimination with partial pivoting (the normal equations of
/// [`local_polynomial`], N ≤ 4); `None` when `m` is singular to working precision.
fn solve_small<const N: usize>(mut m: [[f64; N]; N], mut rhs: [f64; N]) -> Option<[f64; N]> {
    let norm = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    for col in 0..N {
        let pivot = (col..N).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        let size = m[pivot][col].abs();
        if size.is_nan() || size <= 1e-13 * norm {
            return None;
        }
        m.swap(col, pivot);
        rhs.swap(col, pivot);
        let top = m[col];
        for row in col + 1..N {
            let f = m[row][col] / top[col];
            for (x, p) in m[row][col..].iter_mut().zip(&top[col..]) {
                *x -= f * p;
            }
            rhs[row] -= f * rhs[col];
        }
    }
    let mut x = [0.0f64; N];
    for row in (0..N).rev() {
        let tail: f64 = (row + 1..N).map(|k| m[row][k] * x[k]).sum();
        x[row] = (rhs[row] - tail) / m[row][row];
    }
    Some(x)
}

/// The least-squares quadratic through the rows (at least three), as its value and first
/// derivative at `at` ([`local_polynomial`]).
///
/// // Why at least a quadratic: the derivative of a least-squares line over a symmetric
/// // window equals the quadratic's at its centre, but the windows here are one-sided (a
/// // held piece ends at the point) and the line's slope lags the curvature; the quadratic is
/// // exact there for signals up to second order.
pub fn local_quadratic(times: &[f64], values: &[f64], at: f64) -> Option<[f64; 2]> {
    local_polynomial::<3>(times, values, at)
}

/// The least-squares cubic through the rows (at least four), as its value and first
/// derivative at `at` ([`local_polynomial`]).
pub fn local_cubic(times: &[f64], values: &[f64], at: f64) -> Option<[f64; 2]> {
    local_polynomial::<4>(times, values, at)
}

/// The differentiator's slope at `at` of the rows of one window: the least-squares cubic's
/// with four rows or more, the quadratic's with three.
///
/// // Why a cubic on a held piece: within the piece the motion follows the tires' fast
/// // response to the angle taken up at its start, whose curvature a quadratic over the whole
/// // piece lags at the piece's end. Measured (Table 4's drivers at 60 km/h with their
/// // preview, relative RMS of the yaw acceleration against the plant's at t_k): the
/// // quadratic over the piece 1.3–1.5% at 100 Hz and at 1 kHz, the cubic 1.0% and 0.2%; K_sen
/// // of the noise-free 100 Hz logs without accelerations −10% to −1% with the quadratic,
/// // within 0.6% with the cubic.
pub fn local_slope(times: &[f64], values: &[f64], at: f64) -> Option<f64> {
    if times.len().min(values.len()) >= 4 {
        local_cubic(times, values, at)
    } else {
        local_quadratic(times, values, at)
    }
    .map(|c| c[1])
}

/// The rows the differentiator fits for grid time `at`, from `piece`, the rows of the held
/// piece that ends at `at` ([`held_piece`], [`HeldPieces`]; for the grid's first point,
/// `first`, any range ending at the rows at or before `at`): the piece when it has at least
/// three rows; otherwise the three rows ending at its end (a log at the driver's rate, whose
/// piece holds only its two ends: the window then spans a steering change, which the fit
/// warns of), forward at the log's start, where there is no past. `None` for a log of under
/// three `rows`.
pub fn differentiator_window(
    piece: std::ops::Range<usize>,
    rows: usize,
    first: bool,
) -> Option<std::ops::Range<usize>> {
    if rows < MIN_WINDOW_ROWS {
        return None;
    }
    if !first && piece.len() >= MIN_WINDOW_ROWS {
        return Some(piece);
    }
    let end = piece.end.max(MIN_WINDOW_ROWS);
    Some(end - MIN_WINDOW_ROWS..end)
}

/// The accelerations `[ax, ay, yaw_acceleration]` at grid time `at` from the log's own
/// motion: [`local_slope`] of `vx`, `vy`, `yaw_rate` over the [`differentiator_window`] of
/// `piece`, the held piece that ends at `at` (`first` at the grid's first point). `None`
/// when the log has fewer than three rows.
///
/// // Why the held piece, measured (docs/fidelity.md, issue 13; the five drivers of the
/// // recovery cases at 100 Hz, relative RMS of the yaw acceleration against the plant's at
/// // t_k): the window of the rows within 0.04 s up to t_k used before reached back across
/// // t_{k−1} whenever the last row fell short of t_k, 8–15% off; the quadratic over the
/// // piece's rows 1.3–5.2%, the cubic 1.0–2.1%. A centred window straddles t_k and averages
/// // both commands (K_sen −5% for driver 3 at 100 Hz).
pub fn differentiated_acceleration(
    log: &Log,
    piece: std::ops::Range<usize>,
    first: bool,
    at: f64,
) -> Option<[f64; 3]> {
    let t = log.times();
    let window = differentiator_window(piece, t.len(), first)?;
    let mut out = [0.0; 3];
    for (slot, column) in out
        .iter_mut()
        .zip([Column::Vx, Column::Vy, Column::YawRate])
    {
        *slot = local_slope(&t[window.clone()], &log.column(column)[window.clone()], at)?;
    }
    Some(out)
}

/// A logged acceleration channel `values` at grid time `at`, read from `piece`, the rows of
/// the held piece that ends at `at` ([`held_piece`], [`HeldPieces`]): the line through the
/// piece's last two rows, at `at` (the row's own value when one lies at `at`; otherwise
/// extrapolated by less than one row's step). `None` when the piece has under two rows (a
/// jittered log at the driver's rate): the caller then interpolates between the rows about
/// `at`.
///
/// // Why not the linear interpolation the positions and velocities get: those are smooth
/// // through t_k (their derivatives are continuous), the accelerations only continuous, and
/// // they turn at t_k as the tires take up the new angle; a row after t_k carries the next
/// // command's response into the value the driver saw. Why the last two rows and not a
/// // quadratic over the piece: within a piece the accelerations follow the tires' fast
/// // response to the new angle, which a quadratic over the whole piece does not follow.
/// // Measured (Table 4's drivers at 60 km/h with their preview, relative RMS of the yaw
/// // acceleration against the plant's at t_k): at 100 Hz linear interpolation 15–17%, the
/// // piece's quadratic 3.7–4.0%, this line 0.3%; at 1 kHz 1.9–2.1%, 5.1–5.4% and under 0.1%.
pub fn held_value(
    times: &[f64],
    values: &[f64],
    piece: std::ops::Range<usize>,
    at: f64,
) -> Option<f64> {
    if piece.len() < 2 {
        return None;
    }
    let (i, j) = (piece.end - 2, piece.end - 1);
    let (ta, tb) = (times[i], times[j]);
    let w = if tb > ta { (at - tb) / (tb - ta) } else { 0.0 };
    let v = values[j] + w * (values[j] - values[i]);
    v.is_finite().then_some(v)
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

/// Slowest mean speed, m/s, of a pair of rows that [`clock_disagreement`] reads (below it a
/// position's last digit is a large part of the step's displacement).
pub const CLOCK_CHECK_MIN_SPEED: f64 = 2.0;

/// The [`clock_disagreement`] above which a fit that differentiates the velocities warns, as
/// a fraction of the log's step. Measured on the 100 Hz example log (examples/fit/, K_sen
/// 0.9197 as written; three seeds; docs/fidelity.md): stamps moved by a uniform ±0.25% of
/// the step (a disagreement of 0.20%) moved K_sen by +1.1% to +1.8%, ±0.5% (0.41%) by −1.4%
/// to +3.9%, ±1% (0.82%) by −15% to −0.3%.
pub const CLOCK_DISAGREEMENT_WARNING: f64 = 0.0025;

/// How far a log's stamps disagree with its own motion, s RMS: for each pair of rows, the
/// stamped step against the time the centre of mass takes over the pair's displacement at
/// the pair's mean velocity, (Δp·v̄)/|v̄|² (the trapezoid rule, exact for a velocity linear
/// in time; at 24 Hz, 14 m/s and 20 m/s³ of jerk it is off by about 9 µs). Over the pairs
/// faster than [`CLOCK_CHECK_MIN_SPEED`]; `None` with fewer than ten.
///
/// // Why: the differentiator reads the velocities against the stamps, so a logger that
/// // stamps its rows on arrival (values on the nominal clock, stamps off by δt) gives value
/// // errors a·δt that the held piece's end-point slope weighs by up to 380 s⁻¹ at 100 Hz;
/// // irregular sampling with true stamps does no harm. Noisy positions raise the figure too
/// // (σ_p·√2/|v|), and noisy velocities harm the differentiator the same way.
pub fn clock_disagreement(log: &Log) -> Option<f64> {
    let t = log.times();
    let (x, y) = (log.column(Column::X), log.column(Column::Y));
    let (vx, vy) = (log.column(Column::Vx), log.column(Column::Vy));
    let (mut sum, mut count) = (0.0f64, 0usize);
    for i in 1..t.len() {
        let (mx, my) = (0.5 * (vx[i - 1] + vx[i]), 0.5 * (vy[i - 1] + vy[i]));
        let speed2 = mx * mx + my * my;
        if speed2 < CLOCK_CHECK_MIN_SPEED * CLOCK_CHECK_MIN_SPEED {
            continue;
        }
        let implied = ((x[i] - x[i - 1]) * mx + (y[i] - y[i - 1]) * my) / speed2;
        let d = (t[i] - t[i - 1]) - implied;
        if d.is_finite() {
            sum += d * d;
            count += 1;
        }
    }
    (count >= 10).then(|| (sum / count as f64).sqrt())
}

/// How a log's columns agree with one another, each `None` where the log cannot tell
/// ([`column_consistency`]). A log whose columns are the ones documented (SI units, the world
/// frame) gives 1, 1 and a few hundredths of a radian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColumnConsistency {
    /// The time the centre of mass takes over the log's displacements at its logged
    /// velocities, over the stamped time: Σ(Δp·v̄)/|v̄|² / ΣΔt over the pairs of rows
    /// faster than [`CLOCK_CHECK_MIN_SPEED`] (at least ten). 1/3.6 for velocities in km/h;
    /// below 1 also for velocities in the body frame on a curve.
    pub velocity_scale: Option<f64>,
    /// The yaw's change over the integral of the yaw rate: Σ wrap(Δψ) / Σ r̄·Δt over the whole
    /// log, when the yaw rate turns the car by at least [`YAW_CHECK_MIN_TURN`]. 57.3 for a
    /// yaw in degrees beside a yaw rate in rad/s.
    pub yaw_rate_scale: Option<f64>,
    /// The mean angle between the yaw and the direction of travel (the sideslip), rad, over
    /// the pairs faster than [`CLOCK_CHECK_MIN_SPEED`] (at least ten): a yaw in degrees,
    /// measured from another axis or clockwise, or velocities in the body frame give tenths
    /// of a radian or more.
    pub heading_offset: Option<f64>,
    /// The logged yaw rate against the kinematic one of the logged steering, u·δ_sw/(n·L)
    /// (n the steering ratio, L the wheelbase): the least-squares slope through 0 over the
    /// pairs faster than [`CLOCK_CHECK_MIN_SPEED`] whose kinematic yaw rate exceeds
    /// [`STEERING_CHECK_MIN_RATE`] (at least ten). An understeering car gives a little under
    /// 1 (its steady-state 1/(1 + K·u²), less in transients); 0.0175 for an angle in degrees,
    /// about n for the road-wheel angle, negative for clockwise-positive steering.
    pub steering_yaw_gain: Option<f64>,
}

/// Least kinematic yaw rate, rad/s, of a pair of rows that
/// [`ColumnConsistency::steering_yaw_gain`] reads.
pub const STEERING_CHECK_MIN_RATE: f64 = 0.02;

/// The range of [`ColumnConsistency::steering_yaw_gain`] a fit accepts without saying the
/// steering disagrees with the yaw rate: a tenth to three times the kinematic yaw rate (a
/// wrong steering ratio in the environment moves it by the ratio of the ratios).
pub const STEERING_YAW_GAIN_RANGE: (f64, f64) = (0.1, 3.0);

/// Least turn, rad, over which [`ColumnConsistency::yaw_rate_scale`] is read (the yaw's
/// last digits are then a small part of the change).
pub const YAW_CHECK_MIN_TURN: f64 = 0.2;

/// How far [`ColumnConsistency`]'s two scales may lie from 1 before a fit says the columns
/// disagree (a tenth: the trapezoid rule and logged rounding stay within a few thousandths).
pub const COLUMN_SCALE_TOLERANCE: f64 = 0.1;

/// Largest [`ColumnConsistency::heading_offset`] a fit accepts without saying the yaw and
/// the direction of travel disagree, rad (17°: a car's mean sideslip stays within a few
/// degrees, a drift's within about fifteen).
pub const MAX_HEADING_OFFSET: f64 = 0.3;

/// Check a log's columns against each other ([`ColumnConsistency`]): the velocities against
/// the positions, the yaw rate against the yaw, the yaw against the direction of travel.
/// Each comparison sums over the log before dividing, so noise in the positions or the yaw
/// telescopes out instead of biasing the figure. `steering_ratio` and `wheelbase` are the
/// logged car's (the environment's vehicle), for the steering against the yaw rate.
pub fn column_consistency(log: &Log, steering_ratio: f64, wheelbase: f64) -> ColumnConsistency {
    let t = log.times();
    let (x, y) = (log.column(Column::X), log.column(Column::Y));
    let (vx, vy) = (log.column(Column::Vx), log.column(Column::Vy));
    let (yaw, rate) = (log.column(Column::Yaw), log.column(Column::YawRate));
    let (mut implied, mut stamped, mut offset, mut moving) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let (mut turned, mut integrated) = (0.0f64, 0.0f64);
    let wheel = log.steering_wheel_angles();
    let per_wheel = 1.0 / (steering_ratio * wheelbase);
    let (mut rate_kin, mut kin2, mut steered) = (0.0f64, 0.0f64, 0usize);
    for i in 1..t.len() {
        let dt = t[i] - t[i - 1];
        turned += wrap_angle(yaw[i] - yaw[i - 1]);
        integrated += 0.5 * (rate[i - 1] + rate[i]) * dt;
        let (mx, my) = (0.5 * (vx[i - 1] + vx[i]), 0.5 * (vy[i - 1] + vy[i]));
        let speed2 = mx * mx + my * my;
        if speed2 < CLOCK_CHECK_MIN_SPEED * CLOCK_CHECK_MIN_SPEED {
            continue;
        }
        implied += ((x[i] - x[i - 1]) * mx + (y[i] - y[i - 1]) * my) / speed2;
        stamped += dt;
        let mean_yaw = yaw[i - 1] + 0.5 * wrap_angle(yaw[i] - yaw[i - 1]);
        offset += wrap_angle(my.atan2(mx) - mean_yaw).abs();
        moving += 1;
        let kinematic = speed2.sqrt() * 0.5 * (wheel[i - 1] + wheel[i]) * per_wheel;
        if kinematic.abs() > STEERING_CHECK_MIN_RATE {
            rate_kin += 0.5 * (rate[i - 1] + rate[i]) * kinematic;
            kin2 += kinematic * kinematic;
            steered += 1;
        }
    }
    let finite = |v: f64| v.is_finite().then_some(v);
    ColumnConsistency {
        velocity_scale: (moving >= 10 && stamped > 0.0)
            .then(|| implied / stamped)
            .and_then(finite),
        yaw_rate_scale: (integrated.abs() >= YAW_CHECK_MIN_TURN)
            .then(|| turned / integrated)
            .and_then(finite),
        heading_offset: (moving >= 10)
            .then(|| offset / moving as f64)
            .and_then(finite),
        steering_yaw_gain: (steered >= 10 && kin2 > 0.0)
            .then(|| rate_kin / kin2)
            .and_then(finite),
    }
}

impl ColumnConsistency {
    /// What disagrees, one sentence each, empty when nothing does (the thresholds
    /// [`COLUMN_SCALE_TOLERANCE`] and [`MAX_HEADING_OFFSET`]).
    pub fn disagreements(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(s) = self.velocity_scale
            && (s - 1.0).abs() > COLUMN_SCALE_TOLERANCE
        {
            out.push(format!(
                "the velocities disagree with the positions: at the logged vx, vy the centre \
                 of mass would take {s:.3} times the stamped time over the logged \
                 displacements (1 when vx, vy are the rate of change of x, y in m/s; 0.278 \
                 for velocities in km/h, 0.447 in mph; below 1 also for velocities in the \
                 car's frame on a curve)"
            ));
        }
        if let Some(s) = self.yaw_rate_scale
            && (s - 1.0).abs() > COLUMN_SCALE_TOLERANCE
        {
            out.push(format!(
                "the yaw rate disagrees with the yaw: the yaw changes {s:.3} times the \
                 integral of yaw_rate (1 when both are in radians; 57.3 for a yaw in degrees \
                 beside a yaw rate in rad/s, 0.0175 the other way, negative for opposite \
                 senses of rotation)"
            ));
        }
        if let Some(o) = self.heading_offset
            && o > MAX_HEADING_OFFSET
        {
            out.push(format!(
                "the yaw disagrees with the direction of travel: they differ by {o:.3} rad \
                 ({:.0}°) on average while moving, where a car's sideslip is a few degrees \
                 (yaw in radians, counter-clockwise from the world's x axis; vx, vy in the \
                 world frame)",
                o.to_degrees()
            ));
        }
        let (lo, hi) = STEERING_YAW_GAIN_RANGE;
        if let Some(g) = self.steering_yaw_gain
            && !(lo..=hi).contains(&g)
        {
            out.push(format!(
                "the steering disagrees with the yaw rate: the logged yaw rate is {g:.3} times \
                 the kinematic one of the logged steering-wheel angle, speed × angle / \
                 (steering ratio × wheelbase) of the environment's vehicle (a little under 1 \
                 for a car; 0.0175 for an angle in degrees, about the steering ratio for the \
                 road-wheel angle, negative for steering positive clockwise)"
            ));
        }
        out
    }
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
            let d = local_quadratic(&times, &values, at).expect("enough rows")[1];
            assert!((d - (-2.0 + 80.0 * at)).abs() < 1e-9, "at {at}: {d}");
        }
        assert!(local_quadratic(&times[..2], &values[..2], 0.0).is_none());
    }

    #[test]
    fn the_local_cubic_is_exact_on_cubics_and_the_slope_takes_it_from_four_rows() {
        let times: Vec<f64> = (0..6)
            .map(|i| 0.01 * i as f64 + 0.0009 * ((i * 3 % 4) as f64 - 1.5))
            .collect();
        let f = |t: f64| 1.0 + 0.5 * t - 20.0 * t * t + 900.0 * t * t * t;
        let df = |t: f64| 0.5 - 40.0 * t + 2700.0 * t * t;
        let values: Vec<f64> = times.iter().map(|&t| f(t)).collect();
        let at = times[5];
        let c = local_cubic(&times, &values, at).expect("enough rows");
        assert!(
            (c[0] - f(at)).abs() < 1e-10 && (c[1] - df(at)).abs() < 1e-7,
            "{c:?}"
        );
        let s = local_slope(&times[2..], &values[2..], at).expect("four rows");
        assert!((s - df(at)).abs() < 1e-7, "{s}");
        // Three rows: the quadratic, which a cubic term bends.
        let q = local_slope(&times[3..], &values[3..], at).expect("three rows");
        assert!((q - df(at)).abs() > 1e-4, "{q}");
        assert!(local_cubic(&times[..3], &values[..3], at).is_none());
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
        let d = local_quadratic(&times, &values, t).expect("enough rows")[1];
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

    /// A circle at 14 m/s sampled at 100 Hz: exact rows agree with their stamps; rows whose
    /// stamps alone moved by a uniform ±5% of the step disagree by the RMS of the
    /// difference of two such moves, 5%·√(2/3) of the step; rows sampled at irregular
    /// stamps agree again; a log standing still tells nothing.
    /// The row at `t` of a car driving counter-clockwise on a circle of `radius` at `speed`
    /// from the origin, heading +x, with the wheel straight.
    fn on_circle(speed: f64, radius: f64, t: f64) -> LogSample {
        let a = speed * t / radius;
        LogSample {
            t,
            x: radius * a.sin(),
            y: radius * (1.0 - a.cos()),
            yaw: a,
            vx: speed * a.cos(),
            vy: speed * a.sin(),
            yaw_rate: speed / radius,
            steering_wheel_angle: 0.0,
        }
    }

    /// A car on a circle at the kinematic steering angle, logged as documented, then with
    /// one column in another unit or frame at a time: each check finds its own mistake and
    /// only it (the yaw in degrees breaks two, since it is compared twice).
    #[test]
    fn the_column_checks_find_units_and_frames_other_than_the_documented_ones() {
        let (speed, radius, ratio, wheelbase) = (14.0, 40.0, 16.0, 2.6);
        let row = |t: f64| LogSample {
            steering_wheel_angle: ratio * wheelbase / radius,
            ..on_circle(speed, radius, t)
        };
        let check = |edit: &dyn Fn(&mut LogSample)| {
            let log = Log::from_samples((0..400).map(|i| {
                let mut r = row(0.01 * i as f64);
                edit(&mut r);
                r
            }))
            .expect("valid");
            let c = column_consistency(&log, ratio, wheelbase);
            (c, c.disagreements().len())
        };
        let near = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-3 * b.abs());
        let (c, n) = check(&|_| {});
        assert!(near(c.velocity_scale, 1.0), "{c:?}");
        assert!(near(c.yaw_rate_scale, 1.0), "{c:?}");
        assert!(c.heading_offset.is_some_and(|o| o < 1e-3), "{c:?}");
        assert!(near(c.steering_yaw_gain, 1.0), "{c:?}");
        assert_eq!(n, 0);
        let (c, n) = check(&|r| {
            r.vx *= 3.6;
            r.vy *= 3.6;
        });
        assert!(near(c.velocity_scale, 1.0 / 3.6), "{c:?}");
        // The kinematic yaw rate grows with the speed as well, within the gain's range.
        assert!(near(c.steering_yaw_gain, 1.0 / 3.6), "{c:?}");
        assert_eq!(n, 1);
        let (c, n) = check(&|r| r.yaw_rate = r.yaw_rate.to_degrees());
        assert!(near(c.yaw_rate_scale, 1.0f64.to_radians()), "{c:?}");
        assert!(near(c.steering_yaw_gain, 1.0f64.to_degrees()), "{c:?}");
        assert_eq!(n, 2);
        let (c, n) = check(&|r| r.yaw = r.yaw.to_degrees());
        assert!(near(c.yaw_rate_scale, 1.0f64.to_degrees()), "{c:?}");
        assert!(
            c.heading_offset.is_some_and(|o| o > MAX_HEADING_OFFSET),
            "{c:?}"
        );
        assert_eq!(n, 2);
        let (c, n) = check(&|r| r.steering_wheel_angle = -r.steering_wheel_angle);
        assert!(near(c.steering_yaw_gain, -1.0), "{c:?}");
        assert_eq!(n, 1);
        let (c, n) = check(&|r| r.steering_wheel_angle /= ratio);
        assert!(near(c.steering_yaw_gain, ratio), "{c:?}");
        assert_eq!(n, 1);
        // Velocities in the car's frame: (u, 0) however the car is heading.
        let (c, n) = check(&|r| {
            r.vx = speed;
            r.vy = 0.0;
        });
        assert!(c.velocity_scale.is_some_and(|s| s < 0.9), "{c:?}");
        assert!(
            c.heading_offset.is_some_and(|o| o > MAX_HEADING_OFFSET),
            "{c:?}"
        );
        assert_eq!(n, 2);
        // A parked car tells nothing.
        let parked = Log::from_samples((0..400).map(|i| LogSample {
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            ..row(0.01 * i as f64)
        }))
        .expect("valid");
        let c = column_consistency(&parked, ratio, wheelbase);
        assert_eq!(
            (c.velocity_scale, c.heading_offset, c.steering_yaw_gain),
            (None, None, None)
        );
    }

    #[test]
    fn the_clock_disagreement_finds_stamps_that_moved_without_their_values() {
        let (speed, radius, step) = (14.0, 40.0, 0.01);
        let row = |t: f64, stamp: f64| LogSample {
            t: stamp,
            ..on_circle(speed, radius, t)
        };
        let mut draws = crate::model::fitting::synthetic::Gaussian::new(3);
        let mut uniform = move || 2.0 * draws.uniform() - 1.0;
        let n = 2000;
        let moves: Vec<f64> = (0..n)
            .map(|i| if i == 0 { 0.0 } else { 0.05 * step * uniform() })
            .collect();
        let exact = Log::from_samples((0..n).map(|i| {
            let t = i as f64 * step;
            row(t, t)
        }))
        .expect("valid");
        let d = clock_disagreement(&exact).expect("moving");
        assert!(d < 1e-4 * step, "exact rows: {d}");
        let stamped = Log::from_samples((0..n).map(|i| {
            let t = i as f64 * step;
            row(t, t + moves[i])
        }))
        .expect("valid");
        let d = clock_disagreement(&stamped).expect("moving");
        let expected = 0.05 * step * (2.0f64 / 3.0).sqrt();
        assert!((d / expected - 1.0).abs() < 0.05, "{d} against {expected}");
        assert!(d > CLOCK_DISAGREEMENT_WARNING * step);
        let sampled = Log::from_samples((0..n).map(|i| {
            let t = i as f64 * step + moves[i];
            row(t, t)
        }))
        .expect("valid");
        let d = clock_disagreement(&sampled).expect("moving");
        assert!(d < 1e-4 * step, "irregular sampling: {d}");
        let parked = Log::from_samples((0..n).map(|i| LogSample {
            vx: 0.5,
            x: 0.5 * i as f64 * step,
            ..row(0.0, i as f64 * step)
        }))
        .expect("valid");
        assert_eq!(clock_disagreement(&parked), None);
    }

    #[test]
    fn differentiated_accelerations_recover_the_motion_and_need_enough_rows() {
        let ts = 1.0 / 24.0;
        let times: Vec<f64> = (0..40).map(|i| 0.01 * i as f64).collect();
        let l = log(&times, |_| 0.0);
        let piece = held_piece(l.times(), 0.2 - ts, 0.2);
        let a = differentiated_acceleration(&l, piece, false, 0.2).expect("long enough");
        assert!((a[0] - 0.5).abs() < 1e-9 && (a[1] - 0.08).abs() < 1e-9);
        assert!((a[2] - 0.1).abs() < 1e-9);
        // The first row: a one-sided window, still exact on these quadratics.
        let a = differentiated_acceleration(&l, held_piece(l.times(), 0.0, 0.0), true, 0.0)
            .expect("long enough");
        assert!((a[1] - 0.0).abs() < 1e-9);
        let short = log(&times[..2], |_| 0.0);
        assert!(differentiated_acceleration(&short, 0..2, true, 0.01).is_none());
        assert_eq!(window_rows_before(0.01, ts), 4);
        assert_eq!(window_rows_before(ts, ts), 2);
        assert_eq!(window_rows_before(0.001, ts), 42);
    }

    /// A signal smooth on each driver step and bent at the steps (the accelerations under a
    /// held angle that changes at every t_k): quadratic in t on each piece, with a
    /// different quadratic on every piece, continuous at the steps.
    fn bent_at_steps(t: f64, ts: f64) -> f64 {
        let k = (t / ts).floor();
        let u = t - k * ts;
        // Continuous: each piece starts where the previous one ended.
        let start: f64 = (0..k as usize).map(|j| piece(j as f64, ts)).sum();
        start + (1.0 + k) * u - 30.0 * (k % 3.0 - 1.0) * u * u
    }

    /// Continuous, a line on each driver step with a different slope on each.
    fn line_at_steps(t: f64, ts: f64) -> f64 {
        let k = (t / ts).floor();
        let start: f64 = (0..k as usize)
            .map(|j| (1.0 + 3.0 * (j % 2) as f64) * ts)
            .sum();
        start + (1.0 + 3.0 * (k % 2.0)) * (t - k * ts)
    }

    fn piece(k: f64, ts: f64) -> f64 {
        (1.0 + k) * ts - 30.0 * (k % 3.0 - 1.0) * ts * ts
    }

    #[test]
    fn the_held_piece_is_the_rows_of_the_step_that_ends_at_the_point() {
        let ts = 1.0 / 24.0;
        // 100 Hz with jitter: rows of [t_{k−1}, t_k] only, the ends included.
        let times: Vec<f64> = (0..30)
            .map(|i| 0.01 * i as f64 + 0.0007 * ((i * 3 % 5) as f64 - 2.0))
            .collect();
        let (from, at) = (4.0 * ts, 5.0 * ts);
        let piece = held_piece(&times, from, at);
        assert!(piece.len() >= 3, "{piece:?}");
        assert!(times[piece.clone()].iter().all(|&t| t >= from && t <= at));
        assert!(times[piece.start - 1] < from && times[piece.end] > at);
        // The walk over a grid finds the same pieces.
        let grid: Vec<f64> = (0..7).map(|k| k as f64 * ts).collect();
        let mut walk = HeldPieces::default();
        for w in grid.windows(2) {
            assert_eq!(
                walk.piece(&times, w[0], w[1]),
                held_piece(&times, w[0], w[1])
            );
        }
        // A row exactly at both ends is in.
        let on: Vec<f64> = (0..11).map(|i| i as f64 * ts / 5.0).collect();
        assert_eq!(held_piece(&on, on[5], on[10]), 5..11);
    }

    #[test]
    fn accelerations_are_read_from_the_held_piece_exactly_where_the_signal_bends_at_the_steps() {
        let ts = 1.0 / 24.0;
        let times: Vec<f64> = (0..60)
            .map(|i| 0.01 * i as f64 + 0.0008 * ((i * 7 % 5) as f64 - 2.0))
            .map(|t: f64| t.max(0.0))
            .collect();
        let values: Vec<f64> = times.iter().map(|&t| bent_at_steps(t, ts)).collect();
        for k in 1..12 {
            let (from, at) = ((k - 1) as f64 * ts, k as f64 * ts);
            // The value at t_k of the piece held before, from its last two rows: within a
            // row step's extrapolation of the quadratic of step k − 1 (60·h² ≈ 6e-3 for
            // h = 0.01 s), far closer than rows after t_k (the next piece) would bring it.
            let piece = held_piece(&times, from, at);
            let v = held_value(&times, &values, piece.clone(), at).expect("rows in the piece");
            let expected = bent_at_steps(at - 1e-12, ts);
            assert!((v - expected).abs() < 7e-3, "k {k}: {v} vs {expected}");
            let lines: Vec<f64> = times.iter().map(|&t| line_at_steps(t, ts)).collect();
            let v = held_value(&times, &lines, piece.clone(), at).expect("rows in the piece");
            let expected = line_at_steps(at - 1e-12, ts);
            assert!((v - expected).abs() < 1e-9, "k {k}: {v} vs {expected}");
            // The derivative from the same rows: the piece's slope at its end.
            let w = differentiator_window(piece, times.len(), false).expect("a window");
            let d = local_slope(&times[w.clone()], &values[w], at).expect("rows");
            let kk = (k - 1) as f64;
            let slope = (1.0 + kk) - 60.0 * (kk % 3.0 - 1.0) * ts;
            assert!((d - slope).abs() < 1e-7, "k {k}: {d} vs {slope}");
        }
        // The linear interpolation across t_k is not exact on the lines (what the held
        // piece mends): at t_4 the rows about it lie in two pieces.
        let lines: Vec<f64> = times.iter().map(|&t| line_at_steps(t, ts)).collect();
        let at = 4.0 * ts;
        let j = times.partition_point(|&t| t <= at);
        let w = (at - times[j - 1]) / (times[j] - times[j - 1]);
        let lin = lines[j - 1] + w * (lines[j] - lines[j - 1]);
        assert!((lin - line_at_steps(at - 1e-12, ts)).abs() > 1e-4);
        // A log at the driver's rate has only the piece's ends: the line through them gives
        // the row at t_k itself, a piece of one row none (the caller interpolates), and the
        // differentiator takes the three rows ending at the point.
        let at_rate: Vec<f64> = (0..10).map(|i| i as f64 * ts).collect();
        let v: Vec<f64> = at_rate.iter().map(|&t| bent_at_steps(t, ts)).collect();
        let piece = held_piece(&at_rate, 3.0 * ts, 4.0 * ts);
        assert!(
            (held_value(&at_rate, &v, piece.clone(), 4.0 * ts).expect("two rows") - v[4]).abs()
                < 1e-12
        );
        let short = held_piece(&at_rate[..4], 3.5 * ts, 4.0 * ts);
        assert!(held_value(&at_rate[..4], &v[..4], short, 4.0 * ts).is_none());
        assert_eq!(
            differentiator_window(piece, at_rate.len(), false),
            Some(2..5)
        );
        let first = held_piece(&at_rate, 0.0, 0.0);
        assert_eq!(
            differentiator_window(first, at_rate.len(), true),
            Some(0..3)
        );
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
