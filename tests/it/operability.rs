//! `/metrics` in the Prometheus text format, `x-request-id` taken or made and echoed, the
//! one `info` line per request (the real binary's log), and `/readyz` failing while writes
//! fail (a real lock held on the real SQLite file).

use crate::common;

use std::io::Read;
use std::process::Stdio;
use std::str::FromStr;
use std::time::Duration;

use common::{TestApp, empty_snapshot, problem};
use reqwest::{Method, StatusCode};
use sqlx::ConnectOptions;
use tdsteer::service::auth::{Scope, new_key};

/// The value of the sample `line_start` (name and labels) in an exposition.
fn sample(text: &str, line_start: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(line_start)?.strip_prefix(' '))
        .and_then(|v| v.parse().ok())
}

#[tokio::test]
async fn metrics_count_requests_by_route_and_status() {
    let app = TestApp::spawn().await;
    for _ in 0..3 {
        assert_eq!(app.get("/v1/jobs").await.status(), StatusCode::OK);
    }
    assert_eq!(
        app.get("/v1/jobs/not-a-uuid").await.status(),
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        app.evaluate(&empty_snapshot()).await.status(),
        StatusCode::OK
    );
    assert_eq!(
        app.get("/no/such/path").await.status(),
        StatusCode::NOT_FOUND
    );

    let response = app.get("/metrics").await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        common::content_type(&response),
        "text/plain; version=0.0.4; charset=utf-8"
    );
    let text = response.text().await.expect("text");
    let get = |l: &str| sample(&text, l);
    assert_eq!(
        get(r#"tdsteer_http_requests_total{method="GET",route="/v1/jobs",status="200"}"#),
        Some(3.0),
        "{text}"
    );
    assert_eq!(
        get(r#"tdsteer_http_requests_total{method="GET",route="/v1/jobs/{id}",status="404"}"#),
        Some(1.0)
    );
    assert_eq!(
        get(r#"tdsteer_http_requests_total{method="GET",route="unmatched",status="404"}"#),
        Some(1.0)
    );
    assert_eq!(
        get(r#"tdsteer_http_request_duration_seconds_count{route="/v1/jobs"}"#),
        Some(3.0)
    );
    assert_eq!(
        get(r#"tdsteer_http_request_duration_seconds_bucket{route="/v1/jobs",le="+Inf"}"#),
        Some(3.0)
    );
    assert_eq!(get("tdsteer_evaluations_stored_total"), Some(1.0));
    assert_eq!(get("tdsteer_evaluations_pending"), Some(0.0));
    assert_eq!(get("tdsteer_job_runs_queued"), Some(0.0));
    assert_eq!(get("tdsteer_writes_failing"), Some(0.0));
    assert_eq!(get("tdsteer_database_errors_total"), Some(0.0));
    assert!(get("tdsteer_connections_open").is_some_and(|n| n >= 1.0));
    for family in [
        "tdsteer_fit_duration_seconds",
        "tdsteer_job_runs_running",
        "tdsteer_job_runs_finished_total",
    ] {
        assert!(text.contains(&format!("# TYPE {family} ")), "{family}");
    }
    // Every sample line is `name{labels} value` with a number.
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let value = line.rsplit(' ').next().expect("a value");
        assert!(
            value.parse::<f64>().is_ok() || value == "NaN",
            "bad sample line {line:?}"
        );
    }
}

#[tokio::test]
async fn metrics_need_a_read_key_when_keys_are_configured() {
    let (read, line) = new_key(Scope::Read, "");
    let app = TestApp::builder()
        .configure(move |c| c.api_keys = Some(line))
        .spawn()
        .await;
    problem(app.get("/metrics").await, StatusCode::UNAUTHORIZED).await;
    let response = app.send_as(Method::GET, "/metrics", &read, None).await;
    assert_eq!(response.status(), StatusCode::OK);
}

#[tokio::test]
async fn the_request_id_is_taken_or_made_and_echoed() {
    let app = TestApp::spawn().await;
    let response = app
        .get_with("/healthz", "x-request-id", "trace-me-42")
        .await;
    assert_eq!(response.headers()["x-request-id"], "trace-me-42");
    // Also on problems.
    let response = app.get_with("/v1/jobs/x", "x-request-id", "bad-one").await;
    assert_eq!(response.headers()["x-request-id"], "bad-one");
    let made = app.get("/healthz").await;
    let id = made.headers()["x-request-id"]
        .to_str()
        .expect("ASCII")
        .to_owned();
    assert!(uuid::Uuid::parse_str(&id).is_ok(), "{id}");
    let again = app.get("/healthz").await;
    assert_ne!(again.headers()["x-request-id"].to_str().expect("ASCII"), id);
    // A value too long to be an id is replaced.
    let long = "x".repeat(200);
    let response = app.get_with("/healthz", "x-request-id", &long).await;
    let echoed = response.headers()["x-request-id"].to_str().expect("ASCII");
    assert!(uuid::Uuid::parse_str(echoed).is_ok(), "{echoed}");
}

/// The real binary at the default `info` level logs one line per request with the method,
/// route, status, latency and request id.
#[tokio::test]
async fn one_info_line_per_request() {
    let dir = tempfile::tempdir().expect("a directory");
    let port = common::free_port();
    let mut child = common::serve_command(port, &dir.path().join("log.db"))
        .env("RUST_LOG", "info")
        .env_remove("TDSTEER_API_KEYS_FILE")
        .stderr(Stdio::piped())
        .spawn()
        .expect("serve starts");
    let client = reqwest::Client::new();
    let base = format!("http://127.0.0.1:{port}");
    common::wait_ready(&client, &base).await;
    let response = client
        .get(format!(
            "{base}/v1/jobs/00000000-0000-0000-0000-000000000000"
        ))
        .header("x-request-id", "log-line-7")
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = child.kill();
    let _ = child.wait();
    let mut log = String::new();
    child
        .stderr
        .take()
        .expect("piped")
        .read_to_string(&mut log)
        .expect("the log");
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("log-line-7") && l.contains("INFO"))
        .collect();
    assert_eq!(lines.len(), 1, "{log}");
    let line = lines[0];
    for part in [
        "method=\"GET\"",
        "route=\"/v1/jobs/{id}\"",
        "status=404",
        "latency_ms=",
        "request_id=log-line-7",
    ] {
        assert!(line.contains(part), "{part} missing from {line}");
    }
}

/// A write lock held by another process's connection past the busy timeout makes the
/// evaluation's write fail: 503 with `Retry-After`, `/readyz` 503 until a write succeeds.
#[tokio::test]
async fn readyz_fails_while_writes_fail() {
    let app = TestApp::spawn().await;
    assert_eq!(app.get("/readyz").await.status(), StatusCode::OK);
    let url = app.state.config.database.clone();
    let mut blocker = sqlx::sqlite::SqliteConnectOptions::from_str(&url)
        .expect("the URL")
        .connect()
        .await
        .expect("a second connection");
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut blocker)
        .await
        .expect("the write lock");

    let response = app.evaluate(&empty_snapshot()).await;
    assert_eq!(response.headers()["retry-after"], "5");
    problem(response, StatusCode::SERVICE_UNAVAILABLE).await;
    let response = app.get("/readyz").await;
    assert_eq!(response.headers()["retry-after"], "5");
    let p = problem(response, StatusCode::SERVICE_UNAVAILABLE).await;
    assert!(
        p["detail"]
            .as_str()
            .is_some_and(|d| d.contains("last write")),
        "{p}"
    );
    let text = app.get("/metrics").await.text().await.expect("text");
    assert_eq!(sample(&text, "tdsteer_writes_failing"), Some(1.0));
    assert!(sample(&text, "tdsteer_database_errors_total").is_some_and(|n| n >= 1.0));

    sqlx::query("ROLLBACK")
        .execute(&mut blocker)
        .await
        .expect("released");
    let response = app.evaluate(&empty_snapshot()).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(app.get("/readyz").await.status(), StatusCode::OK);
}
