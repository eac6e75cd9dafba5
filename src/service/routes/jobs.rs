//! `/v1/jobs`: scenario batch jobs, submitted, watched, read back, cancelled, deleted.

use super::rfc3339;
use std::collections::{BTreeSet, HashMap};
use std::convert::Infallible;
use std::io::Read;
use std::time::Duration;

use anyhow::Context;
use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures::Stream;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sha2::{Digest, Sha256};
use utoipa::ToSchema;
use uuid::Uuid;

use crate::model::scenario::{RunResult, Summary};
use crate::model::types::DriverParameters;
use crate::report;
use crate::service::error::{ApiError, ApiResult, FieldError, Problem};
use crate::service::extract::{Format, JsonBody, Path, Query};
use crate::service::jobs::plan::{self, Plan, SubmitJobRequest};
use crate::service::jobs::queue::{JobRecord, NewJob, RunRecord, Status, Submitted};
use crate::service::jobs::{Jobs, runner};
use crate::service::paging::{JobToken, PageToken, Paging, RunToken};
use crate::service::state::AppState;
use crate::service::store::evaluations::now_ms;

pub use crate::service::error::RETRY_AFTER_SECONDS;
/// Longest accepted `Idempotency-Key`.
pub const MAX_IDEMPOTENCY_KEY: usize = 255;
/// Bodies with more scenarios than this are planned on the blocking pool.
const INLINE_PLAN_LIMIT: usize = 32;
/// How often an event stream looks at its job.
const EVENT_POLL: Duration = Duration::from_millis(200);

/// A job's progress: runs finished out of `total`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Progress {
    /// Runs that succeeded.
    pub completed: u64,
    /// Runs that failed.
    pub failed: u64,
    /// Runs dropped by a cancel before they started.
    pub cancelled: u64,
    /// Runs in the job (a max-speed scan is one run).
    pub total: u64,
}

/// A job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobDto {
    /// The job's id.
    pub id: String,
    /// Its state.
    pub status: Status,
    /// Runs finished.
    pub progress: Progress,
    /// When it was submitted (RFC 3339).
    pub created_at: String,
    /// When its first run started.
    pub started_at: Option<String>,
    /// When its last run ended; for a cancelled job, when the runs that were in flight at
    /// the cancel ended (null until then).
    pub finished_at: Option<String>,
    /// The first run error of a failed job.
    pub error: Option<String>,
}

impl From<&JobRecord> for JobDto {
    fn from(j: &JobRecord) -> Self {
        Self {
            id: j.id.to_string(),
            status: j.status,
            progress: Progress {
                completed: j.completed,
                failed: j.failed,
                cancelled: j.cancelled,
                total: j.total,
            },
            created_at: rfc3339(j.created_at_ms),
            started_at: j.started_at_ms.map(rfc3339),
            finished_at: j.finished_at_ms.map(rfc3339),
            error: j.error.clone(),
        }
    }
}

/// A page of jobs, newest first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobPage {
    /// The jobs.
    pub items: Vec<JobDto>,
    /// Token of the next page; absent on the last.
    pub next_page_token: Option<String>,
}

/// One run of a job.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RunItem {
    /// Index in the job.
    pub index: u32,
    /// `scenario` or `max_speed`.
    pub kind: String,
    /// Its state.
    pub status: Status,
    /// The flat spec it runs (a scan's at its lowest speed).
    #[schema(value_type = Object)]
    pub scenario: Value,
    /// The grid assignments that made it.
    #[schema(value_type = Object)]
    pub vary: Map<String, Value>,
    /// The summary of the CLI (summary.json) once succeeded; for a scan, that of the traced
    /// speed with `max_speed_kmh`, `first_collision_kmh`, `windows_kmh` added.
    #[schema(value_type = Option<Object>)]
    pub summary: Option<Value>,
    /// The error of a failed run.
    pub error: Option<String>,
}

/// A page of runs, by index.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RunPage {
    /// The runs.
    pub items: Vec<RunItem>,
    /// Token of the next page; absent on the last.
    pub next_page_token: Option<String>,
}

/// The answer of `validate_only`: the specs as they would run.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Validated {
    /// Always true (an invalid body is a 422).
    pub valid: bool,
    /// Runs the job would have.
    pub runs: usize,
    /// Simulations the job would run (a scan counts each of its speeds).
    pub simulations: usize,
    /// Each run's scenario with every default filled (a scan's at its lowest speed);
    /// absent with `view=summary`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Object>>)]
    pub specs: Option<Vec<Value>>,
}

fn parse_id(id: &str) -> ApiResult<Uuid> {
    // An id that is not a UUID cannot name a job.
    Uuid::parse_str(id).map_err(|_| ApiError::NotFound(format!("no job {id:?}")))
}

fn no_job(id: Uuid) -> ApiError {
    ApiError::NotFound(format!("no job {id}"))
}

/// Query of `POST /v1/jobs`.
#[derive(Debug, Deserialize)]
pub struct SubmitQuery {
    validate_only: Option<String>,
    view: Option<String>,
}

fn idempotency_key(headers: &HeaderMap) -> ApiResult<Option<String>> {
    let Some(value) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let key = value
        .to_str()
        .ok()
        .map(str::trim)
        .filter(|k| !k.is_empty() && k.len() <= MAX_IDEMPOTENCY_KEY)
        .ok_or_else(|| {
            ApiError::field(
                "/Idempotency-Key",
                format!("must be 1 to {MAX_IDEMPOTENCY_KEY} visible ASCII characters"),
            )
        })?;
    Ok(Some(key.to_owned()))
}

/// The profiles named in the body, then the plan on the blocking pool (big bodies: a
/// thousand specs take milliseconds to resolve, which must not stall the runtime).
async fn plan_request(jobs: &Jobs, request: SubmitJobRequest) -> ApiResult<Plan> {
    let profiles = lookup_profiles(jobs, &plan::profile_ids(&request)).await?;
    let limits = jobs.limits;
    tokio::task::spawn_blocking(move || {
        let lookup = |id: &str| profiles.get(id).copied();
        plan::plan(&request, &lookup, &limits)
    })
    .await
    .context("the planning task failed")
    .map_err(ApiError::Internal)?
    .map_err(ApiError::Validation)
}

/// Submit a job: scenarios, a sweep, max-speed scans.
///
/// Every spec is validated first; a bad one is a 422 naming the field by its JSON pointer
/// in the body (`/scenarios/3/obstacles/0/length`) and nothing is queued. With
/// `validate_only=true` the resolved specs are returned and nothing is queued. The same
/// `Idempotency-Key` with the same body returns the same job.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    request_body = SubmitJobRequest,
    params(
        ("validate_only" = Option<bool>, Query, description = "Validate and resolve only"),
        ("view" = Option<String>, Query, description = "With validate_only: `full` (default) \
            answers every resolved spec, `summary` only the counts (for large batches)"),
        ("Idempotency-Key" = Option<String>, Header, description = "Replays return the same job"),
    ),
    responses(
        (status = 202, description = "Queued (or the job of this Idempotency-Key)", body = JobDto,
            headers(("location" = String, description = "The job"))),
        (status = 200, description = "validate_only: the resolved specs", body = Validated),
        (status = 400, description = "The body is not JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid specs or limits, with JSON pointers; the \
            Idempotency-Key was used with another body; or an invalid query parameter",
            body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many queued runs", body = Problem,
            content_type = "application/problem+json",
            headers(("retry-after" = u64, description = "Seconds"))),
    ))]
pub async fn submit(
    State(state): State<AppState>,
    Query(query): Query<SubmitQuery>,
    headers: HeaderMap,
    body: JsonBody<SubmitJobRequest>,
) -> ApiResult<Response> {
    let validate_only = match query.validate_only.as_deref() {
        None | Some("false") => false,
        Some("true") => true,
        Some(_) => {
            return Err(ApiError::field("/validate_only", "must be true or false"));
        }
    };
    let summary = match query.view.as_deref() {
        None | Some("full") => false,
        Some("summary") => true,
        Some(_) => return Err(ApiError::field("/view", "must be full or summary")),
    };
    let key = idempotency_key(&headers)?;
    // The canonical body (keys sorted, whitespace dropped) decides "the same body".
    let canonical: Value = serde_json::from_slice(&body.raw)
        .context("a parsed body is JSON")
        .map_err(ApiError::Internal)?;
    let request_hash: [u8; 32] = Sha256::digest(canonical.to_string().as_bytes()).into();
    let jobs = &state.jobs;

    let small = body.value.scenarios.len() <= INLINE_PLAN_LIMIT
        && body.value.sweep.is_none()
        && body.value.max_speed.is_none();
    let planned = if small {
        let ids = plan::profile_ids(&body.value);
        let profiles = lookup_profiles(jobs, &ids).await?;
        let lookup = |id: &str| profiles.get(id).copied();
        plan::plan(&body.value, &lookup, &jobs.limits).map_err(ApiError::Validation)?
    } else {
        plan_request(jobs, body.value).await?
    };

    if validate_only {
        let specs = if summary {
            None
        } else {
            Some(
                planned
                    .resolved
                    .iter()
                    .map(serde_json::to_value)
                    .collect::<Result<Vec<_>, _>>()
                    .context("serializing resolved specs")
                    .map_err(ApiError::Internal)?,
            )
        };
        return Ok(Json(Validated {
            valid: true,
            runs: planned.runs.len(),
            simulations: planned.runs.iter().map(|r| r.speeds().len().max(1)).sum(),
            specs,
        })
        .into_response());
    }

    let adding = planned.runs.len() as u64;
    let bound = jobs.config.max_queued_runs;
    if adding > bound {
        // However empty the queue, this job never fits: not a 429 to retry.
        return Err(ApiError::field(
            "",
            format!(
                "the job has {adding} runs and the queue holds at most {bound} \
                 (--max-queued-runs): split it into jobs of at most {bound} runs"
            ),
        ));
    }
    let job = NewJob {
        id: Uuid::new_v4(),
        idempotency_key: key.clone(),
        request_hash,
        runs: planned.runs,
        created_at_ms: now_ms(),
    };
    let submitted = jobs.queue.submit(job, jobs.config.max_queued_runs).await;
    match &submitted {
        Ok(_) => state.metrics.record_write(Ok(())),
        Err(e) => state.metrics.record_write(Err(&e.to_string())),
    }
    let record = match submitted? {
        Submitted::Created(record) => {
            jobs.wake.notify_waiters();
            record
        }
        Submitted::Existing(record) => record,
        Submitted::KeyReused => {
            return Err(ApiError::IdempotencyKeyReused(key.unwrap_or_default()));
        }
        Submitted::Full { queued, bound } => {
            return Err(ApiError::QueueFull {
                queued,
                bound,
                adding,
            });
        }
    };
    let mut response = (StatusCode::ACCEPTED, Json(JobDto::from(&record))).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/v1/jobs/{}", record.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

async fn lookup_profiles(
    jobs: &Jobs,
    ids: &[String],
) -> ApiResult<HashMap<String, DriverParameters>> {
    if ids.is_empty() {
        return Ok(HashMap::new());
    }
    jobs.profiles
        .lookup(ids)
        .await
        .context("looking up driver profiles")
        .map_err(ApiError::Internal)
}

/// Read a job: status, progress, times, error.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The job", body = JobDto),
        (status = 404, description = "No such job", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Json<JobDto>> {
    let id = parse_id(&id)?;
    let job = state.jobs.queue.get(id).await?.ok_or_else(|| no_job(id))?;
    Ok(Json(JobDto::from(&job)))
}

/// Query of `GET /v1/jobs`.
#[derive(Debug, Deserialize)]
pub struct ListQuery {
    page_size: Option<String>,
    page_token: Option<String>,
    status: Option<String>,
}

/// List jobs, newest first, optionally of one status.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs",
    params(
        ("page_size" = Option<u32>, Query, description = "1 to 1000, default 50"),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
        ("status" = Option<Status>, Query, description = "Only jobs in this state"),
    ),
    responses(
        (status = 200, description = "One page", body = JobPage),
        (status = 422, description = "Invalid query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_jobs(
    State(state): State<AppState>,
    Query(query): Query<ListQuery>,
) -> ApiResult<Json<JobPage>> {
    let mut errors = Vec::new();
    let paging = Paging::<JobToken>::parse(
        query.page_size.as_deref(),
        query.page_token.as_deref(),
        &mut errors,
    );
    let status = match query.status.as_deref() {
        None => None,
        Some(s) => {
            let status = Status::parse(s);
            if status.is_none() {
                errors.push(FieldError::new(
                    "/status",
                    "must be queued, running, succeeded, failed or cancelled",
                ));
            }
            status
        }
    };
    ApiError::check(errors)?;
    let after = paging.after.map(|t| t.0);
    let mut rows = state.jobs.queue.list(status, after, paging.fetch()).await?;
    let next_page_token = paging.finish(&mut rows, |j| JobToken(j.cursor));
    Ok(Json(JobPage {
        items: rows.iter().map(JobDto::from).collect(),
        next_page_token,
    }))
}

/// Query of `GET /v1/jobs/{id}/runs`.
#[derive(Debug, Deserialize)]
pub struct RunsQuery {
    page_size: Option<String>,
    page_token: Option<String>,
    format: Option<String>,
}

fn run_item(run: RunRecord) -> ApiResult<RunItem> {
    let summary = run
        .summary
        .as_deref()
        .map(serde_json::from_str::<Value>)
        .transpose()
        .context("a stored summary is not JSON")
        .map_err(ApiError::Internal)?;
    Ok(RunItem {
        index: run.index,
        kind: run.work.kind().to_owned(),
        status: run.status,
        scenario: run.work.spec().clone(),
        vary: run.work.vary().clone(),
        summary,
        error: run.error,
    })
}

/// List a job's runs by index with their summaries; `format=csv` gives the whole job as
/// one table (one row per run, the page parameters ignored).
#[utoipa::path(get, path = "/v1/jobs/{id}/runs", tag = "jobs",
    params(
        ("id" = String, Path, description = "The job's id"),
        ("page_size" = Option<u32>, Query, description = "1 to 1000, default 50"),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
        ("format" = Option<String>, Query, description = "`json` (default) or `csv`"),
    ),
    responses(
        (status = 200, description = "One page, or the whole job as CSV", content(
            (RunPage = "application/json"),
            (String = "text/csv"),
        )),
        (status = 404, description = "No such job", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path or query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_runs(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(query): Query<RunsQuery>,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let mut errors = Vec::new();
    let paging = Paging::<RunToken>::parse(
        query.page_size.as_deref(),
        query.page_token.as_deref(),
        &mut errors,
    );
    let format = Format::parse(query.format.as_deref(), &mut errors);
    ApiError::check(errors)?;
    let queue = &state.jobs.queue;
    if format == Format::Csv {
        let mut runs = Vec::new();
        let mut after = None;
        loop {
            let page = queue
                .runs(id, after, RunToken::MAX_SIZE)
                .await?
                .ok_or_else(|| no_job(id))?;
            let done = page.len() < RunToken::MAX_SIZE as usize;
            after = page.last().map(|r| r.index);
            runs.extend(page);
            if done {
                break;
            }
        }
        let body = runs_csv(runs)?;
        return Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response());
    }
    let mut rows = queue
        .runs(id, paging.after.map(|t| t.0), paging.fetch())
        .await?
        .ok_or_else(|| no_job(id))?;
    let next_page_token = paging.finish(&mut rows, |r| RunToken(r.index));
    let items = rows.into_iter().map(run_item).collect::<ApiResult<_>>()?;
    Ok(Json(RunPage {
        items,
        next_page_token,
    })
    .into_response())
}

/// The summary columns of the job table, after `index`, `kind`, `status`, `name` and the
/// varied fields.
pub const RUN_CSV_COLUMNS: [&str; 14] = [
    "collided",
    "collision_time",
    "collision_object",
    "min_clearance",
    "max_task_difficulty",
    "max_steering_wheel_angle",
    "max_steering_wheel_rate",
    "max_lateral_acceleration",
    "max_slip_angle",
    "final_time",
    "max_speed_kmh",
    "first_collision_kmh",
    "windows_kmh",
    "error",
];

fn cell(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
    }
}

fn runs_csv(runs: Vec<RunRecord>) -> ApiResult<Vec<u8>> {
    let keys: BTreeSet<String> = runs
        .iter()
        .flat_map(|r| r.work.vary().keys().cloned())
        .collect();
    let fail = |e: csv::Error| ApiError::Internal(anyhow::Error::new(e).context("CSV writing"));
    let mut out = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["index", "kind", "status", "name"]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    header.extend(keys.iter().cloned());
    header.extend(RUN_CSV_COLUMNS.iter().map(|s| (*s).to_owned()));
    out.write_record(&header).map_err(fail)?;
    for run in runs {
        let summary: Value = match run.summary.as_deref() {
            Some(s) => serde_json::from_str(s)
                .context("a stored summary is not JSON")
                .map_err(ApiError::Internal)?,
            None => Value::Null,
        };
        let name = summary
            .pointer("/scenario/name")
            .and_then(Value::as_str)
            .map(str::to_owned)
            .or_else(|| {
                run.work
                    .spec()
                    .get("builtin")
                    .and_then(Value::as_str)
                    .map(str::to_owned)
            })
            .unwrap_or_else(|| "custom".to_owned());
        let mut record = vec![
            run.index.to_string(),
            run.work.kind().to_owned(),
            run.status.as_str().to_owned(),
            name,
        ];
        for key in &keys {
            record.push(cell(run.work.vary().get(key)));
        }
        let min_clearance = summary
            .get("min_clearance")
            .and_then(Value::as_object)
            .and_then(|m| m.values().filter_map(Value::as_f64).reduce(f64::min));
        let windows = summary
            .get("windows_kmh")
            .and_then(Value::as_array)
            .map(|ws| {
                ws.iter()
                    .filter_map(|w| Some(format!("{}-{}", w.get(0)?, w.get(1)?)))
                    .collect::<Vec<_>>()
                    .join(";")
            });
        let field = |name: &str| cell(summary.get(name));
        record.extend([
            field("collided"),
            cell(summary.pointer("/collision/time")),
            cell(summary.pointer("/collision/object")),
            min_clearance.map(|v| v.to_string()).unwrap_or_default(),
            field("max_task_difficulty"),
            field("max_steering_wheel_angle"),
            field("max_steering_wheel_rate"),
            field("max_lateral_acceleration"),
            field("max_slip_angle"),
            field("final_time"),
            field("max_speed_kmh"),
            field("first_collision_kmh"),
            windows.unwrap_or_default(),
            run.error.unwrap_or_default(),
        ]);
        out.write_record(&record).map_err(fail)?;
    }
    out.into_inner()
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("CSV writing failed: {e}")))
}

/// Query of the trace endpoint.
#[derive(Debug, Deserialize)]
pub struct TraceQuery {
    format: Option<String>,
}

/// The stored trace of a succeeded run, or why there is none.
async fn stored_trace(
    state: &AppState,
    id: &str,
    index: &str,
) -> ApiResult<crate::service::jobs::queue::StoredTrace> {
    let id = parse_id(id)?;
    let no_run = || ApiError::NotFound(format!("job {id} has no run {index:?}"));
    let index: u32 = index.parse().map_err(|_| no_run())?;
    let queue = &state.jobs.queue;
    if let Some(trace) = queue.trace(id, index).await? {
        return Ok(trace);
    }
    match queue.run_status(id, index).await? {
        None if queue.get(id).await?.is_none() => Err(no_job(id)),
        None => Err(no_run()),
        Some(status) => Err(ApiError::NotReady(format!(
            "run {index} of job {id} is {}: no trace",
            status.as_str()
        ))),
    }
}

/// A run's trace: the CLI's trace.csv columns, `t` first; JSON `{columns, data}` (one
/// array per column) by default, `format=csv` streamed.
#[utoipa::path(get, path = "/v1/jobs/{id}/runs/{index}/trace", tag = "jobs",
    params(
        ("id" = String, Path, description = "The job's id"),
        ("index" = u32, Path, description = "The run's index"),
        ("format" = Option<String>, Query, description = "`json` (default) or `csv`"),
    ),
    responses(
        (status = 200, description = "The trace", content(
            (Object = "application/json"),
            (String = "text/csv"),
        )),
        (status = 404, description = "No such job or run", body = Problem,
            content_type = "application/problem+json"),
        (status = 409, description = "The run has not succeeded", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path or query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_trace(
    State(state): State<AppState>,
    Path((id, index)): Path<(String, String)>,
    Query(query): Query<TraceQuery>,
) -> ApiResult<Response> {
    let mut errors = Vec::new();
    let format = Format::parse(query.format.as_deref(), &mut errors);
    ApiError::check(errors)?;
    let stored = stored_trace(&state, &id, &index).await?;
    if format == Format::Csv {
        return Ok((
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            Body::from_stream(inflate_stream(stored.trace_gz)),
        )
            .into_response());
    }
    let json = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, String> {
        let text = runner::decode_trace_csv(&stored.trace_gz)?;
        let trace = runner::parse_trace_csv(&text)?;
        serde_json::to_vec(&trace).map_err(|e| e.to_string())
    })
    .await
    .context("the trace task failed")
    .map_err(ApiError::Internal)?
    .map_err(|e| ApiError::Internal(anyhow::anyhow!(e)))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], json).into_response())
}

/// Inflate `gz` on the blocking pool in 64 KiB chunks, as a body stream.
fn inflate_stream(gz: Vec<u8>) -> impl Stream<Item = Result<Bytes, std::io::Error>> {
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Bytes, std::io::Error>>(4);
    tokio::task::spawn_blocking(move || {
        let mut decoder = flate2::read::GzDecoder::new(gz.as_slice());
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            match decoder.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    if tx
                        .blocking_send(Ok(Bytes::copy_from_slice(&buf[..n])))
                        .is_err()
                    {
                        break; // The client went away.
                    }
                }
                Err(e) => {
                    let _ = tx.blocking_send(Err(e));
                    break;
                }
            }
        }
    });
    tokio_stream::wrappers::ReceiverStream::new(rx)
}

/// A run's plot: `trajectory.svg`, `steering.svg` or `task_difficulty.svg`.
#[utoipa::path(get, path = "/v1/jobs/{id}/runs/{index}/plots/{plot}", tag = "jobs",
    params(
        ("id" = String, Path, description = "The job's id"),
        ("index" = u32, Path, description = "The run's index"),
        ("plot" = String, Path, description = "`trajectory.svg`, `steering.svg` or `task_difficulty.svg`"),
    ),
    responses(
        (status = 200, description = "The plot", content((String = "image/svg+xml"))),
        (status = 404, description = "No such job, run or plot", body = Problem,
            content_type = "application/problem+json"),
        (status = 409, description = "The run has not succeeded", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_plot(
    State(state): State<AppState>,
    Path((id, index, plot)): Path<(String, String, String)>,
) -> ApiResult<Response> {
    let render: fn(&RunResult) -> String = match plot.as_str() {
        "trajectory.svg" => report::trajectory_svg,
        "steering.svg" => report::steering_svg,
        "task_difficulty.svg" => report::task_difficulty_svg,
        _ => {
            return Err(ApiError::NotFound(format!(
                "no plot {plot:?}: trajectory.svg, steering.svg or task_difficulty.svg"
            )));
        }
    };
    let stored = stored_trace(&state, &id, &index).await?;
    let svg = tokio::task::spawn_blocking(move || -> Result<String, String> {
        let summary: Summary =
            serde_json::from_str(&stored.summary).map_err(|e| format!("a stored summary: {e}"))?;
        let trace = runner::parse_trace_csv(&runner::decode_trace_csv(&stored.trace_gz)?)?;
        Ok(render(&RunResult { summary, trace }))
    })
    .await
    .context("the plot task failed")
    .map_err(ApiError::Internal)?
    .map_err(|e| ApiError::Internal(anyhow::anyhow!(e)))?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// Cancel a job: its runs not yet started are dropped (`cancelled`); runs in flight finish
/// and are kept, as are finished ones, and count in `completed` or `failed`.
///
/// The job becomes `cancelled` when at least one run was dropped; its `finished_at` is set
/// once the runs in flight have ended. A job whose runs have all started is left running
/// and ends `succeeded` or `failed` as they do, so a job's status never contradicts its
/// runs. Cancelling a finished job changes nothing.
#[utoipa::path(post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The job after cancelling", body = JobDto),
        (status = 404, description = "No such job", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn cancel_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Json<JobDto>> {
    let id = parse_id(&id)?;
    let job = state
        .jobs
        .queue
        .cancel(id)
        .await?
        .ok_or_else(|| no_job(id))?;
    Ok(Json(JobDto::from(&job)))
}

/// Delete a job and everything stored for it (runs in flight are dropped).
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "No such job", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn delete_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    let id = parse_id(&id)?;
    if state.jobs.queue.delete(id).await? {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(no_job(id))
    }
}

fn job_event(kind: &str, id: u64, job: &JobRecord) -> Event {
    let data = serde_json::to_string(&JobDto::from(job)).unwrap_or_default();
    Event::default().event(kind).id(id.to_string()).data(data)
}

/// One Server-Sent Event of `GET /v1/jobs/{id}/events`, as an event-stream reader parses it
/// (OpenAPI 3.1 reads a `text/event-stream` schema as the schema of each event). A schema
/// only: [`job_event`] writes the events.
#[derive(ToSchema)]
#[allow(dead_code)] // never built: it documents the events
pub struct JobEvent {
    /// `progress` while the job runs, `done` once it has ended.
    #[schema(pattern = "^(progress|done)$")]
    event: String,
    /// Runs finished (progress), or the total plus one (done); `Last-Event-ID` resumes after it.
    #[schema(pattern = "^[0-9]+$")]
    id: String,
    /// The job (a `JobDto`) as JSON text.
    data: String,
}

/// Server-Sent Events of a job: `progress` events (id: runs finished) while it runs, then
/// one `done` event (id: total + 1) with the final status, and the stream ends. Data: the
/// job. `Last-Event-ID` resumes after that event.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(
        ("id" = String, Path, description = "The job's id"),
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event"),
    ),
    responses(
        (status = 200, description = "The event stream", content((JobEvent = "text/event-stream"))),
        (status = 404, description = "No such job", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn job_events(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let id = parse_id(&id)?;
    let queue = state.jobs.queue.clone();
    let first = queue.get(id).await?.ok_or_else(|| no_job(id))?;
    let resume: Option<u64> = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|s| s.trim().parse().ok());
    let stream = async_stream::stream! {
        let mut sent = resume;
        let mut job = first;
        loop {
            let finished = job.completed + job.failed;
            if sent.is_none_or(|s| s < finished) {
                yield Ok(job_event("progress", finished, &job));
                sent = Some(finished);
            }
            // A cancelled job is done once its runs in flight have ended.
            if job.status.is_final() && job.finished_at_ms.is_some() {
                let last = job.total + 1;
                if sent.is_none_or(|s| s < last) {
                    yield Ok(job_event("done", last, &job));
                }
                break;
            }
            tokio::time::sleep(EVENT_POLL).await;
            match queue.get(id).await {
                Ok(Some(next)) => job = next,
                // Deleted meanwhile, or the database is gone: end the stream.
                Ok(None) => break,
                Err(error) => {
                    tracing::warn!(%error, job = %id, "event stream cannot read its job");
                    break;
                }
            }
        }
    };
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
