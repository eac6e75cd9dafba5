//! What surprised a new user (issue 17): a cancelled job whose runs had all run, colour
//! codes in a redirected log, a database created by a `serve` that could not listen.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::common::TestApp;

/// A short built-in run: 2 s of the step steer.
fn short(speed_kmh: f64) -> Value {
    json!({"builtin": "step_steer", "speed_kmh": speed_kmh, "duration": 2.0})
}

async fn submit(app: &TestApp, runs: usize) -> String {
    let scenarios: Vec<Value> = (0..runs).map(|i| short(30.0 + i as f64)).collect();
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&json!({ "scenarios": scenarios }))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let job: Value = r.json().await.expect("a job");
    job["id"].as_str().expect("an id").to_owned()
}

async fn cancel(app: &TestApp, id: &str) -> Value {
    let r = app
        .client
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::OK);
    r.json().await.expect("a job")
}

async fn job(app: &TestApp, id: &str) -> Value {
    app.get(&format!("/v1/jobs/{id}"))
        .await
        .json()
        .await
        .expect("a job")
}

/// The test plays the worker (the app has none): it claims and finishes runs itself, so
/// that "in flight at the cancel" is exact rather than a race.
#[tokio::test]
async fn a_cancel_drops_the_runs_not_started_and_the_status_agrees_with_the_runs() {
    let app = TestApp::spawn().await;
    let queue = app.state.jobs.queue.clone();

    // Two runs, the first in flight: the second is dropped, the job is cancelled but not
    // finished until the first ends, and then counts it.
    let id = submit(&app, 2).await;
    let claim = queue.claim_next().await.expect("a claim").expect("a run");
    assert_eq!(claim.index, 0);
    let after = cancel(&app, &id).await;
    assert_eq!(after["status"], "cancelled");
    assert_eq!(
        after["progress"],
        json!({"completed": 0, "failed": 0, "cancelled": 1, "total": 2})
    );
    assert!(after["finished_at"].is_null(), "{after}");
    assert!(
        queue
            .fail_run(&claim, "ended by the test")
            .await
            .expect("stored")
    );
    let done = job(&app, &id).await;
    assert_eq!(done["status"], "cancelled");
    assert_eq!(
        done["progress"],
        json!({"completed": 0, "failed": 1, "cancelled": 1, "total": 2})
    );
    assert!(done["finished_at"].is_string(), "{done}");

    // One run, in flight: nothing is left to drop, the job is not cancelled and ends as
    // its run does.
    let id = submit(&app, 1).await;
    let claim = queue.claim_next().await.expect("a claim").expect("a run");
    let after = cancel(&app, &id).await;
    assert_eq!(after["status"], "running", "{after}");
    assert_eq!(after["progress"]["cancelled"], 0);
    assert!(
        queue
            .fail_run(&claim, "ended by the test")
            .await
            .expect("stored")
    );
    let done = job(&app, &id).await;
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(
        done["progress"],
        json!({"completed": 0, "failed": 1, "cancelled": 0, "total": 1})
    );
}

/// `tdsteer serve` on an address in use fails without creating the database.
#[test]
fn serve_on_a_port_in_use_fails_before_the_database_is_created() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let addr = taken.local_addr().expect("an address");
    let dir = tempfile::tempdir().expect("a directory");
    let db = dir.path().join("never.db");
    let out = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["serve", "--addr", &addr.to_string()])
        .env("TDSTEER_DATABASE_URL", format!("sqlite://{}", db.display()))
        .output()
        .expect("the binary runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("failed to listen on"), "{stderr}");
    assert!(!db.exists(), "the database was created");
}

/// A log that is not a terminal carries no ANSI escape codes; `tdsteer healthcheck`
/// passes against the running service, also once nobody reads its log any more.
#[test]
fn a_redirected_log_has_no_colour_codes() {
    let dir = tempfile::tempdir().expect("a directory");
    let db = dir.path().join("log.db");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["serve", "--addr", "127.0.0.1:0", "--workers", "1"])
        .env("TDSTEER_DATABASE_URL", format!("sqlite://{}", db.display()))
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let stderr = child.stderr.take().expect("piped");
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut lines = Vec::new();
    let mut reader = BufReader::new(stderr).lines();
    for line in reader.by_ref() {
        let line = line.expect("text");
        let listening = line.contains("tdsteer listening");
        lines.push(line);
        if listening || Instant::now() > deadline {
            break;
        }
    }
    // The log's reader goes away (a log collector that exited): the service must still
    // answer. Its request line then fails to write; the subscriber's own report of that
    // failure used to panic and the probe got an empty answer.
    drop(reader);
    let log = lines.join("\n");
    // The container's health check: the binary probes the running service.
    let addr = log
        .split_whitespace()
        .find_map(|word| word.strip_prefix("addr="))
        .map(str::to_owned);
    let probe = addr.as_ref().map(|addr| {
        Command::new(env!("CARGO_BIN_EXE_tdsteer"))
            .args(["healthcheck", "--addr", addr])
            .output()
            .expect("the probe runs")
    });
    child.kill().expect("stopped");
    let _ = child.wait();
    assert!(log.contains("tdsteer listening"), "{log}");
    assert!(!log.contains('\u{1b}'), "colour codes in {log:?}");
    let probe = probe.expect("the log names the address");
    assert!(probe.status.success(), "{probe:?}");
}
