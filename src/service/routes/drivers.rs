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

use crate::service::store::Pool;
use anyhow::Context;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use serde_json::value::RawValue;
use utoipa::{IntoParams, ToSchema};
use uuid::Uuid;

pub use crate::fit::report::{FitMultipartDto, FitRequestDto};
use crate::fit::{self, FitInputError, FittedLogs, ParsedLog};
pub use crate::fit::{
    FitReport, FitStatisticsDto, FitStatusDto, LogSummary, MAX_LOG_ROWS, MAX_LOGS, ParametersDto,
    StatisticsDto,
};
use crate::model::fitting::{FitOptions, Log, LogError};
use crate::model::scenario::FieldError as ScenarioFieldError;
use crate::model::scenario::replay::{ScenarioEnvironment, SteeringSeries};
use crate::model::types::DriverParameters;
use crate::service::error::{ApiError, FieldError, Problem};
use crate::service::extract::{JsonBody, Path, Query};
use crate::service::paging::{DriverToken, Paging};
use crate::service::state::AppState;
use crate::service::store::StoreError;
use crate::service::store::drivers::{self as store, DriverRow, NewFit, NewLog};
use crate::service::store::evaluations::now_ms;

pub use crate::service::config::DEFAULT_MAX_FIT_BODY_BYTES;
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
        .map_err(ApiError::from)?;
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
    .map_err(ApiError::from)?;
    let next_page_token = paging.finish(&mut rows, |r| DriverToken(r.seq));
    let page = DriverPage {
        drivers: rows.into_iter().map(|r| driver_response(r, None)).collect(),
        next_page_token,
    };
    let bytes = serde_json::to_vec(&page).context("serializing a page")?;
    Ok(json_response(StatusCode::OK, bytes, None))
}

async fn existing_driver(pool: &Pool, id: &str) -> Result<DriverRow, ApiError> {
    store::get_driver(pool, id)
        .await
        .map_err(ApiError::from)?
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
    let fits = summaries(store::list_fits(pool, &id).await.map_err(ApiError::from)?)?;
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
        .map_err(ApiError::from)?
    {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::NotFound(format!("no driver profile {id}")))
    }
}

impl From<FitInputError> for ApiError {
    fn from(e: FitInputError) -> Self {
        match e {
            FitInputError::Syntax(m) => ApiError::MalformedJson(m),
            FitInputError::Fields(v) => ApiError::Validation(
                v.into_iter()
                    .map(|f| FieldError::new(f.pointer, f.message))
                    .collect(),
            ),
        }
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

/// A fit's body as it arrives, cut off with an error once it passes `limit` bytes (the
/// `Content-Length` was checked before; this catches chunked bodies and lying lengths).
/// [`BodyLimit::tripped`] tells afterwards whether a read failed for that reason.
#[derive(Debug, Clone)]
struct BodyLimit {
    limit: usize,
    tripped: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl BodyLimit {
    fn new(limit: usize) -> Self {
        Self {
            limit,
            tripped: Default::default(),
        }
    }

    fn wrap(&self, body: axum::body::Body) -> axum::body::Body {
        use futures::StreamExt;
        let limit = self.limit;
        let tripped = self.tripped.clone();
        let mut seen = 0usize;
        axum::body::Body::from_stream(body.into_data_stream().map(move |chunk| {
            let chunk = chunk.map_err(axum::BoxError::from)?;
            seen = seen.saturating_add(chunk.len());
            if seen > limit {
                tripped.store(true, std::sync::atomic::Ordering::Relaxed);
                return Err(axum::BoxError::from(format!(
                    "the body exceeds the limit of {limit} bytes"
                )));
            }
            Ok(chunk)
        }))
    }

    fn tripped(&self) -> bool {
        self.tripped.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// A failed read as the client's error: 413 when the limit cut it, else `other`.
    fn or(&self, other: ApiError) -> ApiError {
        if self.tripped() {
            ApiError::PayloadTooLarge(self.limit)
        } else {
            other
        }
    }

    fn multipart_error(&self, e: axum::extract::multipart::MultipartError) -> ApiError {
        self.or(ApiError::MalformedJson(format!(
            "malformed multipart body: {}",
            e.body_text()
        )))
    }
}

/// Parse a JSON fit body as it arrives: the chunks go to [`fit::stream::parse_json_stream`]
/// on the blocking pool, so the body is never held whole (only the parsed columns are).
async fn parse_json_streaming(
    request: Request,
    limit: &BodyLimit,
) -> Result<(Vec<ParsedLog>, FitOptions), ApiError> {
    use futures::StreamExt;
    crate::service::extract::check_content_type(&request)?;
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    let parser = tokio::task::spawn_blocking(move || {
        fit::stream::parse_json_stream(
            ChannelReader {
                rx,
                current: Bytes::new(),
            },
            MAX_LOG_ROWS,
        )
    });
    let mut body = request.into_body().into_data_stream();
    let mut failure = None;
    while let Some(chunk) = body.next().await {
        match chunk {
            Ok(chunk) => {
                // The parser stopped early (a bad row): the rest is not needed.
                if tx.send(Ok(chunk)).await.is_err() {
                    break;
                }
            }
            Err(e) => {
                let _ = tx
                    .send(Err(std::io::Error::other("the upload failed")))
                    .await;
                failure = Some(limit.or(ApiError::MalformedJson(format!(
                    "the body could not be read: {e}"
                ))));
                break;
            }
        }
    }
    drop(tx);
    let parsed = parser
        .await
        .context("the JSON log parser failed")
        .map_err(ApiError::Internal)?;
    if let Some(f) = failure {
        return Err(f);
    }
    Ok(parsed?)
}

/// Parse a multipart fit body: parts `environment` (JSON spec), `samples` (CSV, parsed
/// streaming as it arrives) and optionally `steering_timing` (`commanded`, `measured` or
/// `auto`).
async fn parse_multipart(
    mut multipart: Multipart,
    limit: &BodyLimit,
) -> Result<(Vec<ParsedLog>, FitOptions), ApiError> {
    let multipart_error = |e| limit.multipart_error(e);
    let mut options = FitOptions::default();
    let mut timing_error = None;
    let mut environment: Option<Result<(String, ScenarioEnvironment), Vec<ScenarioFieldError>>> =
        None;
    let mut samples: Option<Result<Log, LogError>> = None;
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        match field.name() {
            Some("environment") => {
                let text = field.text().await.map_err(multipart_error)?;
                environment = Some(fit::parse_environment_text(&text));
            }
            Some("steering_timing") => {
                let text = field.text().await.map_err(multipart_error)?;
                match fit::parse_timing(&text) {
                    Ok(t) => options.steering_timing = t,
                    Err(e) => timing_error = Some(e),
                }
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
    if let Some(e) = timing_error {
        return Err(e.into());
    }
    Ok((fit::parts_log(environment, samples)?, options))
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
        (FitRequestDto = "application/json"),
        (FitMultipartDto = "multipart/form-data"),
    ), description = "A log, `{\"logs\": [...]}`, or multipart `environment` + `samples` (CSV) \
        [+ `steering_timing`]"),
    responses(
        (status = 201, description = "The fit", body = FitReport,
            headers(("location" = String, description = "The fit"))),
        (status = 400, description = "The body is not JSON or not multipart", body = Problem,
            content_type = "application/problem+json"),
        (status = 404, description = "No such profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over `--max-fit-body-bytes` (a declared \
            `Content-Length` is refused before the body is read)", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "Neither JSON nor multipart", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "A bad log: the row and column, or the environment's \
            fields; or an invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "As many fits as `--max-concurrent-fits` are running, or \
            this one's memory estimate would take the running fits' over `--fit-memory-budget`: \
            answered before the body is read, with `Retry-After`", body = Problem,
            content_type = "application/problem+json",
            headers(("retry-after" = u64, description = "Seconds to wait"))),
    ))]
pub async fn create_fit(
    State(state): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Response, ApiError> {
    // Before a byte of the body is read: its declared length, then the cap on fits at once
    // and the fits' memory budget.
    let max_bytes = state.config.max_fit_body_bytes;
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if declared.is_some_and(|n| n > max_bytes as u64) {
        return Err(ApiError::PayloadTooLarge(max_bytes));
    }
    let multipart = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.to_ascii_lowercase().starts_with("multipart/form-data"));
    let admission = FitAdmission::admit(&state, declared.unwrap_or(max_bytes as u64), multipart)?;
    let answer = admitted_fit(&state, id, request, max_bytes, multipart).await;
    // Before the answer is sent: a client that posts its next fit on this one's answer
    // finds the permits free.
    admission.release().await;
    answer
}

/// [`create_fit`] once admitted: read, parse, fit and store.
async fn admitted_fit(
    state: &AppState,
    id: String,
    request: Request,
    max_bytes: usize,
    multipart: bool,
) -> Result<Response, ApiError> {
    let pool = state.store.pool().clone();
    existing_driver(&pool, &id).await?;
    let limit = BodyLimit::new(max_bytes);
    let (parts, body) = request.into_parts();
    let request = Request::from_parts(parts, limit.wrap(body));
    let started = std::time::Instant::now();
    let (logs, options) = if multipart {
        let multipart = Multipart::from_request(request, state)
            .await
            .map_err(|e| ApiError::MalformedJson(e.body_text()))?;
        parse_multipart(multipart, &limit).await?
    } else {
        parse_json_streaming(request, &limit).await?
    };
    let parsed_at = started.elapsed().as_secs_f64();
    let peak_after_parse = peak_rss_mb();
    let rss_after_parse = rss_mb();
    let rows: usize = logs.iter().map(|l| l.log.len()).sum();
    let FittedLogs {
        mut report,
        series,
        logs,
        phase_seconds: [estimate_s, open_loop_s, replay_s],
    } = tokio::task::spawn_blocking(move || fit::fit_logs(logs, &options))
        .await
        .context("the fit failed")
        .map_err(ApiError::Internal)??;
    let fitted_at = started.elapsed().as_secs_f64();
    let peak_after_fit = peak_rss_mb();
    let rss_after_fit = rss_mb();

    let fit_id = Uuid::new_v4().to_string();
    let created_at_ms = now_ms();
    report.id = Some(fit_id.clone());
    report.driver_id = Some(id.clone());
    report.created_at = Some(rfc3339(created_at_ms));
    // Serialized and encoded on the blocking pool (a million rows take about a second to
    // deflate), each log dropped as soon as it is encoded: the row is written from the
    // encoded bytes alone.
    let (report, result, series_json, logs) = tokio::task::spawn_blocking(move || {
        let result = serde_json::to_vec(&report).context("serializing a fit")?;
        let series_json = store::compress_json(&series).context("serializing the series")?;
        drop(series);
        let logs: Vec<NewLog> = logs
            .into_iter()
            .map(|(environment, samples)| NewLog::encode(environment, &samples))
            .collect();
        anyhow::Ok((report, result, series_json, logs))
    })
    .await
    .context("encoding the fit failed")
    .map_err(ApiError::Internal)?
    .map_err(ApiError::Internal)?;
    let plausible = report.status == FitStatusDto::Plausible;
    let parameters = DriverParameters::from(report.parameters.clone());
    let new = NewFit {
        id: fit_id.clone(),
        driver_id: id.clone(),
        created_at_ms,
        parameters,
        preview_time: report.parameters.preview_time,
        preview_time_reason: report.parameters.preview_time_reason.clone(),
        plausible,
        result,
        series: series_json,
        logs,
    };
    let result = new.result.clone();
    let stored = store::insert_fit(&pool, new)
        .await
        .map_err(ApiError::from)?;
    if !stored {
        return Err(ApiError::NotFound(format!(
            "no driver profile {id} (deleted during the fit)"
        )));
    }
    tracing::info!(
        rows,
        parse_s = parsed_at,
        estimate_s,
        open_loop_replay_s = open_loop_s,
        closed_loop_replay_s = replay_s,
        fit_s = fitted_at - parsed_at,
        store_s = started.elapsed().as_secs_f64() - fitted_at,
        peak_rss_after_parse_mb = peak_after_parse,
        peak_rss_after_fit_mb = peak_after_fit,
        peak_rss_after_store_mb = peak_rss_mb(),
        rss_after_parse_mb = rss_after_parse,
        rss_after_fit_mb = rss_after_fit,
        rss_after_store_mb = rss_mb(),
        "fit phase timings"
    );
    Ok(json_response(
        StatusCode::CREATED,
        result,
        Some(format!("/v1/fits/{fit_id}")),
    ))
}

/// A field of /proc/self/status in kB (`VmHWM:`, `VmRSS:`) as MB, to 0.1; `None` where
/// there is no such file (not Linux).
fn proc_status_mb(field: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some((kb / 1024.0 * 10.0).round() / 10.0)
}

/// The process's peak resident set size so far (`VmHWM`), MB. For the fit's phase log: the
/// peak is the whole process's (other requests' included), and it only grows.
fn peak_rss_mb() -> Option<f64> {
    proc_status_mb("VmHWM:")
}

/// The process's resident set size now (`VmRSS`), MB.
fn rss_mb() -> Option<f64> {
    proc_status_mb("VmRSS:")
}

/// The server's memory per byte of a JSON fit body, at its peak: the highest peak RSS of
/// eight 120 MB JSON fits run one after another, less the idle server's, over the body's size
/// (1.9; the first fit alone 1.45: the heap keeps some of each fit's memory after it;
/// docs/performance.md "Tenth stop").
const JSON_FIT_MEMORY_PER_BODY_BYTE: f64 = 2.0;
/// The same for a multipart CSV body, whose rows are about half as long as JSON ones for the
/// same parsed columns: 3.1 for the 1,000,001-row (77 MB) fit (docs/performance.md "Tenth
/// stop").
const CSV_FIT_MEMORY_PER_BODY_BYTE: f64 = 3.0;

/// A fit's admission: its place under `--max-concurrent-fits` and its estimate's share of
/// `--fit-memory-budget`. Dropped when the request ends, whatever its outcome: the memory the
/// fit freed is first given back to the system ([`release_free_memory`]), then the permits,
/// so the next fit starts from a trimmed heap rather than beside the last one's free blocks.
struct FitAdmission {
    permits: Option<(
        tokio::sync::OwnedSemaphorePermit,
        Option<tokio::sync::OwnedSemaphorePermit>,
    )>,
}

impl FitAdmission {
    /// Admit a fit of a body of `body_bytes` (declared, or the limit when none was), or say
    /// why not: the count cap, then the memory budget, both before the body is read.
    fn admit(state: &AppState, body_bytes: u64, multipart: bool) -> Result<Self, ApiError> {
        let count = state
            .fits
            .clone()
            .try_acquire_owned()
            .map_err(|_| ApiError::FitsBusy(state.config.max_concurrent_fits))?;
        let memory = match &state.fit_memory {
            None => None,
            Some(budget) => {
                let total =
                    crate::service::state::fit_memory_permits(state.config.fit_memory_budget);
                let per_byte = if multipart {
                    CSV_FIT_MEMORY_PER_BODY_BYTE
                } else {
                    JSON_FIT_MEMORY_PER_BODY_BYTE
                };
                let estimate_kib = (body_bytes as f64 * per_byte / 1024.0).ceil();
                // At most the whole budget: a fit estimated over it runs alone.
                let wanted = (estimate_kib as usize).clamp(1, total);
                let permits = u32::try_from(wanted).unwrap_or(u32::MAX);
                match budget.clone().try_acquire_many_owned(permits) {
                    Ok(p) => Some(p),
                    Err(_) => {
                        let running = total.saturating_sub(budget.available_permits());
                        return Err(ApiError::FitMemoryBusy {
                            running_mib: (running as u64).div_ceil(1024),
                            estimate_mib: (estimate_kib as u64).div_ceil(1024),
                            budget_mib: (total as u64) / 1024,
                        });
                    }
                }
            }
        };
        Ok(Self {
            permits: Some((count, memory)),
        })
    }
}

impl FitAdmission {
    /// Give the fit's memory back, then release the permits, and wait for both: the fit's
    /// answer follows. (Dropped instead, when the client went away mid-fit, the same is
    /// done without anyone waiting.)
    async fn release(mut self) {
        if let Some(permits) = self.permits.take() {
            let _ = tokio::task::spawn_blocking(move || trim_then_release(permits)).await;
        }
    }
}

/// The heap trimmed (milliseconds: it walks the whole heap), then `permits` released.
fn trim_then_release<P>(permits: P) {
    let before = rss_mb();
    let started = std::time::Instant::now();
    release_free_memory();
    tracing::info!(
        trim_ms = started.elapsed().as_secs_f64() * 1e3,
        rss_before_mb = before,
        rss_after_mb = rss_mb(),
        "fit memory given back"
    );
    drop(permits);
}

impl Drop for FitAdmission {
    fn drop(&mut self) {
        let Some(permits) = self.permits.take() else {
            return;
        };
        // On the blocking pool; outside a runtime (shutting down) simply released.
        if let Ok(runtime) = tokio::runtime::Handle::try_current() {
            runtime.spawn_blocking(move || trim_then_release(permits));
        }
    }
}

/// Give the heap's free memory back to the system: glibc's `malloc_trim(0)`, which trims
/// every arena and returns the free pages inside them. A fit frees hundreds of MB in blocks
/// below glibc's mmap threshold, which each thread's arena otherwise keeps for later, so
/// the peaks of successive fits on other threads would add up. A no-op on other platforms.
fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `malloc_trim` takes no pointer and only returns the allocator's own free
    // memory; it is thread-safe (each arena is locked while it is trimmed).
    unsafe {
        libc::malloc_trim(0);
    }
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
    let rows = store::list_fits(pool, &id).await.map_err(ApiError::from)?;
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
        .map_err(ApiError::from)?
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
        .map_err(ApiError::from)?
        .ok_or_else(|| ApiError::NotFound(format!("no fit {id}")))?;
    let series: Vec<SteeringSeries> = serde_json::from_slice(&bytes)
        .context("stored series do not parse")
        .map_err(ApiError::Internal)?;
    let svg = crate::report::fit::fit_steering_svg(&format!("fit {id}"), &series);
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// The current parameters of the profiles named in a scenario spec (or an array of specs)
/// at `/driver/profile`, for [`ScenarioSpec::resolve_with`]; unknown ids are absent (the
/// resolution then reports them at `/driver/profile`).
pub async fn resolve_driver_profiles(
    pool: &Pool,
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
pub async fn snapshot_driver(pool: &Pool, id: &str) -> Result<DriverParameters, ApiError> {
    match store::get_driver(pool, id).await.map_err(ApiError::from)? {
        Some(d) => Ok(d.parameters.unwrap_or_else(DriverParameters::ideal)),
        None => Err(ApiError::field(
            "/driver_id",
            format!("unknown driver profile {id:?}"),
        )),
    }
}
