//! `POST /v1/snapshots/evaluate`: the model on one posted snapshot, stored before answering.

use anyhow::Context;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use uuid::Uuid;

use crate::model::snapshot::{self, Evaluation, Snapshot};
use crate::service::dto::{EvaluateRequest, EvaluateResponse};
use crate::service::error::{ApiError, Problem};
use crate::service::extract::JsonBody;
use crate::service::state::AppState;
use crate::service::store::evaluations::{compress, now_ms};
use crate::service::store::{NewEvaluation, StoreError};

/// Snapshots larger than this (obstacles plus road-edge points) are evaluated on the
/// blocking pool so they do not stall the runtime's workers.
const INLINE_WORK_LIMIT: usize = 256;

/// Evaluate task difficulty and steering for a snapshot.
///
/// Runs the collision avoidance algorithm of the paper (§2.4) on the posted scene. Unless
/// `store` is false, the request and response are committed to the database before the
/// response is sent and can be read back at `/v1/evaluations/{id}`.
#[utoipa::path(post, path = "/v1/snapshots/evaluate", tag = "snapshots",
    request_body = EvaluateRequest,
    responses(
        (status = 200, description = "The evaluation", body = EvaluateResponse,
            headers(("location" = String, description = "The stored evaluation, when stored"))),
        (status = 400, description = "The body is not JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over the limit", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "The body is not declared as JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields, with JSON pointers", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "The evaluation could not be stored", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn evaluate(
    State(state): State<AppState>,
    body: JsonBody<EvaluateRequest>,
) -> Result<Response, ApiError> {
    let mut valid = body.value.validate().map_err(ApiError::Validation)?;
    if let Some(driver_id) = &body.value.driver_id {
        if body.value.driver.is_some() {
            return Err(ApiError::field(
                "/driver_id",
                "give either `driver` or `driver_id`, not both",
            ));
        }
        valid.snapshot.driver =
            super::drivers::snapshot_driver(state.store.pool(), driver_id).await?;
    }
    let evaluation = run_model(valid.snapshot).await?;

    // Time-ordered (v7) ids: the unique index on `id` grows at its end instead of taking a
    // random page per insert, which keeps the single writer's per-row cost flat.
    let id = valid.store.then(Uuid::now_v7);
    let response = EvaluateResponse::from_evaluation(id.map(|id| id.to_string()), &evaluation);
    let bytes = serde_json::to_vec(&response).context("failed to serialize a response")?;

    if let Some(id) = id {
        state
            .store
            .insert(NewEvaluation {
                id,
                session: valid.session,
                time: valid.time,
                created_at_ms: now_ms(),
                model_version: response.model_version,
                request: compress(&body.raw),
                response: compress(&bytes),
            })
            .await
            .map_err(|e| match e {
                StoreError::Corrupt(_) => ApiError::Internal(e.into()),
                _ => ApiError::Unavailable(format!("the evaluation could not be stored: {e}")),
            })?;
    }
    let mut http = ([(header::CONTENT_TYPE, "application/json")], bytes).into_response();
    if let Some(id) = id
        && let Ok(location) = HeaderValue::from_str(&format!("/v1/evaluations/{id}"))
    {
        http.headers_mut().insert(header::LOCATION, location);
    }
    Ok(http)
}

async fn run_model(snapshot: Snapshot) -> Result<Evaluation, ApiError> {
    let work = snapshot.obstacles.len()
        + snapshot
            .road_edges
            .iter()
            .map(|e| e.points.len())
            .sum::<usize>();
    if work <= INLINE_WORK_LIMIT {
        return Ok(snapshot::evaluate(&snapshot));
    }
    tokio::task::spawn_blocking(move || snapshot::evaluate(&snapshot))
        .await
        .context("the model task failed")
        .map_err(ApiError::Internal)
}
