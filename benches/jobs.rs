//! Jobs speed: submitting a 1,000-scenario job, and a 20-cell max-speed job through HTTP
//! against the same scan as `tdsteer table1` (the model's `table1`) in the same process.
//!
//! `cargo bench --bench jobs`. Targets: the submission answers in ≤ 100 ms; the HTTP job
//! takes ≤ 1.2× the CLI's Table 1 on the same machine. The scan is 20 → 250 km/h in
//! `TDSTEER_BENCH_STEP_KMH` (default 5) so a sample takes seconds, not minutes.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use serde_json::{Value, json};
use tdsteer::model::scenario::builtins::TightGap;
use tdsteer::model::scenario::spec::Settings;
use tdsteer::model::scenario::table1::{self, TABLE1_DX, TABLE1_GAPS};
use tdsteer::service::config::{Config, default_workers};
use tdsteer::service::{AppState, router};

struct App {
    base: String,
    client: reqwest::Client,
    _dir: tempfile::TempDir,
}

async fn app(workers: Option<usize>) -> App {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let url = format!("sqlite://{}", dir.path().join("bench.db").display());
    let mut config = Config::with_database(url);
    config.jobs.max_queued_runs = u64::MAX;
    let state = AppState::start(config).await.expect("the service starts");
    if let Some(n) = workers {
        state.jobs.start_workers(n).await.expect("workers start");
    }
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("a port");
    let addr = listener.local_addr().expect("an address");
    tokio::spawn(async move { axum::serve(listener, router(state)).await });
    App {
        base: format!("http://{addr}"),
        client: reqwest::Client::new(),
        _dir: dir,
    }
}

fn step_kmh() -> f64 {
    std::env::var("TDSTEER_BENCH_STEP_KMH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0)
}

fn submit_1000(c: &mut Criterion) {
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    // No workers: the queue only grows, the measure is the submission alone.
    let app = rt.block_on(app(None));
    let scenarios: Vec<Value> = (0..1000)
        .map(|i| {
            json!({"builtin": "tight_gap", "gap": 0.2 + f64::from(i % 8) * 0.1,
                   "dx": 20 + 10 * (i % 5), "speed_kmh": 40 + i % 100})
        })
        .collect();
    let body = serde_json::to_vec(&json!({ "scenarios": scenarios })).expect("json");
    let mut g = c.benchmark_group("jobs");
    g.sample_size(20);
    g.bench_function("submit_1000_scenarios", |b| {
        b.iter(|| {
            rt.block_on(async {
                let r = app
                    .client
                    .post(format!("{}/v1/jobs", app.base))
                    .header("content-type", "application/json")
                    .body(body.clone())
                    .send()
                    .await
                    .expect("sent");
                assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED);
                r.bytes().await.expect("a body")
            })
        })
    });
    g.finish();
}

fn max_speed_job_vs_cli(c: &mut Criterion) {
    let step = step_kmh();
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    let app = rt.block_on(app(Some(default_workers())));
    let body = json!({"max_speed": {
        "base": {"builtin": "tight_gap"},
        "vary": {"gap": TABLE1_GAPS, "dx": TABLE1_DX},
        "min_kmh": 20.0, "max_kmh": 250.0, "resolution_kmh": step,
    }});
    let mut g = c.benchmark_group("table1");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(30));
    g.bench_function(format!("cli_table1_step_{step}"), |b| {
        b.iter(|| {
            table1::table1(
                &TightGap::default(),
                &Settings::default(),
                20.0,
                250.0,
                step,
                None,
            )
            .expect("Table 1 runs")
        })
    });
    g.bench_function(format!("http_job_20_cells_step_{step}"), |b| {
        b.iter(|| {
            rt.block_on(async {
                let r = app
                    .client
                    .post(format!("{}/v1/jobs", app.base))
                    .json(&body)
                    .send()
                    .await
                    .expect("sent");
                assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED);
                let job: Value = r.json().await.expect("a job");
                let url = format!("{}/v1/jobs/{}", app.base, job["id"].as_str().expect("id"));
                let deadline = Instant::now() + Duration::from_secs(600);
                loop {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    let j: Value = app
                        .client
                        .get(&url)
                        .send()
                        .await
                        .expect("sent")
                        .json()
                        .await
                        .expect("a job");
                    if j["status"] == "succeeded" {
                        break;
                    }
                    assert!(j["status"] != "failed" && Instant::now() < deadline, "{j}");
                }
            })
        })
    });
    g.finish();
}

criterion_group!(benches, submit_1000, max_speed_job_vs_cli);
criterion_main!(benches);
