//! Driver profiles: `/v1/drivers` (create, list, get, delete), fits from uploaded logs
//! (`/v1/drivers/{id}/fits`, JSON or multipart CSV), stored fits (`/v1/fits/{id}`) and their
//! steering plot (Figs. 24–26).
//!
//! A log is `{"environment": spec, "samples": [...]}` (JSON) or the multipart parts
//! `environment` (the spec JSON) and `samples` (CSV with a header naming the eight columns;
//! others are ignored), parsed streaming on the blocking pool while the part arrives.
//! `{"logs": [log, ...]}` pools several logs of one driver. A profile's current parameters
//! follow its latest plausible fit.

use super::rfc3339;
use std::collections::HashMap;
use std::io::Read;

use anyhow::Context;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use serde_json::value::RawValue;
use sqlx::sqlite::SqlitePool;
use utoipa::{IntoParams, ToSchema};
use uuid::Uuid;

use crate::model::fitting::{FitError, FitOptions, FitStatistics, FitStatus, Log, LogError};
use crate::model::scenario::ScenarioSpec;
use crate::model::scenario::replay::{ScenarioEnvironment, SteeringSeries, fit_scenario_logs};
use crate::model::types::DriverParameters;
use crate::service::error::{ApiError, FieldError, Problem};
use crate::service::extract::{JsonBody, Path, Query, parse};
use crate::service::paging::{DriverToken, Paging};
use crate::service::state::AppState;
use crate::service::store::StoreError;
use crate::service::store::drivers::{self as store, DriverRow, NewFit, NewLog};
use crate::service::store::evaluations::now_ms;

/// Body limit of the fit route, bytes: a 100 Hz log of about three hours as CSV.
pub const FIT_BODY_LIMIT: usize = 128 * 1024 * 1024;
/// Most rows of one log.
pub const MAX_LOG_ROWS: usize = 2_000_000;
/// Most logs pooled in one fit.
pub const MAX_LOGS: usize = 64;
/// Longest name, bytes.
const MAX_NAME_BYTES: usize = 200;
/// Longest notes, bytes.
const MAX_NOTES_BYTES: usize = 10_000;

/// Body of `POST /v1/drivers`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateDriver {
    /// Display name, 1 to 200 bytes.
    pub name: String,
    /// Free text, at most 10 000 bytes.
    #[serde(default)]
    pub notes: Option<String>,
}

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

/// A fit in a profile's history.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FitSummary {
    /// The fit's id.
    pub id: String,
    /// When it was computed, RFC 3339 UTC.
    pub created_at: String,
    /// §4.1's bounding conditions.
    pub status: FitStatusDto,
    /// The fitted parameters.
    pub parameters: ParametersDto,
}

/// A driver profile.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct DriverResponse {
    /// The profile's id.
    pub id: String,
    /// Display name.
    pub name: String,
    /// Free text.
    pub notes: Option<String>,
    /// When it was created, RFC 3339 UTC.
    pub created_at: String,
    /// Current parameters: the latest plausible fit's, or the ideal driver's before any.
    pub parameters: ParametersDto,
    /// The fit the parameters come from; null before any plausible fit.
    pub current_fit: Option<String>,
    /// The fits, newest first (only on `GET /v1/drivers/{id}`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fits: Option<Vec<FitSummary>>,
}

/// One page of profiles, in creation order.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct DriverPage {
    /// The profiles of this page.
    pub drivers: Vec<DriverResponse>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

/// A profile's fits.
#[derive(Debug, Serialize, ToSchema)]
pub struct FitList {
    /// The fits, newest first.
    #[schema(value_type = Vec<FitReport>)]
    pub fits: Vec<Box<RawValue>>,
}

/// Query of `GET /v1/drivers`.
#[derive(Debug, Deserialize, IntoParams)]
pub struct ListQuery {
    /// Only profiles whose name contains this (case-insensitive for ASCII).
    pub name: Option<String>,
    /// 1 to 500, default 50.
    pub page_size: Option<String>,
    /// `next_page_token` of the previous page.
    pub page_token: Option<String>,
}

fn store_error(e: StoreError) -> ApiError {
    match e {
        StoreError::Corrupt(_) => ApiError::Internal(e.into()),
        _ => ApiError::Unavailable(format!("the database is not available: {e}")),
    }
}

fn driver_response(row: DriverRow, fits: Option<Vec<FitSummary>>) -> DriverResponse {
    DriverResponse {
        id: row.id,
        name: row.name,
        notes: row.notes,
        created_at: rfc3339(row.created_at_ms),
        parameters: match row.parameters {
            Some(p) => ParametersDto {
                preview_time: row.preview_time,
                preview_time_reason: row.preview_time_reason,
                ..p.into()
            },
            None => DriverParameters::ideal().into(),
        },
        current_fit: row.current_fit,
        fits,
    }
}

fn json_response(status: StatusCode, bytes: Vec<u8>, location: Option<String>) -> Response {
    let mut r = (status, [(header::CONTENT_TYPE, "application/json")], bytes).into_response();
    if let Some(l) = location.and_then(|l| HeaderValue::from_str(&l).ok()) {
        r.headers_mut().insert(header::LOCATION, l);
    }
    r
}

/// Create a driver profile.
///
/// The profile starts with the ideal driver's parameters (K_sen = 1, TD_min = 0, no rate
/// cap) until a plausible fit replaces them.
#[utoipa::path(post, path = "/v1/drivers", tag = "drivers",
    request_body = CreateDriver,
    responses(
        (status = 201, description = "The new profile", body = DriverResponse,
            headers(("location" = String, description = "The profile"))),
        (status = 400, description = "The body is not JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn create_driver(
    State(state): State<AppState>,
    body: JsonBody<CreateDriver>,
) -> Result<Response, ApiError> {
    let CreateDriver { name, notes } = body.value;
    let mut errors = Vec::new();
    if name.trim().is_empty() {
        errors.push(FieldError::new("/name", "must not be empty"));
    } else if name.len() > MAX_NAME_BYTES {
        errors.push(FieldError::new(
            "/name",
            format!("must be at most {MAX_NAME_BYTES} bytes"),
        ));
    }
    if notes.as_ref().is_some_and(|n| n.len() > MAX_NOTES_BYTES) {
        errors.push(FieldError::new(
            "/notes",
            format!("must be at most {MAX_NOTES_BYTES} bytes"),
        ));
    }
    if !errors.is_empty() {
        return Err(ApiError::Validation(errors));
    }
    let id = Uuid::new_v4().to_string();
    let row = store::create_driver(state.store.pool(), &id, &name, notes.as_deref(), now_ms())
        .await
        .map_err(store_error)?;
    let bytes = serde_json::to_vec(&driver_response(row, Some(Vec::new())))
        .context("serializing a profile")?;
    Ok(json_response(
        StatusCode::CREATED,
        bytes,
        Some(format!("/v1/drivers/{id}")),
    ))
}

/// List driver profiles.
///
/// In creation order, paged; `name` keeps those whose name contains it.
#[utoipa::path(get, path = "/v1/drivers", tag = "drivers",
    params(ListQuery),
    responses(
        (status = 200, description = "One page", body = DriverPage),
        (status = 422, description = "Invalid query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_drivers(
    State(state): State<AppState>,
    Query(query): Query<ListQuery>,
) -> Result<Response, ApiError> {
    let mut errors = Vec::new();
    let paging = Paging::<DriverToken>::parse(
        query.page_size.as_deref(),
        query.page_token.as_deref(),
        &mut errors,
    );
    ApiError::check(errors)?;
    let mut rows = store::list_drivers(
        state.store.pool(),
        query.name.as_deref(),
        paging.after.map_or(0, |t| t.0),
        paging.fetch(),
    )
    .await
    .map_err(store_error)?;
    let next_page_token = paging.finish(&mut rows, |r| DriverToken(r.seq));
    let page = DriverPage {
        drivers: rows.into_iter().map(|r| driver_response(r, None)).collect(),
        next_page_token,
    };
    let bytes = serde_json::to_vec(&page).context("serializing a page")?;
    Ok(json_response(StatusCode::OK, bytes, None))
}

async fn existing_driver(pool: &SqlitePool, id: &str) -> Result<DriverRow, ApiError> {
    store::get_driver(pool, id)
        .await
        .map_err(store_error)?
        .ok_or_else(|| ApiError::NotFound(format!("no driver profile {id}")))
}

fn summaries(rows: Vec<store::FitRow>) -> Result<Vec<FitSummary>, ApiError> {
    rows.into_iter()
        .map(|f| {
            let report: FitReport = serde_json::from_slice(&f.result)
                .context("a stored fit does not parse")
                .map_err(ApiError::Internal)?;
            Ok(FitSummary {
                id: f.id,
                created_at: rfc3339(f.created_at_ms),
                status: report.status,
                parameters: report.parameters,
            })
        })
        .collect()
}

/// Get a driver profile with its current parameters and fit history.
#[utoipa::path(get, path = "/v1/drivers/{id}", tag = "drivers",
    params(("id" = String, Path, description = "The profile's id")),
    responses(
        (status = 200, description = "The profile", body = DriverResponse),
        (status = 404, description = "No such profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_driver(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let pool = state.store.pool();
    let row = existing_driver(pool, &id).await?;
    let fits = summaries(store::list_fits(pool, &id).await.map_err(store_error)?)?;
    let bytes = serde_json::to_vec(&driver_response(row, Some(fits))).context("serializing")?;
    Ok(json_response(StatusCode::OK, bytes, None))
}

/// Delete a driver profile with its fits and stored logs.
///
/// The logs are personal data and go with the profile. Jobs that copied the profile's
/// parameters at submission keep their copy.
#[utoipa::path(delete, path = "/v1/drivers/{id}", tag = "drivers",
    params(("id" = String, Path, description = "The profile's id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "No such profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn delete_driver(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    if store::delete_driver(state.store.pool(), &id)
        .await
        .map_err(store_error)?
    {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::NotFound(format!("no driver profile {id}")))
    }
}

/// A parsed, validated log with its environment.
#[derive(Debug)]
pub struct ParsedLog {
    /// The environment spec as posted.
    pub environment_json: String,
    /// The resolved environment.
    pub environment: ScenarioEnvironment,
    /// The samples.
    pub log: Log,
    /// JSON pointer of the log in the request (`""`, or `/logs/3`).
    pub prefix: String,
}

/// Parse and resolve an environment spec; errors point into it under `prefix`.
pub fn parse_environment(
    value: Value,
    prefix: &str,
) -> Result<(String, ScenarioEnvironment), Vec<FieldError>> {
    let text = value.to_string();
    let at = |pointer: &str| format!("{prefix}/environment{pointer}");
    let fields = |e: crate::model::scenario::ScenarioError| -> Vec<FieldError> {
        e.field_errors()
            .into_iter()
            .map(|f| FieldError::new(at(&f.pointer), f.message))
            .collect()
    };
    let spec = ScenarioSpec::from_value(value).map_err(fields)?;
    // The environment's own driver plays no part in a fit: any profile it names is
    // accepted as the ideal driver.
    let resolved = spec
        .resolve_with(&|_| Some(DriverParameters::ideal()))
        .map_err(fields)?;
    let env = ScenarioEnvironment::new(resolved).map_err(fields)?;
    Ok((text, env))
}

fn log_field_error(prefix: &str, e: &LogError) -> FieldError {
    match (&e.pointer, e.row, &e.column) {
        (Some(p), _, _) => FieldError::new(format!("{prefix}{p}"), e.to_string()),
        (None, Some(_), _) | (None, _, Some(_)) => {
            FieldError::new(format!("{prefix}/samples"), e.to_string())
        }
        (None, None, None) => FieldError::new(format!("{prefix}/samples"), e.message.clone()),
    }
}

#[derive(Deserialize)]
struct OneLog<'a> {
    #[serde(borrow)]
    environment: Option<&'a RawValue>,
}

#[derive(Deserialize)]
struct FitBody<'a> {
    #[serde(borrow, default)]
    logs: Option<Vec<&'a RawValue>>,
    #[serde(default)]
    options: Option<FitOptions>,
}

/// Parse a JSON fit body: one log `{"environment", "samples"}` or `{"logs": [...]}`, and
/// optional `options` (the fitting's options). 400 when it is not JSON; 422 naming the
/// row and column (a JSON pointer such as `/samples/12/t`) when a log is bad.
pub fn parse_json_logs(raw: &[u8]) -> Result<(Vec<ParsedLog>, FitOptions), ApiError> {
    // The syntax first (400), then the shape (422).
    parse::<serde::de::IgnoredAny>(raw)?;
    let body: FitBody<'_> = serde_json::from_slice(raw)
        .map_err(|e| ApiError::field("", format!("not a log or `{{\"logs\": [...]}}`: {e}")))?;
    let options = body.options.unwrap_or_default();
    let items: Vec<(String, &[u8])> = match &body.logs {
        Some(logs) => {
            if logs.is_empty() || logs.len() > MAX_LOGS {
                return Err(ApiError::field(
                    "/logs",
                    format!("must hold 1 to {MAX_LOGS} logs"),
                ));
            }
            logs.iter()
                .enumerate()
                .map(|(i, r)| (format!("/logs/{i}"), r.get().as_bytes()))
                .collect()
        }
        None => vec![(String::new(), raw)],
    };
    let mut out = Vec::with_capacity(items.len());
    let mut errors = Vec::new();
    for (prefix, bytes) in items {
        let one: OneLog<'_> = match serde_json::from_slice(bytes) {
            Ok(o) => o,
            Err(e) => {
                errors.push(FieldError::new(prefix.clone(), e.to_string()));
                continue;
            }
        };
        let environment = match one
            .environment
            .map(|r| serde_json::from_str::<Value>(r.get()))
        {
            None => Err(vec![FieldError::new(
                format!("{prefix}/environment"),
                "missing: the scenario spec whose road edges and obstacles the driver faced",
            )]),
            Some(Err(e)) => Err(vec![FieldError::new(
                format!("{prefix}/environment"),
                e.to_string(),
            )]),
            Some(Ok(v)) => parse_environment(v, &prefix),
        };
        let log = Log::from_json(bytes, MAX_LOG_ROWS).map_err(|e| log_field_error(&prefix, &e));
        match (environment, log) {
            (Ok((environment_json, environment)), Ok(log)) => out.push(ParsedLog {
                environment_json,
                environment,
                log,
                prefix,
            }),
            (env, log) => {
                if let Err(e) = env {
                    errors.extend(e);
                }
                if let Err(e) = log {
                    errors.push(e);
                }
            }
        }
    }
    if errors.is_empty() {
        Ok((out, options))
    } else {
        Err(ApiError::Validation(errors))
    }
}

/// What [`fit_logs`] returns.
#[derive(Debug)]
pub struct FittedLogs {
    /// The result body, without ids.
    pub report: FitReport,
    /// The plot's series, one per log.
    pub series: Vec<SteeringSeries>,
    /// The logs back, each with its environment JSON, for storage.
    pub logs: Vec<(String, Log)>,
}

/// Fit parsed logs: the result body (without ids), the plot series and the logs back.
pub fn fit_logs(logs: Vec<ParsedLog>, options: &FitOptions) -> Result<FittedLogs, ApiError> {
    let summaries: Vec<LogSummary> = logs
        .iter()
        .map(|l| LogSummary {
            rows: l.log.len(),
            duration: l.log.duration(),
            environment: l.environment.scenario().name.clone(),
        })
        .collect();
    let (meta, pairs): (Vec<(String, String, ScenarioEnvironment)>, Vec<Log>) = logs
        .into_iter()
        .map(|l| ((l.prefix, l.environment_json, l.environment), l.log))
        .unzip();
    let input: Vec<(Log, &ScenarioEnvironment)> = pairs
        .into_iter()
        .zip(meta.iter().map(|(_, _, e)| e))
        .collect();
    let fitted = match fit_scenario_logs(input, options) {
        Ok(f) => f,
        Err(e) => {
            // Rebuild enough of the logs' identity to point at the offending one.
            let pointers: Vec<ParsedLogPointer> = meta
                .iter()
                .map(|(p, _, _)| ParsedLogPointer(p.clone()))
                .collect();
            return Err(ApiError::Validation(vec![fit_error_at(&pointers, &e)]));
        }
    };
    let r = &fitted.result;
    let closed = r.closed_loop.unwrap_or(r.open_loop);
    let explanations = match &r.status {
        FitStatus::Plausible => Vec::new(),
        FitStatus::Implausible { reasons } => {
            reasons.iter().map(|x| x.explanation.clone()).collect()
        }
    };
    let estimator = serde_json::json!({
        "selected": r.selected,
        "estimators": r.estimators,
        "max_steering_wheel_rate": r.max_steering_wheel_rate,
        "samples": r.samples,
        "bounding_conditions": r.status,
    });
    let report = FitReport {
        id: None,
        driver_id: None,
        created_at: None,
        parameters: ParametersDto {
            preview_time: r.preview.preview_time,
            preview_time_reason: r.preview.reason.clone(),
            ..r.parameters.into()
        },
        statistics: FitStatisticsDto {
            mean_abs_error_deg: closed.mean_abs_error_deg,
            std_error_deg: closed.std_error_deg,
            normalized_mean_abs_error: closed.normalized_mean_abs_error,
            normalized_std_error: closed.normalized_std_error,
            correlation: closed.correlation,
            samples: closed.samples,
            open_loop: r.open_loop.into(),
        },
        status: if r.status.is_plausible() {
            FitStatusDto::Plausible
        } else {
            FitStatusDto::Implausible
        },
        explanations,
        estimator,
        logs: summaries,
    };
    let logs = meta
        .into_iter()
        .zip(fitted.logs)
        .map(|((_, env, _), log)| (env, log))
        .collect();
    Ok(FittedLogs {
        report,
        series: fitted.series,
        logs,
    })
}

/// A log's pointer prefix, for errors raised after the logs were moved into the fit.
struct ParsedLogPointer(String);

fn fit_error_at(pointers: &[ParsedLogPointer], e: &FitError) -> FieldError {
    let prefix = |i: usize| pointers.get(i).map_or(String::new(), |p| p.0.clone());
    match e {
        FitError::Log { index, error } => log_field_error(&prefix(*index), error),
        FitError::Environment { index, message } => {
            FieldError::new(format!("{}/environment", prefix(*index)), message.clone())
        }
        FitError::NoSteering
        | FitError::NoInformativeSamples
        | FitError::Estimation { .. }
        | FitError::NoLogs => {
            let pointer = if pointers.len() == 1 {
                format!("{}/samples", prefix(0))
            } else {
                "/logs".to_owned()
            };
            FieldError::new(pointer, e.to_string())
        }
        FitError::Replay(_) | FitError::Statistics(_) => FieldError::new("", e.to_string()),
    }
}

/// A blocking reader over byte chunks sent from the async side (a multipart part).
struct ChannelReader {
    rx: tokio::sync::mpsc::Receiver<Result<Bytes, std::io::Error>>,
    current: Bytes,
}

impl Read for ChannelReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while self.current.is_empty() {
            match self.rx.blocking_recv() {
                None => return Ok(0),
                Some(Ok(chunk)) => self.current = chunk,
                Some(Err(e)) => return Err(e),
            }
        }
        let n = buf.len().min(self.current.len());
        buf[..n].copy_from_slice(&self.current[..n]);
        self.current = self.current.slice(n..);
        Ok(n)
    }
}

fn multipart_error(e: axum::extract::multipart::MultipartError) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge(FIT_BODY_LIMIT)
    } else {
        ApiError::MalformedJson(format!("malformed multipart body: {}", e.body_text()))
    }
}

/// Parse a multipart fit body: parts `environment` (JSON spec) and `samples` (CSV), the CSV
/// parsed streaming as it arrives.
async fn parse_multipart(mut multipart: Multipart) -> Result<Vec<ParsedLog>, ApiError> {
    let mut environment: Option<Result<(String, ScenarioEnvironment), Vec<FieldError>>> = None;
    let mut samples: Option<Result<Log, LogError>> = None;
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        match field.name() {
            Some("environment") => {
                let text = field.text().await.map_err(multipart_error)?;
                environment = Some(match serde_json::from_str::<Value>(&text) {
                    Ok(v) => parse_environment(v, ""),
                    Err(e) => Err(vec![FieldError::new(
                        "/environment",
                        format!("not valid JSON: {e}"),
                    )]),
                });
            }
            Some("samples") => {
                let (tx, rx) = tokio::sync::mpsc::channel(16);
                let parser = tokio::task::spawn_blocking(move || {
                    Log::from_csv(
                        ChannelReader {
                            rx,
                            current: Bytes::new(),
                        },
                        MAX_LOG_ROWS,
                    )
                });
                let mut failure = None;
                loop {
                    match field.chunk().await {
                        Ok(Some(chunk)) => {
                            // The parser stopped early (a bad row): the rest is not needed.
                            if tx.send(Ok(chunk)).await.is_err() {
                                break;
                            }
                        }
                        Ok(None) => break,
                        Err(e) => {
                            let _ = tx
                                .send(Err(std::io::Error::other("the upload failed")))
                                .await;
                            failure = Some(multipart_error(e));
                            break;
                        }
                    }
                }
                drop(tx);
                let parsed = parser
                    .await
                    .context("the CSV parser failed")
                    .map_err(ApiError::Internal)?;
                if let Some(f) = failure {
                    return Err(f);
                }
                samples = Some(parsed);
            }
            _ => {}
        }
    }
    let mut errors = Vec::new();
    let environment = match environment {
        None => {
            errors.push(FieldError::new(
                "/environment",
                "missing part `environment`",
            ));
            None
        }
        Some(Err(e)) => {
            errors.extend(e);
            None
        }
        Some(Ok(e)) => Some(e),
    };
    let log = match samples {
        None => {
            errors.push(FieldError::new("/samples", "missing part `samples` (CSV)"));
            None
        }
        Some(Err(e)) => {
            errors.push(log_field_error("", &e));
            None
        }
        Some(Ok(l)) => Some(l),
    };
    match (environment, log) {
        (Some((environment_json, environment)), Some(log)) if errors.is_empty() => {
            Ok(vec![ParsedLog {
                environment_json,
                environment,
                log,
                prefix: String::new(),
            }])
        }
        _ => Err(ApiError::Validation(errors)),
    }
}

/// Fit a driver's parameters from one or more logs.
///
/// The body is a log `{"environment": spec, "samples": [{"t", "x", "y", "yaw", "vx", "vy",
/// "yaw_rate", "steering_wheel_angle"}, ...]}`, several pooled as `{"logs": [...]}`, or
/// multipart with the parts `environment` (the spec) and `samples` (CSV with those
/// columns). A trace exported by a scenario run is a valid log. K_sen and TD_min come from
/// the dead-zone least squares on the unsaturated steps (eqs. 48–54), δ̇_max from the
/// steering-wheel rate; the statistics replay the fitted driver closed loop on the
/// scenario's plant from each log's initial state, and open loop along the log. A plausible
/// fit becomes the profile's current parameters.
#[utoipa::path(post, path = "/v1/drivers/{id}/fits", tag = "drivers",
    params(("id" = String, Path, description = "The profile's id")),
    request_body(content(
        (Object = "application/json"),
        (Object = "multipart/form-data"),
    ), description = "A log, `{\"logs\": [...]}`, or multipart `environment` + `samples` (CSV)"),
    responses(
        (status = 201, description = "The fit", body = FitReport,
            headers(("location" = String, description = "The fit"))),
        (status = 400, description = "The body is not JSON or not multipart", body = Problem,
            content_type = "application/problem+json"),
        (status = 404, description = "No such profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over the limit", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "Neither JSON nor multipart", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "A bad log: the row and column, or the environment's \
            fields; or an invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn create_fit(
    State(state): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Response, ApiError> {
    let pool = state.store.pool().clone();
    existing_driver(&pool, &id).await?;
    let content_type = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let (logs, options) = if content_type.starts_with("multipart/form-data") {
        let multipart = Multipart::from_request(request, &state)
            .await
            .map_err(|e| ApiError::MalformedJson(e.body_text()))?;
        (parse_multipart(multipart).await?, FitOptions::default())
    } else {
        let body = JsonBody::<serde::de::IgnoredAny>::from_request(request, &state)
            .await
            .map_err(|e| match e {
                ApiError::PayloadTooLarge(_) => ApiError::PayloadTooLarge(FIT_BODY_LIMIT),
                other => other,
            })?;
        let raw = body.raw;
        tokio::task::spawn_blocking(move || parse_json_logs(&raw))
            .await
            .context("the log parser failed")
            .map_err(ApiError::Internal)??
    };
    let FittedLogs {
        mut report,
        series,
        logs,
    } = tokio::task::spawn_blocking(move || fit_logs(logs, &options))
        .await
        .context("the fit failed")
        .map_err(ApiError::Internal)??;

    let fit_id = Uuid::new_v4().to_string();
    let created_at_ms = now_ms();
    report.id = Some(fit_id.clone());
    report.driver_id = Some(id.clone());
    report.created_at = Some(rfc3339(created_at_ms));
    let result = serde_json::to_vec(&report).context("serializing a fit")?;
    let series_json = serde_json::to_vec(&series).context("serializing the series")?;
    let plausible = report.status == FitStatusDto::Plausible;
    let parameters = DriverParameters {
        sensitivity_gain: report.parameters.sensitivity_gain,
        min_difficulty: report.parameters.min_difficulty,
        max_steering_wheel_rate: report.parameters.max_steering_wheel_rate,
        preview_time: report.parameters.preview_time.unwrap_or(0.0),
    };
    let new = NewFit {
        id: fit_id.clone(),
        driver_id: id.clone(),
        created_at_ms,
        parameters,
        preview_time: report.parameters.preview_time,
        preview_time_reason: report.parameters.preview_time_reason.clone(),
        plausible,
        result: result.clone(),
        series: series_json,
        logs: logs
            .into_iter()
            .map(|(environment, samples)| NewLog {
                environment,
                samples,
            })
            .collect(),
    };
    if !store::insert_fit(&pool, &new).await.map_err(store_error)? {
        return Err(ApiError::NotFound(format!(
            "no driver profile {id} (deleted during the fit)"
        )));
    }
    Ok(json_response(
        StatusCode::CREATED,
        result,
        Some(format!("/v1/fits/{fit_id}")),
    ))
}

/// List a profile's fits, newest first.
#[utoipa::path(get, path = "/v1/drivers/{id}/fits", tag = "drivers",
    params(("id" = String, Path, description = "The profile's id")),
    responses(
        (status = 200, description = "The fits", body = FitList),
        (status = 404, description = "No such profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_fits(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let pool = state.store.pool();
    existing_driver(pool, &id).await?;
    let rows = store::list_fits(pool, &id).await.map_err(store_error)?;
    let fits = rows
        .into_iter()
        .map(|f| {
            String::from_utf8(f.result)
                .context("a stored fit is not text")
                .and_then(|s| RawValue::from_string(s).context("a stored fit is not JSON"))
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .map_err(ApiError::Internal)?;
    let bytes = serde_json::to_vec(&FitList { fits }).context("serializing")?;
    Ok(json_response(StatusCode::OK, bytes, None))
}

/// Get a stored fit.
#[utoipa::path(get, path = "/v1/fits/{id}", tag = "drivers",
    params(("id" = String, Path, description = "The fit's id")),
    responses(
        (status = 200, description = "The fit", body = FitReport),
        (status = 404, description = "No such fit", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_fit(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let fit = store::get_fit(state.store.pool(), &id)
        .await
        .map_err(store_error)?
        .ok_or_else(|| ApiError::NotFound(format!("no fit {id}")))?;
    Ok(json_response(StatusCode::OK, fit.result, None))
}

/// The fit's steering plot: the driver's steering-wheel angle against the fitted model's,
/// closed and open loop, per log (as Figs. 24–26).
#[utoipa::path(get, path = "/v1/fits/{id}/plots/steering.svg", tag = "drivers",
    params(("id" = String, Path, description = "The fit's id")),
    responses(
        (status = 200, description = "SVG", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such fit", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn steering_plot(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let bytes = store::get_fit_series(state.store.pool(), &id)
        .await
        .map_err(store_error)?
        .ok_or_else(|| ApiError::NotFound(format!("no fit {id}")))?;
    let series: Vec<SteeringSeries> = serde_json::from_slice(&bytes)
        .context("stored series do not parse")
        .map_err(ApiError::Internal)?;
    let svg = steering_svg(&format!("fit {id}"), &series);
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// Most logs drawn in one plot (one panel each).
const MAX_PANELS: usize = 4;

/// Driver against model steering-wheel angle, degrees, one panel per log (at most four).
pub fn steering_svg(title: &str, series: &[SteeringSeries]) -> String {
    use plotters::prelude::*;
    let deg = 180.0 / std::f64::consts::PI;
    let panels = series.len().clamp(1, MAX_PANELS);
    let mut out = String::new();
    let result: Result<(), String> = (|| {
        let root =
            SVGBackend::with_string(&mut out, (1000, 300 * panels as u32 + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root
            .titled(title, ("sans-serif", 20))
            .map_err(|e| e.to_string())?;
        let areas = root.split_evenly((panels, 1));
        for (i, (s, area)) in series.iter().zip(areas.iter()).enumerate() {
            let (t0, t1) = (
                s.times.first().copied().unwrap_or(0.0),
                s.times.last().copied().unwrap_or(1.0).max(1e-6),
            );
            let values = s
                .driver
                .iter()
                .chain(&s.closed_loop)
                .chain(&s.open_loop)
                .map(|v| v * deg)
                .filter(|v| v.is_finite());
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in values {
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if !(lo.is_finite() && hi - lo > 1e-6) {
                (lo, hi) = (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0);
            }
            let pad = 0.05 * (hi - lo);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("log {i}"), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc("steering-wheel angle (deg)")
                .draw()
                .map_err(|e| e.to_string())?;
            let line = |v: &[f64]| {
                s.times
                    .iter()
                    .zip(v)
                    .map(|(t, a)| (*t, a * deg))
                    .collect::<Vec<_>>()
            };
            for (values, color, label) in [
                (&s.driver, BLACK, "driver"),
                (&s.closed_loop, BLUE, "model, closed loop"),
                (&s.open_loop, RED, "model, open loop"),
            ] {
                chart
                    .draw_series(LineSeries::new(line(values), color.stroke_width(2)))
                    .map_err(|e| e.to_string())?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())
    })();
    if let Err(e) = result {
        out.push_str(&format!("<!-- plot error: {} -->", e.replace("--", "- -")));
    }
    out
}

/// The current parameters of the profiles named in a scenario spec (or an array of specs)
/// at `/driver/profile`, for [`ScenarioSpec::resolve_with`]; unknown ids are absent (the
/// resolution then reports them at `/driver/profile`).
pub async fn resolve_driver_profiles(
    pool: &SqlitePool,
    spec_json: &Value,
) -> Result<HashMap<String, DriverParameters>, StoreError> {
    let specs: Vec<&Value> = match spec_json {
        Value::Array(a) => a.iter().collect(),
        v => vec![v],
    };
    let ids: Vec<String> = specs
        .iter()
        .filter_map(|s| s.pointer("/driver/profile").and_then(Value::as_str))
        .map(str::to_owned)
        .collect();
    store::lookup_parameters(pool, &ids).await
}

/// The current parameters of profile `id` for a snapshot's `driver_id`: 422 at
/// `/driver_id` when unknown.
pub async fn snapshot_driver(pool: &SqlitePool, id: &str) -> Result<DriverParameters, ApiError> {
    match store::get_driver(pool, id).await.map_err(store_error)? {
        Some(d) => Ok(d.parameters.unwrap_or_else(DriverParameters::ideal)),
        None => Err(ApiError::field(
            "/driver_id",
            format!("unknown driver profile {id:?}"),
        )),
    }
}
