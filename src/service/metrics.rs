//! Operability: `/metrics` in the Prometheus text format (0.0.4), the request id and the
//! one `info` line per request, and the write health `/readyz` reports.
//!
//! The exposition is written by hand: counters and gauges from atomics, histograms with
//! fixed buckets. Families:
//!
//! - `tdsteer_http_requests_total{method,route,status}`, and
//!   `tdsteer_http_request_duration_seconds{route}` (histogram, to the response head);
//! - `tdsteer_evaluations_pending` (evaluations waiting for the database writer's commit:
//!   its queue depth plus the batch in hand), `tdsteer_evaluations_stored_total`;
//! - `tdsteer_job_runs_queued`, `tdsteer_job_runs_running`, `tdsteer_job_runs_finished_total`
//!   (its `rate()` is runs/s);
//! - `tdsteer_fit_duration_seconds` (histogram of successful fit requests);
//! - `tdsteer_database_errors_total` (answers 503 because the database failed),
//!   `tdsteer_writes_failing` (1 while the last write failed);
//! - `tdsteer_connections_open`, `tdsteer_connections_accepted_total`,
//!   `tdsteer_connections_evicted_total`, `tdsteer_request_body_timeouts_total`,
//!   `tdsteer_request_timeouts_total`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use tracing::Instrument;

use super::error::{ApiError, Problem};
use super::state::AppState;

/// Upper bounds of the latency buckets, seconds.
pub const LATENCY_BUCKETS: [f64; 14] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
];
/// Upper bounds of the fit-duration buckets, seconds.
pub const FIT_BUCKETS: [f64; 10] = [0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0];

/// The request-id header, taken from the request when valid, made otherwise, and echoed.
pub const REQUEST_ID: &str = "x-request-id";

/// Job runs executing now (the workers' count; one process, one engine).
pub static RUNS_RUNNING: AtomicI64 = AtomicI64::new(0);
/// Job runs finished (succeeded or failed) since the start.
pub static RUNS_FINISHED: AtomicU64 = AtomicU64::new(0);

/// A histogram with fixed buckets.
#[derive(Debug, Clone)]
pub struct Histogram {
    bounds: &'static [f64],
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    /// An empty histogram over `bounds`.
    pub fn new(bounds: &'static [f64]) -> Self {
        Self {
            bounds,
            counts: vec![0; bounds.len()],
            sum: 0.0,
            count: 0,
        }
    }

    /// Count one observation.
    pub fn observe(&mut self, value: f64) {
        if let Some(i) = self.bounds.iter().position(|b| value <= *b) {
            self.counts[i] += 1;
        }
        self.sum += value;
        self.count += 1;
    }

    fn write(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        let mut cumulative = 0;
        for (bound, n) in self.bounds.iter().zip(&self.counts) {
            cumulative += n;
            let _ = writeln!(
                out,
                "{name}_bucket{{{labels}{sep}le=\"{bound}\"}} {cumulative}"
            );
        }
        let _ = writeln!(
            out,
            "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {}",
            self.count
        );
        let braces = if labels.is_empty() {
            String::new()
        } else {
            format!("{{{labels}}}")
        };
        let _ = writeln!(out, "{name}_sum{braces} {}", self.sum);
        let _ = writeln!(out, "{name}_count{braces} {}", self.count);
    }
}

/// The service's metrics; one per [`AppState`].
#[derive(Debug)]
pub struct Metrics {
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
    latency: Mutex<BTreeMap<String, Histogram>>,
    fits: Mutex<Histogram>,
    /// Evaluations handed to the writer and not yet committed.
    pub evaluations_pending: AtomicI64,
    /// Evaluations committed.
    pub evaluations_stored: AtomicU64,
    /// Answers 503 because the database failed.
    pub database_errors: AtomicU64,
    writes_failing: AtomicBool,
    write_error: Mutex<String>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            requests: Mutex::default(),
            latency: Mutex::default(),
            fits: Mutex::new(Histogram::new(&FIT_BUCKETS)),
            evaluations_pending: AtomicI64::new(0),
            evaluations_stored: AtomicU64::new(0),
            database_errors: AtomicU64::new(0),
            writes_failing: AtomicBool::new(false),
            write_error: Mutex::default(),
        }
    }
}

impl Metrics {
    /// Count a request.
    pub fn observe_request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        if let Ok(mut map) = self.requests.lock() {
            *map.entry((method.to_owned(), route.to_owned(), status))
                .or_default() += 1;
        }
        if let Ok(mut map) = self.latency.lock() {
            map.entry(route.to_owned())
                .or_insert_with(|| Histogram::new(&LATENCY_BUCKETS))
                .observe(seconds);
        }
        if method == "POST" && route == "/v1/drivers/{id}/fits" && status == 201 {
            if let Ok(mut h) = self.fits.lock() {
                h.observe(seconds);
            }
        }
    }

    /// Record the outcome of a write to the database: `/readyz` fails while the last one
    /// failed.
    pub fn record_write(&self, result: Result<(), &str>) {
        match result {
            // A load first: the common case writes nothing shared.
            Ok(()) => {
                if self.writes_failing.load(Ordering::Relaxed) {
                    self.writes_failing.store(false, Ordering::Relaxed);
                }
            }
            Err(error) => {
                if let Ok(mut message) = self.write_error.lock() {
                    error.clone_into(&mut message);
                }
                self.writes_failing.store(true, Ordering::Relaxed);
            }
        }
    }

    /// The error of the last write, if it failed.
    pub fn write_failure(&self) -> Option<String> {
        if !self.writes_failing.load(Ordering::Relaxed) {
            return None;
        }
        Some(
            self.write_error
                .lock()
                .map_or_else(|_| String::new(), |m| m.clone()),
        )
    }

    /// The exposition, with the queued runs counted by the caller (a database query).
    pub fn render(&self, state: &AppState, queued_runs: Option<u64>) -> String {
        let mut out = String::with_capacity(8192);
        family(
            &mut out,
            "tdsteer_http_requests_total",
            "counter",
            "HTTP requests answered",
        );
        if let Ok(map) = self.requests.lock() {
            for ((method, route, status), n) in map.iter() {
                let _ = writeln!(
                    out,
                    "tdsteer_http_requests_total{{method=\"{}\",route=\"{}\",status=\"{status}\"}} {n}",
                    escape(method),
                    escape(route)
                );
            }
        }
        family(
            &mut out,
            "tdsteer_http_request_duration_seconds",
            "histogram",
            "Time from the request head to the response head",
        );
        if let Ok(map) = self.latency.lock() {
            for (route, h) in map.iter() {
                h.write(
                    &mut out,
                    "tdsteer_http_request_duration_seconds",
                    &format!("route=\"{}\"", escape(route)),
                );
            }
        }
        family(
            &mut out,
            "tdsteer_fit_duration_seconds",
            "histogram",
            "Successful fit requests",
        );
        if let Ok(h) = self.fits.lock() {
            h.write(&mut out, "tdsteer_fit_duration_seconds", "");
        }
        let gauges: [(&str, &str, &str, f64); 12] = [
            (
                "tdsteer_evaluations_pending",
                "gauge",
                "Evaluations waiting for the database writer's commit",
                self.evaluations_pending.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_evaluations_stored_total",
                "counter",
                "Evaluations committed",
                self.evaluations_stored.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_job_runs_queued",
                "gauge",
                "Job runs queued (NaN when the database did not answer)",
                queued_runs.map_or(f64::NAN, |n| n as f64),
            ),
            (
                "tdsteer_job_runs_running",
                "gauge",
                "Job runs executing",
                RUNS_RUNNING.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_job_runs_finished_total",
                "counter",
                "Job runs finished, succeeded or failed (rate: runs/s)",
                RUNS_FINISHED.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_database_errors_total",
                "counter",
                "Requests answered 503 because the database failed",
                self.database_errors.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_writes_failing",
                "gauge",
                "1 while the last database write failed",
                if self.write_failure().is_some() {
                    1.0
                } else {
                    0.0
                },
            ),
            (
                "tdsteer_connections_open",
                "gauge",
                "HTTP connections open",
                state.server.open.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_connections_accepted_total",
                "counter",
                "HTTP connections accepted",
                state.server.accepted.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_connections_evicted_total",
                "counter",
                "Idle connections closed to make room under --max-connections",
                state.server.evicted.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_request_body_timeouts_total",
                "counter",
                "Requests answered 408: the body stalled or was too slow",
                state.server.body_timeouts.load(Ordering::Relaxed) as f64,
            ),
            (
                "tdsteer_request_timeouts_total",
                "counter",
                "Requests answered 503: the handler overran --request-timeout",
                state.server.request_timeouts.load(Ordering::Relaxed) as f64,
            ),
        ];
        for (name, kind, help, value) in gauges {
            family(&mut out, name, kind, help);
            let _ = writeln!(out, "{name} {}", number(value));
        }
        out
    }
}

fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

fn number(value: f64) -> String {
    if value.is_nan() {
        "NaN".to_owned()
    } else {
        format!("{value}")
    }
}

/// A label value escaped as the text format wants (`\`, `"`, newline).
fn escape(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// The Prometheus text format's media type.
pub const PROMETHEUS_TEXT: &str = "text/plain; version=0.0.4; charset=utf-8";

/// The metrics in the Prometheus text format.
#[utoipa::path(get, path = "/metrics", tag = "health",
    responses(
        (status = 200, description = "Prometheus text format 0.0.4: requests by route and \
            status, latency histograms, the writer's pending evaluations, job runs queued, \
            running and finished, fit durations, database errors, connections and timeouts",
            body = String, content_type = "text/plain"),
    ))]
pub async fn metrics(State(state): State<AppState>) -> Response {
    let queued = state.jobs.queue.queued_runs().await.ok();
    let body = state.metrics.render(&state, queued);
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static(PROMETHEUS_TEXT),
        )],
        body,
    )
        .into_response()
}

/// A request id from the client is kept when it is 1 to 128 visible ASCII characters.
fn valid_request_id(value: &HeaderValue) -> Option<String> {
    let text = value.to_str().ok()?;
    (!text.is_empty() && text.len() <= 128 && text.bytes().all(|b| b.is_ascii_graphic()))
        .then(|| text.to_owned())
}

/// The outermost middleware: the request id (taken or made, echoed, on every log line of
/// the request), the metrics and the `info` line.
pub async fn observe(State(state): State<AppState>, mut request: Request, next: Next) -> Response {
    let started = Instant::now();
    let id = request
        .headers()
        .get(REQUEST_ID)
        .and_then(valid_request_id)
        .unwrap_or_else(|| uuid::Uuid::now_v7().to_string());
    if let Ok(value) = HeaderValue::from_str(&id) {
        request.headers_mut().insert(REQUEST_ID, value);
    }
    let method = request.method().as_str().to_owned();
    let route = request.extensions().get::<MatchedPath>().map_or_else(
        || unmatched(request.uri().path()),
        |m| m.as_str().to_owned(),
    );
    let span = tracing::info_span!("request", request_id = %id);
    let mut response = next.run(request).instrument(span).await;
    let status = response.status();
    let latency = started.elapsed();
    if let Ok(value) = HeaderValue::from_str(&id) {
        response.headers_mut().insert(REQUEST_ID, value);
    }
    if status == StatusCode::SERVICE_UNAVAILABLE && is_database_failure(&response) {
        state
            .metrics
            .database_errors
            .fetch_add(1, Ordering::Relaxed);
    }
    state
        .metrics
        .observe_request(&method, &route, status.as_u16(), latency.as_secs_f64());
    tracing::info!(
        request_id = %id,
        method,
        route,
        status = status.as_u16(),
        latency_ms = latency.as_secs_f64() * 1e3,
        "request"
    );
    response
}

/// The route label of a request no route matched: the docs UI's files share one label,
/// everything else is `unmatched` (a path per unknown URL would grow without bound).
fn unmatched(path: &str) -> String {
    if path == super::openapi::DOCS_PATH || path.starts_with("/docs/") {
        "/docs".to_owned()
    } else if path == super::openapi::OPENAPI_PATH {
        path.to_owned()
    } else {
        "unmatched".to_owned()
    }
}

/// Marker on a 503 that the database caused (set by [`ApiError`]'s rendering).
#[derive(Debug, Clone, Copy)]
pub struct DatabaseFailure;

fn is_database_failure(response: &Response) -> bool {
    response.extensions().get::<DatabaseFailure>().is_some()
}

/// `/readyz`'s check: the database answers, and the last write did not fail.
pub async fn readiness(state: &AppState) -> Result<(), ApiError> {
    state
        .store
        .ping()
        .await
        .map_err(|e| ApiError::database("the database is unreachable", &e))?;
    if let Some(error) = state.metrics.write_failure() {
        return Err(ApiError::database(
            "the last write to the database failed",
            &error,
        ));
    }
    Ok(())
}

/// A problem for a 503 the server itself makes (not the database's).
pub fn overload_problem(detail: String) -> Problem {
    Problem {
        kind: "https://tdsteer.invalid/problems/timeout".to_owned(),
        title: "Request timeout".to_owned(),
        status: 503,
        detail,
        errors: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative() {
        let mut h = Histogram::new(&[0.125, 1.0]);
        for v in [0.0625, 0.125, 0.5, 2.0] {
            h.observe(v);
        }
        let mut out = String::new();
        h.write(&mut out, "x", "route=\"/a\"");
        assert_eq!(
            out,
            "x_bucket{route=\"/a\",le=\"0.125\"} 2\nx_bucket{route=\"/a\",le=\"1\"} 3\n\
             x_bucket{route=\"/a\",le=\"+Inf\"} 4\nx_sum{route=\"/a\"} 2.6875\nx_count{route=\"/a\"} 4\n"
        );
    }

    #[test]
    fn request_ids_are_kept_only_when_sane() {
        assert_eq!(
            valid_request_id(&HeaderValue::from_static("abc-123")),
            Some("abc-123".to_owned())
        );
        assert_eq!(valid_request_id(&HeaderValue::from_static("a b")), None);
        assert_eq!(valid_request_id(&HeaderValue::from_static("")), None);
        let long = "x".repeat(129);
        assert_eq!(
            valid_request_id(&HeaderValue::from_str(&long).expect("a value")),
            None
        );
        assert_eq!(escape("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}
