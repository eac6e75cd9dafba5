//! Liveness and readiness probes.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use utoipa::ToSchema;

use crate::service::error::{ApiError, Problem};
use crate::service::state::AppState;

/// Body of the probes.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`.
    pub status: &'static str,
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "health",
    responses((status = 200, description = "The process is alive", body = Health)))]
pub async fn healthz() -> Json<Health> {
    Json(Health { status: "ok" })
}

/// Readiness: the database answers `SELECT 1` and the last write to it did not fail.
#[utoipa::path(get, path = "/readyz", tag = "health",
    responses(
        (status = 200, description = "Ready to serve", body = Health),
        (status = 503, description = "The database is unreachable, or the last write to it \
            failed (disk full, locked past the busy timeout)", body = Problem,
            content_type = "application/problem+json",
            headers(("retry-after" = u64, description = "Seconds"))),
    ))]
pub async fn readyz(State(state): State<AppState>) -> Result<Json<Health>, ApiError> {
    crate::service::metrics::readiness(&state).await?;
    Ok(Json(Health { status: "ok" }))
}
