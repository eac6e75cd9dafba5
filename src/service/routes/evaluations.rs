//! Stored evaluations: one by id, and a session's in time order (JSON or CSV pages).

use super::rfc3339;
use anyhow::Context;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderName, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::value::RawValue;
use uuid::Uuid;

use crate::service::dto::{
    EvaluateResponse, EvaluationPage, EvaluationRead, ObjectKindDto, SideDto, StoredEvaluation,
};
use crate::service::error::{ApiError, Problem};
use crate::service::extract::{Format, Path, Query};
use crate::service::paging::Paging;
use crate::service::state::AppState;
use crate::service::store::{Cursor, EvaluationRow};

/// Response header carrying the next page token of a CSV page.
pub const NEXT_PAGE_TOKEN_HEADER: &str = "next-page-token";

fn raw(bytes: Vec<u8>) -> Result<Box<RawValue>, ApiError> {
    let text = String::from_utf8(bytes).context("a stored body is not UTF-8")?;
    RawValue::from_string(text)
        .context("a stored body is not JSON")
        .map_err(ApiError::Internal)
}

fn stored(row: EvaluationRow) -> Result<StoredEvaluation, ApiError> {
    Ok(StoredEvaluation {
        id: row.id.to_string(),
        session: row.session,
        time: row.time,
        created_at: rfc3339(row.created_at_ms),
        model_version: row.model_version,
        request: raw(row.request)?,
        original_media_type: row.original_media_type,
        response: raw(row.response)?,
    })
}

/// Query of `GET /v1/evaluations/{id}`.
#[derive(Debug, Deserialize)]
pub struct GetQuery {
    original: Option<bool>,
}

/// Read a stored evaluation: the request as posted, the response as returned.
///
/// For a snapshot posted in an OSI encoding (or sent on a stream), `request` is the JSON
/// snapshot it was mapped to and `original_media_type` names the encoding; with
/// `original=true` the answer is the body exactly as posted, with that media type
/// (`application/json` and the request for a JSON snapshot posted as such).
#[utoipa::path(get, path = "/v1/evaluations/{id}", tag = "evaluations",
    params(
        ("id" = String, Path, description = "The evaluation's id (a UUID)"),
        ("original" = Option<bool>, Query, description = "`true`: the body as posted, in its media type"),
    ),
    responses(
        (status = 200, description = "The stored evaluation, or with `original=true` the body as posted", content(
            (EvaluationRead = "application/json"),
            (Vec<u8> = "application/x-protobuf; proto=osi3.GroundTruth"),
            (Object = "application/vnd.asam.osi.groundtruth+json"),
        )),
        (status = 404, description = "No such evaluation", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid path or query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn get_evaluation(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(query): Query<GetQuery>,
) -> Result<Response, ApiError> {
    let not_found = || ApiError::NotFound(format!("no evaluation {id:?}"));
    // An id that is not a UUID cannot name a stored evaluation.
    let uuid = Uuid::parse_str(&id).map_err(|_| not_found())?;
    if query.original == Some(true) {
        let original = state
            .store
            .get_original(uuid)
            .await
            .map_err(ApiError::from)?;
        let original = original.ok_or_else(not_found)?;
        let media_type = HeaderValue::from_str(&original.media_type)
            .context("a stored media type is not a header value")?;
        return Ok(([(header::CONTENT_TYPE, media_type)], original.bytes).into_response());
    }
    let row = state.store.get(uuid).await.map_err(ApiError::from)?;
    Ok(Json(stored(row.ok_or_else(not_found)?)?).into_response())
}

/// Query of a session listing; parsed by hand so every mistake is a 422 with a pointer.
#[derive(Debug, Deserialize)]
pub struct PageQuery {
    page_size: Option<String>,
    page_token: Option<String>,
    format: Option<String>,
}

/// Page through a session's stored evaluations in time order (ties in insertion order).
///
/// JSON by default; `format=csv` gives one row per object per evaluation (an evaluation
/// without objects gives one row with the object columns empty), and the next page token in
/// the `next-page-token` header.
#[utoipa::path(get, path = "/v1/sessions/{session}/evaluations", tag = "evaluations",
    params(
        ("session" = String, Path, description = "The session"),
        ("page_size" = Option<u32>, Query, description = "1 to 1000, default 100"),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
        ("format" = Option<String>, Query, description = "`json` (default) or `csv`"),
    ),
    responses(
        (status = 200, description = "One page", content(
            (EvaluationPage = "application/json"),
            (String = "text/csv"),
        )),
        (status = 422, description = "Invalid path or query parameter", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn list_session(
    State(state): State<AppState>,
    Path(session): Path<String>,
    Query(query): Query<PageQuery>,
) -> Result<Response, ApiError> {
    let mut errors = Vec::new();
    let paging = Paging::<Cursor>::parse(
        query.page_size.as_deref(),
        query.page_token.as_deref(),
        &mut errors,
    );
    let format = Format::parse(query.format.as_deref(), &mut errors);
    ApiError::check(errors)?;

    let mut rows = state
        .store
        .session_page(&session, paging.after, paging.fetch())
        .await
        .map_err(ApiError::from)?;
    let next_page_token = paging.finish(&mut rows, |r| r.cursor);

    match format {
        Format::Json => {
            let evaluations = rows.into_iter().map(stored).collect::<Result<_, _>>()?;
            Ok(Json(EvaluationPage {
                session,
                evaluations,
                next_page_token,
            })
            .into_response())
        }
        Format::Csv => {
            let body = csv_page(&rows)?;
            let mut response =
                ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response();
            if let Some(token) = next_page_token
                && let Ok(value) = HeaderValue::from_str(&token)
            {
                response
                    .headers_mut()
                    .insert(HeaderName::from_static(NEXT_PAGE_TOKEN_HEADER), value);
            }
            Ok(response)
        }
    }
}

/// The CSV columns, in order.
pub const CSV_HEADER: [&str; 14] = [
    "evaluation_id",
    "time",
    "object_id",
    "kind",
    "side",
    "demand",
    "capability",
    "task_difficulty",
    "ttc",
    "tta",
    "gain",
    "object_steering_change",
    "steering_change",
    "steering_angle",
];

fn number(v: Option<f64>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

fn csv_page(rows: &[EvaluationRow]) -> Result<Vec<u8>, ApiError> {
    let mut out = csv::Writer::from_writer(Vec::new());
    let fail =
        |e: csv::Error| ApiError::Internal(anyhow::Error::new(e).context("CSV writing failed"));
    out.write_record(CSV_HEADER).map_err(fail)?;
    for row in rows {
        let response: EvaluateResponse = serde_json::from_slice(&row.response)
            .context("a stored response does not match the response schema")?;
        let id = row.id.to_string();
        let time = number(row.time);
        let change = number(Some(response.steering_change));
        let angle = number(Some(response.steering_angle));
        if response.obstacles.is_empty() {
            let mut record = vec![id.clone(), time.clone()];
            record.extend(std::iter::repeat_n(String::new(), 10));
            record.extend([change.clone(), angle.clone()]);
            out.write_record(&record).map_err(fail)?;
        }
        for o in &response.obstacles {
            let kind = match o.kind {
                ObjectKindDto::Obstacle => "obstacle",
                ObjectKindDto::RoadEdge => "road_edge",
            };
            let side = match o.side {
                SideDto::Left => "left",
                SideDto::Right => "right",
            };
            out.write_record([
                id.clone(),
                time.clone(),
                o.id.clone(),
                kind.to_owned(),
                side.to_owned(),
                number(Some(o.demand)),
                number(Some(o.capability)),
                number(Some(o.task_difficulty)),
                number(o.ttc),
                number(o.tta),
                number(o.gain),
                number(Some(o.steering_change)),
                change.clone(),
                angle.clone(),
            ])
            .map_err(fail)?;
        }
    }
    out.into_inner()
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("CSV writing failed: {e}")))
}
