//! `POST /v1/snapshots/assess`: intervention advice on one snapshot (the paper's §5
//! switching function, [`crate::model::assess`]), and the stored assessments: one by id,
//! its plot, a session's in time order.
//!
//! An assessment is a few closed-loop predictions (milliseconds of CPU): it runs on the
//! blocking pool, never on the runtime's workers. A stored one is committed before the
//! response, in its own table (migration 0009), by a plain `INSERT` on the read pool: the
//! evaluations' group-commit writer is not in its way.

use std::time::{Duration, Instant};

use anyhow::Context;
use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Request, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use uuid::Uuid;

use super::rfc3339;
use crate::model::assess::{self, AssessmentInput};
use crate::report;
use crate::service::assess_dto::{
    AssessRequest, AssessResponse, AssessmentPage, PlantDto, StoredAssessment, ValidAssessment,
};
use crate::service::dto::{DriverDto, EvaluateRequest};
use crate::service::error::{ApiError, FieldError, Problem};
use crate::service::extract::{JsonOr, Path, Query};
use crate::service::osi;
use crate::service::paging::Paging;
use crate::service::state::AppState;
use crate::service::store::assessments::{self as store, AssessmentRow, NewAssessment};
use crate::service::store::evaluations::{compress, now_ms};
use crate::service::store::{Cursor, StoreError};

fn model_errors(errors: Vec<crate::model::scenario::FieldError>) -> ApiError {
    ApiError::Validation(
        errors
            .into_iter()
            .map(|e| FieldError::new(e.pointer, e.message))
            .collect(),
    )
}

/// Where a thread pool runs the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pool {
    /// tokio's blocking pool, at normal priority (a request waits for its answer).
    Blocking,
    /// The low-priority simulation pool of the jobs (a stream's assessments, so that other
    /// streams' plain replies go first).
    Simulation,
}

/// How long an assessment waited for a thread of its pool, and computed on it.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ModelTiming {
    /// From the hand-off to the pool to the start of the computation.
    pub waited: Duration,
    /// The computation.
    pub computed: Duration,
}

/// Assess `input` on `pool`.
pub(crate) async fn run_model(
    input: AssessmentInput,
    pool: Pool,
) -> Result<(AssessmentInput, assess::Assessment, ModelTiming), ApiError> {
    let handed = Instant::now();
    let work = move || {
        let started = Instant::now();
        let result = assess::assess(&input);
        let timing = ModelTiming {
            waited: started.saturating_duration_since(handed),
            computed: started.elapsed(),
        };
        (input, result, timing)
    };
    let (input, result, timing) = match pool {
        Pool::Blocking => tokio::task::spawn_blocking(work)
            .await
            .context("the assessment task failed")
            .map_err(ApiError::Internal)?,
        Pool::Simulation => {
            let (tx, rx) = tokio::sync::oneshot::channel();
            crate::service::jobs::worker::simulation_pool().spawn(move || {
                // The receiver may be gone (the stream closed); nothing to tell then.
                let _ = tx.send(work());
            });
            rx.await
                .context("the assessment task was dropped")
                .map_err(ApiError::Internal)?
        }
    };
    let assessment = result.map_err(model_errors)?;
    Ok((input, assessment, timing))
}

/// One of the `--max-pending-assessments` permits of the request path, or 503
/// `assessments-busy` at once when all are taken.
fn admit(state: &AppState) -> Result<tokio::sync::OwnedSemaphorePermit, ApiError> {
    state
        .assessments
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError::AssessmentsBusy(state.config.max_pending_assessments))
}

/// An assessment answered: its id when stored, the response JSON, and where its time went.
#[derive(Debug)]
pub(crate) struct Assessed {
    /// The stored assessment's id.
    pub id: Option<Uuid>,
    /// The response JSON.
    pub body: Vec<u8>,
    /// The phases of [`assess_and_store`].
    pub timing: Timing,
}

/// Where an assessment's time went on the server, reported in the response's
/// `Server-Timing` header (W3C Server Timing): waiting for a thread of the pool, the
/// model, encoding (the response's and the stored row's JSON and their deflate), and
/// storing (the row's commit; 0 when not stored).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Timing {
    /// The model's wait and computation.
    pub model: ModelTiming,
    /// JSON and deflate.
    pub encode: Duration,
    /// The commit of the stored row.
    pub store: Duration,
}

impl Timing {
    /// The `Server-Timing` header's value: `wait`, `model`, `encode` and `store`, in ms.
    pub fn header(&self) -> String {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        format!(
            "wait;dur={:.3}, model;dur={:.3}, encode;dur={:.3}, store;dur={:.3}",
            ms(self.model.waited),
            ms(self.model.computed),
            ms(self.encode),
            ms(self.store)
        )
    }
}

/// Assess `valid` on `pool` and store it with `request` (the JSON it was read from) unless
/// the request said not to; the row has committed when this returns.
pub(crate) async fn assess_and_store(
    state: &AppState,
    valid: ValidAssessment,
    request: &[u8],
    pool: Pool,
) -> Result<Assessed, ApiError> {
    // The request path admits a bounded number at once (a stream waits for its own).
    let _admitted = match pool {
        Pool::Blocking => Some(admit(state)?),
        Pool::Simulation => None,
    };
    let (input, assessment, model) = run_model(valid.input(), pool).await?;
    let encoding = Instant::now();
    let id = valid.valid.store.then(Uuid::now_v7);
    let response = AssessResponse::new(id.map(|id| id.to_string()), &input, &assessment);
    let body = serde_json::to_vec(&response).context("failed to serialize a response")?;
    let mut timing = Timing {
        model,
        ..Timing::default()
    };
    if let Some(id) = id {
        let input = serde_json::to_vec(&input).context("failed to serialize an input")?;
        let row = NewAssessment {
            id,
            session: valid.valid.session.clone(),
            time: valid.valid.time,
            created_at_ms: now_ms(),
            model_version: response.model_version,
            request: compress(request),
            response: compress(&body),
            input: compress(&input),
        };
        let storing = Instant::now();
        timing.encode = storing.saturating_duration_since(encoding);
        store::insert(state.store.pool(), &row)
            .await
            .map_err(|e| match e {
                StoreError::Corrupt(_) => ApiError::Internal(e.into()),
                _ => ApiError::database("the assessment could not be stored", &e),
            })?;
        timing.store = storing.elapsed();
    } else {
        timing.encode = encoding.elapsed();
    }
    Ok(Assessed { id, body, timing })
}

/// The query of an assessment posted as an OSI GroundTruth, whose body carries only the
/// world: the OSI evaluation's parameters (`session`, `driver_id`, `store`,
/// `sample_time`), then what the JSON form's body says beside the snapshot: the
/// `horizon`, the `plant`, and the driver as a preset name (`driver`) with any of its
/// parameters overridden (`sensitivity_gain`, `min_difficulty`,
/// `max_steering_wheel_rate`, `preview_time`), as the JSON form's `driver` object.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OsiAssessQuery {
    /// Groups the assessments of one drive.
    pub session: Option<String>,
    /// A stored driver profile (instead of `driver` and its parameters).
    pub driver_id: Option<String>,
    /// `false` assesses without storing.
    pub store: Option<bool>,
    /// Driver sample time, s.
    pub sample_time: Option<f64>,
    /// Predicted time, s.
    pub horizon: Option<f64>,
    /// The vehicle model.
    pub plant: Option<PlantDto>,
    /// A driver preset: `ideal`, `table4_driver_1` … `table4_driver_3`.
    pub driver: Option<String>,
    /// Overrides the preset's K_sen.
    pub sensitivity_gain: Option<f64>,
    /// Overrides the preset's TD_min, 1/s.
    pub min_difficulty: Option<f64>,
    /// Overrides the preset's steering-wheel rate cap, rad/s.
    pub max_steering_wheel_rate: Option<f64>,
    /// Overrides the preset's preview time, s.
    pub preview_time: Option<f64>,
}

impl OsiAssessQuery {
    /// The driver it names, as the JSON form's `driver` object; `None` when it names none.
    fn driver(&self) -> Option<DriverDto> {
        let named = self.driver.is_some()
            || self.sensitivity_gain.is_some()
            || self.min_difficulty.is_some()
            || self.max_steering_wheel_rate.is_some()
            || self.preview_time.is_some();
        named.then(|| DriverDto {
            preset: self.driver.clone(),
            sensitivity_gain: self.sensitivity_gain,
            min_difficulty: self.min_difficulty,
            max_steering_wheel_rate: self.max_steering_wheel_rate,
            preview_time: self.preview_time,
        })
    }
}

/// The query parameter a pointer into the assessment request names, for the fields an OSI
/// assessment takes from its query (`/driver/preset` is `driver`); `None` for the others.
fn query_pointer(pointer: &str) -> Option<String> {
    match pointer {
        "/driver/preset" | "/driver" => Some("/driver".to_owned()),
        "/horizon" | "/plant" | "/session" | "/sample_time" | "/store" | "/driver_id" => {
            Some(pointer.to_owned())
        }
        p => p.strip_prefix("/driver").map(str::to_owned),
    }
}

/// An assessment body in any accepted encoding: the JSON [`AssessRequest`], or an OSI
/// GroundTruth ([`osi::OSI_PROTOBUF`], [`osi::OSI_JSON`], matched first) with its
/// [`OsiAssessQuery`], mapped to one.
#[derive(Debug)]
pub struct AssessBody {
    /// The request (mapped, for OSI).
    pub request: AssessRequest,
    /// The JSON stored as the request: the body as received, or the mapped request.
    pub stored_request: Bytes,
    /// For OSI: where the objects came from, to name OSI fields in errors.
    pub origins: Option<osi::Origins>,
}

impl FromRequest<AppState> for AssessBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let (encoding, body, query) =
            match JsonOr::<AssessRequest, osi::Encoding, OsiAssessQuery>::from_request(req, state)
                .await?
            {
                JsonOr::Json(body) => {
                    return Ok(Self {
                        request: body.value,
                        stored_request: body.raw,
                        origins: None,
                    });
                }
                JsonOr::Other {
                    encoding,
                    body,
                    query,
                } => (encoding, body, query),
            };
        let mapped = osi::read(
            encoding,
            body,
            &osi::OsiQuery {
                session: query.session.clone(),
                driver_id: query.driver_id.clone(),
                store: query.store,
                sample_time: query.sample_time,
            },
        )?;
        // The GroundTruth carries no driver: the query's, as the JSON form's `driver`.
        let snapshot = EvaluateRequest {
            driver: query.driver(),
            ..mapped.request
        };
        let request = AssessRequest::from_snapshot(snapshot, query.horizon, query.plant);
        let stored_request =
            serde_json::to_vec(&request).context("failed to serialize a mapped request")?;
        Ok(Self {
            request,
            stored_request: stored_request.into(),
            origins: Some(mapped.origins),
        })
    }
}

/// Validate an assessment request and resolve its `driver_id`; the pointers of a request
/// mapped from OSI (`origins`) translated: the snapshot's to OSI fields, the rest to the
/// query parameters they came from.
async fn prepare(
    state: &AppState,
    request: &AssessRequest,
    origins: Option<&osi::Origins>,
) -> Result<ValidAssessment, ApiError> {
    let translate = |errors: Vec<FieldError>| -> Vec<FieldError> {
        let Some(origins) = origins else {
            return errors;
        };
        errors
            .into_iter()
            .map(|e| match query_pointer(&e.pointer) {
                Some(p) => FieldError::new(p, e.detail),
                None => FieldError::new(origins.pointer(&e.pointer), e.detail),
            })
            .collect()
    };
    let mut valid = request
        .validate()
        .map_err(|errors| ApiError::Validation(translate(errors)))?;
    if let Some(driver_id) = &request.driver_id {
        if request.driver.is_some() {
            return Err(ApiError::Validation(translate(vec![FieldError::new(
                "/driver_id",
                "give either `driver` or `driver_id`, not both",
            )])));
        }
        valid.valid.snapshot.driver =
            super::drivers::snapshot_driver(state.store.pool(), driver_id).await?;
    }
    Ok(valid)
}

/// Will this driver avoid a collision, and until when can an assistant wait?
///
/// Predicts `horizon` seconds (default 4, at most 10) forward from the snapshot's state:
/// the ego on the chosen plant (default `single_track`, which the snapshot describes
/// exactly; `fourteen_dof` on request) from its position, yaw, velocity, yaw rate and steering angle with
/// its speed held, the obstacles at constant acceleration and yaw rate, the road edges
/// fixed, the driver (inline, a `preset`, or a stored profile by `driver_id`; default the
/// ideal driver) in the loop every `sample_time`. The answer: `capable` (no collision
/// within the horizon), the first collision and the minimum clearance to each object for
/// this driver and for the ideal driver, the predicted trajectories, and `intervene_by`,
/// the latest takeover time by the ideal driver that still avoids (a coarse scan of
/// takeover times every 0.5 s, then bisection in the last safe bracket). Unless `store` is
/// false, it is committed before the response and read back at `/v1/assessments/{id}`,
/// its plot at `/v1/assessments/{id}/plot.svg`.
///
/// The body is the JSON request, or an ASAM OSI 3.x `osi3.GroundTruth` as protobuf binary
/// (`application/x-protobuf; proto=osi3.GroundTruth`) or in the protobuf JSON mapping
/// (`application/vnd.asam.osi.groundtruth+json`), mapped to the snapshot as
/// `POST /v1/snapshots/evaluate` maps it. An OSI body carries only the world: the query
/// parameters stand for the JSON form's other fields (`session`, `store`, `sample_time`,
/// `horizon`, `plant`; the driver as `driver_id`, or as a preset name `driver` with
/// `sensitivity_gain`, `min_difficulty`, `max_steering_wheel_rate`, `preview_time`
/// overriding its parameters). The stored request of an OSI assessment is the mapped JSON
/// request. Pointers of an OSI body's errors name OSI fields by their .proto names, or the
/// query parameter.
#[utoipa::path(post, path = "/v1/snapshots/assess", tag = "snapshots",
    params(
        ("session" = Option<String>, Query, description = "OSI bodies only: the drive"),
        ("driver_id" = Option<String>, Query, description = "OSI bodies only: a stored driver profile"),
        ("store" = Option<bool>, Query, description = "OSI bodies only: `false` assesses without storing"),
        ("sample_time" = Option<f64>, Query, description = "OSI bodies only: driver sample time, s (default 1/24)"),
        ("horizon" = Option<f64>, Query, description = "OSI bodies only: predicted time, s, within (0, 10] (default 4)"),
        ("plant" = Option<PlantDto>, Query, description = "OSI bodies only: the vehicle model (default `single_track`)"),
        ("driver" = Option<String>, Query, description = "OSI bodies only: a driver preset (`ideal`, `table4_driver_1` … `table4_driver_3`; default `ideal`)"),
        ("sensitivity_gain" = Option<f64>, Query, description = "OSI bodies only: overrides the preset's K_sen"),
        ("min_difficulty" = Option<f64>, Query, description = "OSI bodies only: overrides the preset's TD_min, 1/s"),
        ("max_steering_wheel_rate" = Option<f64>, Query, description = "OSI bodies only: overrides the preset's steering-wheel rate cap, rad/s"),
        ("preview_time" = Option<f64>, Query, description = "OSI bodies only: overrides the preset's preview time, s"),
    ),
    request_body(content(
        (AssessRequest = "application/json"),
        (Vec<u8> = "application/x-protobuf; proto=osi3.GroundTruth"),
        (Object = "application/vnd.asam.osi.groundtruth+json"),
    )),
    responses(
        (status = 200, description = "The assessment", body = AssessResponse,
            headers(("location" = String, description = "The stored assessment, when stored"),
                ("server-timing" = String, description = "Where the time went on the server, ms \
                    (W3C Server Timing): `wait` for a thread, `model`, `encode` (JSON and deflate), \
                    `store` (the commit; 0 when not stored)"))),
        (status = 400, description = "The body is not JSON, or not the protobuf its type names", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over the limit", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "The body is not declared as JSON or OSI", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields (a horizon outside (0, 10] s, an unknown preset, profile or plant among them), with JSON pointers", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "The assessment could not be stored, the request overran \
            --request-timeout, or as many assessments as `--max-pending-assessments` are running \
            or waiting (`assessments-busy`); retry after the given seconds", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn assess(State(state): State<AppState>, body: AssessBody) -> Result<Response, ApiError> {
    let valid = prepare(&state, &body.request, body.origins.as_ref()).await?;
    let done = assess_and_store(&state, valid, &body.stored_request, Pool::Blocking).await?;
    let mut http = ([(header::CONTENT_TYPE, "application/json")], done.body).into_response();
    if let Ok(timing) = HeaderValue::from_str(&done.timing.header()) {
        http.headers_mut().insert("server-timing", timing);
    }
    if let Some(id) = done.id
        && let Ok(location) = HeaderValue::from_str(&format!("/v1/assessments/{id}"))
    {
        http.headers_mut().insert(header::LOCATION, location);
    }
    Ok(http)
}

fn raw(bytes: Vec<u8>) -> Result<Box<serde_json::value::RawValue>, ApiError> {
    let text = String::from_utf8(bytes).context("a stored body is not UTF-8")?;
    serde_json::value::RawValue::from_string(text)
        .context("a stored body is not JSON")
        .map_err(ApiError::Internal)
}

fn stored(row: AssessmentRow) -> Result<StoredAssessment, ApiError> {
    Ok(StoredAssessment {
        id: row.id.to_string(),
        session: row.session,
        time: row.time,
        created_at: rfc3339(row.created_at_ms),
        model_version: row.model_version,
        request: raw(row.request)?,
        response: raw(row.response)?,
    })
}

fn parse_id(id: &str) -> Result<Uuid, ApiError> {
    // An id that is not a UUID cannot name a stored assessment.
    Uuid::parse_str(id).map_err(|_| ApiError::NotFound(format!("no assessment {id:?}")))
}

/// Read a stored assessment: the request as posted, the response as returned.
#[utoipa::path(get, path = "/v1/assessments/{id}", tag = "evaluations",
    params(("id" = String, Path, description = "The assessment's id (a UUID)")),
    responses(
        (status = 200, description = "The stored assessment", body = StoredAssessment),
        (status = 404, description = "No such assessment", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_assessment(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<StoredAssessment>, ApiError> {
    let uuid = parse_id(&id)?;
    let row = store::get(state.store.pool(), uuid)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no assessment {id:?}")))?;
    Ok(Json(stored(row)?))
}

/// The predicted scene of a stored assessment from above, as the run plots draw it: road
/// edges, this driver's predicted path and boxes, the obstacles' extrapolated boxes.
///
/// Drawn from the stored model input, predicted again (the model is deterministic).
#[utoipa::path(get, path = "/v1/assessments/{id}/plot.svg", tag = "evaluations",
    params(("id" = String, Path, description = "The assessment's id (a UUID)")),
    responses(
        (status = 200, description = "The plot", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such assessment", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path parameter", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "The database failed, the request overran \
            --request-timeout, or as many assessments as `--max-pending-assessments` are running \
            or waiting (`assessments-busy`); retry after the given seconds", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_plot(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let uuid = parse_id(&id)?;
    let input = store::get_input(state.store.pool(), uuid)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no assessment {id:?}")))?;
    let input: AssessmentInput =
        serde_json::from_slice(&input).context("a stored assessment input does not parse")?;
    let _admitted = admit(&state)?;
    let (_, assessment, _) = run_model(input, Pool::Blocking).await?;
    let svg = report::assessment_svg(&assessment);
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// Query of a session listing; parsed by hand so every mistake is a 422 with a pointer.
#[derive(Debug, Deserialize)]
pub struct PageQuery {
    page_size: Option<String>,
    page_token: Option<String>,
}

/// Page through a session's stored assessments in time order (ties in insertion order).
#[utoipa::path(get, path = "/v1/sessions/{session}/assessments", tag = "evaluations",
    params(
        ("session" = String, Path, description = "The session"),
        ("page_size" = Option<u32>, Query, description = "1 to 1000, default 100"),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
    ),
    responses(
        (status = 200, description = "One page", body = AssessmentPage),
        (status = 422, description = "Invalid path or query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_session(
    State(state): State<AppState>,
    Path(session): Path<String>,
    Query(query): Query<PageQuery>,
) -> Result<Json<AssessmentPage>, ApiError> {
    let mut errors = Vec::new();
    let paging = Paging::<Cursor>::parse(
        query.page_size.as_deref(),
        query.page_token.as_deref(),
        &mut errors,
    );
    ApiError::check(errors)?;
    let mut rows =
        store::session_page(state.store.pool(), &session, paging.after, paging.fetch()).await?;
    let next_page_token = paging.finish(&mut rows, |r| r.cursor);
    let assessments = rows.into_iter().map(stored).collect::<Result<_, _>>()?;
    Ok(Json(AssessmentPage {
        session,
        assessments,
        next_page_token,
    }))
}
