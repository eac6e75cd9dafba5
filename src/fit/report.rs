//! The fit's result as the service returns and stores it and `tdsteer fit` prints it.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::model::fitting::FitStatistics;
use crate::model::types::DriverParameters;

/// The human parameters of eqs. 48–49.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParametersDto {
    /// Sensitivity gain K_sen, dimensionless.
    pub sensitivity_gain: f64,
    /// Minimum noticeable difficulty TD_min, 1/s.
    pub min_difficulty: f64,
    /// Maximum steering-wheel rate δ̇_max, rad/s of steering wheel; null for no cap.
    pub max_steering_wheel_rate: Option<f64>,
}

impl From<DriverParameters> for ParametersDto {
    fn from(p: DriverParameters) -> Self {
        Self {
            sensitivity_gain: p.sensitivity_gain,
            min_difficulty: p.min_difficulty,
            max_steering_wheel_rate: p.max_steering_wheel_rate,
        }
    }
}

impl From<ParametersDto> for DriverParameters {
    fn from(p: ParametersDto) -> Self {
        Self {
            sensitivity_gain: p.sensitivity_gain,
            min_difficulty: p.min_difficulty,
            max_steering_wheel_rate: p.max_steering_wheel_rate,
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

/// Whether a fit satisfies §4.1's bounding conditions (K_sen > 0, TD_min ≥ 0).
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
    /// Why the fit is implausible (empty when plausible).
    pub explanations: Vec<String>,
    /// The estimator's details: the selected estimator, both estimators' values with
    /// standard errors, the δ̇_max estimates and the step counts.
    #[schema(value_type = Object)]
    pub estimator: Value,
    /// The logs fitted, in order.
    pub logs: Vec<LogSummary>,
}
