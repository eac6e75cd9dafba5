//! `POST /v1/snapshots/assess`: intervention advice on one snapshot (the paper's §5
//! switching function, [`crate::model::assess`]), and the stored assessments: one by id,
//! its plot, a session's in time order.
//!
//! An assessment is a few closed-loop predictions (milliseconds of CPU): it runs on the
//! blocking pool, never on the runtime's workers. A stored one is committed before the
//! response, in its own table (migration 0009), by a plain `INSERT` on the read pool: the
//! evaluations' group-commit writer is not in its way.

use anyhow::Context;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use uuid::Uuid;

use super::rfc3339;
use crate::model::assess::{self, AssessmentInput};
use crate::report;
use crate::service::assess_dto::{
    AssessRequest, AssessResponse, AssessmentPage, StoredAssessment, ValidAssessment,
};
use crate::service::error::{ApiError, FieldError, Problem};
use crate::service::extract::{JsonBody, Path, Query};
use crate::service::paging::Paging;
use crate::service::state::AppState;
use crate::service::store::assessments::{self as store, AssessmentRow, NewAssessment};
use crate::service::store::evaluations::{compress, now_ms};
use crate::service::store::{Cursor, StoreError};

fn store_error(e: StoreError) -> ApiError {
    match e {
        StoreError::Corrupt(_) => ApiError::Internal(e.into()),
        _ => ApiError::database("the database failed", &e),
    }
}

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

/// Assess `input` on `pool`.
pub(crate) async fn run_model(
    input: AssessmentInput,
    pool: Pool,
) -> Result<(AssessmentInput, assess::Assessment), ApiError> {
    let work = move || {
        let result = assess::assess(&input);
        (input, result)
    };
    let (input, result) = match pool {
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
    Ok((input, assessment))
}

/// An assessment answered: its id when stored and the response JSON.
#[derive(Debug)]
pub(crate) struct Assessed {
    /// The stored assessment's id.
    pub id: Option<Uuid>,
    /// The response JSON.
    pub body: Vec<u8>,
}

/// Assess `valid` on `pool` and store it with `request` (the JSON it was read from) unless
/// the request said not to; the row has committed when this returns.
pub(crate) async fn assess_and_store(
    state: &AppState,
    valid: ValidAssessment,
    request: &[u8],
    pool: Pool,
) -> Result<Assessed, ApiError> {
    let (input, assessment) = run_model(valid.input(), pool).await?;
    let id = valid.valid.store.then(Uuid::now_v7);
    let response = AssessResponse::new(id.map(|id| id.to_string()), &input, &assessment);
    let body = serde_json::to_vec(&response).context("failed to serialize a response")?;
    if let Some(id) = id {
        let input = serde_json::to_vec(&input).context("failed to serialize an input")?;
        store::insert(
            state.store.pool(),
            &NewAssessment {
                id,
                session: valid.valid.session.clone(),
                time: valid.valid.time,
                created_at_ms: now_ms(),
                model_version: response.model_version,
                request: compress(request),
                response: compress(&body),
                input: compress(&input),
            },
        )
        .await
        .map_err(|e| match e {
            StoreError::Corrupt(_) => ApiError::Internal(e.into()),
            _ => ApiError::database("the assessment could not be stored", &e),
        })?;
    }
    Ok(Assessed { id, body })
}

/// Validate an assessment request and resolve its `driver_id`.
pub(crate) async fn prepare(
    state: &AppState,
    request: &AssessRequest,
) -> Result<ValidAssessment, ApiError> {
    let mut valid = request.validate().map_err(ApiError::Validation)?;
    if let Some(driver_id) = &request.driver_id {
        if request.driver.is_some() {
            return Err(ApiError::field(
                "/driver_id",
                "give either `driver` or `driver_id`, not both",
            ));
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
#[utoipa::path(post, path = "/v1/snapshots/assess", tag = "snapshots",
    request_body = AssessRequest,
    responses(
        (status = 200, description = "The assessment", body = AssessResponse,
            headers(("location" = String, description = "The stored assessment, when stored"))),
        (status = 400, description = "The body is not JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over the limit", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "The body is not declared as JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields (a horizon outside (0, 10] s, an unknown preset, profile or plant among them), with JSON pointers", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "The assessment could not be stored", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn assess(
    State(state): State<AppState>,
    body: JsonBody<AssessRequest>,
) -> Result<Response, ApiError> {
    let valid = prepare(&state, &body.value).await?;
    let done = assess_and_store(&state, valid, &body.raw, Pool::Blocking).await?;
    let mut http = ([(header::CONTENT_TYPE, "application/json")], done.body).into_response();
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
        .await
        .map_err(store_error)?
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
    ))]
pub async fn get_plot(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let uuid = parse_id(&id)?;
    let input = store::get_input(state.store.pool(), uuid)
        .await
        .map_err(store_error)?
        .ok_or_else(|| ApiError::NotFound(format!("no assessment {id:?}")))?;
    let input: AssessmentInput =
        serde_json::from_slice(&input).context("a stored assessment input does not parse")?;
    let (_, assessment) = run_model(input, Pool::Blocking).await?;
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
    let mut rows = store::session_page(state.store.pool(), &session, paging.after, paging.fetch())
        .await
        .map_err(store_error)?;
    let next_page_token = paging.finish(&mut rows, |r| r.cursor);
    let assessments = rows.into_iter().map(stored).collect::<Result<_, _>>()?;
    Ok(Json(AssessmentPage {
        session,
        assessments,
        next_page_token,
    }))
}
