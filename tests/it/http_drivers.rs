//! Driver profiles and fits over HTTP, on a real SQLite file: the profile lifecycle, fits
//! from JSON and multipart CSV logs (simulated traces of the 90° turn), every bad-log case
//! with its row and column, `driver_id` in a snapshot and an implausible fit.
//!
//! The same suite runs twice (tests/it/main.rs): on SQLite, and with everything stored in a
//! real PostgreSQL server started for each test (`http_drivers_postgres`), skipped with one
//! line where no server can be started. `super::STORE_ON_POSTGRES` says which.

use crate::common;

use std::sync::OnceLock;

use common::TestApp;
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::model::scenario::{RunResult, ScenarioSpec, simulate};
use tdsteer::service::store::Pool;

/// The logged driver (driver 3 of Table 4: the one that stays on the road of the turn at
/// 30 km/h on the 14-DOF plant; see tests/fitting_recovery.rs).
const K_SEN: f64 = 0.92;
const TD_MIN: f64 = 0.05;
const RATE_DEG_S: f64 = 141.0;

/// The environment: a shortened 90° turn at 30 km/h.
fn environment() -> Value {
    json!({"builtin": "ninety_degree_turn", "speed_kmh": 30.0, "straight_length": 30.0,
           "exit_run": 20.0})
}

fn trace() -> &'static RunResult {
    static TRACE: OnceLock<RunResult> = OnceLock::new();
    TRACE.get_or_init(|| {
        let mut spec = environment();
        spec["driver"] = json!({"sensitivity_gain": K_SEN, "min_difficulty": TD_MIN,
                                "max_steering_wheel_rate": RATE_DEG_S.to_radians()});
        let resolved = ScenarioSpec::from_value(spec)
            .and_then(|s| s.resolve())
            .expect("a valid spec");
        let r = simulate(&resolved).expect("runs");
        assert!(!r.summary.collided, "the logged driver stays on the road");
        r
    })
}

/// The log's columns as a trace exports them, the optional accelerations included (the
/// CSV of a trace carries them too, so the JSON and CSV logs hold the same samples).
const COLUMNS: [&str; 11] = [
    "t",
    "x",
    "y",
    "yaw",
    "vx",
    "vy",
    "yaw_rate",
    "steering_wheel_angle",
    "ax",
    "ay",
    "yaw_acceleration",
];

/// The trace's samples as JSON objects, the steering scaled by `steer_sign`.
fn samples(steer_sign: f64) -> Vec<Value> {
    let t = &trace().trace;
    let cols: Vec<&[f64]> = COLUMNS
        .iter()
        .map(|c| t.column(c).expect("a trace column"))
        .collect();
    (0..t.len())
        .map(|i| {
            let mut m = serde_json::Map::new();
            for (name, col) in COLUMNS.iter().zip(&cols) {
                let v = if *name == "steering_wheel_angle" {
                    steer_sign * col[i]
                } else {
                    col[i]
                };
                m.insert((*name).to_owned(), json!(v));
            }
            Value::Object(m)
        })
        .collect()
}

fn json_log() -> Value {
    json!({"environment": environment(), "samples": samples(1.0)})
}

async fn create(app: &TestApp, name: &str) -> String {
    let r = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": name, "notes": "test"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::CREATED);
    let location = r
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned);
    let body: Value = r.json().await.expect("json");
    let id = body["id"].as_str().expect("an id").to_owned();
    assert_eq!(
        location.as_deref(),
        Some(format!("/v1/drivers/{id}").as_str())
    );
    id
}

async fn post_fit(app: &TestApp, id: &str, body: &Value) -> (StatusCode, Value) {
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .json(body)
        .send()
        .await
        .expect("sent");
    let status = r.status();
    let content_type = common::content_type(&r);
    let v: Value = r.json().await.expect("json");
    if status.is_client_error() {
        assert_eq!(content_type, "application/problem+json");
    }
    (status, v)
}

async fn post_multipart(app: &TestApp, id: &str, env: String, csv: String) -> (StatusCode, Value) {
    let form = reqwest::multipart::Form::new()
        .part(
            "environment",
            reqwest::multipart::Part::text(env)
                .mime_str("application/json")
                .expect("mime"),
        )
        .part(
            "samples",
            reqwest::multipart::Part::text(csv)
                .file_name("log.csv")
                .mime_str("text/csv")
                .expect("mime"),
        );
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .multipart(form)
        .send()
        .await
        .expect("sent");
    let status = r.status();
    (status, r.json().await.expect("json"))
}

fn first_error(problem: &Value) -> (String, String) {
    let e = &problem["errors"][0];
    (
        e["pointer"].as_str().unwrap_or_default().to_owned(),
        e["detail"].as_str().unwrap_or_default().to_owned(),
    )
}

async fn count(app: &TestApp, table: &str) -> i64 {
    let sql = match table {
        "drivers" => "SELECT COUNT(*) AS n FROM drivers",
        "driver_fits" => "SELECT COUNT(*) AS n FROM driver_fits",
        "driver_logs" => "SELECT COUNT(*) AS n FROM driver_logs",
        other => panic!("no table {other}"),
    };
    let counted = match app.state.store.pool() {
        Pool::Sqlite(pool) => sqlx::query_scalar(sql).fetch_one(pool).await,
        Pool::Postgres(pool) => sqlx::query_scalar(sql).fetch_one(pool).await,
    };
    counted.expect("counted")
}

/// The app on this suite's backend, or `None` (the test is skipped) when that is PostgreSQL
/// and no server can be started here.
async fn spawn() -> Option<TestApp> {
    TestApp::builder()
        .postgres(super::STORE_ON_POSTGRES)
        .try_spawn()
        .await
}

fn assert_near_truth(parameters: &Value) {
    let k = parameters["sensitivity_gain"].as_f64().expect("K_sen");
    let td = parameters["min_difficulty"].as_f64().expect("TD_min");
    assert!((k / K_SEN - 1.0).abs() < 0.10, "K_sen {k}");
    assert!((td - TD_MIN).abs() < 0.10, "TD_min {td}");
}

#[tokio::test]
async fn profiles_are_created_listed_read_and_deleted_with_their_fits_and_logs() {
    let Some(app) = spawn().await else { return };
    let alice = create(&app, "Alice").await;
    let _bob = create(&app, "Bob").await;
    let _alina = create(&app, "alina").await;

    let page: Value = app
        .get("/v1/drivers?page_size=2")
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(page["drivers"].as_array().map(Vec::len), Some(2));
    let token = page["next_page_token"]
        .as_str()
        .expect("a next page")
        .to_owned();
    let page2: Value = app
        .get(&format!("/v1/drivers?page_size=2&page_token={token}"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(page2["drivers"].as_array().map(Vec::len), Some(1));
    assert!(page2["next_page_token"].is_null());
    let named: Value = app
        .get("/v1/drivers?name=ALI")
        .await
        .json()
        .await
        .expect("json");
    let names: Vec<&str> = named["drivers"]
        .as_array()
        .expect("drivers")
        .iter()
        .filter_map(|d| d["name"].as_str())
        .collect();
    assert_eq!(names, ["Alice", "alina"]);
    let bad = app.get("/v1/drivers?page_size=0").await;
    assert_eq!(bad.status(), StatusCode::UNPROCESSABLE_ENTITY);

    let fresh: Value = app
        .get(&format!("/v1/drivers/{alice}"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(fresh["parameters"]["sensitivity_gain"], json!(1.0));
    assert_eq!(fresh["parameters"]["min_difficulty"], json!(0.0));
    assert!(fresh["current_fit"].is_null());
    assert_eq!(fresh["fits"], json!([]));

    let (status, fit) = post_fit(&app, &alice, &json_log()).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(count(&app, "driver_fits").await, 1);
    assert_eq!(count(&app, "driver_logs").await, 1);

    let r = app
        .client
        .delete(app.url(&format!("/v1/drivers/{alice}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert_eq!(
        app.get(&format!("/v1/drivers/{alice}")).await.status(),
        StatusCode::NOT_FOUND
    );
    let fit_id = fit["id"].as_str().expect("fit id");
    assert_eq!(
        app.get(&format!("/v1/fits/{fit_id}")).await.status(),
        StatusCode::NOT_FOUND
    );
    assert_eq!(count(&app, "driver_fits").await, 0);
    assert_eq!(count(&app, "driver_logs").await, 0);
    assert_eq!(count(&app, "drivers").await, 2);
    let again = app
        .client
        .delete(app.url(&format!("/v1/drivers/{alice}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(again.status(), StatusCode::NOT_FOUND);

    let empty = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": "  "}))
        .send()
        .await
        .expect("sent");
    assert_eq!(empty.status(), StatusCode::UNPROCESSABLE_ENTITY);
}

#[tokio::test]
async fn a_json_fit_recovers_the_driver_and_becomes_the_profile() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Driver 2").await;
    let (status, fit) = post_fit(&app, &id, &json_log()).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["status"], json!("plausible"));
    assert_eq!(fit["explanations"], json!([]));
    assert_near_truth(&fit["parameters"]);
    let c = fit["statistics"]["correlation"]
        .as_f64()
        .expect("closed loop r");
    assert!(c > 0.95, "closed-loop correlation {c}");
    assert!(
        fit["statistics"]["open_loop"]["correlation"]
            .as_f64()
            .expect("r")
            > 0.95
    );
    for key in [
        "mean_abs_error_deg",
        "std_error_deg",
        "normalized_mean_abs_error",
        "normalized_std_error",
    ] {
        assert!(fit["statistics"][key].as_f64().is_some(), "{key}");
    }
    assert_eq!(fit["estimator"]["selected"], json!("dead_zone"));
    assert_eq!(fit["logs"][0]["rows"], json!(trace().trace.len()));

    let profile: Value = app
        .get(&format!("/v1/drivers/{id}"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(profile["parameters"], fit["parameters"]);
    assert_eq!(profile["current_fit"], fit["id"]);
    assert_eq!(profile["fits"][0]["id"], fit["id"]);

    let fit_id = fit["id"].as_str().expect("id");
    let stored: Value = app
        .get(&format!("/v1/fits/{fit_id}"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(stored, fit);
    let list: Value = app
        .get(&format!("/v1/drivers/{id}/fits"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(list["fits"][0], fit);

    let svg = app
        .get(&format!("/v1/fits/{fit_id}/plots/steering.svg"))
        .await;
    assert_eq!(svg.status(), StatusCode::OK);
    assert_eq!(
        svg.headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok()),
        Some("image/svg+xml")
    );
    let text = svg.text().await.expect("text");
    assert!(
        text.starts_with("<svg") && text.contains("model, closed loop"),
        "{}",
        &text[..200.min(text.len())]
    );
    assert!(!text.contains("plot error"));

    // Two logs pooled give a fit over both.
    let (status, pooled) = post_fit(&app, &id, &json!({"logs": [json_log(), json_log()]})).await;
    assert_eq!(status, StatusCode::CREATED, "{pooled}");
    assert_eq!(pooled["logs"].as_array().map(Vec::len), Some(2));
    assert_near_truth(&pooled["parameters"]);

    let unknown = post_fit(&app, "no-such-driver", &json_log()).await;
    assert_eq!(unknown.0, StatusCode::NOT_FOUND);
}

/// A spreadsheet in a decimal-comma locale saves the same log with semicolons between the
/// columns and commas in the numbers: the same samples, so the same fit, digit for digit.
#[tokio::test]
async fn a_semicolon_csv_with_decimal_commas_fits_as_the_comma_one() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Semikolon").await;
    let csv = trace().trace.to_csv();
    let localised = csv.replace(',', ";").replace('.', ",");
    assert_ne!(csv, localised);
    let (status, plain) = post_multipart(&app, &id, environment().to_string(), csv).await;
    assert_eq!(status, StatusCode::CREATED, "{plain}");
    let (status, fit) = post_multipart(&app, &id, environment().to_string(), localised).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_near_truth(&fit["parameters"]);
    assert_eq!(fit["parameters"], plain["parameters"]);
    assert_eq!(fit["logs"][0]["rows"], plain["logs"][0]["rows"]);
}

#[tokio::test]
async fn a_multipart_csv_fit_matches_the_json_one() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "CSV").await;
    let csv = trace().trace.to_csv();
    let (status, fit) = post_multipart(&app, &id, environment().to_string(), csv).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_near_truth(&fit["parameters"]);
    // The stored log keeps every column the fit used, the trace's accelerations included:
    // 11 little-endian f64 a row, row-major.
    let sql = "SELECT rows, columns FROM driver_logs";
    let row: Result<(i64, i64), _> = match app.state.store.pool() {
        Pool::Sqlite(pool) => sqlx::query_as(sql).fetch_one(pool).await,
        Pool::Postgres(pool) => sqlx::query_as(sql).fetch_one(pool).await,
    };
    let (rows, columns) = row.expect("one stored log");
    let fit_id = fit["id"].as_str().expect("the fit's id");
    let samples = tdsteer::service::store::drivers::log_samples(app.state.store.pool(), fit_id, 0)
        .await
        .expect("a read")
        .expect("the fit's first log");
    let bytes =
        tdsteer::service::store::evaluations::decompress(&samples).expect("a deflated blob");
    let tr = &trace().trace;
    assert_eq!((rows as usize, columns), (tr.len(), 11));
    assert_eq!(bytes.len(), tr.len() * 11 * 8);
    let value = |r: usize, c: usize| {
        let at = (r * 11 + c) * 8;
        f64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"))
    };
    let last = tr.len() - 1;
    for (c, name) in COLUMNS.iter().enumerate() {
        let col = tr.column(name).expect("a trace column");
        assert_eq!(value(last, c), col[last], "{name}");
    }
    let (_, json_fit) = post_fit(&app, &id, &json_log()).await;
    // The same samples up to the last digit of serde_json's float parsing (its default
    // parser is not correctly rounded), so the same fit to a few parts in 10⁸.
    for key in [
        "sensitivity_gain",
        "min_difficulty",
        "max_steering_wheel_rate",
    ] {
        // δ̇_max is null for both when the log shows no cap (the driver never reached it).
        match (
            fit["parameters"][key].as_f64(),
            json_fit["parameters"][key].as_f64(),
        ) {
            (Some(a), Some(b)) => assert!(
                (a - b).abs() <= 1e-6 * a.abs().max(1.0),
                "{key}: {a} vs {b}"
            ),
            (None, None) => {}
            (a, b) => panic!("{key}: {a:?} vs {b:?}"),
        }
    }
}

#[tokio::test]
async fn bad_logs_are_422_naming_the_row_and_column() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Bad").await;

    // Time not increasing at index 3.
    let mut log = json_log();
    log["samples"][3]["t"] = json!(0.0);
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/samples/3/t");

    // A missing column in a sample.
    let mut log = json_log();
    log["samples"][5]
        .as_object_mut()
        .expect("object")
        .remove("yaw");
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/samples/5/yaw");

    // A value that is not a number.
    let mut log = json_log();
    log["samples"][7]["vx"] = json!("NaN");
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/samples/7/vx");

    // Too few samples for the fit.
    let log = json!({"environment": environment(), "samples": samples(1.0)[..5].to_vec()});
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    let (pointer, detail) = first_error(&p);
    assert_eq!(pointer, "/samples");
    assert!(detail.contains("at least"), "{detail}");

    // An environment that fails validation.
    let mut log = json_log();
    log["environment"]["speed_kmh"] = json!(-5.0);
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(first_error(&p).0.starts_with("/environment"), "{p}");
    let log = json!({"samples": samples(1.0)});
    let (status, p) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/environment");

    // In a pooled body the pointer names the log.
    let mut bad = json_log();
    bad["samples"][2]["t"] = json!(-1.0);
    let (status, p) = post_fit(&app, &id, &json!({"logs": [json_log(), bad]})).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/logs/1/samples/2/t");

    // Not JSON at all.
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .header("content-type", "application/json")
        .body("{\"samples\": [")
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);

    // CSV: a NaN on data row 4, a time going back on row 6, a missing column.
    let csv = trace().trace.to_csv();
    let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let vy = header.iter().position(|c| *c == "vy").expect("vy column");
    let mut cells: Vec<String> = lines[4].split(',').map(str::to_owned).collect();
    cells[vy] = "NaN".into();
    let mut nan_lines = lines.clone();
    nan_lines[4] = cells.join(",");
    let (status, p) =
        post_multipart(&app, &id, environment().to_string(), nan_lines.join("\n")).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    let (pointer, detail) = first_error(&p);
    assert_eq!(pointer, "/samples");
    assert!(
        detail.contains("row 4") && detail.contains("`vy`"),
        "{detail}"
    );

    let mut back = lines.clone();
    back.swap(6, 7);
    let (status, p) = post_multipart(&app, &id, environment().to_string(), back.join("\n")).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    let detail = first_error(&p).1;
    assert!(
        detail.contains("row 7") && detail.contains("`t`"),
        "{detail}"
    );

    lines[0] = lines[0].replace("yaw_rate", "yaw_rte");
    let (status, p) = post_multipart(&app, &id, environment().to_string(), lines.join("\n")).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(first_error(&p).1.contains("yaw_rate"), "{p}");

    let (status, p) = post_multipart(&app, &id, "{".into(), csv.clone()).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(first_error(&p).0, "/environment");

    // Nothing was stored by any of these.
    assert_eq!(count(&app, "driver_fits").await, 0);
}

#[tokio::test]
async fn an_implausible_fit_is_reported_and_leaves_the_profile_alone() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Mirror").await;
    let (_, good) = post_fit(&app, &id, &json_log()).await;
    // The same trajectory with the steering mirrored: the driver turned toward the edges.
    let mirrored = json!({"environment": environment(), "samples": samples(-1.0)});
    let (status, fit) = post_fit(&app, &id, &mirrored).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["status"], json!("implausible"));
    assert!(fit["parameters"]["sensitivity_gain"].as_f64().expect("K") <= 0.0);
    let why = fit["explanations"][0].as_str().expect("an explanation");
    assert!(why.contains("K_sen"), "{why}");
    // The log says so itself: its steering turns against its yaw rate.
    let explanations = fit["explanations"].to_string();
    assert!(
        explanations.contains("the steering disagrees with the yaw rate"),
        "{explanations}"
    );
    let profile: Value = app
        .get(&format!("/v1/drivers/{id}"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(profile["parameters"], good["parameters"]);
    assert_eq!(profile["current_fit"], good["id"]);
    assert_eq!(profile["fits"].as_array().map(Vec::len), Some(2));
    assert_eq!(profile["fits"][0]["status"], json!("implausible"));
}

/// The commonest mistakes of a log written by hand: speeds in km/h (the fit is stored but
/// implausible, saying which columns disagree and by how much) and the steering wheel in
/// degrees (refused, naming the row and the column).
#[tokio::test]
async fn a_log_in_other_units_is_told_apart_from_a_driver() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Units").await;
    let mut kmh = samples(1.0);
    for s in &mut kmh {
        for c in ["vx", "vy"] {
            let v = s[c].as_f64().expect("a velocity");
            s[c] = json!(v * 3.6);
        }
    }
    let (status, fit) = post_fit(
        &app,
        &id,
        &json!({"environment": environment(), "samples": kmh}),
    )
    .await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["status"], json!("implausible"));
    let explanations = fit["explanations"].to_string();
    assert!(
        explanations.contains("log 0: the velocities disagree with the positions")
            && explanations.contains("0.278 times"),
        "{explanations}"
    );
    let mut degrees = samples(1.0);
    for s in &mut degrees {
        let v = s["steering_wheel_angle"].as_f64().expect("an angle");
        s["steering_wheel_angle"] = json!(v.to_degrees());
    }
    let (status, p) = post_fit(
        &app,
        &id,
        &json!({"environment": environment(), "samples": degrees}),
    )
    .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    let (pointer, detail) = first_error(&p);
    assert!(
        pointer.starts_with("/samples/") && pointer.ends_with("/steering_wheel_angle"),
        "{pointer}"
    );
    assert!(detail.contains("three turns"), "{detail}");
    // The good log still fits plausibly beside them.
    let (status, good) = post_fit(&app, &id, &json_log()).await;
    assert_eq!(status, StatusCode::CREATED, "{good}");
    assert_eq!(good["status"], json!("plausible"), "{good}");
}

#[tokio::test]
async fn a_snapshot_with_driver_id_uses_the_profile() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Snap").await;
    let (_, fit) = post_fit(&app, &id, &json_log()).await;
    // A car alongside on the left drifting toward the ego: the driver steers away.
    let snapshot = json!({
        "store": false,
        "ego": {"position": {"x": 0.0, "y": 0.0}, "yaw": 0.0,
                "velocity": {"x": 20.0, "y": 0.0}, "acceleration": {"x": 0.0, "y": 0.0},
                "length": 4.4, "width": 1.7},
        "obstacles": [{"id": "car", "position": {"x": 0.0, "y": 2.5}, "yaw": 0.0,
                       "velocity": {"x": 20.0, "y": -2.0}, "length": 4.4, "width": 1.7}]
    });

    let mut by_id = snapshot.clone();
    by_id["driver_id"] = json!(id);
    let a: Value = app.evaluate(&by_id).await.json().await.expect("json");
    let mut explicit = snapshot.clone();
    explicit["driver"] = fit["parameters"].clone();
    let b: Value = app.evaluate(&explicit).await.json().await.expect("json");
    let ideal: Value = app.evaluate(&snapshot).await.json().await.expect("json");
    // Equal up to serde_json's parsing of the posted parameters (not correctly rounded).
    let (sa, sb) = (
        a["steering_change"].as_f64().expect("a number"),
        b["steering_change"].as_f64().expect("a number"),
    );
    assert!(
        (sa - sb).abs() <= 1e-12 * sa.abs().max(1e-3),
        "{sa} vs {sb}"
    );
    assert_ne!(
        a["steering_change"], ideal["steering_change"],
        "the profile changes the answer"
    );

    let mut unknown = snapshot.clone();
    unknown["driver_id"] = json!("nobody");
    let r = app.evaluate(&unknown).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let p: Value = r.json().await.expect("json");
    assert_eq!(first_error(&p).0, "/driver_id");

    let mut both = by_id.clone();
    both["driver"] = json!({"sensitivity_gain": 1.0});
    assert_eq!(
        app.evaluate(&both).await.status(),
        StatusCode::UNPROCESSABLE_ENTITY
    );
}

#[tokio::test]
async fn the_fit_route_takes_bodies_over_the_general_limit() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "Big").await;
    let logs: Vec<Value> = (0..48).map(|_| json_log()).collect();
    let body = json!({ "logs": logs });
    let size = serde_json::to_vec(&body).expect("serializes").len();
    let general = tdsteer::service::config::DEFAULT_MAX_BODY_BYTES;
    assert!(size > general, "{size} bytes is over the general limit");
    let (status, fit) = post_fit(&app, &id, &body).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["logs"].as_array().map(Vec::len), Some(48));
    // The general limit still holds elsewhere.
    let mut snapshot = common::empty_snapshot();
    snapshot["session"] = json!("x".repeat(size));
    assert_eq!(
        app.evaluate(&snapshot).await.status(),
        StatusCode::PAYLOAD_TOO_LARGE
    );
    // And the fit route's own limit is enforced.
    let over = vec![b' '; tdsteer::service::routes::drivers::DEFAULT_MAX_FIT_BODY_BYTES + 1];
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .header("content-type", "application/json")
        .body(over)
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE);
}

/// Query-string and path-parameter failures of the driver routes are problem+json 422s
/// naming the parameter.
#[tokio::test]
async fn malformed_query_strings_and_path_parameters_are_422_problems() {
    use reqwest::Method;
    let Some(app) = spawn().await else { return };
    for (method, path, pointer) in [
        (Method::GET, "/v1/drivers?name=a&name=b", "/name"),
        (
            Method::GET,
            "/v1/drivers?page_size=1&page_size=1",
            "/page_size",
        ),
        (Method::GET, "/v1/drivers/%FF", "/id"),
        (Method::DELETE, "/v1/drivers/%FF", "/id"),
        (Method::GET, "/v1/drivers/%FF/fits", "/id"),
        (Method::POST, "/v1/drivers/%FF/fits", "/id"),
        (Method::GET, "/v1/fits/%FF", "/id"),
        (Method::GET, "/v1/fits/%FF/plots/steering.svg", "/id"),
    ] {
        let found = common::parameter_problem(&app.client, method, app.url(path)).await;
        assert_eq!(found, [pointer], "{path}");
    }
}

/// The committed 100 Hz example log (examples/fit/), as JSON rows, with each stamp after the
/// first moved by `moved(i)` s while the values keep the nominal clock.
fn example_100hz_log(moved: impl Fn(usize) -> f64) -> Value {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/examples/fit/log.csv")).expect("the log");
    let environment: Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{root}/examples/fit/environment.json"))
            .expect("the environment"),
    )
    .expect("JSON");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let samples: Vec<Value> = lines
        .enumerate()
        .map(|(i, line)| {
            let mut row = serde_json::Map::new();
            for (name, cell) in header.iter().zip(line.split(',')) {
                let mut v: f64 = cell.parse().expect("a number");
                if *name == "t" && i > 0 {
                    v += moved(i);
                }
                row.insert((*name).to_owned(), json!(v));
            }
            Value::Object(row)
        })
        .collect();
    json!({"environment": environment, "samples": samples})
}

/// A log whose stamps moved while its values kept the nominal clock (a logger stamping rows
/// on arrival) is told so: the stamps' disagreement with the logged motion is reported, and
/// over 0.25% of the step the fit warns; the log as written is not warned about.
#[tokio::test]
async fn a_fit_warns_when_the_stamps_disagree_with_the_motion() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "stamps").await;
    let clock_warning = |fit: &Value| {
        fit["warnings"]
            .as_array()
            .expect("warnings")
            .iter()
            .any(|w| w.as_str().is_some_and(|w| w.contains("stamps disagree")))
    };
    let (status, fit) = post_fit(&app, &id, &example_100hz_log(|_| 0.0)).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["logs"][0]["accelerations"], "differentiated");
    let agreed = fit["logs"][0]["clock_disagreement"]
        .as_f64()
        .expect("a disagreement");
    assert!(agreed < 1e-5, "{agreed}");
    assert!(!clock_warning(&fit), "{}", fit["warnings"]);
    // Stamps moved by ±5% of the 10 ms step, alternately: the difference of two moves is
    // 10% of the step at every pair of rows.
    let moved = |i: usize| if i % 2 == 0 { 0.0005 } else { -0.0005 };
    let (status, fit) = post_fit(&app, &id, &example_100hz_log(moved)).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    let found = fit["logs"][0]["clock_disagreement"]
        .as_f64()
        .expect("a disagreement");
    assert!((found / 0.001 - 1.0).abs() < 0.05, "{found}");
    assert!(clock_warning(&fit), "{}", fit["warnings"]);
}

/// Issue 13 over HTTP: the result says how the log was read (steering timing with both
/// residuals, the acceleration source, the vehicle and the warning that none was stated);
/// an unknown `steering_timing` and a log coarser than T_s are 422s naming the field or
/// the row and column.
#[tokio::test]
async fn a_fit_reports_its_reading_and_refuses_unknown_timings_and_coarse_logs() {
    let Some(app) = spawn().await else { return };
    let id = create(&app, "reading").await;
    // The trace without its acceleration columns, declared commanded.
    let mut log = json_log();
    for s in log["samples"].as_array_mut().expect("samples") {
        let m = s.as_object_mut().expect("a sample");
        for c in ["ax", "ay", "yaw_acceleration"] {
            m.remove(c);
        }
    }
    log["steering_timing"] = json!("commanded");
    let (status, fit) = post_fit(&app, &id, &log).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["logs"][0]["accelerations"], "differentiated");
    // At the driver's rate: the three rows ending at each step, two before it.
    assert_eq!(fit["logs"][0]["half_window_rows"], 2);
    assert_eq!(fit["steering_timing"]["requested"], "commanded");
    assert_eq!(fit["steering_timing"]["used"], "commanded");
    assert_eq!(fit["vehicle"]["steering_ratio"], 16.0);
    assert_eq!(fit["vehicle"]["stated"], json!([]));
    let warnings = fit["warnings"].as_array().expect("warnings");
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().is_some_and(|w| w.contains("states no vehicle"))),
        "{warnings:?}"
    );
    // This 24 Hz log without accelerations fits K_sen about 10% high (docs/fidelity.md:
    // the three-row differentiator at the driver's rate straddles the steering steps); the
    // recovery bands are tests/fitting_logs.rs's. The result says so.
    assert!(
        fit["parameters"]["sensitivity_gain"]
            .as_f64()
            .is_some_and(|k| k > 0.0)
    );
    let spans = |fit: &Value| {
        fit["warnings"]
            .as_array()
            .expect("warnings")
            .iter()
            .any(|w| {
                w.as_str().is_some_and(|w| {
                    w.starts_with("log 0:") && w.contains("spans steering commands")
                })
            })
    };
    assert!(spans(&fit), "{warnings:?}");

    // auto (the default) tries both on a log at the driver's rate and reports both.
    let (status, fit) = post_fit(&app, &id, &json_log()).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    // With its acceleration columns the log is not differentiated: no such warning.
    assert!(!spans(&fit), "{}", fit["warnings"]);
    assert_eq!(fit["steering_timing"]["requested"], "auto");
    assert_eq!(fit["steering_timing"]["used"], "commanded");
    let trials = fit["steering_timing"]["trials"].as_array().expect("trials");
    assert_eq!(trials.len(), 2);
    assert!(
        trials
            .iter()
            .all(|t| t["open_loop_mean_abs_error_deg"].is_f64())
    );
    // A stated vehicle is named and not warned about.
    let mut stated = json_log();
    stated["environment"]["vehicle"] = json!({"steering_ratio": 16.0});
    let (status, fit) = post_fit(&app, &id, &stated).await;
    assert_eq!(status, StatusCode::CREATED, "{fit}");
    assert_eq!(fit["vehicle"]["stated"], json!(["steering_ratio"]));
    assert!(
        !fit["warnings"]
            .as_array()
            .expect("warnings")
            .iter()
            .any(|w| w.as_str().is_some_and(|w| w.contains("states no vehicle")))
    );

    let mut bad = json_log();
    bad["steering_timing"] = json!("sometimes");
    let (status, problem) = post_fit(&app, &id, &bad).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    let (pointer, detail) = first_error(&problem);
    assert_eq!(pointer, "/steering_timing");
    assert!(detail.contains("commanded"), "{detail}");
    let form = reqwest::multipart::Form::new()
        .text("environment", environment().to_string())
        .text("steering_timing", "late")
        .text("samples", "t,x\n0,0\n");
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .multipart(form)
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let problem: Value = r.json().await.expect("json");
    assert_eq!(first_error(&problem).0, "/steering_timing");

    // Every other row dropped from row 40 on: 12 Hz against T_s = 1/24 s.
    let mut coarse = json_log();
    let rows = coarse["samples"].as_array().expect("samples").clone();
    let kept: Vec<Value> = rows
        .into_iter()
        .enumerate()
        .filter(|(i, _)| *i < 40 || i % 2 == 0)
        .map(|(_, r)| r)
        .collect();
    coarse["samples"] = Value::Array(kept);
    let (status, problem) = post_fit(&app, &id, &coarse).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{problem}");
    let (pointer, detail) = first_error(&problem);
    assert_eq!(pointer, "/samples/41/t", "{detail}");
    assert!(
        detail.contains("coarser than the driver's sample time"),
        "{detail}"
    );
}
