//! The jobs API end to end: the real router and workers on an ephemeral port over a real
//! SQLite file, driven with reqwest. Short scenarios, coarse scans.
//!
//! The same suite runs twice (tests/it/main.rs): with the jobs in the SQLite file, and with
//! the jobs in a real PostgreSQL server started for each test (`http_jobs_postgres`), which
//! is skipped with one line where no server can be started. `super::JOBS_ON_POSTGRES` says
//! which.

use crate::common;

use std::time::{Duration, Instant};

use common::{content_type, pointers, problem};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::model::scenario::{ScenarioSpec, max_speed_scan};
use tdsteer::service::config::Config;
use tdsteer::service::{AppState, router};

struct App {
    base: String,
    client: reqwest::Client,
    state: AppState,
    _dir: tempfile::TempDir,
    _postgres: Option<common::postgres::PgServer>,
}

struct Options {
    workers: Option<usize>,
    max_queued_runs: u64,
    retain_jobs: Option<Duration>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            workers: Some(1),
            max_queued_runs: 10_000,
            retain_jobs: None,
        }
    }
}

/// The app, or `None` when the suite runs on PostgreSQL and no server can be started here
/// (the test is then skipped; the harness printed why).
async fn spawn_with(options: Options) -> Option<App> {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let url = format!("sqlite://{}", dir.path().join("jobs.db").display());
    let mut config = Config::with_database(url);
    let postgres = if super::JOBS_ON_POSTGRES {
        let server = common::postgres::PgServer::start()?;
        config.jobs_database = Some(server.url());
        Some(server)
    } else {
        None
    };
    config.jobs.max_queued_runs = options.max_queued_runs;
    config.jobs.retain_jobs = options.retain_jobs;
    let state = AppState::start(config).await.expect("the service starts");
    if let Some(n) = options.workers {
        state.jobs.start_workers(n).await.expect("workers start");
    }
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("an ephemeral port");
    let addr = listener.local_addr().expect("a bound address");
    let app = router(state.clone());
    tokio::spawn(async move { axum::serve(listener, app).await });
    Some(App {
        base: format!("http://{addr}"),
        client: reqwest::Client::new(),
        state,
        _dir: dir,
        _postgres: postgres,
    })
}

async fn spawn() -> Option<App> {
    spawn_with(Options::default()).await
}

/// An app whose queue is never drained (no workers).
async fn spawn_idle() -> Option<App> {
    spawn_with(Options {
        workers: None,
        ..Options::default()
    })
    .await
}

impl App {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.expect("sent")
    }

    async fn post(&self, path: &str, body: &Value) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("sent")
    }

    async fn submit(&self, body: &Value) -> Value {
        let r = self.post("/v1/jobs", body).await;
        assert_eq!(r.status(), StatusCode::ACCEPTED, "{:?}", r.text().await);
        r.json().await.expect("a job")
    }

    async fn job(&self, id: &str) -> Value {
        let r = self.get(&format!("/v1/jobs/{id}")).await;
        assert_eq!(r.status(), StatusCode::OK);
        r.json().await.expect("a job")
    }

    async fn wait_final(&self, id: &str) -> Value {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let job = self.job(id).await;
            let status = job["status"].as_str().unwrap_or_default();
            if ["succeeded", "failed", "cancelled"].contains(&status) {
                return job;
            }
            assert!(Instant::now() < deadline, "job {id} did not finish: {job}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

/// A short built-in run: 2 s of the step steer.
fn short(speed_kmh: f64) -> Value {
    json!({"builtin": "step_steer", "speed_kmh": speed_kmh, "duration": 2.0})
}

#[tokio::test]
async fn a_job_runs_and_its_results_read_back() {
    let Some(app) = spawn().await else { return };
    let r = app
        .post(
            "/v1/jobs",
            &json!({"scenarios": [short(40.0), short(60.0)]}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let location = r
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .expect("a Location")
        .to_owned();
    let job: Value = r.json().await.expect("a job");
    let id = job["id"].as_str().expect("an id").to_owned();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert_eq!(job["progress"]["total"], json!(2));

    let done = app.wait_final(&id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["progress"]["completed"], json!(2));
    assert!(done["started_at"].is_string() && done["finished_at"].is_string());
    assert!(done["error"].is_null());

    let runs: Value = app
        .get(&format!("/v1/jobs/{id}/runs"))
        .await
        .json()
        .await
        .expect("runs");
    let items = runs["items"].as_array().expect("items");
    assert_eq!(items.len(), 2);
    for (i, item) in items.iter().enumerate() {
        assert_eq!(item["index"], json!(i));
        assert_eq!(item["status"], "succeeded");
        assert!(item["summary"]["collided"].is_boolean());
        assert_eq!(item["summary"]["scenario"]["name"], "step_steer");
    }
    // Each run's stored summary is the one the model gives for its spec.
    let direct = ScenarioSpec::from_value(short(60.0))
        .and_then(|s| s.resolve())
        .and_then(|r| tdsteer::model::scenario::simulate(&r))
        .expect("runs");
    assert_eq!(
        items[1]["summary"]["max_lateral_acceleration"].as_f64(),
        Some(direct.summary.max_lateral_acceleration)
    );

    // The trace, as JSON columns and as CSV, agree with the model's own.
    let trace: Value = app
        .get(&format!("/v1/jobs/{id}/runs/1/trace"))
        .await
        .json()
        .await
        .expect("a trace");
    assert_eq!(trace["columns"][0], "t");
    assert_eq!(
        trace["columns"].as_array().map(Vec::len),
        Some(direct.trace.columns.len())
    );
    assert_eq!(
        trace["data"][0].as_array().map(Vec::len),
        Some(direct.trace.len())
    );
    let r = app
        .get(&format!("/v1/jobs/{id}/runs/1/trace?format=csv"))
        .await;
    assert!(content_type(&r).starts_with("text/csv"));
    assert_eq!(r.text().await.expect("text"), direct.trace.to_csv());

    for plot in ["trajectory.svg", "steering.svg", "task_difficulty.svg"] {
        let r = app.get(&format!("/v1/jobs/{id}/runs/0/plots/{plot}")).await;
        assert_eq!(r.status(), StatusCode::OK, "{plot}");
        assert_eq!(content_type(&r), "image/svg+xml");
        assert!(r.text().await.expect("svg").contains("<svg"));
    }
}

#[tokio::test]
async fn a_bad_spec_at_index_3_is_422_with_its_pointer_and_queues_nothing() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let mut scenarios: Vec<Value> = (0..5).map(|i| short(30.0 + f64::from(i))).collect();
    scenarios[3] = json!({
        "ego": {"position": [0.0, 0.0], "yaw": 0.0, "speed_kmh": 50.0},
        "duration": 2.0,
        "obstacles": [{"length": -4.0, "width": 1.6,
            "trajectory": {"type": "constant_velocity", "position": [40.0, 0.0]}}]
    });
    let p = problem(
        app.post("/v1/jobs", &json!({ "scenarios": scenarios }))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/scenarios/3/obstacles/0/length"]);

    // A field of the wrong type is caught by the body's own parsing, with its pointer.
    let p = problem(
        app.post("/v1/jobs", &json!({"scenarios": [short(30.0)], "sweep": 5}))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/sweep"]);
    // Over the duration limit.
    let p = problem(
        app.post(
            "/v1/jobs",
            &json!({"scenarios": [short(30.0), {"builtin": "step_steer", "duration": 500.0}]}),
        )
        .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/scenarios/1/duration"]);
    // An empty job.
    problem(
        app.post("/v1/jobs", &json!({})).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;

    let list: Value = app.get("/v1/jobs").await.json().await.expect("a page");
    assert_eq!(list["items"], json!([]));
    assert_eq!(app.state.jobs.queue.queued_runs().await.expect("counts"), 0);
}

#[tokio::test]
async fn validate_only_resolves_and_queues_nothing() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let body = json!({
        "scenarios": [short(40.0)],
        "sweep": {"base": {"builtin": "tight_gap", "duration": 3.0},
                  "vary": {"gap": [0.2, 0.4], "driver.sensitivity_gain": [0.5, 1.0]}},
    });
    let r = app.post("/v1/jobs?validate_only=true", &body).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["valid"], json!(true));
    assert_eq!(v["runs"], json!(5));
    let specs = v["specs"].as_array().expect("specs");
    assert_eq!(specs.len(), 5);
    assert_eq!(specs[0]["name"], "step_steer");
    // Defaults are filled: the sample time of the paper, 1/24 s.
    assert_eq!(specs[0]["sample_time"].as_f64(), Some(1.0 / 24.0));
    // Keys in name order, the last varying fastest: driver.sensitivity_gain, then gap.
    assert_eq!(specs[1]["driver"]["sensitivity_gain"].as_f64(), Some(0.5));
    assert_eq!(specs[2]["driver"]["sensitivity_gain"].as_f64(), Some(0.5));
    assert_eq!(specs[3]["driver"]["sensitivity_gain"].as_f64(), Some(1.0));
    let list: Value = app.get("/v1/jobs").await.json().await.expect("a page");
    assert_eq!(list["items"], json!([]));

    // A bad varied value points at the value.
    let bad = json!({"sweep": {"base": {"builtin": "tight_gap", "duration": 3.0},
                               "vary": {"gap": [0.2, -1.0]}}});
    let p = problem(
        app.post("/v1/jobs?validate_only=true", &bad).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/sweep/vary/gap/1"]);
    let p = problem(
        app.post("/v1/jobs?validate_only=maybe", &body).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/validate_only"]);
}

#[tokio::test]
async fn idempotency_key_same_body_same_job_different_body_422() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let body = json!({"scenarios": [short(40.0)]});
    let send = |body: Value, key: &'static str| {
        let request = app
            .client
            .post(app.url("/v1/jobs"))
            .header("idempotency-key", key)
            .json(&body);
        async move { request.send().await.expect("sent") }
    };
    let first = send(body.clone(), "k-1").await;
    assert_eq!(first.status(), StatusCode::ACCEPTED);
    let first: Value = first.json().await.expect("a job");
    // The same body, keys in another order: the same job.
    let reordered: Value = serde_json::from_str(
        r#"{"scenarios":[{"duration":2.0,"speed_kmh":40.0,"builtin":"step_steer"}]}"#,
    )
    .expect("json");
    let again = send(reordered, "k-1").await;
    assert_eq!(again.status(), StatusCode::ACCEPTED);
    let again: Value = again.json().await.expect("a job");
    assert_eq!(again["id"], first["id"]);

    let other = send(json!({"scenarios": [short(41.0)]}), "k-1").await;
    let p = problem(other, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        p["type"]
            .as_str()
            .is_some_and(|t| t.ends_with("idempotency-key-reused"))
    );

    // Another key is another job.
    let third: Value = send(body, "k-2").await.json().await.expect("a job");
    assert_ne!(third["id"], first["id"]);
    let list: Value = app.get("/v1/jobs").await.json().await.expect("a page");
    assert_eq!(list["items"].as_array().map(Vec::len), Some(2));
}

#[tokio::test]
async fn cancel_stops_queued_runs_and_keeps_the_job() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let job = app
        .submit(&json!({"scenarios": [short(30.0), short(40.0), short(50.0)]}))
        .await;
    let id = job["id"].as_str().expect("an id");
    assert_eq!(job["status"], "queued");
    let r = app
        .client
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::OK);
    let cancelled: Value = r.json().await.expect("a job");
    assert_eq!(cancelled["status"], "cancelled");
    assert!(cancelled["finished_at"].is_string());
    assert_eq!(
        cancelled["progress"]["cancelled"], 3,
        "every queued run counted"
    );
    let runs: Value = app
        .get(&format!("/v1/jobs/{id}/runs"))
        .await
        .json()
        .await
        .expect("runs");
    for run in runs["items"].as_array().expect("items") {
        assert_eq!(run["status"], "cancelled");
        assert!(run["summary"].is_null());
    }
    // Nothing is left for a worker; starting one changes nothing.
    assert_eq!(app.state.jobs.queue.queued_runs().await.expect("counts"), 0);
    app.state.jobs.start_workers(1).await.expect("workers");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(app.job(id).await["status"], "cancelled");
    // No trace for a cancelled run.
    problem(
        app.get(&format!("/v1/jobs/{id}/runs/0/trace")).await,
        StatusCode::CONFLICT,
    )
    .await;
}

#[tokio::test]
async fn cancelling_a_finished_job_keeps_its_results() {
    let Some(app) = spawn().await else { return };
    let job = app.submit(&json!({"scenarios": [short(30.0)]})).await;
    let id = job["id"].as_str().expect("an id");
    assert_eq!(app.wait_final(id).await["status"], "succeeded");
    let r = app
        .client
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .expect("sent");
    let after: Value = r.json().await.expect("a job");
    assert_eq!(after["status"], "succeeded");
    let r = app.get(&format!("/v1/jobs/{id}/runs/0/trace")).await;
    assert_eq!(r.status(), StatusCode::OK);
}

#[tokio::test]
async fn jobs_and_runs_are_paged() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let mut ids = Vec::new();
    for i in 0..5 {
        let job = app
            .submit(&json!({"scenarios": [short(30.0 + f64::from(i))]}))
            .await;
        ids.push(job["id"].as_str().expect("an id").to_owned());
    }
    let mut seen = Vec::new();
    let mut path = "/v1/jobs?page_size=2".to_owned();
    loop {
        let page: Value = app.get(&path).await.json().await.expect("a page");
        let items = page["items"].as_array().expect("items");
        assert!(items.len() <= 2);
        seen.extend(
            items
                .iter()
                .map(|j| j["id"].as_str().expect("id").to_owned()),
        );
        match page["next_page_token"].as_str() {
            Some(t) => path = format!("/v1/jobs?page_size=2&page_token={t}"),
            None => break,
        }
    }
    ids.reverse(); // newest first
    assert_eq!(seen, ids);

    // Filter by status.
    let cancel = app
        .client
        .post(app.url(&format!("/v1/jobs/{}/cancel", ids[0])))
        .send()
        .await
        .expect("sent");
    assert_eq!(cancel.status(), StatusCode::OK);
    let page: Value = app
        .get("/v1/jobs?status=cancelled")
        .await
        .json()
        .await
        .expect("a page");
    assert_eq!(page["items"].as_array().map(Vec::len), Some(1));
    assert_eq!(page["items"][0]["id"].as_str(), Some(ids[0].as_str()));
    let page: Value = app
        .get("/v1/jobs?status=queued")
        .await
        .json()
        .await
        .expect("a page");
    assert_eq!(page["items"].as_array().map(Vec::len), Some(4));
    for bad in [
        "status=done",
        "page_size=0",
        "page_size=x",
        "page_token=zzz",
    ] {
        problem(
            app.get(&format!("/v1/jobs?{bad}")).await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
    }

    // Runs of one job, paged by index.
    let job = app
        .submit(
            &json!({"sweep": {"base": short(30.0), "vary": {"speed_kmh": [30, 40, 50, 60, 70]}}}),
        )
        .await;
    let id = job["id"].as_str().expect("an id");
    let mut indexes = Vec::new();
    let mut path = format!("/v1/jobs/{id}/runs?page_size=2");
    loop {
        let page: Value = app.get(&path).await.json().await.expect("a page");
        for item in page["items"].as_array().expect("items") {
            indexes.push(item["index"].as_u64().expect("an index"));
            assert_eq!(item["status"], "queued");
            assert_eq!(
                item["vary"]["speed_kmh"].as_f64(),
                item["scenario"]["speed_kmh"].as_f64()
            );
        }
        match page["next_page_token"].as_str() {
            Some(t) => path = format!("/v1/jobs/{id}/runs?page_size=2&page_token={t}"),
            None => break,
        }
    }
    assert_eq!(indexes, vec![0, 1, 2, 3, 4]);
    // A jobs token is not a runs token.
    let jobs_page: Value = app
        .get("/v1/jobs?page_size=1")
        .await
        .json()
        .await
        .expect("a page");
    let token = jobs_page["next_page_token"].as_str().expect("a token");
    problem(
        app.get(&format!("/v1/jobs/{id}/runs?page_token={token}"))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
}

#[tokio::test]
async fn a_max_speed_job_is_one_run_per_cell_and_a_csv_table() {
    let Some(app) = spawn().await else { return };
    let job = app
        .submit(&json!({
            "scenarios": [short(50.0)],
            "max_speed": {"base": {"builtin": "tight_gap"}, "vary": {"gap": [0.2, 0.9]},
                          "min_kmh": 30, "max_kmh": 90, "resolution_kmh": 20}
        }))
        .await;
    assert_eq!(job["progress"]["total"], json!(3));
    let id = job["id"].as_str().expect("an id");
    let done = app.wait_final(id).await;
    assert_eq!(done["status"], "succeeded", "{done}");

    let runs: Value = app
        .get(&format!("/v1/jobs/{id}/runs"))
        .await
        .json()
        .await
        .expect("runs");
    for (k, gap) in [(1, 0.2), (2, 0.9)] {
        let run = &runs["items"][k];
        assert_eq!(run["kind"], "max_speed");
        let expected = max_speed_scan(
            |v| {
                ScenarioSpec::from_value(
                    json!({"builtin": "tight_gap", "gap": gap, "speed_kmh": v}),
                )?
                .resolve()
            },
            30.0,
            90.0,
            20.0,
        )
        .expect("scans");
        assert_eq!(
            run["summary"]["max_speed_kmh"],
            json!(expected.max_speed_kmh)
        );
        assert_eq!(run["summary"]["windows_kmh"], json!(expected.windows_kmh));
        assert_eq!(run["summary"]["speeds_scanned"], json!(4));
        let traced = run["summary"]["traced_speed_kmh"]
            .as_f64()
            .expect("a speed");
        assert_eq!(
            run["summary"]["scenario"]["ego"]["speed_kmh"].as_f64(),
            Some(traced)
        );
    }

    let r = app.get(&format!("/v1/jobs/{id}/runs?format=csv")).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(content_type(&r).starts_with("text/csv"));
    let text = r.text().await.expect("csv");
    let mut rows = csv::Reader::from_reader(text.as_bytes());
    let header = rows.headers().expect("a header").clone();
    assert_eq!(&header[0], "index");
    let gap = header
        .iter()
        .position(|h| h == "gap")
        .expect("a gap column");
    let max = header
        .iter()
        .position(|h| h == "max_speed_kmh")
        .expect("a max speed column");
    let records: Vec<csv::StringRecord> = rows.records().map(|r| r.expect("a row")).collect();
    assert_eq!(records.len(), 3);
    assert_eq!(&records[1][gap], "0.2");
    assert_eq!(&records[0][gap], "");
    assert_eq!(
        records[2][max].parse::<f64>().ok(),
        runs["items"][2]["summary"]["max_speed_kmh"].as_f64()
    );
    problem(
        app.get(&format!("/v1/jobs/{id}/runs?format=xml")).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
}

/// The events of an SSE body: (event, id, data).
fn sse_events(text: &str) -> Vec<(String, String, Value)> {
    text.split("\n\n")
        .filter_map(|block| {
            let mut event = None;
            let mut id = None;
            let mut data = None;
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    event = Some(v.trim().to_owned());
                } else if let Some(v) = line.strip_prefix("id:") {
                    id = Some(v.trim().to_owned());
                } else if let Some(v) = line.strip_prefix("data:") {
                    data = serde_json::from_str(v.trim()).ok();
                }
            }
            Some((event?, id?, data?))
        })
        .collect()
}

#[tokio::test]
async fn events_stream_progress_and_end_with_the_final_status() {
    let Some(app) = spawn().await else { return };
    let job = app
        .submit(&json!({"scenarios": [short(30.0), short(40.0), short(50.0)]}))
        .await;
    let id = job["id"].as_str().expect("an id");
    let r = app.get(&format!("/v1/jobs/{id}/events")).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(content_type(&r).starts_with("text/event-stream"));
    let text = tokio::time::timeout(Duration::from_secs(60), r.text())
        .await
        .expect("the stream ends")
        .expect("text");
    let events = sse_events(&text);
    let (last_event, last_id, last_data) = events.last().expect("events").clone();
    assert_eq!(last_event, "done");
    assert_eq!(last_id, "4");
    assert_eq!(last_data["status"], "succeeded");
    assert_eq!(last_data["progress"]["completed"], json!(3));
    let ids: Vec<u64> = events
        .iter()
        .map(|(_, id, _)| id.parse().expect("numeric ids"))
        .collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:?}");

    // Resuming after the progress event 2 gives only what follows it.
    let r = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/events")))
        .header("last-event-id", "2")
        .send()
        .await
        .expect("sent");
    let events = sse_events(&r.text().await.expect("text"));
    let ids: Vec<&str> = events.iter().map(|(_, id, _)| id.as_str()).collect();
    assert_eq!(ids, vec!["3", "4"]);
}

#[tokio::test]
async fn past_the_queue_bound_is_429_with_retry_after() {
    let Some(app) = spawn_with(Options {
        workers: None,
        max_queued_runs: 3,
        ..Options::default()
    })
    .await
    else {
        return;
    };
    app.submit(&json!({"scenarios": [short(30.0), short(40.0)]}))
        .await;
    let r = app
        .post(
            "/v1/jobs",
            &json!({"scenarios": [short(30.0), short(40.0)]}),
        )
        .await;
    assert!(r.headers().get("retry-after").is_some());
    let p = problem(r, StatusCode::TOO_MANY_REQUESTS).await;
    assert!(
        p["type"]
            .as_str()
            .is_some_and(|t| t.ends_with("queue-full"))
    );
    // One more run still fits.
    app.submit(&json!({"scenarios": [short(30.0)]})).await;
}

#[tokio::test]
async fn unknown_jobs_runs_and_plots_are_404() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let missing = "00000000-0000-4000-8000-000000000000";
    for path in [
        format!("/v1/jobs/{missing}"),
        "/v1/jobs/not-a-uuid".to_owned(),
        format!("/v1/jobs/{missing}/runs"),
        format!("/v1/jobs/{missing}/runs/0/trace"),
        format!("/v1/jobs/{missing}/events"),
    ] {
        problem(app.get(&path).await, StatusCode::NOT_FOUND).await;
    }
    let job = app.submit(&json!({"scenarios": [short(30.0)]})).await;
    let id = job["id"].as_str().expect("an id");
    problem(
        app.get(&format!("/v1/jobs/{id}/runs/7/trace")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    problem(
        app.get(&format!("/v1/jobs/{id}/runs/x/trace")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    problem(
        app.get(&format!("/v1/jobs/{id}/runs/0/plots/speed.svg"))
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;
    // Queued: no trace yet.
    problem(
        app.get(&format!("/v1/jobs/{id}/runs/0/trace")).await,
        StatusCode::CONFLICT,
    )
    .await;
    let cancel = app
        .client
        .post(app.url(&format!("/v1/jobs/{missing}/cancel")))
        .send()
        .await
        .expect("sent");
    problem(cancel, StatusCode::NOT_FOUND).await;

    // Delete: 204, then gone.
    let r = app
        .client
        .delete(app.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    problem(
        app.get(&format!("/v1/jobs/{id}")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    let r = app
        .client
        .delete(app.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .expect("sent");
    problem(r, StatusCode::NOT_FOUND).await;
    assert_eq!(app.state.jobs.queue.queued_runs().await.expect("counts"), 0);
}

#[tokio::test]
async fn finished_jobs_are_deleted_after_the_retention() {
    let Some(app) = spawn_with(Options {
        retain_jobs: Some(Duration::from_millis(100)),
        ..Options::default()
    })
    .await
    else {
        return;
    };
    let job = app.submit(&json!({"scenarios": [short(30.0)]})).await;
    let id = job["id"].as_str().expect("an id");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let r = app.get(&format!("/v1/jobs/{id}")).await;
        if r.status() == StatusCode::NOT_FOUND {
            break;
        }
        let job: Value = r.json().await.expect("a job");
        assert!(Instant::now() < deadline, "not deleted: {job}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn builtins_are_listed_with_their_defaults() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let list: Value = app
        .get("/v1/scenarios/builtins")
        .await
        .json()
        .await
        .expect("json");
    let tight = list
        .as_array()
        .expect("a list")
        .iter()
        .find(|b| b["name"] == "tight_gap")
        .expect("tight_gap");
    let gap = tight["parameters"]
        .as_array()
        .expect("parameters")
        .iter()
        .find(|p| p["name"] == "gap")
        .expect("gap");
    let default = tdsteer::model::scenario::builtins::TightGap::default().gap;
    assert_eq!(gap["default"].as_f64(), Some(default));
}

#[tokio::test]
async fn a_short_scenario_runs_at_once() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let r = app.post("/v1/scenarios/run", &short(50.0)).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.expect("json");
    let direct = ScenarioSpec::from_value(short(50.0))
        .and_then(|s| s.resolve())
        .and_then(|r| tdsteer::model::scenario::simulate(&r))
        .expect("runs");
    assert_eq!(v["summary"]["collided"], json!(direct.summary.collided));
    assert_eq!(v["trace"]["columns"][0], "t");
    assert_eq!(
        v["trace"]["data"][0].as_array().map(Vec::len),
        Some(direct.trace.len())
    );
    let p = problem(
        app.post(
            "/v1/scenarios/run",
            &json!({"builtin": "step_steer", "duration": 60.0}),
        )
        .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/duration"]);
    let p = problem(
        app.post("/v1/scenarios/run", &json!({"builtin": "no_such_thing"}))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(!pointers(&p).is_empty());
}

#[tokio::test]
async fn a_job_copies_a_stored_driver_profile_and_rejects_an_unknown_one() {
    let Some(app) = spawn_idle().await else {
        return;
    };
    let r = app
        .post(
            "/v1/drivers",
            &json!({"name": "subject 3", "notes": "simulator"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let id = r.json::<Value>().await.expect("json")["id"]
        .as_str()
        .expect("an id")
        .to_string();
    // A profile with no fit yet stands for the ideal driver (K_sen 1, TD_min 0).
    let body = json!({"scenarios": [{"builtin": "step_steer", "duration": 3.0,
                                     "driver": {"profile": id}}]});
    let r = app.post("/v1/jobs?validate_only=true", &body).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.expect("json");
    assert_eq!(
        v["specs"][0]["driver"]["sensitivity_gain"].as_f64(),
        Some(1.0)
    );
    assert_eq!(
        v["specs"][0]["driver"]["min_difficulty"].as_f64(),
        Some(0.0)
    );

    let unknown = json!({"scenarios": [{"builtin": "step_steer", "duration": 3.0,
                                        "driver": {"profile": "no-such-driver"}}]});
    let p = problem(
        app.post("/v1/jobs", &unknown).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/scenarios/0/driver/profile"]);
}

/// Query-string and path-parameter failures of the jobs routes are problem+json 422s
/// naming the parameter; the query is read after the path, the body after both.
#[tokio::test]
async fn malformed_query_strings_and_path_parameters_are_422_problems() {
    use reqwest::Method;
    let Some(app) = spawn_idle().await else {
        return;
    };
    let job = app.submit(&json!({"scenarios": [short(30.0)]})).await;
    let id = job["id"].as_str().expect("an id");
    for (method, path, pointer) in [
        (
            Method::GET,
            "/v1/jobs?status=queued&status=failed".to_owned(),
            "/status",
        ),
        (
            Method::GET,
            "/v1/jobs?page_token=j&page_token=j".to_owned(),
            "/page_token",
        ),
        (
            Method::POST,
            "/v1/jobs?validate_only=true&validate_only=true".to_owned(),
            "/validate_only",
        ),
        (Method::GET, "/v1/jobs/%FF".to_owned(), "/id"),
        (Method::DELETE, "/v1/jobs/%FF".to_owned(), "/id"),
        (Method::POST, "/v1/jobs/%FF/cancel".to_owned(), "/id"),
        (
            Method::GET,
            "/v1/jobs/%FF/runs?format=xml".to_owned(),
            "/id",
        ),
        (Method::GET, "/v1/jobs/%FF/events".to_owned(), "/id"),
        (
            Method::GET,
            format!("/v1/jobs/{id}/runs?format=csv&format=json"),
            "/format",
        ),
        (
            Method::GET,
            format!("/v1/jobs/{id}/runs/%FF/trace"),
            "/index",
        ),
        (
            Method::GET,
            format!("/v1/jobs/{id}/runs/0/trace?format=a&format=b"),
            "/format",
        ),
        (
            Method::GET,
            format!("/v1/jobs/{id}/runs/0/plots/%FF"),
            "/plot",
        ),
    ] {
        let found = common::parameter_problem(&app.client, method, app.url(&path)).await;
        assert_eq!(found, [pointer], "{path}");
    }
}
