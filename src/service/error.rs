//! The API's one error type and its RFC 9457 `application/problem+json` rendering.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// Media type of every error body (RFC 9457 §3).
pub const PROBLEM_JSON: &str = "application/problem+json";
/// `Retry-After` of a 429 ([`ApiError::QueueFull`]), seconds.
pub const RETRY_AFTER_SECONDS: u64 = 10;
/// `Retry-After` of a 503 ([`ApiError::Unavailable`]: the database is unreachable or a
/// write failed; and the server's own), seconds.
pub const RETRY_AFTER_UNAVAILABLE_SECONDS: u64 = 5;

/// `Retry-After` of a 503 for a fit over the concurrency cap ([`ApiError::FitsBusy`]),
/// seconds: about one fit of a long log.
pub const FIT_RETRY_AFTER_SECONDS: u64 = 2;

/// `Retry-After` of a 503 for an assessment over the admission cap
/// ([`ApiError::AssessmentsBusy`]), seconds.
pub const ASSESSMENT_RETRY_AFTER_SECONDS: u64 = 1;

/// One offending field of a request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct FieldError {
    /// JSON pointer (RFC 6901) to the field in the request body, or `/<name>` for a query,
    /// path or header parameter; `""` for the whole body.
    pub pointer: String,
    /// What is wrong with it.
    pub detail: String,
}

impl FieldError {
    /// A field error at `pointer`.
    pub fn new(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            pointer: pointer.into(),
            detail: detail.into(),
        }
    }
}

/// The body of every error response (RFC 9457 problem details).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    /// URI naming the kind of problem.
    #[serde(rename = "type")]
    pub kind: String,
    /// Short summary of the kind of problem.
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What went wrong in this occurrence.
    pub detail: String,
    /// The offending fields; empty when the problem is not about a field.
    pub errors: Vec<FieldError>,
}

/// Everything a handler can fail with. Each variant maps to one status and problem type.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The body is not JSON (syntax error, truncated, a number out of range).
    #[error("the body is not valid JSON: {0}")]
    MalformedJson(String),
    /// The body is not the protobuf message its `Content-Type` names; the detail carries
    /// the message and field where decoding stopped.
    #[error("{0}")]
    MalformedProtobuf(String),
    /// The request's `Content-Type` is not JSON.
    #[error("expected Content-Type application/json, found {0}")]
    UnsupportedMediaType(String),
    /// The body is larger than the configured limit.
    #[error("the body exceeds the limit of {0} bytes")]
    PayloadTooLarge(usize),
    /// The body is JSON but not a valid request; every offending field is listed.
    #[error("the request has {} invalid field(s)", .0.len())]
    Validation(Vec<FieldError>),
    /// The resource does not exist.
    #[error("{0}")]
    NotFound(String),
    /// The path exists but not with this method.
    #[error("method not allowed on this path")]
    MethodNotAllowed,
    /// The resource exists but has no result yet (a job's run that has not succeeded).
    #[error("{0}")]
    NotReady(String),
    /// The `Idempotency-Key` (carried here) was first used with another body.
    #[error("the Idempotency-Key {0:?} was used with a different body")]
    IdempotencyKeyReused(String),
    /// The job queue is full: 429 with `Retry-After`.
    #[error(
        "{queued} runs are queued and the bound is {bound}; this job adds {adding}: retry later"
    )]
    QueueFull {
        /// Runs queued now.
        queued: u64,
        /// The bound.
        bound: u64,
        /// Runs the refused job had.
        adding: u64,
    },
    /// The resource is a WebSocket: the request did not ask for the upgrade (426 with
    /// `Upgrade: websocket`).
    #[error("this resource is a WebSocket: {0}")]
    UpgradeRequired(String),
    /// A dependency (the database) is not available.
    #[error("{0}")]
    Unavailable(String),
    /// The request body stalled or arrived too slowly: 408, connection closed.
    #[error("{0}")]
    RequestTimeout(String),
    /// No API key, or an unknown one: 401 with `WWW-Authenticate: Bearer`.
    #[error("{0}")]
    Unauthorized(String),
    /// The key's scope is too small, or the request's `Origin` is not allowed.
    #[error("{0}")]
    Forbidden(String),
    /// The `Host` is not one the service answers for (DNS rebinding): 421.
    #[error("{0}")]
    MisdirectedRequest(String),
    /// As many fits as the cap allows are running: 503 with `Retry-After`, answered before
    /// the body is read.
    #[error("{0} fits are running, the most allowed at once (--max-concurrent-fits): retry later")]
    FitsBusy(usize),
    /// The fits running would, with this one, be estimated over `--fit-memory-budget`: 503
    /// with the fits' `Retry-After`, answered before the body is read.
    #[error(
        "the fits running are estimated at {running_mib} MiB and this one at {estimate_mib} MiB, over the budget of {budget_mib} MiB (--fit-memory-budget): retry later"
    )]
    FitMemoryBusy {
        /// The running fits' estimate, MiB.
        running_mib: u64,
        /// This fit's estimate, MiB.
        estimate_mib: u64,
        /// The budget, MiB.
        budget_mib: u64,
    },
    /// As many assessments as admitted at once are running or waiting: retry later.
    #[error(
        "{0} assessments are running or waiting, the most admitted at once (--max-pending-assessments): retry later"
    )]
    AssessmentsBusy(usize),
    /// A bug or an unexpected failure; logged, not shown to the client in detail.
    #[error("internal error")]
    Internal(#[from] anyhow::Error),
}

/// What a handler returns.
pub type ApiResult<T> = Result<T, ApiError>;

impl ApiError {
    /// A 422 for one field.
    pub fn field(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::Validation(vec![FieldError::new(pointer, detail)])
    }

    /// `Ok` when `errors` is empty, else a 422 listing every one of them.
    pub fn check(errors: Vec<FieldError>) -> ApiResult<()> {
        if errors.is_empty() {
            Ok(())
        } else {
            Err(Self::Validation(errors))
        }
    }

    /// The status code of this error.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::MalformedJson(_) | Self::MalformedProtobuf(_) => StatusCode::BAD_REQUEST,
            Self::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            Self::Validation(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::NotReady(_) => StatusCode::CONFLICT,
            Self::IdempotencyKeyReused(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::QueueFull { .. } => StatusCode::TOO_MANY_REQUESTS,
            Self::UpgradeRequired(_) => StatusCode::UPGRADE_REQUIRED,
            Self::Unavailable(_)
            | Self::FitsBusy(_)
            | Self::FitMemoryBusy { .. }
            | Self::AssessmentsBusy(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::RequestTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            Self::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::MisdirectedRequest(_) => StatusCode::MISDIRECTED_REQUEST,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn slug_and_title(&self) -> (&'static str, &'static str) {
        match self {
            Self::MalformedJson(_) => ("malformed-json", "Malformed JSON"),
            Self::MalformedProtobuf(_) => ("malformed-protobuf", "Malformed protobuf"),
            Self::UnsupportedMediaType(_) => ("unsupported-media-type", "Unsupported media type"),
            Self::PayloadTooLarge(_) => ("payload-too-large", "Payload too large"),
            Self::Validation(_) => ("validation", "Invalid request"),
            Self::NotFound(_) => ("not-found", "Not found"),
            Self::MethodNotAllowed => ("method-not-allowed", "Method not allowed"),
            Self::NotReady(_) => ("not-ready", "No result yet"),
            Self::IdempotencyKeyReused(_) => ("idempotency-key-reused", "Idempotency key reused"),
            Self::QueueFull { .. } => ("queue-full", "Too many queued runs"),
            Self::UpgradeRequired(_) => ("upgrade-required", "Upgrade required"),
            Self::Unavailable(_) => ("unavailable", "Service unavailable"),
            Self::RequestTimeout(_) => ("request-timeout", "Request timeout"),
            Self::Unauthorized(_) => ("unauthorized", "API key required"),
            Self::Forbidden(_) => ("forbidden", "Forbidden"),
            Self::MisdirectedRequest(_) => ("misdirected-request", "Host not allowed"),
            Self::FitsBusy(_) | Self::FitMemoryBusy { .. } => {
                ("fits-busy", "Too many fits running")
            }
            Self::AssessmentsBusy(_) => ("assessments-busy", "Too many assessments at once"),
            Self::Internal(_) => ("internal", "Internal server error"),
        }
    }

    /// The problem-details body of this error.
    pub fn problem(&self) -> Problem {
        let (slug, title) = self.slug_and_title();
        let errors = match self {
            Self::Validation(errors) => errors.clone(),
            // The whole body is what differs from the first request with this key.
            Self::IdempotencyKeyReused(_) => vec![FieldError::new(
                "",
                "the body differs from the one first sent with this key",
            )],
            // Decoding stopped inside the body; the detail names where.
            Self::MalformedProtobuf(detail) => vec![FieldError::new("", detail.clone())],
            _ => Vec::new(),
        };
        Problem {
            kind: format!("https://tdsteer.invalid/problems/{slug}"),
            title: title.to_owned(),
            status: self.status().as_u16(),
            detail: self.to_string(),
            errors,
        }
    }
}

impl ApiError {
    /// A 503 for a failing database: the client is told `context` and the kind of failure
    /// ([`Fault`](crate::service::store::Fault): "disk full", "locked", ...), never SQLite's
    /// or sqlx's own text, which is logged here (inside a request, with its request id).
    pub fn database(context: &str, error: &dyn std::fmt::Display) -> Self {
        let text = error.to_string();
        let fault = crate::service::store::Fault::of_message(&text);
        tracing::warn!(error = text, ?fault, "{context}");
        ApiError::Unavailable(format!("{context}: {}", fault.describe()))
    }
}

/// A failing store: a corrupt row is a bug (500), a failing or unreachable database a 503
/// with `Retry-After` and the kind of failure (the database's own text is logged). The one
/// mapping for every route that reads or writes the store.
impl From<crate::service::store::StoreError> for ApiError {
    fn from(e: crate::service::store::StoreError) -> Self {
        use crate::service::store::StoreError;
        match e {
            StoreError::Corrupt(_) => ApiError::Internal(e.into()),
            StoreError::Database(_) => ApiError::database("the database is not available", &e),
            StoreError::WriterGone => {
                ApiError::Unavailable(format!("the database is not available: {e}"))
            }
        }
    }
}

/// The job queue's failures, mapped as the store's.
impl From<crate::service::jobs::QueueError> for ApiError {
    fn from(e: crate::service::jobs::QueueError) -> Self {
        use crate::service::jobs::QueueError;
        match e {
            QueueError::Corrupt(_) => ApiError::Internal(e.into()),
            QueueError::Database(_) => ApiError::database("the database is not available", &e),
        }
    }
}

/// Render a [`Problem`] as a response with the problem+json media type.
pub fn problem_response(problem: &Problem) -> Response {
    let status = StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    // Serializing a struct of strings and numbers cannot fail.
    let body = serde_json::to_vec(problem).unwrap_or_default();
    let mut response = (status, body).into_response();
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
    response
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            // Logged here, once; the client sees only the generic detail.
            Self::Internal(error) => {
                tracing::error!(error = format!("{error:#}"), "internal error")
            }
            Self::Unavailable(detail) => tracing::warn!(detail, "service unavailable"),
            _ => {}
        }
        let mut response = problem_response(&self.problem());
        if let Self::QueueFull { .. } = self {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_SECONDS));
        }
        if let Self::Unavailable(_) = self {
            response.headers_mut().insert(
                header::RETRY_AFTER,
                HeaderValue::from(RETRY_AFTER_UNAVAILABLE_SECONDS),
            );
            response
                .extensions_mut()
                .insert(super::metrics::DatabaseFailure);
        }
        if let Self::Unauthorized(_) = self {
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"tdsteer\""),
            );
        }
        if let Self::FitsBusy(_) | Self::FitMemoryBusy { .. } = self {
            response.headers_mut().insert(
                header::RETRY_AFTER,
                HeaderValue::from(FIT_RETRY_AFTER_SECONDS),
            );
        }
        if let Self::AssessmentsBusy(_) = self {
            response.headers_mut().insert(
                header::RETRY_AFTER,
                HeaderValue::from(ASSESSMENT_RETRY_AFTER_SECONDS),
            );
        }
        if let Self::UpgradeRequired(_) = self {
            let headers = response.headers_mut();
            headers.insert(header::UPGRADE, HeaderValue::from_static("websocket"));
            headers.insert(header::CONNECTION, HeaderValue::from_static("upgrade"));
        }
        response
    }
}

/// Response for a panic inside a handler (tower-http `CatchPanicLayer`): a problem+json 500.
#[derive(Debug, Clone, Copy, Default)]
pub struct PanicProblem;

impl tower_http::catch_panic::ResponseForPanic for PanicProblem {
    type ResponseBody = axum::body::Body;

    fn response_for_panic(
        &mut self,
        err: Box<dyn std::any::Any + Send + 'static>,
    ) -> axum::http::Response<Self::ResponseBody> {
        let message = err
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| err.downcast_ref::<&str>().copied())
            .unwrap_or("unknown panic");
        tracing::error!(panic = message, "handler panicked");
        problem_response(&ApiError::Internal(anyhow::anyhow!("panic")).problem())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(error: &ApiError) -> serde_json::Value {
        serde_json::to_value(error.problem()).expect("a problem serializes")
    }

    #[test]
    fn queue_full_is_a_429_with_retry_after() {
        let error = ApiError::QueueFull {
            queued: 7,
            bound: 8,
            adding: 3,
        };
        assert_eq!(
            body(&error),
            serde_json::json!({
                "type": "https://tdsteer.invalid/problems/queue-full",
                "title": "Too many queued runs",
                "status": 429,
                "detail": "7 runs are queued and the bound is 8; this job adds 3: retry later",
                "errors": [],
            })
        );
        let response = error.into_response();
        assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(
            response.headers().get(header::RETRY_AFTER),
            Some(&HeaderValue::from(RETRY_AFTER_SECONDS))
        );
        assert_eq!(
            response.headers().get(header::CONTENT_TYPE),
            Some(&HeaderValue::from_static(PROBLEM_JSON))
        );
    }

    #[test]
    fn reused_key_points_at_the_whole_body() {
        let error = ApiError::IdempotencyKeyReused("k-1".to_owned());
        assert_eq!(
            body(&error),
            serde_json::json!({
                "type": "https://tdsteer.invalid/problems/idempotency-key-reused",
                "title": "Idempotency key reused",
                "status": 422,
                "detail": "the Idempotency-Key \"k-1\" was used with a different body",
                "errors": [{"pointer": "", "detail": "the body differs from the one first sent with this key"}],
            })
        );
        assert!(
            error
                .into_response()
                .headers()
                .get(header::RETRY_AFTER)
                .is_none()
        );
    }

    #[test]
    fn a_database_failure_is_told_by_its_kind_with_retry_after() {
        let raw = "encountered unexpected or invalid data: error returned from database: \
                   (code: 13) database or disk is full";
        let error = ApiError::database("the database is not available", &raw);
        let p = error.problem();
        assert_eq!(p.status, 503);
        assert_eq!(
            p.detail,
            "the database is not available: disk full: no space left for the database"
        );
        assert!(!p.detail.contains("code"), "{}", p.detail);
        let response = error.into_response();
        assert_eq!(
            response.headers().get(header::RETRY_AFTER),
            Some(&HeaderValue::from(RETRY_AFTER_UNAVAILABLE_SECONDS))
        );
        // A lock held past the busy timeout, an extended I/O code, a text without a code.
        let detail = |raw: &str| ApiError::database("x", &raw).problem().detail;
        assert_eq!(
            detail("error returned from database: (code: 5) database is locked"),
            "x: the database is locked by another connection"
        );
        // sqlx's pool timeout names no lock: on PostgreSQL it is most often a server that
        // cannot be reached.
        assert_eq!(
            detail("pool timed out while waiting for an open connection"),
            "x: no database connection came free in time (the database is busy, or its \
             server cannot be reached)"
        );
        assert_eq!(
            detail("(code: 4874) disk I/O error"),
            "x: the database file could not be read or written (I/O error)"
        );
        assert_eq!(
            detail("error with configuration: no such table: evaluations"),
            "x: the database failed"
        );
    }

    #[test]
    fn not_ready_is_a_409_with_its_detail() {
        let error = ApiError::NotReady("run 2 of job j is queued: no trace".to_owned());
        let p = error.problem();
        assert_eq!(
            (
                p.status,
                p.kind.as_str(),
                p.title.as_str(),
                p.detail.as_str()
            ),
            (
                409,
                "https://tdsteer.invalid/problems/not-ready",
                "No result yet",
                "run 2 of job j is queued: no trace"
            )
        );
        assert!(p.errors.is_empty());
    }
}
