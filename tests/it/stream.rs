//! `GET /v1/sessions/{session}/stream` over a real WebSocket: replies in order, the driver's
//! hold between steps, error replies that keep the stream open, storage paged back per
//! session, the limits and the close on shutdown.

use crate::common;

use std::time::Duration;

use common::{TestApp, problem};
use futures::{SinkExt, StreamExt};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::service::config::Config;
use tdsteer::service::osi::OSI_PROTOBUF;
use tdsteer::service::{AppState, router};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn open(app: &TestApp, path_and_query: &str) -> Socket {
    let url = format!("ws://{}{path_and_query}", app.addr);
    let (socket, response) = tokio_tungstenite::connect_async(url)
        .await
        .expect("the stream opens");
    assert_eq!(response.status(), 101);
    socket
}

/// Send `message` and return the reply, parsed.
async fn exchange(socket: &mut Socket, message: Message) -> Value {
    socket.send(message).await.expect("sent");
    next_reply(socket).await
}

async fn next_reply(socket: &mut Socket) -> Value {
    let reply = tokio::time::timeout(Duration::from_secs(10), socket.next())
        .await
        .expect("a reply in time")
        .expect("the stream is open")
        .expect("a message");
    match reply {
        Message::Text(text) => serde_json::from_str(text.as_str()).expect("JSON"),
        other => panic!("not a text reply: {other:?}"),
    }
}

/// The README's scene at `time`: a car drifting toward the ego from the right; no steering
/// angle, so the stream supplies it.
fn drifting_car(time: f64) -> Value {
    json!({
        "time": time,
        "ego": {"position": {"x": 0, "y": 0}, "yaw": 0, "velocity": {"x": 20, "y": 0}},
        "obstacles": [{"id": "car", "position": {"x": 3, "y": -2.6 + 1.5 * time}, "yaw": 0,
                       "velocity": {"x": 20, "y": 1.5}, "length": 4.4, "width": 1.7}],
        "driver": {"max_steering_wheel_rate": 2.0}
    })
}

fn text(value: &Value) -> Message {
    Message::text(value.to_string())
}

#[tokio::test]
async fn the_driver_steps_each_sample_time_and_holds_in_between() {
    let app = TestApp::spawn().await;
    let mut socket = open(&app, "/v1/sessions/drive-ws/stream?sample_time=0.05").await;
    let mut replies = Vec::new();
    for i in 0..12 {
        let time = f64::from(i) * 0.01;
        replies.push(exchange(&mut socket, text(&drifting_car(time))).await);
    }
    // Steps at 0, 0.05 and 0.10; the angle is held at the others.
    let mut angle = 0.0;
    for (i, reply) in replies.iter().enumerate() {
        let change = reply["steering_change"].as_f64().expect("a change");
        let now = reply["steering_angle"].as_f64().expect("an angle");
        if i % 5 == 0 {
            assert!(change > 0.0, "message {i} is a step: {reply}");
            // The step is the POST's evaluation from the held angle.
            let mut posted = drifting_car(i as f64 * 0.01);
            posted["ego"]["steering_angle"] = json!(angle);
            posted["sample_time"] = json!(0.05);
            posted["store"] = json!(false);
            let expected: Value = app.evaluate(&posted).await.json().await.expect("JSON");
            assert_eq!(
                reply["steering_change"], expected["steering_change"],
                "message {i}"
            );
            assert_eq!(reply["obstacles"], expected["obstacles"], "message {i}");
            assert!((now - (angle + change)).abs() < 1e-15);
        } else {
            assert_eq!(change, 0.0, "message {i} is held: {reply}");
            assert_eq!(now, angle, "message {i} keeps the angle");
        }
        angle = now;
    }
    // The rate cap acts per step: 2 rad/s of steering wheel over 0.05 s, road wheel.
    let cap = 2.0 * 0.05 / 16.0;
    assert!(
        replies[5]["steering_change"]
            .as_f64()
            .is_some_and(|c| c <= cap + 1e-15)
    );

    // Stored in order, paged back per session, each with its message's time.
    let ids: Vec<&str> = replies
        .iter()
        .map(|r| r["id"].as_str().expect("stored"))
        .collect();
    let page: Value = app
        .get("/v1/sessions/drive-ws/evaluations?page_size=5")
        .await
        .json()
        .await
        .expect("JSON");
    let mut paged: Vec<Value> = page["evaluations"].as_array().expect("a list").clone();
    let token = page["next_page_token"]
        .as_str()
        .expect("more pages")
        .to_owned();
    let rest: Value = app
        .get(&format!(
            "/v1/sessions/drive-ws/evaluations?page_size=100&page_token={token}"
        ))
        .await
        .json()
        .await
        .expect("JSON");
    paged.extend(
        rest["evaluations"]
            .as_array()
            .expect("a list")
            .iter()
            .cloned(),
    );
    let paged_ids: Vec<&str> = paged
        .iter()
        .map(|e| e["id"].as_str().expect("an id"))
        .collect();
    assert_eq!(paged_ids, ids);
    for (i, stored) in paged.iter().enumerate() {
        assert_eq!(stored["time"], json!(i as f64 * 0.01));
        assert_eq!(stored["original_media_type"], json!("application/json"));
        assert_eq!(stored["request"]["session"], json!("drive-ws"));
        // The stored request is the snapshot as evaluated: with the held angle.
        let held = if i == 0 {
            Value::Null
        } else {
            replies[i - 1]["steering_angle"].clone()
        };
        assert_eq!(stored["request"]["ego"]["steering_angle"], held);
        assert_eq!(stored["response"], replies[i]);
    }
    let original = app
        .get(&format!("/v1/evaluations/{}?original=true", ids[3]))
        .await;
    let sent: Value = original.json().await.expect("JSON");
    assert_eq!(sent, drifting_car(0.03));
}

#[tokio::test]
async fn bad_messages_get_problem_replies_and_the_stream_goes_on() {
    let app = TestApp::spawn().await;
    let mut socket = open(&app, "/v1/sessions/drive-bad/stream").await;
    let first = exchange(&mut socket, text(&drifting_car(1.0))).await;
    assert!(first["id"].is_string());

    let reply = exchange(&mut socket, Message::text("{\"ego\": ")).await;
    assert_eq!(reply["status"], json!(400));
    assert_eq!(
        reply["type"],
        json!("https://tdsteer.invalid/problems/malformed-json")
    );

    let mut wrong = drifting_car(1.1);
    wrong["obstacles"][0]["length"] = json!(-1.0);
    wrong["session"] = json!("another");
    let reply = exchange(&mut socket, text(&wrong)).await;
    assert_eq!(reply["status"], json!(422));
    assert_eq!(common::pointers(&reply), ["/session"]);
    wrong["session"] = json!("drive-bad");
    let reply = exchange(&mut socket, text(&wrong)).await;
    assert_eq!(common::pointers(&reply), ["/obstacles/0/length"]);

    let reply = exchange(&mut socket, text(&drifting_car(0.5))).await;
    assert_eq!(common::pointers(&reply), ["/time"], "time went back");
    let mut timeless = drifting_car(0.0);
    timeless.as_object_mut().expect("an object").remove("time");
    let reply = exchange(&mut socket, text(&timeless)).await;
    assert_eq!(common::pointers(&reply), ["/time"]);

    let reply = exchange(&mut socket, Message::binary(vec![0x1a, 0x05, 0x01])).await;
    assert_eq!(
        reply["type"],
        json!("https://tdsteer.invalid/problems/malformed-protobuf")
    );

    // An OSI GroundTruth as binary, with its errors pointing at OSI fields.
    let osi = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/osi/readme_example.osi.pb"
    ))
    .expect("a fixture");
    let reply = exchange(&mut socket, Message::binary(osi.clone())).await;
    // Its timestamp (12.5 s) is after 1.0: a step, stored with its original.
    let id = reply["id"].as_str().expect("stored").to_owned();
    let stored: Value = app
        .get(&format!("/v1/evaluations/{id}"))
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(stored["original_media_type"], json!(OSI_PROTOBUF));
    assert_eq!(stored["session"], json!("drive-bad"));
    let original = app
        .get(&format!("/v1/evaluations/{id}?original=true"))
        .await;
    assert_eq!(original.bytes().await.expect("bytes").to_vec(), osi);

    // Still going: two stored evaluations in the session.
    let last = exchange(&mut socket, text(&drifting_car(13.0))).await;
    assert!(last["id"].is_string(), "{last}");
    let page: Value = app
        .get("/v1/sessions/drive-bad/evaluations")
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(page["evaluations"].as_array().expect("a list").len(), 3);
}

#[tokio::test]
async fn osi_text_messages_and_unstored_streams() {
    let app = TestApp::spawn().await;
    let mut socket = open(&app, "/v1/sessions/drive-osi/stream?text=osi&store=false").await;
    let osi = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/osi/curve_parked_car.osi.json"
    ))
    .expect("a fixture");
    let reply = exchange(&mut socket, Message::text(osi)).await;
    assert_eq!(reply["id"], Value::Null);
    assert_eq!(reply["obstacles"][0]["id"], json!("102"));
    // A tdsteer snapshot is not an OSI GroundTruth: no host vehicle.
    let reply = exchange(&mut socket, text(&drifting_car(4.0))).await;
    assert_eq!(common::pointers(&reply), ["/host_vehicle_id"]);
    let page: Value = app
        .get("/v1/sessions/drive-osi/evaluations")
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(page["evaluations"], json!([]));
}

#[tokio::test]
async fn a_plain_get_is_told_to_upgrade_and_bad_parameters_are_named() {
    let app = TestApp::spawn().await;
    let response = app.get("/v1/sessions/drive/stream").await;
    assert_eq!(response.headers()["upgrade"], "websocket");
    problem(response, StatusCode::UPGRADE_REQUIRED).await;
    let found = common::parameter_problem(
        &app.client,
        reqwest::Method::GET,
        app.url("/v1/sessions/drive/stream?sample_time=-1&text=xml"),
    )
    .await;
    assert_eq!(found, ["/text"]);
    let found = common::parameter_problem(
        &app.client,
        reqwest::Method::GET,
        app.url("/v1/sessions/drive/stream?sample_time=-1"),
    )
    .await;
    assert_eq!(found, ["/sample_time"]);
}

#[tokio::test]
async fn oversized_messages_close_the_stream_and_shutdown_sends_a_close_frame() {
    let app = TestApp::builder().max_body_bytes(4096).spawn().await;
    let mut socket = open(&app, "/v1/sessions/drive-big/stream").await;
    socket
        .send(Message::text("x".repeat(5000)))
        .await
        .expect("sent");
    let close = socket.next().await.expect("a frame").expect("a message");
    match close {
        Message::Close(Some(frame)) => assert_eq!(frame.code, CloseCode::Size),
        other => panic!("not a close frame: {other:?}"),
    }

    let mut socket = open(&app, "/v1/sessions/drive-stop/stream").await;
    let reply = exchange(&mut socket, text(&drifting_car(0.0))).await;
    assert!(reply["id"].is_string());
    app.state.shutdown.trigger();
    let close = socket.next().await.expect("a frame").expect("a message");
    match close {
        Message::Close(Some(frame)) => assert_eq!(frame.code, CloseCode::Away),
        other => panic!("not a close frame: {other:?}"),
    }
    assert!(app.state.shutdown.drained(Duration::from_secs(5)).await);
}

#[tokio::test]
async fn a_message_many_reads_long_is_answered_as_a_short_one() {
    // The service reads a socket 8 KiB at a time: a 100 kB message takes a dozen reads.
    let app = TestApp::spawn().await;
    let mut socket = open(&app, "/v1/sessions/drive-long/stream").await;
    let short = exchange(&mut socket, text(&drifting_car(0.0))).await;
    let padded = format!("{}{}", " ".repeat(100_000), drifting_car(0.5));
    let long = exchange(&mut socket, Message::text(padded)).await;
    assert!(long["id"].is_string(), "{long}");
    let mut again = open(&app, "/v1/sessions/drive-long-2/stream").await;
    exchange(&mut again, text(&drifting_car(0.0))).await;
    let unpadded = exchange(&mut again, text(&drifting_car(0.5))).await;
    // The same answer as the same scene sent short, on a stream in the same state.
    for field in ["steering_angle", "steering_change", "obstacles"] {
        assert!(!long[field].is_null(), "{field}: {long}");
        assert_eq!(long[field], unpadded[field], "{field}");
    }
    assert!(short["id"].is_string());
}

#[tokio::test]
async fn an_idle_stream_is_closed() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let mut config =
        Config::with_database(format!("sqlite://{}", dir.path().join("idle.db").display()));
    config.stream_idle_timeout = Duration::from_millis(300);
    let state = AppState::start(config).await.expect("the service starts");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("a port");
    let addr = listener.local_addr().expect("an address");
    tokio::spawn(async move { axum::serve(listener, router(state)).await });
    // Before the connect: the server's idle clock starts before the client sees the upgrade.
    let started = std::time::Instant::now();
    let (mut socket, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/v1/sessions/idle/stream"))
            .await
            .expect("the stream opens");
    let close = tokio::time::timeout(Duration::from_secs(10), socket.next())
        .await
        .expect("closed in time")
        .expect("a frame")
        .expect("a message");
    match close {
        Message::Close(Some(frame)) => assert_eq!(frame.code, CloseCode::Normal),
        other => panic!("not a close frame: {other:?}"),
    }
    assert!(started.elapsed() >= Duration::from_millis(300));
}
