//! `POST /v1/snapshots/evaluate`: the model on one posted snapshot (tdsteer's JSON or an OSI
//! GroundTruth), stored before answering.

use anyhow::Context;
use std::sync::atomic::Ordering;

use axum::body::Bytes;
use axum::extract::{FromRequest, Request, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use uuid::Uuid;

use crate::model::snapshot::{self, Evaluation, Snapshot};
use crate::service::dto::{EvaluateRequest, EvaluateResponse, ValidRequest};
use crate::service::error::{ApiError, Problem};
use crate::service::extract::{JsonOr, OtherEncoding};
use crate::service::osi;
use crate::service::state::AppState;
use crate::service::store::NewEvaluation;
use crate::service::store::evaluations::{Received, now_ms, packed_bodies};

/// Snapshots larger than this (obstacles plus road-edge points) are evaluated on the
/// blocking pool so they do not stall the runtime's workers.
const INLINE_WORK_LIMIT: usize = 256;

/// The OSI GroundTruth encodings as the other encoding of a snapshot or assessment body
/// ([`JsonOr`]); a body that cannot be read is a 400 `malformed-protobuf`.
impl OtherEncoding for osi::Encoding {
    fn of_content_type(value: &str) -> Option<Self> {
        osi::Encoding::of_content_type(value)
    }

    fn also_accepted() -> String {
        format!(
            "(or an OSI GroundTruth as {} or {})",
            osi::OSI_PROTOBUF,
            osi::OSI_JSON
        )
    }

    fn unreadable(detail: String) -> ApiError {
        ApiError::MalformedProtobuf(detail)
    }
}

/// A snapshot body in any accepted encoding: tdsteer's JSON (`application/json`,
/// `application/*+json`), or an OSI GroundTruth ([`osi::OSI_PROTOBUF`], [`osi::OSI_JSON`],
/// matched first) mapped to it, with its query parameters.
#[derive(Debug)]
pub struct SnapshotBody {
    /// The snapshot (mapped, for OSI).
    pub request: EvaluateRequest,
    /// The JSON to store as the request: the body as received, or the mapped snapshot.
    pub stored_request: Bytes,
    /// For OSI: the encoding, the body as received and where the objects came from.
    pub osi: Option<(osi::Encoding, Bytes, osi::Origins)>,
}

impl FromRequest<AppState> for SnapshotBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let (encoding, body, query) =
            match JsonOr::<EvaluateRequest, osi::Encoding, osi::OsiQuery>::from_request(req, state)
                .await?
            {
                JsonOr::Json(body) => {
                    return Ok(Self {
                        request: body.value,
                        stored_request: body.raw,
                        osi: None,
                    });
                }
                JsonOr::Other {
                    encoding,
                    body,
                    query,
                } => (encoding, body, query),
            };
        let mapped = osi::read(encoding, body, &query)?;
        let stored_request =
            serde_json::to_vec(&mapped.request).context("failed to serialize a mapped snapshot")?;
        Ok(Self {
            request: mapped.request,
            stored_request: stored_request.into(),
            osi: Some((encoding, mapped.original, mapped.origins)),
        })
    }
}

/// Evaluate task difficulty and steering for a snapshot.
///
/// Runs the collision avoidance algorithm of the paper (§2.4) on the posted scene. Unless
/// `store` is false, the request and response are committed to the database before the
/// response is sent and can be read back at `/v1/evaluations/{id}`.
///
/// The body is tdsteer's JSON snapshot, or an ASAM OSI 3.x `osi3.GroundTruth` as protobuf
/// binary (`application/x-protobuf; proto=osi3.GroundTruth`) or in the protobuf JSON
/// mapping (`application/vnd.asam.osi.groundtruth+json`), the two matched exactly and
/// before the JSON rules. An OSI body's `host_vehicle_id` names the ego; the other moving
/// objects and the stationary objects with a base are obstacles, lane boundaries of the
/// physical-edge types road edges (ids in decimal); the query parameters `session`,
/// `driver_id`, `store` and `sample_time` stand for the JSON form's fields. Pointers of an
/// OSI body's errors name OSI fields by their .proto names.
#[utoipa::path(post, path = "/v1/snapshots/evaluate", tag = "snapshots",
    params(
        ("session" = Option<String>, Query, description = "OSI bodies only: the drive"),
        ("driver_id" = Option<String>, Query, description = "OSI bodies only: a stored driver profile"),
        ("store" = Option<bool>, Query, description = "OSI bodies only: `false` evaluates without storing"),
        ("sample_time" = Option<f64>, Query, description = "OSI bodies only: driver sample time, s (default 1/24)"),
    ),
    request_body(content(
        (EvaluateRequest = "application/json"),
        (Vec<u8> = "application/x-protobuf; proto=osi3.GroundTruth"),
        (Object = "application/vnd.asam.osi.groundtruth+json"),
    )),
    responses(
        (status = 200, description = "The evaluation", body = EvaluateResponse,
            headers(("location" = String, description = "The stored evaluation, when stored"))),
        (status = 400, description = "The body is not JSON, or not the protobuf its type names", body = Problem,
            content_type = "application/problem+json"),
        (status = 413, description = "The body is over the limit", body = Problem,
            content_type = "application/problem+json"),
        (status = 415, description = "The body is not declared as JSON or OSI", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields, with JSON pointers", body = Problem,
            content_type = "application/problem+json"),
        (status = 503, description = "The evaluation could not be stored", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn evaluate(
    State(state): State<AppState>,
    body: SnapshotBody,
) -> Result<Response, ApiError> {
    let origins = body.osi.as_ref().map(|(_, _, origins)| origins);
    let valid = prepare(&state, &body.request, origins).await?;
    let original = body.osi.as_ref().map(|(encoding, bytes, _)| Received {
        media_type: encoding.media_type(),
        bytes,
    });
    let done = evaluate_and_store(&state, valid, &body.stored_request, original, |_| {}).await?;
    let mut http = ([(header::CONTENT_TYPE, "application/json")], done.body).into_response();
    if let Some(id) = done.id
        && let Ok(location) = HeaderValue::from_str(&format!("/v1/evaluations/{id}"))
    {
        http.headers_mut().insert(header::LOCATION, location);
    }
    Ok(http)
}

/// Validate `request` (pointers translated to OSI fields when it was mapped from OSI) and
/// resolve its `driver_id`.
pub(crate) async fn prepare(
    state: &AppState,
    request: &EvaluateRequest,
    origins: Option<&osi::Origins>,
) -> Result<ValidRequest, ApiError> {
    let mut valid = request.validate().map_err(|errors| {
        ApiError::Validation(match origins {
            Some(origins) => origins.translate(errors),
            None => errors,
        })
    })?;
    if let Some(driver_id) = &request.driver_id {
        if request.driver.is_some() {
            return Err(ApiError::field(
                "/driver_id",
                "give either `driver` or `driver_id`, not both",
            ));
        }
        valid.snapshot.driver =
            super::drivers::snapshot_driver(state.store.pool(), driver_id).await?;
    }
    Ok(valid)
}

/// An evaluation answered: its id when stored, the response body, the steering angle.
#[derive(Debug)]
pub(crate) struct Answered {
    /// The stored evaluation's id.
    pub id: Option<Uuid>,
    /// The response JSON.
    pub body: Vec<u8>,
    /// The response's `steering_angle`, rad.
    pub steering_angle: f64,
}

/// Run the model on `valid`, let `adjust` amend the evaluation (a stream's driver hold),
/// and store it with `request` (the JSON the snapshot was read from) and `original` (the
/// body as received, when that was not `request`) unless the request said not to; the
/// store has committed when this returns. The three bodies are deflated together, once.
pub(crate) async fn evaluate_and_store(
    state: &AppState,
    valid: ValidRequest,
    request: &[u8],
    original: Option<Received<'_>>,
    adjust: impl FnOnce(&mut Evaluation),
) -> Result<Answered, ApiError> {
    let mut evaluation = run_model(valid.snapshot).await?;
    adjust(&mut evaluation);

    // Time-ordered (v7) ids: the unique index on `id` grows at its end instead of taking a
    // random page per insert, which keeps the single writer's per-row cost flat.
    let id = valid.store.then(Uuid::now_v7);
    let response = EvaluateResponse::from_evaluation(id.map(|id| id.to_string()), &evaluation);
    let bytes = serde_json::to_vec(&response).context("failed to serialize a response")?;

    if let Some(id) = id {
        let metrics = &state.metrics;
        metrics.evaluations_pending.fetch_add(1, Ordering::Relaxed);
        let (request, response_body, original) = packed_bodies(request, &bytes, original);
        let stored = state
            .store
            .insert(NewEvaluation {
                id,
                session: valid.session,
                time: valid.time,
                created_at_ms: now_ms(),
                model_version: response.model_version,
                request,
                response: response_body,
                original,
            })
            .await;
        metrics.evaluations_pending.fetch_sub(1, Ordering::Relaxed);
        match &stored {
            Ok(()) => {
                metrics.evaluations_stored.fetch_add(1, Ordering::Relaxed);
                metrics.record_write(Ok(()));
            }
            Err(e) => metrics.record_write(Err(&e.to_string())),
        }
        stored?;
    }
    Ok(Answered {
        id,
        body: bytes,
        steering_angle: evaluation.steering_angle,
    })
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
