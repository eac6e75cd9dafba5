//! `/v1/scenarios`: the built-ins, and one short scenario run at once for interactive use.

use anyhow::Context;
use axum::Json;
use axum::extract::State;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::model::scenario::{ResolvedScenario, list_builtins, simulate};
use crate::service::error::{ApiError, FieldError, Problem};
use crate::service::extract::JsonBody;
use crate::service::jobs::plan::{self, Limits, SubmitJobRequest};
use crate::service::state::AppState;

/// Longest simulated duration of an interactive run, s (longer ones: submit a job).
pub const MAX_INTERACTIVE_DURATION: f64 = 30.0;

/// One parameter of a built-in.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ParameterDto {
    /// Field name in the spec.
    pub name: String,
    /// Default value.
    #[schema(value_type = Object)]
    pub default: Value,
    /// Meaning and unit.
    pub doc: String,
}

/// A built-in scenario.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct BuiltinDto {
    /// Its name (`builtin` in a spec).
    pub name: String,
    /// What it is.
    pub doc: String,
    /// Its parameters with their defaults.
    pub parameters: Vec<ParameterDto>,
}

/// The built-in scenarios with their parameters and defaults.
#[utoipa::path(get, path = "/v1/scenarios/builtins", tag = "scenarios",
    responses((status = 200, description = "The built-ins", body = Vec<BuiltinDto>)))]
pub async fn builtins() -> Json<Vec<BuiltinDto>> {
    Json(
        list_builtins()
            .into_iter()
            .map(|b| BuiltinDto {
                name: b.name,
                doc: b.doc,
                parameters: b
                    .parameters
                    .into_iter()
                    .map(|p| ParameterDto {
                        name: p.name,
                        default: p.default,
                        doc: p.doc,
                    })
                    .collect(),
            })
            .collect(),
    )
}

/// The result of an interactive run.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RunResponse {
    /// The summary of the CLI (summary.json).
    #[schema(value_type = Object)]
    pub summary: Value,
    /// The trace: `columns` (the CLI's trace.csv header, `t` first) and `data`, one array
    /// per column.
    #[schema(value_type = Object)]
    pub trace: Value,
}

/// Run one short scenario now (at most 30 s simulated) and answer its summary and trace.
///
/// The simulation runs on the blocking pool. For longer runs, grids or scans, submit a job.
#[utoipa::path(post, path = "/v1/scenarios/run", tag = "scenarios",
    request_body(content = Object, description = "A scenario spec, as for `tdsteer scenario run`"),
    responses(
        (status = 200, description = "The summary and trace", body = RunResponse),
        (status = 400, description = "The body is not JSON", body = Problem,
            content_type = "application/problem+json"),
        (status = 422, description = "Invalid spec or over the limits, with JSON pointers",
            body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn run(
    State(state): State<AppState>,
    body: JsonBody<Value>,
) -> Result<Json<RunResponse>, ApiError> {
    // Validated as a one-scenario job, with the interactive duration bound; the pointers
    // are re-rooted at the body.
    let request = SubmitJobRequest {
        scenarios: vec![body.value],
        ..SubmitJobRequest::default()
    };
    let ids = plan::profile_ids(&request);
    let profiles = if ids.is_empty() {
        Default::default()
    } else {
        state
            .jobs
            .profiles
            .lookup(&ids)
            .await
            .context("looking up driver profiles")
            .map_err(ApiError::Internal)?
    };
    let limits = Limits {
        max_duration: MAX_INTERACTIVE_DURATION,
        max_runs: 1,
        ..state.jobs.limits
    };
    let lookup = |id: &str| profiles.get(id).copied();
    let planned = plan::plan(&request, &lookup, &limits).map_err(|errors| {
        ApiError::Validation(
            errors
                .into_iter()
                .map(|e| {
                    let pointer = e
                        .pointer
                        .strip_prefix("/scenarios/0")
                        .unwrap_or(&e.pointer)
                        .to_owned();
                    FieldError::new(pointer, e.detail)
                })
                .collect(),
        )
    })?;
    let resolved: ResolvedScenario = planned
        .resolved
        .into_iter()
        .next()
        .context("a one-scenario plan has one run")
        .map_err(ApiError::Internal)?;
    let result = tokio::task::spawn_blocking(move || simulate(&resolved))
        .await
        .context("the simulation task failed")
        .map_err(ApiError::Internal)?
        .map_err(|e| {
            ApiError::Validation(
                e.field_errors()
                    .into_iter()
                    .map(|f| FieldError::new(f.pointer, f.message))
                    .collect(),
            )
        })?;
    let summary = serde_json::to_value(&result.summary)
        .context("serializing a summary")
        .map_err(ApiError::Internal)?;
    let trace = serde_json::to_value(&result.trace)
        .context("serializing a trace")
        .map_err(ApiError::Internal)?;
    Ok(Json(RunResponse { summary, trace }))
}
