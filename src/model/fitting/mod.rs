//! Fitting the human parameters of §4 (K_sen, TD_min, δ̇_max; eqs. 48–54) from driving logs,
//! and the goodness of fit of Table 3.
//!
//! The pipeline, per log: resample to the driver's T_s ([`Log::resample`]); at every step
//! k → k+1 evaluate the snapshot (ideal driver, logged state and steering angle, the logged
//! ego acceleration, or the bicycle model's where the log has none) to get each object's TD
//! and K_s; keep, per side, the object that drives the steering; pool the steps of all logs;
//! estimate δ̇_max (eq. 50 or a noise-robust slope); run the linear least squares (eqs.
//! 52–54) on the unsaturated steps (eq. 51) and the dead-zone least squares (censored at the
//! rate cap, refined on the angles: [`SelectionOptions`]); check §4.1's bounding conditions;
//! replay the fitted driver open loop along the logged trajectory (and closed loop through
//! [`ClosedLoopReplay`] when one is given) for Table 3's statistics.
//!
//! # Which object drives the steering (eq. 45)
//! Per side, the per-side reading of eq. 45 (NOTES.md) keeps the right-side objects asking
//! for Δδ_i > 0 and the left-side objects asking for Δδ_i < 0; of those the driving one is the
//! most demanding, the largest |K_s|·TD (the ideal driver's |Δδ_i|), ties broken by TD then
//! |K_s|. Both sides add (eq. 45 sums them), so the regressors are summed over the two
//! driving objects: φ = [Σ K_s·TD, −Σ K_s]. With one object per side the ranking does not
//! depend on the unknown TD_min; with several on a side and different gains it could (an
//! object of larger TD but smaller gain may win once TD_min is subtracted): the ideal
//! ranking is used and this is an approximation there.
//!
//! # The dead zone
//! Under eq. 45's per-side rule, a right object (K_s > 0) with TD < TD_min asks for
//! K_sen·K_s·(TD − TD_min) < 0, which max(0, ·) drops: eq. 48 has a dead zone and the model
//! is Δδ = K_sen·Σ K_s·(TD − TD_min)⁺. The paper's linear fit ignores the ⁺ and is biased
//! whenever used steps sit in the dead zone; [`EstimatorKind::DeadZone`] respects it and is
//! the default.

pub mod estimator;
pub mod log;
pub mod prepare;
pub mod preview;
pub mod statistics;
pub mod synthetic;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::snapshot::{
    EgoState, Evaluation, ObjectEvaluation, ObstacleState, PreparedEdges, RoadEdge, Snapshot,
};
use super::types::{BicycleParameters, DriverParameters, RoadEdgeMethod, Side, Vec2};

pub use estimator::{
    BoundingCondition, Driving, Estimate, EstimationError, EstimatorFit, EstimatorKind, FitDomain,
    FitStatus, Implausibility, RateMethod, RegressionSample, SelectionOptions,
};
pub use log::{ACCELERATION_COLUMNS, Column, JsonSamples, Log, LogError, LogSample};
pub use prepare::{AccelerationSource, SteeringTiming};
pub use preview::{PreviewSearch, ProfilePoint};
pub use statistics::{FitStatistics, StatisticsError, statistics};

/// What the driver faced: obstacles over time and road edges (a resolved scenario implements
/// it).
pub trait Environment: Sync {
    /// The driver's sample time T_s, s.
    fn sample_time(&self) -> f64;
    /// The road edges, world frame.
    fn road_edges(&self) -> &[RoadEdge];
    /// The obstacles at time `t` (s, the log's clock), written into `out` (cleared first by
    /// the implementation).
    fn obstacles_at(&self, t: f64, out: &mut Vec<ObstacleState>);
    /// The ego's footprint (length, width), m.
    fn ego_footprint(&self) -> (f64, f64);
    /// The ego's bicycle parameters (gain, and acceleration where the log has none).
    fn bicycle_parameters(&self) -> BicycleParameters;
    /// How collision points on road edges are found.
    fn road_edge_method(&self) -> RoadEdgeMethod;
}

/// Closed-loop replay of a driver from the log's initial state (the scenario engine
/// implements it at merge): returns the simulated steering-wheel angle, rad, at the given
/// times.
pub trait ClosedLoopReplay {
    /// Simulate `driver` from `initial` and sample its steering-wheel angle at `times`.
    fn replay(
        &self,
        driver: &DriverParameters,
        initial: &LogSample,
        times: &[f64],
    ) -> Result<Vec<f64>, FitError>;
}

/// The snapshot model the fit evaluates (the seam lets tests use a synthetic one).
pub trait SnapshotModel: Sync {
    /// Evaluate one snapshot (paper §2.4).
    fn evaluate(&self, snapshot: &Snapshot) -> Evaluation;

    /// Evaluate one snapshot whose road edges `edges` were prepared once for many snapshots
    /// (`edges` index the snapshot's own `road_edges`). The default ignores the preparation.
    fn evaluate_prepared(&self, snapshot: &Snapshot, edges: &PreparedEdges<'_>) -> Evaluation {
        let _ = edges;
        self.evaluate(snapshot)
    }
}

/// The paper's model, [`crate::model::snapshot::evaluate`].
#[derive(Debug, Clone, Copy, Default)]
pub struct PaperModel;

impl SnapshotModel for PaperModel {
    fn evaluate(&self, snapshot: &Snapshot) -> Evaluation {
        super::snapshot::evaluate(snapshot)
    }

    fn evaluate_prepared(&self, snapshot: &Snapshot, edges: &PreparedEdges<'_>) -> Evaluation {
        super::snapshot::evaluate_with_edges(snapshot, edges)
    }
}

/// Options of [`fit`]. Every field has a default (`#[serde(default)]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FitOptions {
    /// The estimator whose K_sen and TD_min become the result (default: dead zone).
    pub estimator: EstimatorKind,
    /// How δ̇_max is estimated (default: local slope over 7 samples).
    pub rate_method: RateMethod,
    /// Which steps enter the least squares.
    pub selection: SelectionOptions,
    /// Fewest samples a log must have after resampling to T_s (default 20).
    pub min_samples: usize,
    /// Fit again without a rate cap and keep that fit when it explains the angles better
    /// (default true; the dead-zone estimator only).
    pub detect_rate_cap: bool,
    /// Which angle a scenario log's rows hold (default: fit both and keep the better;
    /// [`crate::model::scenario::replay::fit_scenario_logs`]).
    pub steering_timing: TimingChoice,
    /// Where a scenario log has no acceleration columns, differentiate its velocities and
    /// yaw rate (default true) rather than take the bicycle model's.
    pub differentiate_accelerations: bool,
    /// The profile search over the preview time (default: on, 0 to 2.5 s).
    pub preview: PreviewSearch,
    /// Longest stretch of each log, s from its first sample, that the scenario fit's
    /// closed-loop replay drives ([`crate::model::scenario::replay::fit_scenario_logs`]);
    /// the closed-loop statistics then cover that stretch. Default 600 s (a scenario spec's
    /// longest `duration`); `null`: the whole log. The open-loop replay always covers all.
    pub closed_loop_max_seconds: Option<f64>,
}

/// The default of [`FitOptions::closed_loop_max_seconds`], s.
pub const DEFAULT_CLOSED_LOOP_MAX_SECONDS: f64 = 600.0;

/// The steering timing of a fit: one convention, or both tried.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimingChoice {
    /// Row t holds the command of the latest driver step at or before t.
    Commanded,
    /// Row t holds the angle in effect at t.
    Measured,
    /// Fit both; keep the one whose open-loop replay is closer to the log.
    #[default]
    Auto,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            estimator: EstimatorKind::DeadZone,
            rate_method: RateMethod::default(),
            selection: SelectionOptions::default(),
            min_samples: 20,
            detect_rate_cap: true,
            steering_timing: TimingChoice::Auto,
            differentiate_accelerations: true,
            preview: PreviewSearch::default(),
            closed_loop_max_seconds: Some(DEFAULT_CLOSED_LOOP_MAX_SECONDS),
        }
    }
}

/// One estimator's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum EstimatorOutcome {
    /// The estimator produced values.
    Fitted(EstimatorFit),
    /// It could not (too few samples, degenerate regressors).
    Failed {
        /// Why.
        reason: String,
    },
}

/// Both estimators' outcomes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimators {
    /// The paper's linear least squares (eqs. 52–54).
    pub linear: EstimatorOutcome,
    /// The dead-zone least squares.
    pub dead_zone: EstimatorOutcome,
}

/// The maximum steering-wheel rate estimates, rad/s of steering wheel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateEstimates {
    /// Eq. 50: the largest one-step rate.
    pub maximum: f64,
    /// The rate by the chosen method.
    pub selected: f64,
    /// The chosen method.
    pub method: RateMethod,
    /// Whether the log shows a rate cap (the fit with a cap explains its angles better than
    /// the fit without); when not, the fitted driver has none and `maximum` is the log's
    /// observed peak.
    #[serde(default = "default_true")]
    pub cap_observed: bool,
}

fn default_true() -> bool {
    true
}

/// The cap handed to the estimator to fit without one, rad/s of steering wheel (a rate no
/// step reaches).
const NO_CAP_RATE: f64 = 1e6;

/// How many steps went where.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleCounts {
    /// Steps k → k+1 over all resampled logs.
    pub steps: usize,
    /// Steps with an object driving the steering.
    pub informative: usize,
    /// Informative steps dropped by eq. 51 (or at the road-wheel limit).
    pub saturated: usize,
    /// Steps in the selected estimator's least squares.
    pub used: usize,
}

/// χ²₁ at 0.95: the likelihood-ratio statistic above which the logs reject zero preview
/// against the profile's minimum (one parameter, T_p, nested at 0), so that a preview is
/// fitted only where the logs show one at the 5% level.
pub const ZERO_PREVIEW_CHI2: f64 = 3.841_458_820_694_124;

/// The result of [`fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitResult {
    /// The fitted driver: the selected estimator's K_sen and TD_min and the selected δ̇_max
    /// (rad/s of steering wheel). Not clamped: see `status`.
    pub parameters: DriverParameters,
    /// The selected estimator's bounding conditions (§4.1).
    pub status: FitStatus,
    /// The estimator behind `parameters`.
    pub selected: EstimatorKind,
    /// Both estimators.
    pub estimators: Estimators,
    /// δ̇_max estimates.
    pub max_steering_wheel_rate: RateEstimates,
    /// Step counts.
    pub samples: SampleCounts,
    /// Table 3 for the open-loop replay along the logged trajectories, all logs pooled.
    pub open_loop: FitStatistics,
    /// Table 3 for the closed-loop replay, when replays were given.
    pub closed_loop: Option<FitStatistics>,
    /// The preview time's fit; `parameters.preview_time` is its value, or 0 when the logs
    /// cannot tell it.
    #[serde(default)]
    pub preview: PreviewFit,
}

/// The fit of the preview time T_p ([`preview`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PreviewFit {
    /// The fitted T_p, s; `None` when the logs cannot tell it (see `reason`).
    pub preview_time: Option<f64>,
    /// Half-width of its 1σ profile interval, s.
    pub uncertainty: Option<f64>,
    /// Why `preview_time` is `None`.
    pub reason: Option<String>,
    /// The profile's grid: the conditional fit's residual RMS at each T_p.
    pub profile: Vec<ProfilePoint>,
    /// The profile took every `profile_stride`-th step (1: all; see [`preview`]).
    #[serde(default = "one")]
    pub profile_stride: usize,
    /// Samples the profile's fit used at its minimum.
    #[serde(default)]
    pub profile_samples_used: usize,
    /// The profile's own minimum, s, when it lay above 0 but the logs did not reject T_p = 0
    /// (the likelihood-ratio test at the 5% level, [`ZERO_PREVIEW_CHI2`]) and 0 was taken
    /// (the logs cannot tell a preview from none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zero_within_interval_of: Option<f64>,
}

fn one() -> usize {
    1
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// No logs were given.
    #[error("no logs to fit")]
    NoLogs,
    /// A log is unusable.
    #[error("log {index}: {error}")]
    Log {
        /// 0-based index of the log.
        index: usize,
        /// What is wrong with it.
        error: LogError,
    },
    /// An environment is unusable.
    #[error("log {index}: environment: {message}")]
    Environment {
        /// 0-based index of the log.
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// The logs never turn the steering wheel, so δ̇_max and the selection are undefined.
    #[error("the steering wheel never moves in the logs")]
    NoSteering,
    /// No step has an object with a gain that drives the steering.
    #[error("no step has an object driving the steering (no difficulty anywhere in the logs)")]
    NoInformativeSamples,
    /// The selected estimator failed.
    #[error("{kind:?} estimator: {error}")]
    Estimation {
        /// Which estimator.
        kind: EstimatorKind,
        /// Why.
        error: EstimationError,
    },
    /// A closed-loop replay failed or returned the wrong number of samples.
    #[error("closed-loop replay: {0}")]
    Replay(String),
    /// The statistics could not be computed.
    #[error("statistics: {0}")]
    Statistics(#[from] StatisticsError),
}

/// The default row limit of a log, generous for 100 Hz over hours.
pub const DEFAULT_MAX_ROWS: usize = 2_000_000;

/// Fit the human parameters to one or more logs of one driver (samples pooled), with the
/// paper's snapshot model and no closed-loop replay.
pub fn fit(logs: &[(Log, &dyn Environment)], options: &FitOptions) -> Result<FitResult, FitError> {
    fit_with(logs, options, &PaperModel, None)
}

/// [`fit`] with a chosen snapshot model and, optionally, one closed-loop replay per log
/// (same order) for `closed_loop` statistics.
pub fn fit_with(
    logs: &[(Log, &dyn Environment)],
    options: &FitOptions,
    model: &dyn SnapshotModel,
    replays: Option<&[&dyn ClosedLoopReplay]>,
) -> Result<FitResult, FitError> {
    if logs.is_empty() {
        return Err(FitError::NoLogs);
    }
    if let Some(r) = replays
        && r.len() != logs.len()
    {
        return Err(FitError::Replay(format!(
            "{} replays for {} logs",
            r.len(),
            logs.len()
        )));
    }
    let estimated = estimate_parameters(logs, options, model)?;
    let driver = estimated.parameters;
    let open_loop: Vec<Vec<f64>> = estimated
        .resampled
        .iter()
        .zip(logs)
        .map(|(r, (_, env))| open_loop_replay(r, *env, model, &driver))
        .collect();
    let mut result = estimated.finish(&open_loop)?;
    if let Some(replays) = replays {
        let closed_loop = estimated
            .resampled
            .iter()
            .zip(replays)
            .map(|(r, replay)| replay_resampled(r, *replay, &driver))
            .collect::<Result<Vec<_>, FitError>>()?;
        result.closed_loop = Some(estimated.pooled_statistics(&closed_loop)?);
    }
    Ok(result)
}

/// A fit up to the fitted driver, before any replay: what [`fit_with`] and the scenario
/// fit share (the latter runs its replays in parallel).
#[derive(Debug, Clone)]
pub(crate) struct Estimated {
    /// The logs resampled to their environments' T_s, in order.
    pub(crate) resampled: Vec<Log>,
    /// The fitted driver (see [`FitResult::parameters`]).
    pub(crate) parameters: DriverParameters,
    status: FitStatus,
    selected: EstimatorKind,
    samples: SampleCounts,
    estimators: Estimators,
    max_steering_wheel_rate: RateEstimates,
    preview: PreviewFit,
}

impl Estimated {
    /// Table 3 for replays of the resampled logs (steering-wheel angles, one series per log
    /// and one angle per row) against the logged angles, all logs pooled.
    pub(crate) fn pooled_statistics(&self, series: &[Vec<f64>]) -> Result<FitStatistics, FitError> {
        let model: Vec<f64> = series.iter().flatten().copied().collect();
        let logged: Vec<f64> = self
            .resampled
            .iter()
            .flat_map(|r| r.steering_wheel_angles().iter().copied())
            .collect();
        Ok(statistics(&model, &logged)?)
    }

    /// The [`FitResult`] from the open-loop replay of each resampled log; `closed_loop` is
    /// left empty.
    pub(crate) fn finish(&self, open_loop: &[Vec<f64>]) -> Result<FitResult, FitError> {
        Ok(FitResult {
            parameters: self.parameters,
            status: self.status.clone(),
            selected: self.selected,
            estimators: self.estimators.clone(),
            max_steering_wheel_rate: self.max_steering_wheel_rate,
            samples: self.samples,
            open_loop: self.pooled_statistics(open_loop)?,
            closed_loop: None,
            preview: self.preview.clone(),
        })
    }
}

/// Resample the logs, pool their regression samples and run both estimators (the steps of
/// [`fit_with`] before the replays).
pub(crate) fn estimate_parameters(
    logs: &[(Log, &dyn Environment)],
    options: &FitOptions,
    model: &dyn SnapshotModel,
) -> Result<Estimated, FitError> {
    estimate_parameters_with(logs, options, model, Log::resample)
}

/// [`estimate_parameters`] with each log resampled to T_s by `resample` (the scenario fit
/// resamples its logs command-aligned without copying them first).
pub(crate) fn estimate_parameters_with(
    logs: &[(Log, &dyn Environment)],
    options: &FitOptions,
    model: &dyn SnapshotModel,
    resample: impl Fn(&Log, f64) -> Log,
) -> Result<Estimated, FitError> {
    if logs.is_empty() {
        return Err(FitError::NoLogs);
    }
    let mut resampled = Vec::with_capacity(logs.len());
    for (index, (log, env)) in logs.iter().enumerate() {
        let ts = env.sample_time();
        if !(ts > 0.0 && ts.is_finite()) {
            return Err(FitError::Environment {
                index,
                message: format!("sample time {ts} s is not positive"),
            });
        }
        let p = env.bicycle_parameters();
        if !(p.steering_ratio > 0.0 && p.steering_ratio.is_finite()) {
            return Err(FitError::Environment {
                index,
                message: format!("steering ratio {} is not positive", p.steering_ratio),
            });
        }
        let r = resample(log, ts);
        if r.len() < options.min_samples.max(3) {
            return Err(FitError::Log {
                index,
                error: LogError {
                    row: None,
                    column: None,
                    pointer: None,
                    message: format!(
                        "{} samples after resampling to T_s = {ts} s ({} rows over {:.3} s); \
                         the fit needs at least {}",
                        r.len(),
                        log.len(),
                        log.duration(),
                        options.min_samples.max(3)
                    ),
                },
            });
        }
        resampled.push(r);
    }

    // δ̇_max, pooled: the largest over the logs.
    let mut maximum = 0.0f64;
    let mut selected_rate = 0.0f64;
    for (r, (_, env)) in resampled.iter().zip(logs) {
        let ts = env.sample_time();
        let swa = r.steering_wheel_angles();
        maximum = maximum
            .max(estimator::max_steering_wheel_rate(swa, ts, RateMethod::Maximum).unwrap_or(0.0));
        selected_rate = selected_rate
            .max(estimator::max_steering_wheel_rate(swa, ts, options.rate_method).unwrap_or(0.0));
    }
    if selected_rate <= 0.0 {
        return Err(FitError::NoSteering);
    }

    // The fit of K_sen, TD_min (and δ̇_max) given T_p; T_p by its profile ([`preview`]).
    let samples_at = |preview_time: f64, stride: usize| -> Vec<RegressionSample> {
        let mut samples = Vec::new();
        for (r, (_, env)) in resampled.iter().zip(logs) {
            samples.extend(regression_samples_strided(
                r,
                *env,
                model,
                preview_time,
                stride,
            ));
        }
        samples
    };
    let estimate_at = |preview_time: f64, stride: usize| -> Result<Conditional, FitError> {
        let samples = samples_at(preview_time, stride);
        let informative = samples.iter().filter(|s| s.is_informative()).count();
        if informative == 0 {
            return Err(FitError::NoInformativeSamples);
        }
        let unsaturated = estimator::unsaturated_mask(&samples, selected_rate, &options.selection);
        let saturated = informative - unsaturated.iter().filter(|m| **m).count();
        let run = |kind| estimator::estimate(kind, &samples, selected_rate, &options.selection);
        let (linear, dead_zone) = (run(EstimatorKind::Linear), run(EstimatorKind::DeadZone));
        Ok(Conditional {
            steps: samples.len(),
            samples,
            informative,
            saturated,
            linear,
            dead_zone,
        })
    };
    let chosen_of = |c: &Conditional| match options.estimator {
        EstimatorKind::Linear => c.linear.clone(),
        EstimatorKind::DeadZone => c.dead_zone.clone(),
    };
    let has_edges = logs.iter().any(|(_, env)| !env.road_edges().is_empty());
    let not_told = |reason: &str| PreviewFit {
        preview_time: None,
        uncertainty: None,
        reason: Some(reason.to_owned()),
        profile: Vec::new(),
        profile_stride: 1,
        profile_samples_used: 0,
        zero_within_interval_of: None,
    };
    let preview_fit = if !options.preview.enabled {
        not_told("not fitted (the fit's options assume no preview)")
    } else if !has_edges {
        not_told("the environment has no road edges: the log cannot tell the preview time")
    } else {
        // The profile's stride (see [`preview`]) and its memo: the grid, the refinement and
        // the interval ask for some T_p more than once.
        let steps: usize = resampled.iter().map(|r| r.len().saturating_sub(1)).sum();
        let stride = steps
            .div_ceil(options.preview.max_profile_steps.max(1))
            .max(1);
        // The conditional fit's residual and steps used at `t`. Only the estimator whose
        // residual is the profile's cost runs (the other's result at a trial T_p is never
        // read): the same value as `estimate_at`'s.
        let conditional_cost = |t: f64| -> Option<(f64, usize)> {
            let samples = samples_at(t, stride);
            samples
                .iter()
                .any(RegressionSample::is_informative)
                .then(|| {
                    estimator::estimate(
                        options.estimator,
                        &samples,
                        selected_rate,
                        &options.selection,
                    )
                    .ok()
                })
                .flatten()
                .map(|f| (f.residual_std, f.samples_used))
        };
        // The grid's points do not depend on one another: they are computed on rayon's pool
        // first (each value as it would be alone) and read from the memo by the search.
        let grid: Vec<(f64, Option<(f64, usize)>)> = preview::grid_times(&options.preview)
            .into_par_iter()
            .map(|t| (t, conditional_cost(t)))
            .collect();
        let memo = std::cell::RefCell::new(grid);
        let evaluate = |t: f64| -> Option<(f64, usize)> {
            if let Some((_, v)) = memo
                .borrow()
                .iter()
                .find(|(x, _)| x.to_bits() == t.to_bits())
            {
                return *v;
            }
            let v = conditional_cost(t);
            memo.borrow_mut().push((t, v));
            v
        };
        let cost = |t: f64| evaluate(t).map(|(c, _)| c);
        match preview::minimize_profile(&cost, &options.preview) {
            None => not_told("the conditional fit fails at every preview time"),
            Some(m) if m.flat => PreviewFit {
                profile: m.grid,
                ..not_told(
                    "the fit does not depend on the preview time (no road-edge demand in the \
                     logs)",
                )
            },
            Some(m) => {
                // The 1σ profile interval: c² ≤ c_min²·(1 + 1/(n − p)), p = 3.
                let used = evaluate(m.preview_time).map_or(0, |(_, n)| n);
                let dof = used.saturating_sub(3).max(1) as f64;
                let level = m.cost * (1.0 + 1.0 / dof).sqrt();
                let half = preview::profile_half_width(
                    &cost,
                    m.preview_time,
                    level,
                    options.preview.max,
                    options.preview.grid_step,
                    options.preview.tolerance * 0.5,
                );
                // Zero preview is the nested, simpler driver (§2's), and a preview is taken
                // only where the logs reject it: the likelihood-ratio test of one parameter
                // at the 5% level, c(0)² ≤ c_min²·(1 + χ²₁(0.95)/(n − p)), rejects 0 when
                // its residual lies above that level (the 1σ level above is the same test at
                // 32%, the interval's). On noisy logs of drivers without preview the
                // profile's minimum wandered to 0.1 s and TD_min followed it by
                // +0.2-0.3 1/s; the 1σ level let a minimum at 0.125 s stand (docs/fidelity.md).
                let zero_level = m.cost * (1.0 + ZERO_PREVIEW_CHI2 / dof).sqrt();
                let zero_fits = m.preview_time > 0.0
                    && evaluate(0.0).is_some_and(|(c, _)| c.is_finite() && c <= zero_level);
                PreviewFit {
                    preview_time: Some(if zero_fits { 0.0 } else { m.preview_time }),
                    // Scaled to the whole log below when the profile was strided.
                    uncertainty: Some(half),
                    reason: None,
                    profile: m.grid,
                    profile_stride: stride,
                    profile_samples_used: used,
                    zero_within_interval_of: zero_fits.then_some(m.preview_time),
                }
            }
        }
    };
    let mut preview_fit = preview_fit;
    let preview_time = preview_fit.preview_time.unwrap_or(0.0);
    let mut conditional = estimate_at(preview_time, 1)?;
    if preview_fit.profile_stride > 1
        && let (Some(h), Ok(full)) = (preview_fit.uncertainty, chosen_of(&conditional))
        && full.samples_used > 0
    {
        let ratio = preview_fit.profile_samples_used as f64 / full.samples_used as f64;
        preview_fit.uncertainty = Some(h * ratio.min(1.0).sqrt());
    }
    // Whether the log shows a rate cap at all (at the chosen preview time). The censored fit
    // puts a cap at the rate estimate into the model; for a driver without one (the ideal
    // driver) that cap sits below the log's own peaks and the fitted profile then steers less
    // than the driver did. Fitted again without a cap, the better of the two on the angles
    // (the same runs, the same objective) says which the log supports: a capped driver's
    // ramps at the cap are missed by the uncapped model, an uncapped driver's peaks by the
    // capped one.
    let mut cap_observed = true;
    let mut uncapped_wins = None;
    if options.detect_rate_cap
        && options.selection.censored
        && let Ok(capped) = &conditional.dead_zone
    {
        let samples = &conditional.samples;
        let rate = capped.max_steering_wheel_rate.unwrap_or(selected_rate);
        let uncapped = estimator::estimate(
            EstimatorKind::DeadZone,
            samples,
            NO_CAP_RATE,
            &options.selection,
        );
        if let Ok(mut u) = uncapped {
            let rss = |f: &EstimatorFit, cap: f64| {
                estimator::angle_rss(
                    samples,
                    f.sensitivity_gain.value,
                    f.min_difficulty.value,
                    cap,
                )
            };
            // A cap that never binds fits exactly as well as none: only a clearly better
            // uncapped fit (beyond the last digits of the arithmetic) says the log shows no
            // cap, so a tie keeps the cap the log does not contradict.
            if rss(&u, f64::INFINITY) < rss(capped, rate) * (1.0 - 1e-9) {
                u.max_steering_wheel_rate = None;
                uncapped_wins = Some(u);
            }
        }
    }
    if let Some(u) = uncapped_wins {
        conditional.dead_zone = Ok(u);
        cap_observed = false;
    }
    let chosen = chosen_of(&conditional).map_err(|error| FitError::Estimation {
        kind: options.estimator,
        error,
    })?;
    let outcome = |r: Result<EstimatorFit, EstimationError>| match r {
        Ok(f) => EstimatorOutcome::Fitted(f),
        Err(e) => EstimatorOutcome::Failed {
            reason: e.to_string(),
        },
    };
    Ok(Estimated {
        resampled,
        parameters: DriverParameters {
            sensitivity_gain: chosen.sensitivity_gain.value,
            min_difficulty: chosen.min_difficulty.value,
            // The dead-zone fit's own δ̇_max where it refined it (the angle-domain fit), else
            // the rate estimate of `rate_method`.
            // No cap where the log shows none (see above).
            max_steering_wheel_rate: (cap_observed || options.estimator == EstimatorKind::Linear)
                .then(|| chosen.max_steering_wheel_rate.unwrap_or(selected_rate)),
            preview_time,
        },
        status: chosen.status.clone(),
        selected: options.estimator,
        samples: SampleCounts {
            steps: conditional.steps,
            informative: conditional.informative,
            saturated: conditional.saturated,
            used: chosen.samples_used,
        },
        estimators: Estimators {
            linear: outcome(conditional.linear),
            dead_zone: outcome(conditional.dead_zone),
        },
        max_steering_wheel_rate: RateEstimates {
            maximum,
            selected: selected_rate,
            method: options.rate_method,
            cap_observed: cap_observed || options.estimator == EstimatorKind::Linear,
        },
        preview: preview_fit,
    })
}

/// The estimators' results at one preview time.
struct Conditional {
    steps: usize,
    samples: Vec<RegressionSample>,
    informative: usize,
    saturated: usize,
    linear: Result<EstimatorFit, EstimationError>,
    dead_zone: Result<EstimatorFit, EstimationError>,
}

/// Table 3 for a closed-loop replay of `driver` against one log (resampled to the
/// environment's T_s first).
pub fn closed_loop_statistics(
    log: &Log,
    env: &dyn Environment,
    replay: &dyn ClosedLoopReplay,
    driver: &DriverParameters,
) -> Result<FitStatistics, FitError> {
    let r = log.resample(env.sample_time());
    let model = replay_resampled(&r, replay, driver)?;
    Ok(statistics(&model, r.steering_wheel_angles())?)
}

fn replay_resampled(
    r: &Log,
    replay: &dyn ClosedLoopReplay,
    driver: &DriverParameters,
) -> Result<Vec<f64>, FitError> {
    if r.is_empty() {
        return Err(FitError::Replay("empty log".to_owned()));
    }
    let out = replay.replay(driver, &r.sample(0), r.times())?;
    if out.len() != r.len() {
        return Err(FitError::Replay(format!(
            "{} angles returned for {} times",
            out.len(),
            r.len()
        )));
    }
    Ok(out)
}

/// The snapshot at row `k` of a (resampled) log with road-wheel angle `steering_angle`.
pub fn snapshot_at(
    log: &Log,
    k: usize,
    env: &dyn Environment,
    steering_angle: f64,
    driver: DriverParameters,
    obstacles: Vec<ObstacleState>,
) -> Snapshot {
    Snapshot {
        ego: ego_at(log, k, env, steering_angle),
        obstacles,
        road_edges: env.road_edges().to_vec(),
        driver,
        sample_time: env.sample_time(),
        road_edge_method: env.road_edge_method(),
    }
}

/// The ego of [`snapshot_at`].
fn ego_at(log: &Log, k: usize, env: &dyn Environment, steering_angle: f64) -> EgoState {
    let s = log.sample(k);
    let logged = log.acceleration(k);
    let (length, width) = env.ego_footprint();
    EgoState {
        position: Vec2::new(s.x, s.y),
        yaw: s.yaw,
        velocity: Vec2::new(s.vx, s.vy),
        // The logged accelerations where the log has them; otherwise the bicycle model
        // supplies them (eqs. 20–21).
        acceleration: logged.map(|a| Vec2::new(a[0], a[1])),
        yaw_rate: s.yaw_rate,
        yaw_acceleration: logged.map(|a| a[2]),
        steering_angle,
        length,
        width,
        vehicle: env.bicycle_parameters(),
    }
}

/// Make `snap`, built by [`snapshot_at`] for the same log and environment, the snapshot at
/// row `k` with `steering_angle`: the ego and the obstacles are replaced, the road edges
/// (the bulk of a snapshot) are kept rather than copied again.
fn move_snapshot_to(
    snap: &mut Snapshot,
    log: &Log,
    k: usize,
    env: &dyn Environment,
    steering_angle: f64,
) {
    snap.ego = ego_at(log, k, env, steering_angle);
    env.obstacles_at(log.times()[k], &mut snap.obstacles);
}

/// Per side, the object that drives the steering (see the module documentation):
/// (right, left).
pub fn driving_objects(objects: &[ObjectEvaluation]) -> (Option<Driving>, Option<Driving>) {
    let mut right: Option<Driving> = None;
    let mut left: Option<Driving> = None;
    let key = |d: &Driving| (d.gain.abs() * d.difficulty, d.difficulty, d.gain.abs());
    for o in objects {
        let Some(gain) = o.gain else { continue };
        if !gain.is_finite() || !o.task_difficulty.is_finite() {
            continue;
        }
        let d = Driving {
            gain,
            difficulty: o.task_difficulty.max(0.0),
        };
        let slot = match (o.side, gain > 0.0, gain < 0.0) {
            (Side::Right, true, _) => &mut right,
            (Side::Left, _, true) => &mut left,
            // A request toward the object's own side is dropped (eq. 45, per side).
            _ => continue,
        };
        let better = match slot {
            None => true,
            Some(cur) => key(&d)
                .partial_cmp(&key(cur))
                .is_some_and(|o| o == std::cmp::Ordering::Greater),
        };
        if better {
            *slot = Some(d);
        }
    }
    (right, left)
}

/// The regression samples of one resampled log: one per step k → k+1 (no preview).
pub fn regression_samples(
    r: &Log,
    env: &dyn Environment,
    model: &dyn SnapshotModel,
) -> Vec<RegressionSample> {
    regression_samples_with(r, env, model, 0.0)
}

/// [`regression_samples`] for a driver of preview time `preview_time`: each step's TD and
/// K_s are the ideal driver's with that T_p (K_sen and TD_min do not change them).
pub fn regression_samples_with(
    r: &Log,
    env: &dyn Environment,
    model: &dyn SnapshotModel,
    preview_time: f64,
) -> Vec<RegressionSample> {
    regression_samples_strided(r, env, model, preview_time, 1)
}

/// [`regression_samples_with`] at every `stride`-th step only (steps 0, stride, 2·stride,
/// …): each sample is its own step's (state k, angles k and k + 1), so a stride takes an
/// evenly spread subset of the same samples.
pub fn regression_samples_strided(
    r: &Log,
    env: &dyn Environment,
    model: &dyn SnapshotModel,
    preview_time: f64,
    stride: usize,
) -> Vec<RegressionSample> {
    let n = r.len();
    if n < 2 {
        return Vec::new();
    }
    let stride = stride.max(1);
    let p = env.bicycle_parameters();
    let ratio = p.steering_ratio;
    let ts = env.sample_time();
    let swa = r.steering_wheel_angles();
    let edges = PreparedEdges::new(env.road_edges());
    (0..n - 1)
        .into_par_iter()
        .step_by(stride)
        .map_init(
            // One snapshot per rayon job, moved along its steps (the edges copied once a job).
            || {
                let driver = DriverParameters {
                    preview_time,
                    ..DriverParameters::ideal()
                };
                snapshot_at(r, 0, env, 0.0, driver, Vec::new())
            },
            |snap, k| {
                move_snapshot_to(snap, r, k, env, swa[k] / ratio);
                let eval = model.evaluate_prepared(snap, &edges);
                let (right, left) = driving_objects(&eval.objects);
                let next = swa[k + 1] / ratio;
                RegressionSample {
                    change: next - swa[k] / ratio,
                    right,
                    left,
                    sample_time: ts,
                    steering_ratio: ratio,
                    at_wheel_limit: next.abs() >= p.max_road_wheel_angle * (1.0 - 1e-9),
                }
            },
        )
        .collect()
}

/// Open-loop replay along a resampled log: δ₀ from the log, then δ_{k+1} = the snapshot
/// model's steering angle at the logged state k with the model's own δ_k and `driver`
/// (eqs. 46, 48, 49). Returns steering-wheel angles, rad, one per row.
pub fn open_loop_replay(
    r: &Log,
    env: &dyn Environment,
    model: &dyn SnapshotModel,
    driver: &DriverParameters,
) -> Vec<f64> {
    let n = r.len();
    let ratio = env.bicycle_parameters().steering_ratio;
    let mut out = Vec::with_capacity(n);
    if n == 0 {
        return out;
    }
    let mut delta = r.steering_wheel_angles()[0] / ratio;
    out.push(delta * ratio);
    let mut snap = snapshot_at(r, 0, env, delta, *driver, Vec::new());
    let edges = PreparedEdges::new(env.road_edges());
    for k in 0..n - 1 {
        move_snapshot_to(&mut snap, r, k, env, delta);
        delta = model.evaluate_prepared(&snap, &edges).steering_angle;
        out.push(delta * ratio);
    }
    out
}
