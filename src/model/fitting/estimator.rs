//! The estimators of §4.2: the maximum steering-wheel rate (eq. 50), the selection of
//! unsaturated samples (eq. 51), the paper's linear least squares (eqs. 52–54) and a
//! dead-zone least squares that respects the threshold of eq. 48.
//!
//! Everything here works on [`RegressionSample`]s, so it can be exercised on synthetic
//! difficulty and gain series without a snapshot model.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The object that drives the steering on one side at one step: its gain and difficulty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Driving {
    /// Steering gain K_s (eq. 31), rad·s of road-wheel angle; > 0 on the right side
    /// (steer left, away), < 0 on the left.
    pub gain: f64,
    /// Task difficulty TD (eq. 30), 1/s, ≥ 0.
    pub difficulty: f64,
}

/// One driver step k → k+1 as the estimators see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegressionSample {
    /// The logged road-wheel change Δδ_d = (δ_sw,k+1 − δ_sw,k) / steering ratio, rad.
    pub change: f64,
    /// The most demanding right-side object (it asks for Δδ > 0), if any.
    pub right: Option<Driving>,
    /// The most demanding left-side object (it asks for Δδ < 0), if any.
    pub left: Option<Driving>,
    /// The driver's sample time T_s of this step, s.
    pub sample_time: f64,
    /// Steering ratio (steering-wheel angle over road-wheel angle).
    pub steering_ratio: f64,
    /// Whether the logged angle sits at the vehicle's road-wheel limit (not a driver choice).
    pub at_wheel_limit: bool,
}

impl RegressionSample {
    fn sides(&self) -> impl Iterator<Item = Driving> + '_ {
        self.right.iter().chain(self.left.iter()).copied()
    }

    /// Whether any object drives the steering at this step.
    pub fn is_informative(&self) -> bool {
        self.right.is_some() || self.left.is_some()
    }

    /// The paper's regressors φ = [Σ K_s·TD, −Σ K_s] (eq. 53), summed over the two sides.
    fn linear_regressors(&self) -> [f64; 2] {
        let mut phi = [0.0, 0.0];
        for d in self.sides() {
            phi[0] += d.gain * d.difficulty;
            phi[1] -= d.gain;
        }
        phi
    }

    /// g(τ) = Σ K_s·(TD − τ)⁺ and b(τ) = Σ_{TD > τ} K_s = −∂g/∂τ, over the two sides.
    fn dead_zone_regressor(&self, tau: f64) -> (f64, f64) {
        let mut g = 0.0;
        let mut b = 0.0;
        for d in self.sides() {
            if d.difficulty > tau {
                g += d.gain * (d.difficulty - tau);
                b += d.gain;
            }
        }
        (g, b)
    }

    /// The largest road-wheel change the driver can make in one step, T_s·δ̇_max / ratio.
    fn cap_step(&self, max_rate: f64) -> f64 {
        max_rate * self.sample_time / self.steering_ratio
    }
}

/// How the maximum steering-wheel rate is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum RateMethod {
    /// The paper's eq. 50: the largest |Δδ_sw|/T_s. Biased upward by noise: the maximum of
    /// many noisy differences picks the noise's largest excursion.
    Maximum,
    /// The largest |slope| of a local straight-line fit over 2·half_window + 1 samples (a
    /// Savitzky–Golay first derivative). A saturated stretch is a straight ramp, so its slope
    /// survives the window unchanged, while white noise of σ on the angle gives a slope error
    /// of σ/(T_s·√(Σj²)) instead of √2·σ/T_s for a plain difference.
    LocalSlope {
        /// Half width m of the window, samples.
        half_window: usize,
    },
}

impl Default for RateMethod {
    fn default() -> Self {
        RateMethod::LocalSlope { half_window: 3 }
    }
}

/// The largest steering-wheel rate of a series sampled every `sample_time`, rad/s, by
/// `method`; `None` for fewer than two samples. A series shorter than the window falls back
/// to plain differences.
pub fn max_steering_wheel_rate(
    steering_wheel_angle: &[f64],
    sample_time: f64,
    method: RateMethod,
) -> Option<f64> {
    let x = steering_wheel_angle;
    if x.len() < 2 || sample_time.is_nan() || sample_time <= 0.0 {
        return None;
    }
    let m = match method {
        RateMethod::LocalSlope { half_window } if half_window >= 1 && x.len() > 2 * half_window => {
            half_window
        }
        _ => {
            // Eq. 50: δ̇_max = max |δ̇_d|, the rate as the difference over one step.
            let max = x
                .windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .fold(0.0, f64::max);
            return Some(max / sample_time);
        }
    };
    // Least-squares slope over j = −m..m: Σ j·x_{i+j} / Σ j², per sample.
    let sum_j2: f64 = (1..=m).map(|j| 2.0 * (j * j) as f64).sum();
    let mut max = 0.0f64;
    for i in m..x.len() - m {
        let mut s = 0.0;
        for j in 1..=m {
            s += j as f64 * (x[i + j] - x[i - j]);
        }
        max = max.max((s / sum_j2).abs());
    }
    Some(max / sample_time)
}

/// A value with its standard error (`None` where it cannot be computed: too few samples or
/// a singular information matrix).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// Its standard error, from the residual variance and (JᵀJ)⁻¹.
    pub standard_error: Option<f64>,
}

/// A bounding condition of §4.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundingCondition {
    /// K_sen > 0 is violated.
    SensitivityGainNotPositive,
    /// TD_min ≥ 0 is violated.
    MinDifficultyNegative,
}

/// A violated bounding condition and what it means (§4.1).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Implausibility {
    /// Which condition is violated.
    pub condition: BoundingCondition,
    /// The paper's reading of the violation.
    pub explanation: String,
}

/// Whether a fit satisfies the bounding conditions of §4.1. Values are never clamped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum FitStatus {
    /// K_sen > 0 and TD_min ≥ 0.
    Plausible,
    /// At least one bounding condition fails; the parameters are reported as estimated.
    Implausible {
        /// The violated conditions.
        reasons: Vec<Implausibility>,
    },
}

impl FitStatus {
    /// The status of K_sen and TD_min against §4.1's bounding conditions.
    pub fn check(sensitivity_gain: f64, min_difficulty: f64) -> Self {
        let mut reasons = Vec::new();
        if sensitivity_gain.is_nan() || sensitivity_gain <= 0.0 {
            reasons.push(Implausibility {
                condition: BoundingCondition::SensitivityGainNotPositive,
                explanation: "K_sen <= 0: the driver turned toward the most demanding object \
                              instead of away from it, as when the object was not detected or \
                              the driver chose to move toward it (paper §4.1)"
                    .to_owned(),
            });
        }
        if min_difficulty < 0.0 {
            reasons.push(Implausibility {
                condition: BoundingCondition::MinDifficultyNegative,
                explanation: "TD_min < 0: the driver moved away from objects that posed no \
                              difficulty, which points to an intent such as overtaking or \
                              changing lanes rather than avoiding a collision (paper §4.1)"
                    .to_owned(),
            });
        }
        if reasons.is_empty() {
            FitStatus::Plausible
        } else {
            FitStatus::Implausible { reasons }
        }
    }

    /// Whether the status is [`FitStatus::Plausible`].
    pub fn is_plausible(&self) -> bool {
        matches!(self, FitStatus::Plausible)
    }
}

/// The estimators on offer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// The paper's linear least squares of eqs. 52–54. Exact when every used sample has
    /// TD > TD_min; biased when samples sit in the dead zone.
    Linear,
    /// Least squares on Δδ = K_sen·Σ K_s·(TD − TD_min)⁺, the dead zone of eq. 48 included.
    #[default]
    DeadZone,
}

/// One estimator's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorFit {
    /// Which estimator.
    pub kind: EstimatorKind,
    /// Sensitivity gain K_sen.
    pub sensitivity_gain: Estimate,
    /// Minimum noticeable difficulty TD_min, 1/s.
    pub min_difficulty: Estimate,
    /// Standard deviation of the least squares' residual, rad of road-wheel angle: of the
    /// change Δδ, or of the angle δ for the angle-domain refinement
    /// ([`SelectionOptions::angles`]).
    pub residual_std: f64,
    /// Samples in the least squares.
    pub samples_used: usize,
    /// The bounding conditions of §4.1.
    pub status: FitStatus,
    /// δ̇_max (rad/s of steering wheel) refined with K_sen and TD_min by the angle-domain
    /// fit ([`SelectionOptions::angles`]); `None` where the estimator took it as given.
    #[serde(default)]
    pub max_steering_wheel_rate: Option<f64>,
    /// What the least squares compared with the model: the steering changes or the angles.
    #[serde(default)]
    pub fitted_on: FitDomain,
}

/// What an estimator's least squares ran on (see [`SelectionOptions::angles`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitDomain {
    /// The per-step changes Δδ (eqs. 52–54 and the censored fit).
    #[default]
    Changes,
    /// The angles along each run of informative steps (the refinement was accepted).
    Angles,
    /// The changes: the angle refinement moved K_sen or TD_min further than 3 standard
    /// errors of the change fit, or δ̇_max more than 5% from its slope estimate, a sign that
    /// the model does not explain the log's angles, and was rejected.
    ChangesAnglesRejected,
}

/// How the sample set is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SelectionOptions {
    /// Eq. 51 keeps |Δδ_d| < fraction·T_s·δ̇_max (1 is the paper's strict reading; below 1
    /// so that noise on a saturated ramp does not leave it in).
    pub saturation_fraction: f64,
    /// Also drop the samples where the estimator's own uncapped prediction |Δδ*| reaches the
    /// cap T_s·δ̇_max (eq. 49 says those were saturated, whatever the noisy log shows); refit
    /// until the set is stable (at most a few passes).
    pub exclude_model_saturated: bool,
    /// The dead-zone estimator keeps every informative step and puts the rate cap of eq. 49
    /// into its model (censored least squares), instead of dropping the steps eq. 51 calls
    /// saturated. Default true; `false` gives the eq. 51 selection for both estimators.
    ///
    /// Why: eq. 51 selects on the logged change, the dependent variable. With noise on the
    /// angle, a step whose true change sits just under the cap is dropped when its noise
    /// pushes it over the threshold and kept when the noise pulls it down, so the kept steps
    /// near the cap carry negative noise on average and K_sen comes out low (a truncation
    /// bias; −53% for driver 2 of Table 4 with 0.3° of noise). Modelling the cap instead,
    /// Δδ = clamp(K_sen·Σ K_s·(TD − TD_min)⁺, ±T_s·δ̇_max/N) + noise, has no selection on the
    /// noise at all: a step is "saturated" by the model's prediction, a function of the
    /// regressors and the parameters, and the least squares stays consistent.
    #[serde(default = "default_true")]
    pub censored: bool,
    /// Refine the censored fit on the steering angles rather than their changes (default
    /// true; only with `censored`).
    ///
    /// Why: noise n_k on the logged angle reaches a change as n_{k+1} − n_k, twice the
    /// variance and correlated from step to step, while the model's changes add up along a
    /// run. Over each run of consecutive informative steps the summed model changes are
    /// compared with the logged angle relative to the run's start, with a free offset per
    /// run (the start's own noise): that is the generalised least squares for white noise on
    /// the angle, and it uses the run's whole ramp instead of its step-to-step jitter.
    #[serde(default = "default_true")]
    pub angles: bool,
}

fn default_true() -> bool {
    true
}

impl Default for SelectionOptions {
    fn default() -> Self {
        Self {
            saturation_fraction: 0.95,
            exclude_model_saturated: true,
            censored: true,
            angles: true,
        }
    }
}

/// What went wrong in a least-squares fit.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EstimationError {
    /// Fewer usable samples than parameters plus one.
    #[error("only {0} usable samples; the fit needs at least 3")]
    TooFewSamples(usize),
    /// The regressors do not determine both parameters.
    #[error("the regressors are degenerate: {0}")]
    Degenerate(&'static str),
}

/// Samples the estimators may use: informative, not at the wheel limit, and unsaturated by
/// eq. 51 (`|Δδ_d| < fraction·T_s·δ̇_max`).
pub fn unsaturated_mask(
    samples: &[RegressionSample],
    max_rate: f64,
    options: &SelectionOptions,
) -> Vec<bool> {
    samples
        .iter()
        .map(|s| {
            s.is_informative()
                && !s.at_wheel_limit
                && s.change.abs() < options.saturation_fraction * s.cap_step(max_rate)
        })
        .collect()
}

struct RawFit {
    theta: [f64; 2],
    /// Inverse of JᵀJ.
    inverse: Option<[f64; 3]>,
    rss: f64,
    /// Samples in the fit.
    n: usize,
    /// Degrees of freedom of the residual (points − parameters).
    dof: usize,
}

fn invert_sym2(a: f64, b: f64, c: f64) -> Option<[f64; 3]> {
    // [[a, b], [b, c]]⁻¹ = [[c, −b], [−b, a]] / (ac − b²); "singular" relative to the scale.
    let det = a * c - b * b;
    if !det.is_finite() || det <= 1e-12 * (a * c).abs() {
        return None;
    }
    Some([c / det, -b / det, a / det])
}

/// Eq. 54: θ = (ΦᵀΦ)⁻¹Φᵀ·Δδ with φ = [Σ K_s·TD, −Σ K_s], θ = [K_sen, K_sen·TD_min].
fn linear_raw(samples: &[RegressionSample], mask: &[bool]) -> Result<RawFit, EstimationError> {
    let (mut a, mut b, mut c, mut p, mut q, mut yy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0);
    for (s, _) in samples.iter().zip(mask).filter(|(_, m)| **m) {
        let phi = s.linear_regressors();
        a += phi[0] * phi[0];
        b += phi[0] * phi[1];
        c += phi[1] * phi[1];
        p += phi[0] * s.change;
        q += phi[1] * s.change;
        yy += s.change * s.change;
        n += 1;
    }
    if n < 3 {
        return Err(EstimationError::TooFewSamples(n));
    }
    let inv = invert_sym2(a, b, c).ok_or(EstimationError::Degenerate(
        "K_s·TD and K_s are collinear (constant difficulty) or zero",
    ))?;
    let theta = [inv[0] * p + inv[1] * q, inv[1] * p + inv[2] * q];
    // RSS = yᵀy − θᵀΦᵀy, floored at 0 against rounding.
    let rss = (yy - theta[0] * p - theta[1] * q).max(0.0);
    Ok(RawFit {
        theta,
        inverse: Some(inv),
        rss,
        n,
        dof: n.saturating_sub(2),
    })
}

fn linear_prediction(s: &RegressionSample, k_sen: f64, td_min: f64) -> f64 {
    let phi = s.linear_regressors();
    k_sen * (phi[0] + phi[1] * td_min)
}

fn dead_zone_prediction(s: &RegressionSample, k_sen: f64, td_min: f64) -> f64 {
    k_sen * s.dead_zone_regressor(td_min).0
}

/// Sums of the profile at τ: (Σg·y, Σg², Σy²).
fn profile_sums(samples: &[RegressionSample], mask: &[bool], tau: f64) -> (f64, f64, f64) {
    let (mut gy, mut gg, mut yy) = (0.0, 0.0, 0.0);
    for (s, _) in samples.iter().zip(mask).filter(|(_, m)| **m) {
        let (g, _) = s.dead_zone_regressor(tau);
        gy += g * s.change;
        gg += g * g;
        yy += s.change * s.change;
    }
    (gy, gg, yy)
}

/// Residual sum of squares of the dead-zone model at τ with the best K_sen for that τ:
/// RSS(τ) = Σy² − (Σg·y)²/Σg², K_sen(τ) = Σg·y/Σg² (the model is linear in K_sen).
fn profile_rss(samples: &[RegressionSample], mask: &[bool], tau: f64) -> (f64, f64) {
    let (gy, gg, yy) = profile_sums(samples, mask, tau);
    if gg > 0.0 {
        ((yy - gy * gy / gg).max(0.0), gy / gg)
    } else {
        (yy, 0.0)
    }
}

/// The used samples' count and the range of thresholds τ the dead-zone fits scan:
/// [min(0, τ_linear), max TD] (bounded below at −10·max TD).
fn threshold_range(
    samples: &[RegressionSample],
    mask: &[bool],
    tau_linear: Option<f64>,
) -> Result<(f64, f64, usize), EstimationError> {
    let n = mask.iter().filter(|m| **m).count();
    if n < 3 {
        return Err(EstimationError::TooFewSamples(n));
    }
    let td_max = samples
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .flat_map(|(s, _)| s.sides().map(|d| d.difficulty))
        .fold(0.0f64, f64::max);
    if td_max <= 0.0 {
        return Err(EstimationError::Degenerate("no used sample has TD > 0"));
    }
    let lo = tau_linear
        .filter(|t| t.is_finite())
        .map_or(0.0, |t| t.min(0.0))
        .max(-10.0 * td_max);
    Ok((lo, td_max, n))
}

/// Used steps from which the τ grid of [`minimise_threshold`] is evaluated in parallel
/// (below it a grid point costs microseconds and the threads' hand-off would dominate).
const PARALLEL_GRID_STEPS: usize = 2_048;

/// The τ in [lo, hi] minimising `rss`: a 200-cell grid, then `iterations` of golden section
/// on the best grid point's two neighbouring cells, kept if it improves on the grid point.
///
/// `rss` gets a scratch value (`scratch()` makes one; each thread of the grid has its own,
/// all made on the calling thread).
/// With `parallel` the grid's 201 points are evaluated on rayon's pool; the values are the
/// same as one after another (each point is its own evaluation), and the best is the first
/// strict minimum in grid order either way, so the answer does not depend on `parallel`.
/// The golden section is sequential (each point depends on the last).
fn minimise_threshold<S: Send>(
    lo: f64,
    hi: f64,
    iterations: usize,
    parallel: bool,
    scratch: impl Fn() -> S + Sync + Send,
    rss: impl Fn(f64, &mut S) -> f64 + Sync + Send,
) -> f64 {
    const GRID: usize = 200;
    let h = (hi - lo) / GRID as f64;
    let at = |i: usize| lo + h * i as f64;
    let values: Vec<f64> = if parallel {
        // One scratch per pool thread, made here on the calling thread and taken by the
        // job's thread index: their memory comes from and returns to this thread's malloc
        // arena, not the workers' (where freed blocks of several MB stayed after the fit).
        // A job's `rss` makes no rayon call, so a thread holds its slot for one point only.
        let threads = rayon::current_num_threads().max(1);
        let slots: Vec<std::sync::Mutex<S>> = (0..threads)
            .map(|_| std::sync::Mutex::new(scratch()))
            .collect();
        (0..=GRID)
            .into_par_iter()
            .map(|i| {
                let slot = rayon::current_thread_index().unwrap_or(0) % threads;
                let mut s = slots[slot]
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                rss(at(i), &mut s)
            })
            .collect()
    } else {
        let mut s = scratch();
        (0..=GRID).map(|i| rss(at(i), &mut s)).collect()
    };
    let mut best = (f64::INFINITY, lo);
    for (i, &f) in values.iter().enumerate() {
        if f < best.0 {
            best = (f, at(i));
        }
    }
    let mut s = scratch();
    let mut rss = |tau: f64| rss(tau, &mut s);
    let (mut a, mut b) = ((best.1 - h).max(lo), (best.1 + h).min(hi));
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = b - r * (b - a);
    let mut x2 = a + r * (b - a);
    let mut f1 = rss(x1);
    let mut f2 = rss(x2);
    for _ in 0..iterations {
        if f1 <= f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - r * (b - a);
            f1 = rss(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + r * (b - a);
            f2 = rss(x2);
        }
    }
    let refined = 0.5 * (a + b);
    if rss(refined) <= best.0 {
        refined
    } else {
        best.1
    }
}

/// Dead-zone least squares: minimise Σ (Δδ_d − K_sen·Σ K_s·(TD − TD_min)⁺)² over (K_sen,
/// TD_min). K_sen is profiled out in closed form; RSS(τ) is scanned on a grid over
/// [min(0, τ_linear), max TD] and refined by golden section in the best cell. The range
/// covers τ < 0, where every sample is active and the model is the linear one, so an
/// implausible negative threshold is found and reported, not clamped.
fn dead_zone_raw(
    samples: &[RegressionSample],
    mask: &[bool],
    tau_linear: Option<f64>,
) -> Result<RawFit, EstimationError> {
    let (lo, hi, n) = threshold_range(samples, mask, tau_linear)?;
    let tau = minimise_threshold(
        lo,
        hi,
        80,
        n >= PARALLEL_GRID_STEPS,
        || (),
        |tau, _| profile_rss(samples, mask, tau).0,
    );
    let (rss, k_sen) = profile_rss(samples, mask, tau);
    if k_sen == 0.0 || k_sen.is_nan() {
        return Err(EstimationError::Degenerate(
            "the best dead-zone fit has K_sen = 0: no reaction to any difficulty",
        ));
    }
    // Jacobian of the prediction: ∂/∂K_sen = g(τ), ∂/∂τ = −K_sen·b(τ).
    let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
    for (s, _) in samples.iter().zip(mask).filter(|(_, m)| **m) {
        let (g, bb) = s.dead_zone_regressor(tau);
        let j2 = -k_sen * bb;
        a11 += g * g;
        a12 += g * j2;
        a22 += j2 * j2;
    }
    let inverse = invert_sym2(a11, a12, a22);
    Ok(RawFit {
        theta: [k_sen, tau],
        inverse,
        rss,
        n,
        dof: n.saturating_sub(2),
    })
}

/// One step of the censored model: regressor g = Σ K_s·(TD − τ)⁺, cap c = T_s·δ̇_max/N,
/// logged change y.
#[derive(Clone, Copy)]
struct CensoredTerm {
    g: f64,
    c: f64,
    y: f64,
}

fn censored_terms(
    samples: &[RegressionSample],
    mask: &[bool],
    tau: f64,
    max_rate: f64,
    out: &mut Vec<CensoredTerm>,
) {
    out.clear();
    out.extend(
        samples
            .iter()
            .zip(mask)
            .filter(|(_, m)| **m)
            .map(|(s, _)| CensoredTerm {
                g: s.dead_zone_regressor(tau).0,
                c: s.cap_step(max_rate),
                y: s.change,
            }),
    );
}

/// The exact minimum over K of f(K) = Σ (y − clamp(K·g, −c, c))² for fixed terms: (RSS, K).
///
/// For K ≥ 0 a term is unclamped while K < b = c/|g| and clamped at sign(g)·c beyond, so f is
/// a continuous piecewise quadratic with breakpoints at the sorted b. On each piece the
/// unclamped terms U give f(K) = Σ_U (y − K·g)² + Σ_{clamped} (y − sign(g)·c)², minimised
/// at Σ_U y·g / Σ_U g² clipped to the piece. Sweeping the breakpoints upward moves one term
/// at a time from U to the clamped set. K ≤ 0 is the same with g → −g (the clamp is odd), so
/// a negative gain is found and reported, never excluded.
///
/// The sweep stops once the clamped terms' own sum Σ_{clamped} (y − sign(g)·c)² reaches the
/// best f so far: that sum only grows along the sweep and every later piece's f is at least
/// it (its other part is a sum of squares, floored at 0), so no later piece can be strictly
/// better. Only the breakpoints the sweep reaches are put in order: the next chunk of the
/// smallest is selected (`select_nth_unstable`, linear) and sorted, chunks doubling. The
/// order is (b, index), a total order, so the prefix is the full sort's prefix and the sums
/// are the full sweep's, term for term. A fit whose optimum clamps few steps (and the
/// uncapped fit, whose breakpoints are all far beyond it) then costs O(n) instead of
/// O(n log n).
fn censored_gain(terms: &[CensoredTerm], order: &mut Vec<(f64, usize)>) -> (f64, f64) {
    let (rss, k, _) = censored_sweep(terms, order);
    (rss, k)
}

/// [`censored_gain`] and how many breakpoints it put in order.
fn censored_sweep(terms: &[CensoredTerm], order: &mut Vec<(f64, usize)>) -> (f64, f64, usize) {
    let mut best = (f64::INFINITY, 0.0);
    // The breakpoints c/|g| do not depend on the sign: one order for both sweeps. The sums
    // over all terms, in one pass with it: those of K ≤ 0 (g → −g) are the same with Σy·g
    // negated, exactly (a product's and a sum's rounding are odd; `0 − x` gives +0 for a
    // sum that cancels, as summing the negated products does), so they are not summed again.
    order.clear();
    let (mut sum_gy, mut sum_gg, mut sum_yy) = (0.0, 0.0, 0.0);
    for (i, t) in terms.iter().enumerate() {
        sum_gy += t.y * t.g;
        sum_gg += t.g * t.g;
        sum_yy += t.y * t.y;
        if t.g != 0.0 {
            order.push((t.c / t.g.abs(), i));
        }
    }
    let total = order.len();
    let first_chunk = (total / 32).max(256);
    // order[..sorted] holds the `sorted` smallest breakpoints in order.
    let mut sorted = 0usize;
    let by_key = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    for sign in [1.0, -1.0] {
        let (mut sgy, mut sgg, mut syy_u, mut r_clamped) = (
            if sign > 0.0 { sum_gy } else { 0.0 - sum_gy },
            sum_gg,
            sum_yy,
            0.0,
        );
        let mut lo = 0.0;
        for j in 0..=total {
            if r_clamped >= best.0 {
                break;
            }
            if j == sorted && sorted < total {
                let rest = &mut order[sorted..];
                let m = first_chunk.max(sorted).min(rest.len());
                if m < rest.len() {
                    rest.select_nth_unstable_by(m, by_key);
                }
                rest[..m].sort_unstable_by(by_key);
                sorted += m;
            }
            let hi = order.get(j).map_or(f64::INFINITY, |o| o.0);
            let k = if sgg > 0.0 { sgy / sgg } else { lo }.clamp(lo, hi.max(lo));
            let f = (syy_u - 2.0 * k * sgy + k * k * sgg).max(0.0) + r_clamped;
            if f < best.0 {
                best = (f, sign * k);
            }
            if let Some(&(b, i)) = order.get(j) {
                let t = terms[i];
                let g = sign * t.g;
                sgy -= t.y * g;
                sgg -= g * g;
                syy_u -= t.y * t.y;
                r_clamped += (t.y - g.signum() * t.c).powi(2);
                lo = b;
            }
        }
    }
    (best.0, best.1, sorted)
}

/// Censored dead-zone least squares: minimise Σ (Δδ_d − clamp(K_sen·Σ K_s·(TD − τ)⁺,
/// ±T_s·δ̇_max/N))² over (K_sen, τ = TD_min), the dead zone of eq. 48 and the rate cap of
/// eq. 49 both in the model (see [`SelectionOptions::censored`]). K_sen is profiled out
/// exactly ([`censored_gain`]); RSS(τ) is scanned on a grid over [min(0, τ_linear), max TD]
/// and refined by golden section in the best cell, as in [`dead_zone_raw`].
fn censored_raw(
    samples: &[RegressionSample],
    mask: &[bool],
    tau_linear: Option<f64>,
    max_rate: f64,
) -> Result<RawFit, EstimationError> {
    let (lo, hi, n) = threshold_range(samples, mask, tau_linear)?;
    let scratch = || (Vec::with_capacity(n), Vec::with_capacity(n));
    let profile = |tau: f64, (terms, order): &mut (Vec<CensoredTerm>, Vec<(f64, usize)>)| {
        censored_terms(samples, mask, tau, max_rate, terms);
        censored_gain(terms, order)
    };
    let tau = minimise_threshold(lo, hi, 60, n >= PARALLEL_GRID_STEPS, scratch, |tau, s| {
        profile(tau, s).0
    });
    let (rss, k_sen) = profile(tau, &mut scratch());
    if k_sen == 0.0 || k_sen.is_nan() {
        return Err(EstimationError::Degenerate(
            "the best dead-zone fit has K_sen = 0: no reaction to any difficulty",
        ));
    }
    // Jacobian over the unclamped steps (a clamped prediction does not move with the
    // parameters): ∂/∂K_sen = g(τ), ∂/∂τ = −K_sen·b(τ).
    let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
    for (s, _) in samples.iter().zip(mask).filter(|(_, m)| **m) {
        let (g, bb) = s.dead_zone_regressor(tau);
        if (k_sen * g).abs() >= s.cap_step(max_rate) {
            continue;
        }
        let j2 = -k_sen * bb;
        a11 += g * g;
        a12 += g * j2;
        a22 += j2 * j2;
    }
    Ok(RawFit {
        theta: [k_sen, tau],
        inverse: invert_sym2(a11, a12, a22),
        rss,
        n,
        dof: n.saturating_sub(2),
    })
}

fn standard_errors(raw: &RawFit, linear: bool) -> (Option<f64>, Option<f64>) {
    if raw.dof == 0 {
        return (None, None);
    }
    let sigma2 = raw.rss / raw.dof as f64;
    let Some(inv) = raw.inverse else {
        return (None, None);
    };
    let var0 = sigma2 * inv[0];
    let se0 = Some(var0.max(0.0).sqrt());
    if linear {
        // TD_min = θ₁/θ₀; the delta method: ∇ = [−θ₁/θ₀², 1/θ₀].
        let [t0, t1] = raw.theta;
        if t0 == 0.0 {
            return (se0, None);
        }
        let g0 = -t1 / (t0 * t0);
        let g1 = 1.0 / t0;
        let var = sigma2 * (g0 * g0 * inv[0] + 2.0 * g0 * g1 * inv[1] + g1 * g1 * inv[2]);
        (se0, Some(var.max(0.0).sqrt()))
    } else {
        (se0, Some((sigma2 * inv[2]).max(0.0).sqrt()))
    }
}

/// Run one estimator on the samples, with the eq. 51 selection and, if asked, the refits
/// that drop the samples the estimator itself predicts saturated.
pub fn estimate(
    kind: EstimatorKind,
    samples: &[RegressionSample],
    max_rate: f64,
    options: &SelectionOptions,
) -> Result<EstimatorFit, EstimationError> {
    if kind == EstimatorKind::DeadZone && options.censored {
        return censored_estimate(samples, max_rate, options);
    }
    let base = unsaturated_mask(samples, max_rate, options);
    let mut mask = base.clone();
    let run = |mask: &[bool]| -> Result<(RawFit, f64, f64), EstimationError> {
        let lin = linear_raw(samples, mask);
        match kind {
            EstimatorKind::Linear => {
                let raw = lin?;
                let k = raw.theta[0];
                let td = raw.theta[1] / k;
                Ok((raw, k, td))
            }
            EstimatorKind::DeadZone => {
                let tau_lin = lin.ok().map(|r| r.theta[1] / r.theta[0]);
                let raw = dead_zone_raw(samples, mask, tau_lin)?;
                let (k, td) = (raw.theta[0], raw.theta[1]);
                Ok((raw, k, td))
            }
        }
    };
    let mut fit = run(&mask)?;
    if options.exclude_model_saturated {
        for _ in 0..5 {
            let (_, k, td) = fit;
            let next: Vec<bool> = samples
                .iter()
                .zip(&base)
                .map(|(s, &keep)| {
                    let pred = match kind {
                        EstimatorKind::Linear => linear_prediction(s, k, td),
                        EstimatorKind::DeadZone => dead_zone_prediction(s, k, td),
                    };
                    keep && pred.abs() < s.cap_step(max_rate)
                })
                .collect();
            if next == mask || next.iter().filter(|m| **m).count() < 3 {
                break;
            }
            match run(&next) {
                Ok(f) => {
                    fit = f;
                    mask = next;
                }
                Err(_) => break,
            }
        }
    }
    let (raw, k_sen, td_min) = fit;
    finish(kind, &raw, k_sen, td_min)
}

/// The censored dead-zone estimator: every informative step off the road-wheel limit, the
/// cap in the model. The linear fit on the eq. 51 selection only bounds the τ grid.
fn censored_estimate(
    samples: &[RegressionSample],
    max_rate: f64,
    options: &SelectionOptions,
) -> Result<EstimatorFit, EstimationError> {
    let unsaturated = unsaturated_mask(samples, max_rate, options);
    let tau_linear = linear_raw(samples, &unsaturated)
        .ok()
        .map(|r| r.theta[1] / r.theta[0]);
    let mask: Vec<bool> = samples
        .iter()
        .map(|s| s.is_informative() && !s.at_wheel_limit)
        .collect();
    let mut raw = censored_raw(samples, &mask, tau_linear, max_rate)?;
    let mut rate = None;
    let mut fitted_on = FitDomain::Changes;
    if options.angles
        && let Some((refined, r)) = angle_refinement(samples, &mask, max_rate, raw.theta)
    {
        // A consistency check in the spirit of Hausman's: with the model right both fits
        // estimate the same parameters and the angle fit is the more precise, so they
        // differ by less than the change fit's own uncertainty. A model error (a log whose
        // driver saw other accelerations than the snapshot model assumes, steering the model
        // does not explain) accumulates along a run in the angles but stays local in the
        // changes: a refinement further than 3 standard errors of the change fit is
        // rejected, and the change fit stands.
        // The rate has no standard error from the change fit: the refinement may move it at
        // most 5% from the slope estimate it started from (within about 2% under 0.3° of
        // noise); a larger move is the cap absorbing a model error.
        let (se_k, se_td) = standard_errors(&raw, false);
        let within =
            |a: f64, b: f64, se: Option<f64>| se.is_some_and(|se| (a - b).abs() <= 3.0 * se);
        if within(refined.theta[0], raw.theta[0], se_k)
            && within(refined.theta[1], raw.theta[1], se_td)
            && (r / max_rate - 1.0).abs() <= 0.05
        {
            raw = refined;
            rate = Some(r);
            fitted_on = FitDomain::Angles;
        } else {
            fitted_on = FitDomain::ChangesAnglesRejected;
        }
    }
    let (k_sen, td_min) = (raw.theta[0], raw.theta[1]);
    let mut fit = finish(EstimatorKind::DeadZone, &raw, k_sen, td_min)?;
    fit.max_steering_wheel_rate = rate;
    fit.fitted_on = fitted_on;
    Ok(fit)
}

/// The angle-domain residual sum of squares (rad² of road-wheel angle) of the censored
/// dead-zone model with K_sen, TD_min and a rate cap `max_rate` (rad/s of steering wheel;
/// `f64::INFINITY` for none) over the runs of informative steps off the road-wheel limit:
/// what [`censored_estimate`]'s angle refinement minimises, for comparing two fits of the
/// same steps (with and without a cap).
pub fn angle_rss(samples: &[RegressionSample], k_sen: f64, td_min: f64, max_rate: f64) -> f64 {
    let mask: Vec<bool> = samples
        .iter()
        .map(|s| s.is_informative() && !s.at_wheel_limit)
        .collect();
    let runs = runs(&mask);
    let mut buf = Vec::new();
    angle_objective(samples, &runs, [k_sen, td_min, max_rate], &mut buf).0
}

/// The runs of consecutive used steps: half-open index ranges into `samples`.
fn runs(mask: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &m) in mask.iter().chain(std::iter::once(&false)).enumerate() {
        match (m, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// The angle-domain objective at θ = (K_sen, τ, δ̇_max): Σ over runs of Σ_m (d_m − mean d)²,
/// with d_m = Y_m − P_m, Y_m the logged angle m steps into the run relative to its start
/// (the sum of the logged changes) and P_m the sum of the model's clamped changes, the cap
/// T_s·δ̇_max/N; also JᵀJ and Jᵀr of the centred d for a Gauss–Newton step (J = ∂P/∂θ,
/// the clamped steps' only derivative being ∂/∂δ̇_max = ±T_s/N). Returns (RSS, points,
/// JᵀJ, Jᵀr).
fn angle_objective(
    samples: &[RegressionSample],
    runs: &[(usize, usize)],
    theta: [f64; 3],
    buf: &mut Vec<[f64; 4]>,
) -> (f64, usize, Matrix3<f64>, Vector3<f64>) {
    let [k, tau, rate] = theta;
    let (mut rss, mut points) = (0.0, 0usize);
    let (mut jj, mut jr) = (Matrix3::zeros(), Vector3::zeros());
    for &(a, b) in runs {
        // Per point m = 0..=L: (d, ∂P/∂K, ∂P/∂τ, ∂P/∂δ̇_max), then centred.
        buf.clear();
        let (mut y, mut p) = (0.0, 0.0);
        let mut d = [0.0; 3];
        buf.push([0.0; 4]);
        for s in &samples[a..b] {
            let (g, gb) = s.dead_zone_regressor(tau);
            let per_rate = s.sample_time / s.steering_ratio;
            let raw = k * g;
            if raw.abs() < rate * per_rate {
                p += raw;
                d[0] += g;
                d[1] -= k * gb;
            } else {
                p += raw.signum() * rate * per_rate;
                d[2] += raw.signum() * per_rate;
            }
            y += s.change;
            buf.push([y - p, d[0], d[1], d[2]]);
        }
        let n = buf.len() as f64;
        let mut mean = [0.0; 4];
        for v in buf.iter() {
            for (m, x) in mean.iter_mut().zip(v) {
                *m += x / n;
            }
        }
        for v in buf.iter() {
            let r = v[0] - mean[0];
            let j = Vector3::new(v[1] - mean[1], v[2] - mean[2], v[3] - mean[3]);
            rss += r * r;
            jj += j * j.transpose();
            jr += j * r;
        }
        points += buf.len();
    }
    (rss, points, jj, jr)
}

/// Levenberg–Marquardt on the angle-domain objective from the censored fit `start` and the
/// rate estimate `max_rate`, refining K_sen, TD_min and δ̇_max together (a ramp at the cap
/// is a straight line in the angles whose slope is δ̇_max: a cap set a little high by the
/// noisy rate estimate would otherwise bend K_sen down to match the ramp). Without any step
/// at the cap δ̇_max is not identified and stays at `max_rate`. `None` when there is too
/// little to fit. The standard errors come from the final JᵀJ with σ² = RSS / (points −
/// runs − parameters) (one offset per run). Returns the fit and the refined δ̇_max.
fn angle_refinement(
    samples: &[RegressionSample],
    mask: &[bool],
    max_rate: f64,
    start: [f64; 2],
) -> Option<(RawFit, f64)> {
    let runs = runs(mask);
    let mut buf = Vec::new();
    let mut theta = [start[0], start[1], max_rate];
    let (mut rss, points, mut jj, mut jr) = angle_objective(samples, &runs, theta, &mut buf);
    let dof = points.checked_sub(runs.len() + 3).filter(|d| *d >= 1)?;
    let mut lambda = 1e-3;
    for _ in 0..60 {
        let mut accepted = false;
        for _ in 0..12 {
            // (JᵀJ + λ·diag(JᵀJ))·Δ = Jᵀr; r = Y − P and J = ∂P/∂θ, so θ + Δ lowers RSS.
            // A parameter the data do not see (no step at the cap: a zero row) is held.
            let mut a = jj;
            let mut rhs = jr;
            for i in 0..3 {
                if a[(i, i)] <= 0.0 {
                    a.fill_row(i, 0.0);
                    a.fill_column(i, 0.0);
                    a[(i, i)] = 1.0;
                    rhs[i] = 0.0;
                } else {
                    a[(i, i)] *= 1.0 + lambda;
                }
            }
            let Some(step) = a.lu().solve(&rhs) else {
                break;
            };
            let next = [theta[0] + step[0], theta[1] + step[1], theta[2] + step[2]];
            if next[2] <= 0.0 {
                lambda *= 10.0;
                continue;
            }
            let (r2, _, jj2, jr2) = angle_objective(samples, &runs, next, &mut buf);
            if r2.is_finite() && r2 <= rss {
                let small = (0..3).all(|i| step[i].abs() <= 1e-10 * theta[i].abs().max(1.0));
                theta = next;
                (rss, jj, jr) = (r2, jj2, jr2);
                lambda = (lambda * 0.3).max(1e-9);
                accepted = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    if theta.iter().any(|t| !t.is_finite()) || theta[0] == 0.0 {
        return None;
    }
    // Standard errors of (K_sen, τ) from the inverse of the full JᵀJ (the rate's row held
    // out when it is not identified).
    let mut full = jj;
    if full[(2, 2)] <= 0.0 {
        full[(2, 2)] = 1.0;
    }
    let inverse = full
        .try_inverse()
        .map(|inv| [inv[(0, 0)], inv[(0, 1)], inv[(1, 1)]]);
    Some((
        RawFit {
            theta: [theta[0], theta[1]],
            inverse,
            rss,
            n: mask.iter().filter(|m| **m).count(),
            dof,
        },
        theta[2],
    ))
}

fn finish(
    kind: EstimatorKind,
    raw: &RawFit,
    k_sen: f64,
    td_min: f64,
) -> Result<EstimatorFit, EstimationError> {
    if !k_sen.is_finite() || !td_min.is_finite() {
        return Err(EstimationError::Degenerate("non-finite estimate"));
    }
    let (se_k, se_td) = standard_errors(raw, kind == EstimatorKind::Linear);
    Ok(EstimatorFit {
        kind,
        sensitivity_gain: Estimate {
            value: k_sen,
            standard_error: se_k,
        },
        min_difficulty: Estimate {
            value: td_min,
            standard_error: se_td,
        },
        residual_std: (raw.rss / (raw.dof + 2) as f64).sqrt(),
        samples_used: raw.n,
        status: FitStatus::check(k_sen, td_min),
        max_steering_wheel_rate: None,
        fitted_on: FitDomain::Changes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(change: f64, gain: f64, difficulty: f64) -> RegressionSample {
        RegressionSample {
            change,
            right: Some(Driving { gain, difficulty }),
            left: None,
            sample_time: 0.1,
            steering_ratio: 1.0,
            at_wheel_limit: false,
        }
    }

    #[test]
    fn linear_is_exact_on_a_line() {
        // Δδ = 0.8·K_s·(TD − 0.3) with TD > 0.3 everywhere.
        let s: Vec<_> = (0..20)
            .map(|i| {
                let td = 0.5 + 0.1 * i as f64;
                let ks = 0.01 * (1.0 + 0.05 * i as f64);
                sample(0.8 * ks * (td - 0.3), ks, td)
            })
            .collect();
        let fit =
            estimate(EstimatorKind::Linear, &s, 1e9, &SelectionOptions::default()).expect("fit");
        assert!((fit.sensitivity_gain.value - 0.8).abs() < 1e-10);
        assert!((fit.min_difficulty.value - 0.3).abs() < 1e-10);
        assert!(fit.status.is_plausible());
    }

    #[test]
    fn negative_threshold_is_reported_not_clamped() {
        let s: Vec<_> = (0..20)
            .map(|i| {
                let td = 0.1 * i as f64;
                let ks = 0.01 * (1.0 + 0.05 * i as f64);
                sample(ks * (td + 0.2), ks, td)
            })
            .collect();
        for kind in [EstimatorKind::Linear, EstimatorKind::DeadZone] {
            let fit = estimate(kind, &s, 1e9, &SelectionOptions::default()).expect("fit");
            assert!(
                (fit.min_difficulty.value + 0.2).abs() < 1e-6,
                "{kind:?} {fit:?}"
            );
            match &fit.status {
                FitStatus::Implausible { reasons } => {
                    assert_eq!(reasons.len(), 1);
                    assert_eq!(
                        reasons[0].condition,
                        BoundingCondition::MinDifficultyNegative
                    );
                }
                other => panic!("expected implausible, got {other:?}"),
            }
        }
    }

    #[test]
    fn negative_gain_is_implausible() {
        let s: Vec<_> = (0..20)
            .map(|i| {
                let td = 0.5 + 0.1 * i as f64;
                sample(-0.5 * 0.01 * (td - 0.1), 0.01 * (1.0 + 0.1 * i as f64), td)
            })
            .collect();
        let fit =
            estimate(EstimatorKind::Linear, &s, 1e9, &SelectionOptions::default()).expect("fit");
        assert!(fit.sensitivity_gain.value < 0.0);
        assert!(matches!(fit.status, FitStatus::Implausible { ref reasons }
            if reasons.iter().any(|r| r.condition == BoundingCondition::SensitivityGainNotPositive)));
    }

    /// A driver of eqs. 48–49 (K_sen, TD_min, cap per step) on a difficulty that swells and
    /// ebbs, right side only, T_s = 1/24 s and ratio 16; `noise_sw` (rad, σ) on the logged
    /// steering-wheel angle, so the changes carry the difference of two noise draws.
    fn capped_driver(
        k_sen: f64,
        td_min: f64,
        rate: f64,
        noise_sw: f64,
        seed: u64,
    ) -> Vec<RegressionSample> {
        let mut g = crate::model::fitting::synthetic::Gaussian::new(seed);
        let (ts, ratio) = (1.0 / 24.0, 16.0);
        let cap = rate * ts / ratio;
        let mut prev_noise = noise_sw * g.sample() / ratio;
        (0..2000)
            .map(|i| {
                let x = i as f64;
                let td = (1.2 + 1.4 * (x / 23.0).sin() + 0.4 * (x / 7.0).cos()).max(0.0);
                let ks = 0.003 * (1.0 + 0.3 * (x / 11.0).sin());
                let noise = noise_sw * g.sample() / ratio;
                let change =
                    (k_sen * ks * (td - td_min).max(0.0)).clamp(-cap, cap) + noise - prev_noise;
                prev_noise = noise;
                RegressionSample {
                    change,
                    right: Some(Driving {
                        gain: ks,
                        difficulty: td,
                    }),
                    left: None,
                    sample_time: ts,
                    steering_ratio: ratio,
                    at_wheel_limit: false,
                }
            })
            .collect()
    }

    #[test]
    fn censored_dead_zone_is_exact_on_a_saturating_noise_free_driver() {
        let rate = 121f64.to_radians();
        let s = capped_driver(1.23, 0.71, rate, 0.0, 1);
        let cap = rate / 24.0 / 16.0;
        let at_cap = s.iter().filter(|x| x.change.abs() > 0.999 * cap).count();
        assert!(at_cap > 200, "the driver must saturate often: {at_cap}");
        let fit = estimate(
            EstimatorKind::DeadZone,
            &s,
            rate,
            &SelectionOptions::default(),
        )
        .expect("fit");
        assert!(
            (fit.sensitivity_gain.value / 1.23 - 1.0).abs() < 1e-6,
            "{fit:?}"
        );
        assert!((fit.min_difficulty.value - 0.71).abs() < 1e-6, "{fit:?}");
        assert!(fit.residual_std < 1e-9, "{fit:?}");
    }

    #[test]
    fn censoring_removes_the_truncation_bias_of_eq_51_under_noise() {
        // Table 4's driver 2 with 0.3° of steering-wheel noise, five seeds: the censored
        // estimator against the same dead-zone model on the eq. 51 selection.
        let rate = 121f64.to_radians();
        let truncated = SelectionOptions {
            censored: false,
            ..SelectionOptions::default()
        };
        let (mut worst_censored, mut mean_truncated) = (0.0f64, 0.0);
        for seed in 0..5 {
            let s = capped_driver(1.23, 0.71, rate, 0.3f64.to_radians(), 100 + seed);
            let c = estimate(
                EstimatorKind::DeadZone,
                &s,
                rate,
                &SelectionOptions::default(),
            )
            .expect("censored fit");
            let t = estimate(EstimatorKind::DeadZone, &s, rate, &truncated).expect("truncated fit");
            let err = |f: &EstimatorFit| (f.sensitivity_gain.value / 1.23 - 1.0).abs();
            println!(
                "seed {seed}: censored K_sen {:.4} TD_min {:.4}; eq. 51 K_sen {:.4} TD_min {:.4}",
                c.sensitivity_gain.value,
                c.min_difficulty.value,
                t.sensitivity_gain.value,
                t.min_difficulty.value
            );
            assert!((c.min_difficulty.value - 0.71).abs() < 0.05, "{c:?}");
            // The standard error is honest: the truth within 4 of them.
            let se = c.sensitivity_gain.standard_error.expect("se");
            assert!((c.sensitivity_gain.value - 1.23).abs() < 4.0 * se, "{c:?}");
            worst_censored = worst_censored.max(err(&c));
            mean_truncated += err(&t) / 5.0;
        }
        assert!(
            worst_censored < 0.05,
            "censored K_sen error {worst_censored}"
        );
        assert!(
            mean_truncated > 2.0 * worst_censored,
            "eq. 51 selection {mean_truncated} vs censored {worst_censored}"
        );
    }

    #[test]
    fn the_angle_domain_refinement_shrinks_the_spread_under_noise() {
        // Short runs, as in a trace that ends at a collision: 60 steps of driver 2, twenty
        // seeds; the RMS errors of the refined fit against the change-domain censored fit.
        let rate = 121f64.to_radians();
        let changes = SelectionOptions {
            angles: false,
            ..SelectionOptions::default()
        };
        let (mut angle_sq, mut change_sq) = (0.0, 0.0);
        for seed in 0..20 {
            let s = &capped_driver(1.23, 0.71, rate, 0.3f64.to_radians(), 500 + seed)[..60];
            let a = estimate(
                EstimatorKind::DeadZone,
                s,
                rate,
                &SelectionOptions::default(),
            )
            .expect("angle fit");
            let c = estimate(EstimatorKind::DeadZone, s, rate, &changes).expect("change fit");
            angle_sq += (a.sensitivity_gain.value / 1.23 - 1.0).powi(2) / 20.0;
            change_sq += (c.sensitivity_gain.value / 1.23 - 1.0).powi(2) / 20.0;
        }
        let (angle, change) = (angle_sq.sqrt(), change_sq.sqrt());
        println!("K_sen RMS error: angles {angle:.4}, changes {change:.4}");
        assert!(angle < 0.6 * change, "angles {angle} vs changes {change}");
    }

    #[test]
    fn an_angle_refinement_far_from_the_change_fit_is_rejected() {
        // The same driver with steering the model does not explain: a slow drift of the
        // wheel (0.02 rad/s of road wheel, a driver easing off) added to every change. In the
        // changes it is a small bias; in the angles it accumulates along the run.
        let rate = 121f64.to_radians();
        let mut s = capped_driver(1.23, 0.71, rate, 0.0, 3);
        for x in &mut s {
            x.change -= 0.02 * x.sample_time;
        }
        let fit = estimate(
            EstimatorKind::DeadZone,
            &s,
            rate,
            &SelectionOptions::default(),
        )
        .expect("fit");
        assert_eq!(fit.fitted_on, FitDomain::ChangesAnglesRejected, "{fit:?}");
        assert_eq!(fit.max_steering_wheel_rate, None);
        // On the model's own data the refinement is kept.
        let clean = capped_driver(1.23, 0.71, rate, 0.3f64.to_radians(), 3);
        let fit = estimate(
            EstimatorKind::DeadZone,
            &clean,
            rate,
            &SelectionOptions::default(),
        )
        .expect("fit");
        assert_eq!(fit.fitted_on, FitDomain::Angles, "{fit:?}");
    }

    /// The sweep of [`censored_gain`] before the early stop and the partial sort: every
    /// breakpoint sorted, every piece evaluated (the reference for the bit-for-bit test).
    fn censored_gain_full_sweep(terms: &[CensoredTerm]) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0);
        let mut order: Vec<(f64, usize)> = terms
            .iter()
            .enumerate()
            .filter(|(_, t)| t.g != 0.0)
            .map(|(i, t)| (t.c / t.g.abs(), i))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for sign in [1.0, -1.0] {
            let (mut sgy, mut sgg, mut syy_u, mut r_clamped) = (0.0, 0.0, 0.0, 0.0);
            for t in terms {
                let g = sign * t.g;
                sgy += t.y * g;
                sgg += g * g;
                syy_u += t.y * t.y;
            }
            let mut lo = 0.0;
            for j in 0..=order.len() {
                let hi = order.get(j).map_or(f64::INFINITY, |o| o.0);
                let k = if sgg > 0.0 { sgy / sgg } else { lo }.clamp(lo, hi.max(lo));
                let f = (syy_u - 2.0 * k * sgy + k * k * sgg).max(0.0) + r_clamped;
                if f < best.0 {
                    best = (f, sign * k);
                }
                if let Some(&(b, i)) = order.get(j) {
                    let t = terms[i];
                    let g = sign * t.g;
                    sgy -= t.y * g;
                    sgg -= g * g;
                    syy_u -= t.y * t.y;
                    r_clamped += (t.y - g.signum() * t.c).powi(2);
                    lo = b;
                }
            }
        }
        best
    }

    /// Terms of a censored driver of gain `k` with cap `c` (a share of them saturated),
    /// noise of σ `noise`, some g = 0 (dead zone), some g < 0 (left side), and repeated
    /// breakpoints (equal |g|, which the (b, index) order must break the same way).
    fn censored_terms_for(n: usize, k: f64, c: f64, noise: f64, seed: u64) -> Vec<CensoredTerm> {
        let mut rng = crate::model::fitting::synthetic::Gaussian::new(seed);
        (0..n)
            .map(|i| {
                let g = match i % 7 {
                    0 => 0.0,
                    1 => 0.004,
                    2 => -0.006 * rng.uniform(),
                    _ => 0.01 * rng.uniform(),
                };
                let y = (k * g).clamp(-c, c) + noise * rng.sample();
                CensoredTerm { g, c, y }
            })
            .collect()
    }

    #[test]
    fn the_early_stopped_censored_sweep_is_the_full_sweep_bit_for_bit() {
        let mut order = Vec::new();
        let (mut stopped_early, mut several_chunks) = (0, 0);
        // Small and large sets (one chunk; several), a binding and a never-binding cap, a
        // positive and a negative gain, with and without noise.
        for (n, k, c, noise) in [
            (40, 0.9, 0.005, 0.0),
            (3_000, 0.9, 0.005, 1e-4),
            (20_000, 0.9, 0.004, 3e-4),
            (20_000, 0.9, 1e3, 1e-4),
            (20_000, -0.7, 0.003, 1e-4),
            (50_000, 1.3, 0.002, 0.0),
            (50_000, 0.2, 0.05, 3e-3),
        ] {
            for seed in 0..3 {
                let terms = censored_terms_for(n, k, c, noise, 7 + seed);
                let (rss, gain, sorted) = censored_sweep(&terms, &mut order);
                let (rss_full, gain_full) = censored_gain_full_sweep(&terms);
                assert_eq!(rss.to_bits(), rss_full.to_bits(), "n {n} k {k} c {c}");
                assert_eq!(gain.to_bits(), gain_full.to_bits(), "n {n} k {k} c {c}");
                // The optimum's gain sign follows the driver's.
                assert_eq!(gain > 0.0, k > 0.0, "n {n} k {k} c {c}: {gain}");
                // A cap that never binds: the sweep stops in the first chunk.
                if c > 1.0 {
                    assert_eq!(sorted, (order.len() / 32).max(256).min(order.len()));
                }
                stopped_early += usize::from(sorted < order.len());
                several_chunks += usize::from(sorted > (order.len() / 32).max(256));
            }
        }
        // Both paths were exercised: a sweep that stopped before the last breakpoint, and
        // one that sorted more than its first chunk.
        assert!(stopped_early > 0 && several_chunks > 0);
    }

    #[test]
    fn the_parallel_threshold_grid_gives_the_sequential_answer() {
        // The censored profile of a saturating driver: the same τ bit for bit from the grid
        // evaluated in parallel and one point after another.
        let rate = 121f64.to_radians();
        let s = capped_driver(1.23, 0.71, rate, 0.3f64.to_radians(), 11);
        let mask: Vec<bool> = s.iter().map(|x| x.is_informative()).collect();
        let (lo, hi, n) = threshold_range(&s, &mask, Some(0.5)).expect("range");
        let profile = |tau: f64, (terms, order): &mut (Vec<CensoredTerm>, Vec<(f64, usize)>)| {
            censored_terms(&s, &mask, tau, rate, terms);
            censored_gain(terms, order).0
        };
        let scratch = || (Vec::with_capacity(n), Vec::with_capacity(n));
        let par = minimise_threshold(lo, hi, 60, true, scratch, profile);
        let seq = minimise_threshold(lo, hi, 60, false, scratch, profile);
        assert_eq!(par.to_bits(), seq.to_bits());
        assert!((par - 0.71).abs() < 0.05, "τ {par}");
    }

    #[test]
    fn censored_gain_matches_a_brute_force_scan() {
        let terms: Vec<CensoredTerm> = (0..40)
            .map(|i| {
                let x = i as f64;
                CensoredTerm {
                    g: 0.5 * (x / 3.0).sin() + 0.1,
                    c: 0.2 + 0.05 * (x / 5.0).cos(),
                    y: 0.3 * (x / 4.0).sin(),
                }
            })
            .collect();
        let f = |k: f64| -> f64 {
            terms
                .iter()
                .map(|t| (t.y - (k * t.g).clamp(-t.c, t.c)).powi(2))
                .sum()
        };
        let (rss, k) = censored_gain(&terms, &mut Vec::new());
        assert!((f(k) - rss).abs() < 1e-12, "{rss} vs f(k) {}", f(k));
        let brute = (-40_000..=40_000)
            .map(|i| f(i as f64 * 1e-4))
            .fold(f64::INFINITY, f64::min);
        assert!(rss <= brute + 1e-12, "{rss} > brute force {brute}");
    }

    #[test]
    fn local_slope_is_exact_on_a_ramp_and_plain_max_matches_eq_50() {
        let x: Vec<f64> = (0..30).map(|i| 0.2 * i as f64).collect();
        let plain = max_steering_wheel_rate(&x, 0.5, RateMethod::Maximum).expect("rate");
        let slope = max_steering_wheel_rate(&x, 0.5, RateMethod::default()).expect("rate");
        assert!((plain - 0.4).abs() < 1e-12);
        assert!((slope - 0.4).abs() < 1e-12);
        // A single jump: the plain maximum sees it whole.
        let y = [0.0, 0.0, 1.0, 1.0];
        let plain = max_steering_wheel_rate(&y, 0.1, RateMethod::Maximum).expect("rate");
        assert!((plain - 10.0).abs() < 1e-12);
    }

    #[test]
    fn standard_errors_shrink_with_samples() {
        // Deterministic pseudo-noise; more samples → smaller standard errors.
        let make = |n: usize| -> Vec<RegressionSample> {
            (0..n)
                .map(|i| {
                    let td = 0.5 + (i % 17) as f64 * 0.1;
                    let ks = 0.01 * (1.0 + 0.03 * (i % 7) as f64);
                    let noise = 1e-4 * (((i * 7919) % 101) as f64 / 50.0 - 1.0);
                    sample(0.9 * ks * (td - 0.2) + noise, ks, td)
                })
                .collect()
        };
        let opts = SelectionOptions::default();
        let small = estimate(EstimatorKind::Linear, &make(50), 1e9, &opts).expect("fit");
        let large = estimate(EstimatorKind::Linear, &make(800), 1e9, &opts).expect("fit");
        let se = |f: &EstimatorFit| f.sensitivity_gain.standard_error.expect("se");
        assert!(
            se(&large) < 0.5 * se(&small),
            "{} {}",
            se(&large),
            se(&small)
        );
    }
}
