//! Everything stored in PostgreSQL (`serve --database postgres://…`) with real processes:
//! two `serve` processes on one database, each evaluation acknowledged by either readable
//! through both and stored once, profiles and jobs shared; assessments stored and read back;
//! retention by count across processes.
//!
//! Every test starts its own server (tests/it/common/postgres.rs) and is skipped, with one
//! line, where none can be started (unless `TDSTEER_REQUIRE_POSTGRES=1`).

use crate::common;

use std::collections::HashSet;
use std::time::{Duration, Instant};

use common::TestApp;
use common::postgres::PgServer;
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::service::examples::tight_gap_assessment;

use crate::common::free_port;
use crate::postgres_jobs::{Proc, get_json, ready};

/// `serve --database <pg> --workers N` on a free port; its base URL.
fn serve(pg: &PgServer, workers: usize, extra: &[&str]) -> (Proc, String) {
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let url = pg.url();
    let workers = workers.to_string();
    let mut args = vec![
        "serve",
        "--addr",
        &addr,
        "--database",
        &url,
        "--workers",
        &workers,
    ];
    args.extend_from_slice(extra);
    (Proc::spawn(&args), format!("http://{addr}"))
}

fn snapshot(session: &str, time: f64, driver_id: Option<&str>) -> Value {
    let mut body = common::four_obstacles_two_edges();
    body["session"] = json!(session);
    body["time"] = json!(time);
    if let Some(id) = driver_id {
        body["driver_id"] = json!(id);
    }
    body
}

/// Every evaluation of `session` through `base`, page by page (page size 7, so the cursors
/// cross many pages).
async fn session_ids(client: &reqwest::Client, base: &str, session: &str) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    let mut token: Option<String> = None;
    loop {
        let mut url = format!("{base}/v1/sessions/{session}/evaluations?page_size=7");
        if let Some(t) = &token {
            url.push_str(&format!("&page_token={t}"));
        }
        let page = get_json(client, url).await;
        for e in page["evaluations"].as_array().expect("evaluations") {
            out.push((
                e["id"].as_str().expect("an id").to_owned(),
                e["time"].as_f64().expect("a time"),
            ));
        }
        match page["next_page_token"].as_str() {
            Some(t) => token = Some(t.to_owned()),
            None => return out,
        }
    }
}

#[tokio::test]
async fn two_serve_processes_store_into_one_database_and_read_each_others_writes() {
    let Some(pg) = PgServer::start() else { return };
    let client = reqwest::Client::new();
    // A runs jobs, B only serves the API; neither has a --jobs-database: the jobs go to
    // --database too.
    let (_a, a) = serve(&pg, 1, &[]);
    let (_b, b) = serve(&pg, 0, &[]);
    ready(&client, &a).await;
    ready(&client, &b).await;

    // A profile created through A drives a snapshot posted through B.
    let created = client
        .post(format!("{a}/v1/drivers"))
        .json(&json!({"name": "shared"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(created.status(), StatusCode::CREATED);
    let driver: Value = created.json().await.expect("a profile");
    let driver_id = driver["id"].as_str().expect("an id").to_owned();
    let seen = get_json(&client, format!("{b}/v1/drivers/{driver_id}")).await;
    assert_eq!(seen["name"], "shared");

    // 400 evaluations, alternately through A and B, 16 at a time: every one acknowledged.
    const N: usize = 400;
    let mut acknowledged = Vec::with_capacity(N);
    for chunk in (0..N).collect::<Vec<_>>().chunks(16) {
        let posts = chunk.iter().map(|&i| {
            let base = if i % 2 == 0 { &a } else { &b };
            let driver = (i % 5 == 0).then_some(driver_id.as_str());
            client
                .post(format!("{base}/v1/snapshots/evaluate"))
                .json(&snapshot("fleet", i as f64 * 0.04, driver))
                .send()
        });
        for (response, &i) in futures::future::join_all(posts)
            .await
            .into_iter()
            .zip(chunk)
        {
            let response = response.expect("sent");
            assert_eq!(response.status(), StatusCode::OK, "evaluation {i}");
            let body: Value = response.json().await.expect("JSON");
            acknowledged.push((body["id"].as_str().expect("stored").to_owned(), i));
        }
    }

    // Through both processes: each acknowledged evaluation once, in time order, and by id.
    for base in [&a, &b] {
        let listed = session_ids(&client, base, "fleet").await;
        assert_eq!(listed.len(), N, "through {base}");
        let ids: HashSet<&str> = listed.iter().map(|(id, _)| id.as_str()).collect();
        assert_eq!(ids.len(), N, "no evaluation listed twice");
        for (id, _) in &acknowledged {
            assert!(ids.contains(id.as_str()), "{id} missing through {base}");
        }
        assert!(
            listed.windows(2).all(|w| w[0].1 < w[1].1),
            "time order through {base}"
        );
    }
    for (id, i) in acknowledged.iter().step_by(37) {
        let other = if i % 2 == 0 { &b } else { &a };
        let stored = get_json(&client, format!("{other}/v1/evaluations/{id}")).await;
        assert_eq!(stored["id"], json!(id));
        assert_eq!(stored["request"]["time"], json!(*i as f64 * 0.04));
    }

    // A job submitted through B with a key, replayed through A: one job, run by A's worker.
    let job = json!({"scenarios": [{"builtin": "tight_gap", "gap": 0.6, "dx": 30.0,
                                     "speed_kmh": 40.0, "duration": 2.0}]});
    let submit = |base: &str| {
        client
            .post(format!("{base}/v1/jobs"))
            .header("idempotency-key", "fleet-job")
            .json(&job)
            .send()
    };
    let first: Value = submit(&b).await.expect("sent").json().await.expect("a job");
    let again: Value = submit(&a).await.expect("sent").json().await.expect("a job");
    assert_eq!(first["id"], again["id"], "{first} {again}");
    let id = first["id"].as_str().expect("an id");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let j = get_json(&client, format!("{b}/v1/jobs/{id}")).await;
        if j["status"] == "succeeded" {
            break;
        }
        assert!(Instant::now() < deadline, "not finished: {j}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn retention_by_count_on_postgres_keeps_the_newest_across_processes() {
    let Some(pg) = PgServer::start() else { return };
    let client = reqwest::Client::new();
    let retention = ["--retain-evaluations", "5", "--retention-interval", "100ms"];
    let (_a, a) = serve(&pg, 0, &retention);
    let (_b, b) = serve(&pg, 0, &retention);
    ready(&client, &a).await;
    ready(&client, &b).await;
    let mut ids = Vec::new();
    for i in 0..12 {
        let base = if i % 2 == 0 { &a } else { &b };
        let body: Value = client
            .post(format!("{base}/v1/snapshots/evaluate"))
            .json(&snapshot("kept", f64::from(i), None))
            .send()
            .await
            .expect("sent")
            .json()
            .await
            .expect("JSON");
        ids.push(body["id"].as_str().expect("stored").to_owned());
    }
    let newest: Vec<String> = ids[7..].to_vec();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let listed: Vec<String> = session_ids(&client, &a, "kept")
            .await
            .into_iter()
            .map(|(id, _)| id)
            .collect();
        if listed == newest {
            break;
        }
        assert!(Instant::now() < deadline, "still {listed:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let gone = client
        .get(format!("{b}/v1/evaluations/{}", ids[0]))
        .send()
        .await
        .expect("sent");
    assert_eq!(gone.status(), StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn assessments_are_stored_and_read_back_on_postgres() {
    let Some(app) = TestApp::builder().postgres(true).try_spawn().await else {
        return;
    };
    let ideal = common::assess_ok(&app, &tight_gap_assessment("ideal")).await;
    let human = common::assess_ok(&app, &tight_gap_assessment("table4_driver_1")).await;
    // By id, per session in time order, and the plot drawn again from the stored input.
    common::assessments_read_back(&app, &ideal, &human).await;
}

/// `n` evaluations of `session` posted to `base` at once (times `from`, `from + 1`, …).
async fn post_many(
    client: &reqwest::Client,
    base: &str,
    session: &str,
    from: usize,
    n: usize,
) -> Vec<reqwest::Response> {
    let posts = (from..from + n).map(|i| {
        client
            .post(format!("{base}/v1/snapshots/evaluate"))
            .json(&snapshot(session, i as f64, None))
            .send()
    });
    futures::future::join_all(posts)
        .await
        .into_iter()
        .map(|r| r.expect("sent"))
        .collect()
}

/// The ids of `responses`, each asserted 200 with a stored id.
async fn stored_ids(responses: Vec<reqwest::Response>, when: &str) -> Vec<String> {
    let mut ids = Vec::with_capacity(responses.len());
    for response in responses {
        assert_eq!(response.status(), StatusCode::OK, "{when}");
        let body: Value = response.json().await.expect("JSON");
        ids.push(body["id"].as_str().expect("stored").to_owned());
    }
    ids
}

/// The evaluation writer keeps its connections between batches and the pool pings only
/// connections idle for a second or more (src/service/store/postgres.rs, `IDLE_PING`): a
/// server stopped at once (`pg_ctl -m immediate`, as a crash) makes the evaluations posted
/// meanwhile 503s, and after its restart the next evaluations are stored with no failure
/// (the broken connections the writer still keeps are pinged, being idle, and replaced),
/// and every evaluation acknowledged before the crash is still there.
#[tokio::test]
async fn evaluations_through_a_crashed_server_are_503_then_stored_after_its_restart() {
    let Some(pg) = PgServer::start() else { return };
    // No keep-alive: the outage takes about the server's idle timeout (10 s), and a
    // connection it closes just as the client reuses it is an error of the client's.
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .build()
        .expect("a client");
    let (_serve, base) = serve(&pg, 0, &[]);
    ready(&client, &base).await;

    // 32 at once: several batches in flight, so several of the writer's connections open.
    let before = stored_ids(post_many(&client, &base, "crash", 0, 32).await, "before").await;

    pg.stop();
    // One at a time: each takes the next of the writer's slots, whose connection (kept,
    // used a moment ago, so not pinged) is broken. The slots not used here keep theirs
    // until after the restart.
    for i in 0..2 {
        let response = post_many(&client, &base, "crash", 100 + i, 1).await;
        for response in response {
            let problem = common::problem(response, StatusCode::SERVICE_UNAVAILABLE).await;
            assert!(
                problem["detail"]
                    .as_str()
                    .is_some_and(|d| d.contains("database")),
                "{problem}"
            );
        }
    }
    // Down past IDLE_PING, so every connection kept from before is pinged before its reuse.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    pg.start_again().expect("the server restarts");

    // Twice 32 at once: every one stored, the first batch after the restart included.
    let mut after = stored_ids(post_many(&client, &base, "crash", 200, 32).await, "after").await;
    after.extend(stored_ids(post_many(&client, &base, "crash", 300, 32).await, "after").await);

    for id in before.iter().chain(&after) {
        let stored = get_json(&client, format!("{base}/v1/evaluations/{id}")).await;
        assert_eq!(stored["id"], json!(id), "{}", pg.log());
    }
    let listed = session_ids(&client, &base, "crash").await;
    assert_eq!(
        listed.len(),
        before.len() + after.len(),
        "none of the 503s stored"
    );
}
