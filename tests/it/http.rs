//! The HTTP API end to end: the real router on an ephemeral port over a real SQLite file,
//! driven with reqwest. One test per endpoint behaviour and per error case.
//!
//! The same suite runs twice (tests/it/main.rs): on SQLite, and with everything stored in a
//! real PostgreSQL server started for each test (`http_postgres`, `--database
//! postgres://…`), skipped with one line where no server can be started.
//! `super::STORE_ON_POSTGRES` says which.

use crate::common;

use std::time::Duration;

use common::{TestApp, empty_snapshot, four_obstacles_two_edges, pointers, problem};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::service::config::Retention;

/// The app on this suite's backend, or `None` (the test is skipped) when that is PostgreSQL
/// and no server can be started here.
async fn spawn() -> Option<TestApp> {
    builder().try_spawn().await
}

/// A builder on this suite's backend.
fn builder() -> common::TestAppBuilder {
    TestApp::builder().postgres(super::STORE_ON_POSTGRES)
}

async fn assert_422_at(app: &TestApp, body: &Value, pointer: &str) -> Value {
    let p = problem(app.evaluate(body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        pointers(&p).iter().any(|q| q == pointer),
        "expected pointer {pointer} in {p}"
    );
    p
}

#[tokio::test]
async fn health_and_readiness() {
    let Some(app) = spawn().await else { return };
    let r = app.get("/healthz").await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().await.expect("json")["status"], "ok");
    let r = app.get("/readyz").await;
    assert_eq!(r.status(), StatusCode::OK);
}

#[tokio::test]
async fn readyz_is_503_when_the_database_is_gone() {
    let Some(app) = spawn().await else { return };
    app.state.store.pool().close().await;
    problem(app.get("/readyz").await, StatusCode::SERVICE_UNAVAILABLE).await;
}

#[tokio::test]
async fn body_that_is_not_json_is_400() {
    let Some(app) = spawn().await else { return };
    problem(
        app.evaluate_raw("this is not json", "application/json")
            .await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    // Truncated after a wrongly typed field: still a syntax problem, not a field problem.
    problem(
        app.evaluate_raw(r#"{"ego": 5, "obst"#, "application/json")
            .await,
        StatusCode::BAD_REQUEST,
    )
    .await;
}

#[tokio::test]
async fn number_out_of_range_is_400() {
    let Some(app) = spawn().await else { return };
    let body = r#"{"ego":{"position":{"x":0,"y":0},"yaw":1e999,"velocity":{"x":20,"y":0}}}"#;
    problem(
        app.evaluate_raw(body, "application/json").await,
        StatusCode::BAD_REQUEST,
    )
    .await;
}

#[tokio::test]
async fn wrong_content_type_is_415() {
    let Some(app) = spawn().await else { return };
    let body = serde_json::to_string(&empty_snapshot()).expect("json");
    problem(
        app.evaluate_raw(body.clone(), "text/plain").await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;
    // Parameters and +json suffixes are accepted.
    let r = app
        .evaluate_raw(body, "application/json; charset=utf-8")
        .await;
    assert_eq!(r.status(), StatusCode::OK);
}

#[tokio::test]
async fn missing_ego_is_422_at_ego() {
    let Some(app) = spawn().await else { return };
    assert_422_at(&app, &json!({"obstacles": []}), "/ego").await;
}

#[tokio::test]
async fn missing_ego_position_x_is_422_at_its_pointer() {
    let Some(app) = spawn().await else { return };
    let mut body = empty_snapshot();
    body["ego"]["position"] = json!({"y": 0.0});
    assert_422_at(&app, &body, "/ego/position/x").await;
}

#[tokio::test]
async fn wrong_type_and_unknown_field_are_422_at_their_pointers() {
    let Some(app) = spawn().await else { return };
    let mut body = empty_snapshot();
    body["ego"]["yaw"] = json!("north");
    assert_422_at(&app, &body, "/ego/yaw").await;
    let mut body = empty_snapshot();
    body["ego"]["yawrate"] = json!(0.1);
    assert_422_at(&app, &body, "/ego/yawrate").await;
    let mut body = four_obstacles_two_edges();
    body["road_edges"][1]["side"] = json!("up");
    assert_422_at(&app, &body, "/road_edges/1/side").await;
}

#[tokio::test]
async fn negative_and_zero_sizes_are_422_every_one_listed() {
    let Some(app) = spawn().await else { return };
    let mut body = four_obstacles_two_edges();
    body["ego"]["width"] = json!(-1.7);
    body["obstacles"][2]["length"] = json!(0.0);
    body["ego"]["vehicle"] = json!({"mass": -1500.0});
    let p = assert_422_at(&app, &body, "/ego/width").await;
    let ps = pointers(&p);
    assert!(ps.contains(&"/obstacles/2/length".to_owned()), "{p}");
    assert!(ps.contains(&"/ego/vehicle/mass".to_owned()), "{p}");
    assert_eq!(ps.len(), 3, "{p}");
}

#[tokio::test]
async fn non_positive_sample_time_is_422() {
    let Some(app) = spawn().await else { return };
    for ts in [0.0, -0.04] {
        let mut body = empty_snapshot();
        body["sample_time"] = json!(ts);
        assert_422_at(&app, &body, "/sample_time").await;
    }
}

#[tokio::test]
async fn road_edge_with_one_point_is_422() {
    let Some(app) = spawn().await else { return };
    let mut body = four_obstacles_two_edges();
    body["road_edges"][0]["points"] = json!([{"x": 0.0, "y": 5.0}]);
    assert_422_at(&app, &body, "/road_edges/0/points").await;
}

#[tokio::test]
async fn more_than_1000_obstacles_is_422() {
    let Some(app) = spawn().await else { return };
    let obstacle = |i: usize| {
        json!({"id": format!("o{i}"), "position": {"x": 50.0 + 10.0 * i as f64, "y": 0.0},
               "yaw": 0.0, "velocity": {"x": 0.0, "y": 0.0}, "length": 4.4, "width": 1.7})
    };
    let mut body = empty_snapshot();
    body["store"] = json!(false);
    body["obstacles"] = (0..1001).map(obstacle).collect();
    assert_422_at(&app, &body, "/obstacles").await;
    body["obstacles"] = (0..1000).map(obstacle).collect();
    assert_eq!(app.evaluate(&body).await.status(), StatusCode::OK);
}

#[tokio::test]
async fn duplicate_ids_are_422() {
    let Some(app) = spawn().await else { return };
    let mut body = four_obstacles_two_edges();
    body["road_edges"][1]["id"] = json!("lead");
    assert_422_at(&app, &body, "/road_edges/1/id").await;
}

#[tokio::test]
async fn body_over_the_limit_is_413() {
    let Some(app) = builder().max_body_bytes(1024).try_spawn().await else {
        return;
    };
    let mut body = four_obstacles_two_edges();
    body["session"] = json!("x".repeat(2000));
    problem(app.evaluate(&body).await, StatusCode::PAYLOAD_TOO_LARGE).await;
    // Under the limit it is fine.
    assert_eq!(
        app.evaluate(&empty_snapshot()).await.status(),
        StatusCode::OK
    );
}

#[tokio::test]
async fn unknown_evaluation_is_404() {
    let Some(app) = spawn().await else { return };
    problem(
        app.get("/v1/evaluations/7d3c2d0e-8a56-4b7e-9b0e-3f1f2f9b1c11")
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;
    problem(
        app.get("/v1/evaluations/not-a-uuid").await,
        StatusCode::NOT_FOUND,
    )
    .await;
}

#[tokio::test]
async fn unknown_path_is_404_and_wrong_method_is_405_as_problems() {
    let Some(app) = spawn().await else { return };
    problem(app.get("/v1/nothing-here").await, StatusCode::NOT_FOUND).await;
    problem(
        app.get("/v1/snapshots/evaluate").await,
        StatusCode::METHOD_NOT_ALLOWED,
    )
    .await;
}

#[tokio::test]
async fn store_false_gives_a_null_id_and_stores_nothing() {
    let Some(app) = spawn().await else { return };
    let mut body = four_obstacles_two_edges();
    body["store"] = json!(false);
    let r = app.evaluate(&body).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.headers().get("location").is_none());
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["id"], Value::Null);
    assert!(
        v["model_version"]
            .as_str()
            .is_some_and(|s| s.starts_with("tdsteer-model/"))
    );
    let page: Value = app
        .get("/v1/sessions/drive-42/evaluations")
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(page["evaluations"], json!([]));
    assert_eq!(page["next_page_token"], Value::Null);
}

#[tokio::test]
async fn stored_evaluation_reads_back_identically() {
    let Some(app) = spawn().await else { return };
    let body = four_obstacles_two_edges();
    let r = app.evaluate(&body).await;
    assert_eq!(r.status(), StatusCode::OK);
    let location = r
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .expect("a location")
        .to_owned();
    let posted: Value = r.json().await.expect("json");
    let id = posted["id"].as_str().expect("an id when stored").to_owned();
    assert_eq!(location, format!("/v1/evaluations/{id}"));
    // The response has the contract's shape.
    for key in [
        "steering_change",
        "steering_angle",
        "most_demanding",
        "obstacles",
    ] {
        assert!(posted.get(key).is_some(), "missing {key} in {posted}");
    }

    let r = app.get(&location).await;
    assert_eq!(r.status(), StatusCode::OK);
    let stored: Value = r.json().await.expect("json");
    assert_eq!(stored["id"], json!(id));
    assert_eq!(stored["response"], posted);
    assert_eq!(stored["request"], body);
    assert_eq!(stored["session"], json!("drive-42"));
    assert_eq!(stored["time"], json!(12.5));
    assert_eq!(stored["model_version"], posted["model_version"]);
    let created = stored["created_at"].as_str().expect("a timestamp");
    assert!(
        time::OffsetDateTime::parse(created, &time::format_description::well_known::Rfc3339)
            .is_ok(),
        "{created}"
    );
}

async fn post_in_session(app: &TestApp, session: &str, time: Option<f64>) -> String {
    let mut body = four_obstacles_two_edges();
    body["session"] = json!(session);
    body["time"] = time.map_or(Value::Null, |t| json!(t));
    let r = app.evaluate(&body).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("an id").to_owned()
}

#[tokio::test]
async fn session_pages_in_time_order_with_tokens() {
    let Some(app) = spawn().await else { return };
    // Posted out of order, with a tie, one untimed, and another session mixed in.
    let times = [3.0, 1.0, 2.5, 0.5, 2.5, 4.0, 1.5];
    let mut ids = Vec::new();
    for &t in &times {
        ids.push((t, post_in_session(&app, "drive-7", Some(t)).await));
        post_in_session(&app, "other", Some(t)).await;
    }
    let untimed = post_in_session(&app, "drive-7", None).await;
    // Expected: by time, ties in posting order, the untimed last.
    let mut expected = ids.clone();
    expected.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut expected: Vec<String> = expected.into_iter().map(|(_, id)| id).collect();
    expected.push(untimed);

    let mut seen = Vec::new();
    let mut times_seen = Vec::new();
    let mut token: Option<String> = None;
    let mut pages = 0;
    loop {
        let path = match &token {
            None => "/v1/sessions/drive-7/evaluations?page_size=3".to_owned(),
            Some(t) => format!("/v1/sessions/drive-7/evaluations?page_size=3&page_token={t}"),
        };
        let r = app.get(&path).await;
        assert_eq!(r.status(), StatusCode::OK);
        let page: Value = r.json().await.expect("json");
        pages += 1;
        let evaluations = page["evaluations"].as_array().expect("an array");
        assert!(evaluations.len() <= 3);
        for e in evaluations {
            assert_eq!(e["session"], "drive-7");
            seen.push(e["id"].as_str().expect("id").to_owned());
            times_seen.push(e["time"].clone());
        }
        match page["next_page_token"].as_str() {
            Some(t) => token = Some(t.to_owned()),
            None => break,
        }
        assert!(pages < 10, "paging does not end");
    }
    assert_eq!(pages, 3);
    assert_eq!(seen, expected);
    assert_eq!(times_seen.last(), Some(&Value::Null));
}

#[tokio::test]
async fn bad_paging_parameters_are_422() {
    let Some(app) = spawn().await else { return };
    for (query, pointer) in [
        ("page_size=0", "/page_size"),
        ("page_size=1001", "/page_size"),
        ("page_size=ten", "/page_size"),
        ("page_token=nonsense", "/page_token"),
        ("format=xml", "/format"),
    ] {
        let p = problem(
            app.get(&format!("/v1/sessions/s/evaluations?{query}"))
                .await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert_eq!(pointers(&p), vec![pointer.to_owned()], "{query}");
    }
}

/// Failures of the query string or of a path parameter that axum answers in plain text
/// (a parameter given twice, a path segment that is not UTF-8 once percent-decoded) are
/// problem+json 422s naming the parameter, like the values the handlers refuse.
#[tokio::test]
async fn malformed_query_strings_and_path_parameters_are_422_problems() {
    let Some(app) = spawn().await else { return };
    for (path, pointer) in [
        (
            "/v1/sessions/s/evaluations?format=json&format=csv",
            "/format",
        ),
        (
            "/v1/sessions/s/evaluations?page_size=2&page_size=3",
            "/page_size",
        ),
        (
            "/v1/sessions/s/evaluations?page_token=a&page_token=b",
            "/page_token",
        ),
        ("/v1/sessions/%FF/evaluations", "/session"),
        ("/v1/sessions/%FF/evaluations?format=xml", "/session"),
        // A query value that decodes to nonsense is the handler's own 422.
        ("/v1/sessions/s/evaluations?page_size=%FF", "/page_size"),
        ("/v1/evaluations/%FF", "/id"),
        ("/v1/evaluations/%C3%28", "/id"),
    ] {
        let found =
            common::parameter_problem(&app.client, reqwest::Method::GET, app.url(path)).await;
        assert_eq!(found, [pointer], "{path}");
    }
}

#[tokio::test]
async fn session_as_csv() {
    let Some(app) = spawn().await else { return };
    for t in [2.0, 1.0, 3.0] {
        post_in_session(&app, "csv-drive", Some(t)).await;
    }
    let page: Value = app
        .get("/v1/sessions/csv-drive/evaluations")
        .await
        .json()
        .await
        .expect("json");
    let evaluations = page["evaluations"].as_array().expect("an array");

    let r = app
        .get("/v1/sessions/csv-drive/evaluations?format=csv&page_size=2")
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .is_ok_and(|c| c.starts_with("text/csv"))
    );
    let token = r
        .headers()
        .get("next-page-token")
        .and_then(|v| v.to_str().ok())
        .expect("a next page token for 3 rows in pages of 2")
        .to_owned();
    let text = r.text().await.expect("text");
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .expect("a header")
        .iter()
        .map(str::to_owned)
        .collect();
    assert_eq!(header, tdsteer::service::routes::evaluations::CSV_HEADER);
    let records: Vec<csv::StringRecord> = reader.records().map(|r| r.expect("a record")).collect();

    // One row per object per evaluation (one row for an evaluation without objects), for
    // the first two evaluations in time order.
    let mut expected_rows = Vec::new();
    for e in &evaluations[..2] {
        let objects = e["response"]["obstacles"].as_array().expect("objects");
        let id = e["id"].as_str().expect("id");
        if objects.is_empty() {
            expected_rows.push((id.to_owned(), String::new()));
        }
        for o in objects {
            expected_rows.push((id.to_owned(), o["id"].as_str().expect("id").to_owned()));
        }
    }
    let rows: Vec<(String, String)> = records
        .iter()
        .map(|r| (r[0].to_owned(), r[2].to_owned()))
        .collect();
    assert_eq!(rows, expected_rows);
    assert_eq!(&records[0][1], "1");
    for r in &records {
        let change: f64 = r[12].parse().expect("a number");
        let eval = evaluations
            .iter()
            .find(|e| e["id"] == r[0])
            .expect("a listed evaluation");
        assert_eq!(Some(change), eval["response"]["steering_change"].as_f64());
    }

    let r = app
        .get(&format!(
            "/v1/sessions/csv-drive/evaluations?format=csv&page_size=2&page_token={token}"
        ))
        .await;
    assert!(r.headers().get("next-page-token").is_none());
    let text = r.text().await.expect("text");
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let times: Vec<String> = reader
        .records()
        .map(|r| r.expect("a record")[1].to_owned())
        .collect();
    assert!(!times.is_empty());
    assert!(times.iter().all(|t| t == "3"));
}

#[tokio::test]
async fn retention_by_count_prunes_the_oldest() {
    let Some(app) = builder()
        .retention(Retention::MaxCount(3))
        .try_spawn()
        .await
    else {
        return;
    };
    let mut ids = Vec::new();
    for t in 0..6 {
        ids.push(post_in_session(&app, "kept", Some(f64::from(t))).await);
    }
    let newest: Vec<String> = ids[3..].to_vec();
    let mut listed = Vec::new();
    for _ in 0..100 {
        let page: Value = app
            .get("/v1/sessions/kept/evaluations")
            .await
            .json()
            .await
            .expect("json");
        listed = page["evaluations"]
            .as_array()
            .expect("an array")
            .iter()
            .map(|e| e["id"].as_str().expect("id").to_owned())
            .collect();
        if listed.len() == 3 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(listed, newest);
    assert_eq!(
        app.get(&format!("/v1/evaluations/{}", ids[0]))
            .await
            .status(),
        StatusCode::NOT_FOUND
    );
}

#[tokio::test]
async fn retention_by_age_keeps_recent_evaluations() {
    let Some(app) = spawn().await else { return };
    let id = post_in_session(&app, "recent", Some(0.0)).await;
    let deleted = app
        .state
        .store
        .apply_retention(Retention::MaxAge(Duration::from_secs(3600)))
        .await
        .expect("retention runs");
    assert_eq!(deleted, 0);
    assert_eq!(
        app.get(&format!("/v1/evaluations/{id}")).await.status(),
        StatusCode::OK
    );
}

#[tokio::test]
async fn retention_by_age_prunes_what_is_older_than_the_age() {
    let Some(app) = spawn().await else { return };
    let old = post_in_session(&app, "old", Some(0.0)).await;
    tokio::time::sleep(Duration::from_millis(20)).await;
    let deleted = app
        .state
        .store
        .apply_retention(Retention::MaxAge(Duration::from_millis(10)))
        .await
        .expect("retention runs");
    assert_eq!(deleted, 1);
    assert_eq!(
        app.get(&format!("/v1/evaluations/{old}")).await.status(),
        StatusCode::NOT_FOUND
    );
}

#[tokio::test]
async fn openapi_document_matches_the_committed_file() {
    let Some(app) = spawn().await else { return };
    let served: Value = app.get("/openapi.json").await.json().await.expect("json");
    let generated: Value =
        serde_json::from_str(&tdsteer::service::openapi::document_json()).expect("json");
    assert_eq!(served, generated);
    let committed_text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json"))
            .expect("openapi/openapi.json is committed");
    let committed: Value =
        serde_json::from_str(&committed_text).expect("the committed file is JSON");
    assert!(
        committed == generated,
        "openapi/openapi.json is out of date: run `cargo run -- openapi > openapi/openapi.json`"
    );
    assert!(
        generated["openapi"]
            .as_str()
            .is_some_and(|v| v.starts_with("3.1"))
    );
    for path in [
        "/v1/snapshots/evaluate",
        "/v1/evaluations/{id}",
        "/v1/sessions/{session}/evaluations",
        "/healthz",
        "/readyz",
    ] {
        assert!(
            generated["paths"].get(path).is_some(),
            "{path} undocumented"
        );
    }
}

#[tokio::test]
async fn docs_ui_is_served() {
    let Some(app) = spawn().await else { return };
    let r = app.get("/docs/").await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.text()
            .await
            .expect("text")
            .to_lowercase()
            .contains("swagger")
    );
}

// ----- The model's numbers through the API (need the snapshot model; enabled at merge) -----

/// Ego centre at x = 0 (front at 2.2 m) at 20 m/s, a stationary 4.4 m obstacle with its rear
/// at 28.2 m: 26 m between the collision points, TTC = 26/20 = 1.3 s, D = 1/1.3,
/// no capability (C = 0, TTA infinite), TD = D.
fn closed_form_body() -> Value {
    json!({
        "store": false,
        "ego": {
            "position": {"x": 0.0, "y": 0.0}, "yaw": 0.0,
            "velocity": {"x": 20.0, "y": 0.0}, "acceleration": {"x": 0.0, "y": 0.0},
            "length": 4.4, "width": 1.7
        },
        "obstacles": [
            {"id": "wall", "position": {"x": 30.4, "y": 0.0}, "yaw": 0.0,
             "velocity": {"x": 0.0, "y": 0.0}, "length": 4.4, "width": 1.7}
        ]
    })
}

#[tokio::test]
async fn closed_form_stationary_obstacle_ahead() {
    let Some(app) = spawn().await else { return };
    let r = app.evaluate(&closed_form_body()).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.expect("json");
    let objects = v["obstacles"].as_array().expect("objects");
    assert_eq!(objects.len(), 1);
    let o = &objects[0];
    let num = |k: &str| o[k].as_f64().unwrap_or(f64::NAN);
    assert_eq!(o["id"], "wall");
    assert_eq!(o["kind"], "obstacle");
    approx::assert_relative_eq!(num("ttc"), 1.3, max_relative = 1e-9);
    approx::assert_relative_eq!(num("demand"), 1.0 / 1.3, max_relative = 1e-9);
    approx::assert_abs_diff_eq!(num("capability"), 0.0, epsilon = 1e-12);
    approx::assert_relative_eq!(num("task_difficulty"), 1.0 / 1.3, max_relative = 1e-9);
    assert_eq!(o["tta"], Value::Null);
    approx::assert_relative_eq!(num("distance"), 26.0, max_relative = 1e-9);
    approx::assert_relative_eq!(num("closing_speed"), 20.0, max_relative = 1e-9);
}

#[tokio::test]
async fn mirrored_scene_mirrors_the_steering() {
    let Some(app) = spawn().await else { return };
    // A car alongside on the left drifting toward the ego: the relative motion is lateral, so
    // the gain is dominated by the lateral term and the driver steers right, away from it.
    // (A wall dead ahead is not a mirror case: its per-object request points toward its own
    // side and eq. 45's per-side rule drops it.)
    let mut body = closed_form_body();
    body["obstacles"][0]["position"] = json!({"x": 0.0, "y": 2.5});
    body["obstacles"][0]["velocity"] = json!({"x": 20.0, "y": -2.0});
    let mut mirrored = body.clone();
    mirrored["obstacles"][0]["position"]["y"] = json!(-2.5);
    mirrored["obstacles"][0]["velocity"]["y"] = json!(2.0);
    let a: Value = app.evaluate(&body).await.json().await.expect("json");
    let b: Value = app.evaluate(&mirrored).await.json().await.expect("json");
    let change = |v: &Value| v["steering_change"].as_f64().unwrap_or(f64::NAN);
    assert!(
        change(&a) < 0.0,
        "steers right, away from the left car: {a}"
    );
    approx::assert_relative_eq!(change(&a), -change(&b), max_relative = 1e-9);
    assert_eq!(a["obstacles"][0]["side"], "left");
    assert_eq!(b["obstacles"][0]["side"], "right");
    assert_eq!(a["most_demanding"]["left"], "wall");
    assert_eq!(b["most_demanding"]["right"], "wall");
}

// ----- Packaging (no Docker engine here: check what can be checked without one) -----

#[test]
fn dockerfile_copies_paths_that_exist_and_runs_unprivileged() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dockerfile =
        std::fs::read_to_string(root.join("docker/Dockerfile")).expect("docker/Dockerfile exists");
    let mut copies = 0;
    for line in dockerfile.lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("COPY ")
            && !rest.starts_with("--from")
        {
            let words: Vec<&str> = rest.split_whitespace().collect();
            for source in &words[..words.len() - 1] {
                assert!(
                    root.join(source).exists(),
                    "COPY source {source} is missing"
                );
                copies += 1;
            }
        }
    }
    assert!(copies >= 3, "expected the sources to be copied");
    assert!(
        dockerfile.contains("USER tdsteer"),
        "the image must not run as root"
    );
    assert!(dockerfile.contains("TDSTEER_DATABASE_URL=sqlite:///data/tdsteer.db"));
    assert!(dockerfile.contains("TDSTEER_ADDR=0.0.0.0:8080"));
    let compose =
        std::fs::read_to_string(root.join("docker/compose.yaml")).expect("compose.yaml exists");
    assert!(compose.contains("dockerfile: docker/Dockerfile"));
    assert!(compose.contains(":/data"));
}
