//! Bodies other than fits: a declared `Content-Length` past `--max-body-bytes` is refused
//! before any of the body is read (snapshots in JSON and protobuf, job submissions); a job
//! that could never fit the queue is a 422 naming the bound; `validate_only` with
//! `view=summary` answers the counts without the resolved specs.

use crate::common;

use std::time::{Duration, Instant};

use common::{TestApp, pointers, problem};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Send a head declaring `length` bytes and none of them; the answer's status line and how
/// long it took.
async fn declare_only(
    app: &TestApp,
    path: &str,
    content_type: &str,
    length: u64,
) -> (String, Duration) {
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    let started = Instant::now();
    stream
        .write_all(
            format!(
                "POST {path} HTTP/1.1\r\nHost: localhost\r\nContent-Type: {content_type}\r\n\
                 Content-Length: {length}\r\n\r\n"
            )
            .as_bytes(),
        )
        .await
        .expect("written");
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(5), stream.read(&mut buf))
        .await
        .expect("an answer before the body timeout")
        .expect("read");
    let text = String::from_utf8_lossy(&buf[..n]).into_owned();
    (text, started.elapsed())
}

#[tokio::test]
async fn a_declared_length_over_the_limit_is_413_before_reading() {
    let app = TestApp::builder()
        .max_body_bytes(64 * 1024)
        .configure(|c| c.body_read_timeout = Duration::from_secs(30))
        .spawn()
        .await;
    for (path, content_type) in [
        ("/v1/snapshots/evaluate", "application/json"),
        (
            "/v1/snapshots/evaluate",
            "application/x-protobuf; proto=osi3.GroundTruth",
        ),
        ("/v1/jobs", "application/json"),
        ("/v1/scenarios/run", "application/json"),
    ] {
        let (answer, took) = declare_only(&app, path, content_type, 64 * 1024 + 1).await;
        assert!(
            answer.starts_with("HTTP/1.1 413"),
            "{path} {content_type}: {answer}"
        );
        assert!(answer.contains("65536 bytes"), "{answer}");
        assert!(took < Duration::from_secs(2), "{path}: {took:?}");
    }
    // At the limit the body is awaited (and stalls: the body timeout would answer).
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    stream
        .write_all(
            b"POST /v1/jobs HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n\
              Content-Length: 65536\r\n\r\n",
        )
        .await
        .expect("written");
    let mut buf = [0u8; 64];
    assert!(
        tokio::time::timeout(Duration::from_millis(500), stream.read(&mut buf))
            .await
            .is_err(),
        "a body within the limit must be read, not refused"
    );
}

fn short(speed_kmh: f64) -> Value {
    json!({"builtin": "step_steer", "speed_kmh": speed_kmh, "duration": 2.0})
}

#[tokio::test]
async fn a_job_larger_than_the_queue_can_hold_is_422_with_the_bound() {
    let app = TestApp::builder()
        .configure(|c| c.jobs.max_queued_runs = 3)
        .spawn()
        .await;
    let too_big = json!({"scenarios": [short(30.0), short(40.0), short(50.0), short(60.0)]});
    let response = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&too_big)
        .send()
        .await
        .expect("sent");
    assert!(response.headers().get("retry-after").is_none());
    let p = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(pointers(&p), vec![""]);
    let detail = p["errors"][0]["detail"].as_str().expect("a detail");
    assert!(
        detail.contains("4 runs") && detail.contains("at most 3"),
        "{detail}"
    );
    // Exactly the bound is accepted.
    let response = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&json!({"scenarios": [short(30.0), short(40.0), short(50.0)]}))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::ACCEPTED);
}

#[tokio::test]
async fn validate_only_summary_has_the_counts_and_no_specs() {
    let app = TestApp::spawn().await;
    let body = json!({
        "scenarios": [short(40.0)],
        "sweep": {"base": {"builtin": "tight_gap", "duration": 3.0},
                  "vary": {"gap": [0.2, 0.4], "driver.sensitivity_gain": [0.5, 1.0]}},
        "max_speed": {"base": {"builtin": "tight_gap"}, "vary": {"gap": [0.2]},
                      "min_kmh": 40.0, "max_kmh": 60.0, "resolution_kmh": 10.0}
    });
    let post = |query: &'static str| {
        app.client
            .post(app.url(&format!("/v1/jobs?{query}")))
            .json(&body)
            .send()
    };
    let full: Value = post("validate_only=true")
        .await
        .expect("sent")
        .json()
        .await
        .expect("JSON");
    assert_eq!(full["runs"], json!(6), "{full}");
    assert_eq!(full["specs"].as_array().map(Vec::len), Some(6));
    // 5 scenario runs and one scan of 40, 50 and 60 km/h.
    assert_eq!(full["simulations"], json!(8), "{full}");

    let response = post("validate_only=true&view=summary").await.expect("sent");
    assert_eq!(response.status(), StatusCode::OK);
    let summary: Value = response.json().await.expect("JSON");
    assert_eq!(summary, json!({"valid": true, "runs": 6, "simulations": 8}));

    let p = problem(
        post("validate_only=true&view=everything")
            .await
            .expect("sent"),
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/view"]);
    let list: Value = app.get("/v1/jobs").await.json().await.expect("a page");
    assert_eq!(list["items"], json!([]));
}
