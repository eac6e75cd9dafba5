//! `POST /v1/snapshots/assess` over the real router and SQLite file: the answer's shape and
//! its agreement with the model, storage by id and per session, the plot, bad input naming
//! its field, and assessments on a WebSocket stream beside plain streams.

use crate::common;

use std::time::Duration;

use common::{TestApp, assess, assess_ok, four_obstacles_two_edges, pointers, problem};
use futures::{SinkExt, StreamExt};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::service::examples::tight_gap_assessment;
use tokio_tungstenite::tungstenite::Message;

#[tokio::test]
async fn the_tight_gap_is_assessed_for_both_drivers_and_stored() {
    let app = TestApp::spawn().await;
    let ideal = assess_ok(&app, &tight_gap_assessment("ideal")).await;
    let human = assess_ok(&app, &tight_gap_assessment("table4_driver_1")).await;
    for a in [&ideal, &human] {
        assert_eq!(a["plant"], "single_track");
        assert_eq!(a["horizon"], 4.0);
        let trajectory = a["driver"]["trajectory"].as_array().expect("samples");
        // Every T_s from 0 (and a last sample at a collision).
        assert!(trajectory.len() >= 2);
        let ts = a["sample_time"].as_f64().expect("T_s");
        let dt = trajectory[1]["t"].as_f64().expect("t") - trajectory[0]["t"].as_f64().expect("t");
        assert!((dt - ts).abs() < 1e-12);
        let ids: Vec<&str> = a["driver"]["min_clearance"]
            .as_array()
            .expect("clearances")
            .iter()
            .map(|c| c["id"].as_str().expect("an id"))
            .collect();
        assert_eq!(ids, ["sedan", "road_edge"]);
        // The comparison is the ideal driver's, whoever drives.
        assert_eq!(a["ideal"], ideal["ideal"]);
        assert_eq!(a["capable"], a["driver"]["capable"]);
        match a["intervene_by"].as_f64() {
            None => assert_eq!(a["capable"], true),
            Some(t) => {
                assert_eq!(a["capable"], false);
                let hit = a["driver"]["collision"]["time"]
                    .as_f64()
                    .expect("a collision");
                assert!((0.0..hit).contains(&t));
            }
        }
    }
    // The ideal driver predicted is its own comparison.
    assert_eq!(ideal["driver"], ideal["ideal"]);
    // The ideal driver who collides still gets a search (a takeover by the same driver).
    assert_eq!(ideal["search"].is_null(), ideal["capable"] == true);
    assert_eq!(
        human["driver_parameters"]["sensitivity_gain"],
        json!(0.73),
        "the preset's parameters"
    );

    // Stored: by id, per session (in time order), and the plot.
    common::assessments_read_back(&app, &ideal, &human).await;
}

/// `a` and `b` equal, numbers within a relative 1e-12; the pointer of the first difference.
fn nearly_equal(a: &Value, b: &Value, at: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            if (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1e-300) {
                Ok(())
            } else {
                Err(format!("{at}: {x} and {y}"))
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .try_for_each(|(i, (x, y))| nearly_equal(x, y, &format!("{at}/{i}"))),
        (Value::Object(x), Value::Object(y)) if x.len() == y.len() => {
            x.iter().try_for_each(|(k, v)| {
                y.get(k)
                    .ok_or_else(|| format!("{at}/{k}: missing"))
                    .and_then(|w| nearly_equal(v, w, &format!("{at}/{k}")))
            })
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} and {b}")),
    }
}

#[tokio::test]
async fn store_false_answers_without_storing_and_the_answer_matches_the_model() {
    let app = TestApp::spawn().await;
    let mut body = four_obstacles_two_edges();
    body["store"] = json!(false);
    body["driver"] = json!({"preset": "table4_driver_2"});
    body["horizon"] = json!(3.0);
    let response = assess(&app, &body).await;
    assert!(response.headers().get("location").is_none());
    let a: Value = response.json().await.expect("JSON");
    assert_eq!(a["id"], Value::Null);
    let page: Value = app
        .get("/v1/sessions/drive-42/assessments")
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(page["assessments"], json!([]));

    // The model itself, on the snapshot the service validated, gives the same answer.
    let request: tdsteer::service::assess_dto::AssessRequest =
        serde_json::from_value(body).expect("a request");
    let valid = request.validate().expect("valid");
    let model = tdsteer::model::assess::assess(&valid.input()).expect("assessable");
    let expected = tdsteer::service::assess_dto::AssessResponse::new(None, &valid.input(), &model);
    // Equal to the last digit or two: serde_json's parsing of the HTTP answer is not
    // correctly rounded (a number can come back one ulp away from the one written).
    let expected = serde_json::to_value(expected).expect("JSON");
    if let Err(at) = nearly_equal(&a, &expected, "") {
        panic!("the answer and the model differ at {at}");
    }
    assert_eq!(
        a["driver"]["min_clearance"].as_array().map(Vec::len),
        Some(6)
    );
}

/// The `name;dur=ms` entries of a response's `Server-Timing` header, in order.
fn server_timing(response: &reqwest::Response) -> Vec<(String, f64)> {
    let header = response
        .headers()
        .get("server-timing")
        .expect("a Server-Timing header")
        .to_str()
        .expect("ASCII");
    header
        .split(',')
        .map(|entry| {
            let (name, dur) = entry.trim().split_once(";dur=").expect("name;dur=ms");
            (name.to_owned(), dur.parse().expect("a number of ms"))
        })
        .collect()
}

#[tokio::test]
async fn the_server_timing_header_says_where_the_time_went() {
    let app = TestApp::spawn().await;
    for store in [true, false] {
        let mut body = four_obstacles_two_edges();
        body["store"] = json!(store);
        let started = std::time::Instant::now();
        let response = assess(&app, &body).await;
        let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
        assert_eq!(response.status(), StatusCode::OK);
        let phases = server_timing(&response);
        let names: Vec<&str> = phases.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["wait", "model", "encode", "store"]);
        assert!(phases.iter().all(|(_, ms)| *ms >= 0.0), "{phases:?}");
        // The phases are parts of the request's own time.
        let total: f64 = phases.iter().map(|(_, ms)| ms).sum();
        assert!(
            total <= elapsed_ms,
            "{total} ms of phases in {elapsed_ms} ms"
        );
        // A few closed-loop predictions take more than a microsecond.
        assert!(phases[1].1 > 1e-3, "{phases:?}");
        // Nothing is committed when nothing is stored.
        assert_eq!(phases[3].1 == 0.0, !store, "{phases:?}");
    }
}

#[tokio::test]
async fn the_fourteen_dof_is_offered_and_a_stored_profile_drives() {
    let app = TestApp::spawn().await;
    let profile: Value = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": "assessed"}))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a profile");
    let mut body = tight_gap_assessment("ideal");
    body.as_object_mut().expect("an object").remove("driver");
    body["driver_id"] = profile["id"].clone();
    body["plant"] = json!("fourteen_dof");
    body["store"] = json!(false);
    let a = assess_ok(&app, &body).await;
    assert_eq!(a["plant"], "fourteen_dof");
    // A profile without a fit drives as the ideal driver.
    assert_eq!(a["driver_parameters"]["sensitivity_gain"], json!(1.0));
}

#[tokio::test]
async fn bad_input_is_a_422_naming_the_field() {
    let app = TestApp::spawn().await;
    let with = |key: &str, value: Value| {
        let mut body = tight_gap_assessment("ideal");
        body[key] = value;
        body
    };
    let cases = [
        (with("horizon", json!(0.0)), "/horizon"),
        (with("horizon", json!(-2.0)), "/horizon"),
        (with("horizon", json!(10.01)), "/horizon"),
        (with("plant", json!("unicycle")), "/plant"),
        (
            with("driver", json!({"preset": "table9_driver_7"})),
            "/driver/preset",
        ),
        (
            {
                let mut b = with("driver_id", json!("no-such-profile"));
                b.as_object_mut().expect("an object").remove("driver");
                b
            },
            "/driver_id",
        ),
    ];
    for (body, pointer) in cases {
        let p = problem(assess(&app, &body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(pointers(&p), [pointer], "{body}");
    }
    // Several problems at once are all listed.
    let mut body = with("horizon", json!(11.0));
    body["sample_time"] = json!(0.0);
    let p = problem(assess(&app, &body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(pointers(&p), ["/sample_time", "/horizon"]);
    // The stream's query parameters too.
    for (query, pointer) in [
        ("assess_every=0", "/assess_every"),
        ("assess_every=2&horizon=12", "/horizon"),
        ("assess_every=2&plant=unicycle", "/plant"),
    ] {
        let found = common::parameter_problem(
            &app.client,
            reqwest::Method::GET,
            app.url(&format!("/v1/sessions/s/stream?{query}")),
        )
        .await;
        assert_eq!(found, [pointer], "{query}");
    }
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn open(app: &TestApp, path_and_query: &str) -> Socket {
    let url = format!("ws://{}{path_and_query}", app.addr);
    let (socket, _) = tokio_tungstenite::connect_async(url)
        .await
        .expect("the stream opens");
    socket
}

async fn exchange(socket: &mut Socket, body: &Value) -> Value {
    socket
        .send(Message::text(body.to_string()))
        .await
        .expect("sent");
    let reply = tokio::time::timeout(Duration::from_secs(20), socket.next())
        .await
        .expect("a reply in time")
        .expect("open")
        .expect("a message");
    match reply {
        Message::Text(text) => serde_json::from_str(text.as_str()).expect("JSON"),
        other => panic!("not a text reply: {other:?}"),
    }
}

#[tokio::test]
async fn a_stream_assesses_every_nth_message_beside_a_plain_stream() {
    let app = TestApp::spawn().await;
    let mut assessed = open(&app, "/v1/sessions/with/stream?assess_every=3&horizon=3").await;
    let mut plain = open(&app, "/v1/sessions/plain/stream?store=false").await;
    let message = |time: f64| {
        let mut m = tight_gap_assessment("table4_driver_1");
        let m = m.as_object_mut().expect("an object");
        m.remove("horizon");
        m.remove("session");
        m.insert("time".into(), json!(time));
        Value::Object(m.clone())
    };
    let mut with_assessment = Vec::new();
    for i in 0..7 {
        let t = 2.0 + f64::from(i) / 24.0;
        let reply = exchange(&mut assessed, &message(t)).await;
        assert!(reply["steering_angle"].is_number(), "{reply}");
        if let Some(a) = reply.get("assessment") {
            with_assessment.push(i);
            // The shape of the POST's answer, stored under the stream's session.
            assert_eq!(a["horizon"], 3.0);
            assert!(a["id"].is_string());
            assert!(a["driver"]["trajectory"].is_array());
        }
        let reply = exchange(&mut plain, &message(t)).await;
        assert!(reply.get("assessment").is_none());
        assert!(reply["steering_angle"].is_number());
    }
    assert_eq!(with_assessment, [0, 3, 6]);
    // The first message's assessment is the POST's on the same snapshot as evaluated.
    let page: Value = app
        .get("/v1/sessions/with/assessments")
        .await
        .json()
        .await
        .expect("JSON");
    let stored = page["assessments"].as_array().expect("assessments");
    assert_eq!(stored.len(), 3);
    let mut post = message(2.0);
    post["horizon"] = json!(3.0);
    post["store"] = json!(false);
    post["ego"]["steering_angle"] = json!(0.0);
    let answer = assess_ok(&app, &post).await;
    assert_eq!(stored[0]["response"]["driver"], answer["driver"]);
    assert_eq!(
        stored[0]["response"]["intervene_by"],
        answer["intervene_by"]
    );
}

const OSI_FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/osi");

fn osi_fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{OSI_FIXTURES}/{name}")).expect("a committed fixture")
}

async fn assess_osi(
    app: &TestApp,
    query: &str,
    body: Vec<u8>,
    content_type: &str,
) -> reqwest::Response {
    app.client
        .post(app.url(&format!("/v1/snapshots/assess?{query}")))
        .header("content-type", content_type)
        .body(body)
        .send()
        .await
        .expect("sent")
}

#[tokio::test]
async fn an_osi_ground_truth_is_assessed_as_its_json_snapshot() {
    use tdsteer::service::osi::{OSI_JSON, OSI_PROTOBUF};
    let app = TestApp::spawn().await;
    // The committed GroundTruth of the four-obstacle scene (protobuf and its JSON
    // mapping) and the JSON snapshot it stands for, with the JSON form's other fields.
    let mut json_form: Value =
        serde_json::from_slice(&osi_fixture("four_obstacles_two_edges.expected.json"))
            .expect("JSON");
    for (k, v) in [
        ("horizon", json!(3.0)),
        ("plant", json!("single_track")),
        (
            "driver",
            json!({"preset": "table4_driver_1", "preview_time": 1.0}),
        ),
    ] {
        json_form[k] = v;
    }
    let mut reference = assess_ok(&app, &json_form).await;
    assert_eq!(reference["capable"], false, "the search runs: {reference}");
    reference.as_object_mut().expect("an object").remove("id");
    let query =
        "session=drive-42&horizon=3&plant=single_track&driver=table4_driver_1&preview_time=1";
    for (file, content_type) in [
        ("four_obstacles_two_edges.osi.pb", OSI_PROTOBUF),
        ("four_obstacles_two_edges.osi.json", OSI_JSON),
    ] {
        let response = assess_osi(&app, query, osi_fixture(file), content_type).await;
        assert_eq!(response.status(), StatusCode::OK, "{file}");
        let location = response
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned);
        let mut answer: Value = response.json().await.expect("JSON");
        let id = answer["id"].as_str().expect("stored").to_owned();
        assert_eq!(location, Some(format!("/v1/assessments/{id}")));
        answer.as_object_mut().expect("an object").remove("id");
        assert_eq!(answer, reference, "{file}");
        // Stored under the query's session, the mapped JSON request as the request.
        let stored: Value = app
            .get(&format!("/v1/assessments/{id}"))
            .await
            .json()
            .await
            .expect("JSON");
        assert_eq!(stored["session"], "drive-42");
        assert_eq!(stored["request"]["horizon"], 3.0);
        assert_eq!(stored["request"]["driver"]["preset"], "table4_driver_1");
        // The mapped ego: the GroundTruth's state (footprint and defaults filled in).
        let ego = (&stored["request"]["ego"], &json_form["ego"]);
        for k in ["/position/x", "/position/y", "/velocity/x", "/velocity/y"]
            .into_iter()
            .chain(["/steering_angle", "/yaw_rate", "/yaw"])
        {
            let number = |v: &Value| v.pointer(k).and_then(Value::as_f64);
            assert_eq!(number(ego.0), number(ego.1), "ego {k}");
            assert!(number(ego.0).is_some(), "ego {k}");
        }
    }

    // Defaults: the ideal driver, 4 s, the single track; `store=false` stores nothing.
    let response = assess_osi(
        &app,
        "store=false",
        osi_fixture("four_obstacles_two_edges.osi.pb"),
        OSI_PROTOBUF,
    )
    .await;
    assert_eq!(response.status(), StatusCode::OK);
    let answer: Value = response.json().await.expect("JSON");
    assert!(answer["id"].is_null());
    assert_eq!(answer["horizon"], 4.0);
    assert_eq!(answer["plant"], "single_track");
    assert_eq!(answer["driver_parameters"]["sensitivity_gain"], 1.0);

    // Bad query parameters are named; so is an OSI field of the body.
    for (query, expected) in [
        ("horizon=0", "/horizon"),
        ("horizon=11", "/horizon"),
        ("plant=tricycle", "/plant"),
        ("driver=table9", "/driver"),
        (
            "driver=table4_driver_1&sensitivity_gain=-1",
            "/sensitivity_gain",
        ),
        ("horizn=3", ""),
    ] {
        let response = assess_osi(
            &app,
            query,
            osi_fixture("four_obstacles_two_edges.osi.pb"),
            OSI_PROTOBUF,
        )
        .await;
        let p = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
        let found = pointers(&p);
        if expected.is_empty() {
            assert_eq!(found.len(), 1, "{query}: {p}");
        } else {
            assert_eq!(found, [expected], "{query}: {p}");
        }
    }
    let mut gt: Value =
        serde_json::from_slice(&osi_fixture("four_obstacles_two_edges.osi.json")).expect("JSON");
    gt["movingObject"][1]["base"]["dimension"]["width"] = json!(-1.0);
    let response = assess_osi(&app, "", gt.to_string().into_bytes(), OSI_JSON).await;
    let p = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        pointers(&p)
            .iter()
            .any(|p| p.starts_with("/moving_object/") && p.ends_with("/base/dimension/width")),
        "{p}"
    );
    // Protobuf that is not a GroundTruth.
    let response = assess_osi(&app, "", vec![0xff, 0xff, 0xff], OSI_PROTOBUF).await;
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
}
