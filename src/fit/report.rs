//! The fit's result as the service returns and stores it and `tdsteer fit` prints it.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::model::fitting::{AccelerationSource, FitStatistics, SteeringTiming, TimingChoice};
use crate::model::types::DriverParameters;

/// The human parameters of eqs. 48–49.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParametersDto {
    /// Sensitivity gain K_sen, dimensionless.
    pub sensitivity_gain: f64,
    /// Minimum noticeable difficulty TD_min, 1/s.
    pub min_difficulty: f64,
    /// Maximum steering-wheel rate δ̇_max, rad/s of steering wheel; null for no cap.
    pub max_steering_wheel_rate: Option<f64>,
    /// Road-edge preview time T_p, s; null when the logs could not tell it (the profile then
    /// drives with 0).
    pub preview_time: Option<f64>,
    /// Why `preview_time` is null.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preview_time_reason: Option<String>,
}

impl From<DriverParameters> for ParametersDto {
    fn from(p: DriverParameters) -> Self {
        Self {
            sensitivity_gain: p.sensitivity_gain,
            min_difficulty: p.min_difficulty,
            max_steering_wheel_rate: p.max_steering_wheel_rate,
            preview_time: Some(p.preview_time),
            preview_time_reason: None,
        }
    }
}

impl From<ParametersDto> for DriverParameters {
    fn from(p: ParametersDto) -> Self {
        Self {
            sensitivity_gain: p.sensitivity_gain,
            min_difficulty: p.min_difficulty,
            max_steering_wheel_rate: p.max_steering_wheel_rate,
            preview_time: p.preview_time.unwrap_or(0.0),
        }
    }
}

/// Table 3's figures for one comparison of steering-wheel angles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StatisticsDto {
    /// Mean |model − driver|, degrees of steering wheel.
    pub mean_abs_error_deg: f64,
    /// Standard deviation of model − driver, degrees of steering wheel.
    pub std_error_deg: f64,
    /// Mean absolute error over the largest |driver angle|.
    pub normalized_mean_abs_error: Option<f64>,
    /// Error standard deviation over the largest |driver angle|.
    pub normalized_std_error: Option<f64>,
    /// Pearson correlation of model and driver.
    pub correlation: Option<f64>,
    /// Samples compared.
    pub samples: usize,
}

impl From<FitStatistics> for StatisticsDto {
    fn from(s: FitStatistics) -> Self {
        Self {
            mean_abs_error_deg: s.mean_abs_error_deg,
            std_error_deg: s.std_error_deg,
            normalized_mean_abs_error: s.normalized_mean_abs_error,
            normalized_std_error: s.normalized_std_error,
            correlation: s.correlation,
            samples: s.samples,
        }
    }
}

/// Goodness of fit: the closed-loop replay on the scenario's plant (the 14-DOF vehicle by
/// default) from each log's initial state, and under `open_loop` the replay along the
/// logged trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitStatisticsDto {
    /// Closed loop: mean |model − driver|, degrees of steering wheel.
    pub mean_abs_error_deg: f64,
    /// Closed loop: error standard deviation, degrees of steering wheel.
    pub std_error_deg: f64,
    /// Closed loop: mean absolute error over the largest |driver angle|.
    pub normalized_mean_abs_error: Option<f64>,
    /// Closed loop: error standard deviation over the largest |driver angle|.
    pub normalized_std_error: Option<f64>,
    /// Closed loop: correlation of model and driver.
    pub correlation: Option<f64>,
    /// Closed loop: samples compared.
    pub samples: usize,
    /// The open-loop replay's figures.
    pub open_loop: StatisticsDto,
}

/// Whether a fit is plausible: §4.1's bounding conditions (K_sen > 0, TD_min ≥ 0) hold and
/// the closed-loop replay follows the log (normalised mean |error| at most 15%).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FitStatusDto {
    /// Both hold: the profile's parameters follow this fit.
    Plausible,
    /// One fails: the values are reported unclamped, the profile keeps its parameters.
    Implausible,
}

/// One fitted log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LogSummary {
    /// Rows as posted.
    pub rows: usize,
    /// Time span, s.
    pub duration: f64,
    /// The environment's scenario name (a built-in's, or `custom`).
    pub environment: String,
    /// The log's typical (median) row step, s.
    #[serde(default)]
    pub step: Option<f64>,
    /// Where the accelerations the snapshots saw came from.
    #[serde(default)]
    pub accelerations: Option<AccelerationSourceDto>,
    /// The differentiator's window, rows before the point in a typical driver step (with
    /// `differentiated`): the rows of the step held before the point, or the two rows before
    /// it for a log at the driver's rate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_window_rows: Option<usize>,
    /// With `differentiated`: how far the stamps disagree with the log's own motion, s RMS
    /// (each pair of rows' stamped step against the time its displacement takes at its mean
    /// velocity). Stamps written on arrival, or noisy positions or velocities, raise it; the
    /// fit warns above 0.25% of the log's step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock_disagreement: Option<f64>,
}

/// The result of a fit, as stored and returned (and printed by `tdsteer fit`, without the
/// ids).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitReport {
    /// The fit's id (absent from the CLI's output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// The profile (absent from the CLI's output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver_id: Option<String>,
    /// When it was computed, RFC 3339 UTC (absent from the CLI's output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_at: Option<String>,
    /// The fitted parameters (δ̇_max in rad/s of steering wheel).
    pub parameters: ParametersDto,
    /// Table 3, closed and open loop.
    pub statistics: FitStatisticsDto,
    /// §4.1's bounding conditions.
    pub status: FitStatusDto,
    /// Why the fit is implausible (empty when plausible): §4.1's bounding conditions, or a
    /// closed-loop replay far from the log.
    pub explanations: Vec<String>,
    /// The estimator's details: the selected estimator, both estimators' values with
    /// standard errors, the δ̇_max estimates and the step counts.
    #[schema(value_type = Object)]
    pub estimator: Value,
    /// The logs fitted, in order.
    pub logs: Vec<LogSummary>,
    /// The steering timing asked for and used, with both residuals under `auto`.
    #[serde(default)]
    pub steering_timing: Option<SteeringTimingReport>,
    /// The vehicle whose steering model the fit used (the first log's environment; a
    /// warning says when the logs' environments differ).
    #[serde(default)]
    pub vehicle: Option<VehicleReport>,
    /// What the caller should know about the result: accelerations from the bicycle model,
    /// no vehicle stated, no rate cap observed.
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// Which steering angle a log's rows hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SteeringTimingDto {
    /// Row t holds the command of the latest driver step at or before t (a trace's rows).
    Commanded,
    /// Row t holds the angle in effect at t: the command of the latest driver step
    /// strictly before t (a steering-angle sensor).
    Measured,
}

impl From<SteeringTiming> for SteeringTimingDto {
    fn from(t: SteeringTiming) -> Self {
        match t {
            SteeringTiming::Commanded => Self::Commanded,
            SteeringTiming::Measured => Self::Measured,
        }
    }
}

/// The `steering_timing` of a fit request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SteeringTimingRequest {
    /// Rows hold the command made at their time.
    Commanded,
    /// Rows hold the angle in effect at their time.
    Measured,
    /// Fit both, keep the one whose open-loop replay is closer to the log (the default).
    Auto,
}

impl From<SteeringTimingRequest> for TimingChoice {
    fn from(t: SteeringTimingRequest) -> Self {
        match t {
            SteeringTimingRequest::Commanded => Self::Commanded,
            SteeringTimingRequest::Measured => Self::Measured,
            SteeringTimingRequest::Auto => Self::Auto,
        }
    }
}

impl From<TimingChoice> for SteeringTimingRequest {
    fn from(t: TimingChoice) -> Self {
        match t {
            TimingChoice::Commanded => Self::Commanded,
            TimingChoice::Measured => Self::Measured,
            TimingChoice::Auto => Self::Auto,
        }
    }
}

/// One steering timing tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TimingTrialDto {
    /// The convention.
    pub timing: SteeringTimingDto,
    /// Its fitted parameters (null when the fit failed under it).
    pub parameters: Option<ParametersDto>,
    /// Its open-loop replay's mean |model − driver|, degrees of steering wheel: the
    /// residual `auto` compares.
    pub open_loop_mean_abs_error_deg: Option<f64>,
    /// Why the fit failed under it.
    pub error: Option<String>,
}

/// The steering timing of a fit: asked for, used, and what was tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SteeringTimingReport {
    /// As requested (`auto` by default).
    pub requested: SteeringTimingRequest,
    /// The one the result is for.
    pub used: SteeringTimingDto,
    /// Under `auto`: both timings read the same angles from these logs (rows inside every
    /// driver step), so one fit served both.
    pub both_read_alike: bool,
    /// Each timing fitted, with its residual.
    pub trials: Vec<TimingTrialDto>,
}

/// Where the accelerations the snapshots saw came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AccelerationSourceDto {
    /// The log's `ax`, `ay`, `yaw_acceleration`.
    Logged,
    /// Differentiated from the log's `vx`, `vy`, `yaw_rate` at its own rate (a local
    /// quadratic over the rows of each driver step, `half_window_rows` before the point).
    Differentiated,
    /// The bicycle model's (eqs. 20–21): no columns, and too few rows to differentiate.
    BicycleModel,
}

impl From<AccelerationSource> for AccelerationSourceDto {
    fn from(a: AccelerationSource) -> Self {
        match a {
            AccelerationSource::Logged => Self::Logged,
            AccelerationSource::Differentiated => Self::Differentiated,
            AccelerationSource::BicycleModel => Self::BicycleModel,
        }
    }
}

/// The vehicle whose steering model (bicycle parameters, steering ratio) the fit used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleReport {
    /// The plant (`fourteen_dof` or `single_track`).
    pub plant: String,
    /// The preset under the environment's `vehicle` overrides (`sedan`).
    pub preset: String,
    /// The parameters the environment's `vehicle` object set, by name; empty when it named
    /// none (the default sedan).
    pub stated: Vec<String>,
    /// Steering ratio (steering-wheel over road-wheel angle).
    pub steering_ratio: f64,
    /// Wheelbase, m.
    pub wheelbase: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Front and rear axle cornering stiffness, N/rad.
    pub cornering_stiffness: [f64; 2],
}

/// One row of a log (JSON sample; the CSV header names the same columns). SI units, world
/// frame (x forward, y left, yaw counter-clockwise). Other keys are ignored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LogSampleDto {
    /// Time, s; strictly increasing, the first row at a driver step.
    pub t: f64,
    /// Centre-of-mass x, m.
    pub x: f64,
    /// Centre-of-mass y, m.
    pub y: f64,
    /// Yaw, rad.
    pub yaw: f64,
    /// Centre-of-mass velocity along world x, m/s.
    pub vx: f64,
    /// Centre-of-mass velocity along world y, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Steering-wheel angle, rad (road-wheel angle × steering ratio), as `steering_timing`
    /// says; at most three turns (6π) from centre.
    #[schema(minimum = -18.84955592153876, maximum = 18.84955592153876)]
    pub steering_wheel_angle: f64,
    /// Optional, with `ay` and `yaw_acceleration` (all three in every row or in none):
    /// centre-of-mass acceleration along world x, m/s².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ax: Option<f64>,
    /// Optional: centre-of-mass acceleration along world y, m/s².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ay: Option<f64>,
    /// Optional: yaw acceleration, rad/s².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_acceleration: Option<f64>,
}

/// One log: what one driver did in one environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LogDto {
    /// The scenario spec whose road edges and obstacles the driver faced (a built-in or a
    /// custom scene), on the log's clock; its `sample_time` is the driver's T_s and its
    /// `plant` and `vehicle` the car whose steering model the fit uses.
    #[schema(value_type = Object)]
    pub environment: Value,
    /// The rows, at 1/T_s (24 Hz) or faster.
    pub samples: Vec<LogSampleDto>,
}

/// The JSON body of `POST /v1/drivers/{id}/fits`: one log (`environment` and `samples`) or
/// several pooled (`logs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitRequestDto {
    /// One log's environment (with `samples`).
    #[schema(value_type = Option<Object>)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<Value>,
    /// One log's rows (with `environment`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<Vec<LogSampleDto>>,
    /// Several logs of the driver, pooled (1 to 64), instead of `environment` + `samples`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub logs: Option<Vec<LogDto>>,
    /// Which angle the rows hold; default `auto`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steering_timing: Option<SteeringTimingRequest>,
    /// The estimator's options (`estimator`, `rate_method`, `selection`, `min_samples`,
    /// `detect_rate_cap`, `differentiate_accelerations`); every field has a default.
    #[schema(value_type = Option<Object>)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<Value>,
}

/// The multipart body of `POST /v1/drivers/{id}/fits`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitMultipartDto {
    /// The environment spec, JSON text.
    pub environment: String,
    /// The rows as CSV with a header naming the columns of `LogSampleDto` (order free,
    /// others ignored).
    #[schema(format = Binary, content_media_type = "text/csv")]
    pub samples: String,
    /// `commanded`, `measured` or `auto` (the default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steering_timing: Option<SteeringTimingRequest>,
}
