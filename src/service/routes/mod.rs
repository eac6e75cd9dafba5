//! The HTTP handlers, one module per resource.

pub mod assessments;
pub mod drivers;
pub mod evaluations;
pub mod health;
pub mod jobs;
pub mod scenarios;
pub mod snapshots;
pub mod stream;

use axum::http::Uri;

use super::error::ApiError;

/// Fallback for unknown paths: a problem+json 404.
pub async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound(format!("no resource at {}", uri.path()))
}

/// Fallback for a known path with the wrong method: a problem+json 405.
pub async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}

/// Milliseconds since the Unix epoch as an RFC 3339 UTC timestamp (empty if out of range).
pub(crate) fn rfc3339(ms: i64) -> String {
    time::OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000)
        .ok()
        .and_then(|t| {
            t.format(&time::format_description::well_known::Rfc3339)
                .ok()
        })
        .unwrap_or_default()
}
