//! ASAM OSI GroundTruth on `POST /v1/snapshots/evaluate`: the committed fixtures
//! (tests/fixtures/osi, made by make_fixtures.py with osi-python 3.8.0) give exactly the
//! answer of the JSON snapshots they stand for; storage of the original; bad input.

use crate::common;

use common::{TestApp, pointers, problem};
use prost::Message;
use reqwest::StatusCode;
use serde_json::{Value, json};
use tdsteer::service::osi::proto::{BoundaryPoint, GroundTruth, Identifier};
use tdsteer::service::osi::{OSI_JSON, OSI_PROTOBUF};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/osi");

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{FIXTURES}/{name}")).expect("a committed fixture")
}

fn manifest() -> Vec<Value> {
    let manifest: Value =
        serde_json::from_slice(&fixture("manifest.json")).expect("the manifest is JSON");
    manifest.as_array().expect("a list").clone()
}

async fn post(app: &TestApp, query: &str, body: Vec<u8>, content_type: &str) -> reqwest::Response {
    app.client
        .post(app.url(&format!("/v1/snapshots/evaluate?{query}")))
        .header("content-type", content_type)
        .body(body)
        .send()
        .await
        .expect("sent")
}

async fn answer(response: reqwest::Response) -> Value {
    let status = response.status();
    let mut body: Value = response.json().await.expect("a JSON answer");
    assert_eq!(status, StatusCode::OK, "{body}");
    body.as_object_mut().expect("an object").remove("id");
    body
}

#[tokio::test]
async fn every_osi_form_gives_exactly_the_json_answer() {
    let app = TestApp::spawn().await;
    let fixtures = manifest();
    assert_eq!(fixtures.len(), 3);
    for entry in fixtures {
        let name = entry["name"].as_str().expect("a name");
        let query = entry["query"].as_str().expect("a query");
        let json_form = answer(
            app.evaluate_raw(
                fixture(&format!("{name}.expected.json")),
                "application/json",
            )
            .await,
        )
        .await;
        let forms = [
            (format!("{name}.osi.pb"), OSI_PROTOBUF.to_owned()),
            (format!("{name}.osi.json"), OSI_JSON.to_owned()),
            (
                format!("{name}.osi_names.json"),
                format!("{OSI_JSON}; charset=utf-8"),
            ),
            (
                format!("{name}.osi.pb"),
                "application/x-protobuf;proto=osi3.GroundTruth".to_owned(),
            ),
        ];
        for (file, content_type) in forms {
            let osi_form = answer(post(&app, query, fixture(&file), &content_type).await).await;
            assert_eq!(osi_form, json_form, "{file} as {content_type}");
        }
        // The ids are the OSI ids in decimal, and every object of the JSON form is there.
        let ids: Vec<&str> = json_form["obstacles"]
            .as_array()
            .expect("objects")
            .iter()
            .map(|o| o["id"].as_str().expect("an id"))
            .collect();
        let mut given: Vec<String> = entry["ids"]
            .as_object()
            .expect("ids")
            .values()
            .map(|v| v.to_string())
            .collect();
        given.sort();
        let mut found: Vec<String> = ids.iter().map(|s| (*s).to_owned()).collect();
        found.sort();
        assert_eq!(
            found, given,
            "{name}: painted lines and base-less objects are ignored"
        );
    }
}

#[tokio::test]
async fn the_mapped_snapshot_is_stored_with_the_original_bytes() {
    let app = TestApp::spawn().await;
    let bytes = fixture("four_obstacles_two_edges.osi.pb");
    let response = post(
        &app,
        "session=osi-drive&sample_time=0.02",
        bytes.clone(),
        OSI_PROTOBUF,
    )
    .await;
    assert_eq!(response.status(), StatusCode::OK);
    let location = response.headers()["location"]
        .to_str()
        .expect("text")
        .to_owned();
    let stored: Value = app.get(&location).await.json().await.expect("JSON");
    assert_eq!(stored["original_media_type"], json!(OSI_PROTOBUF));
    assert_eq!(stored["session"], json!("osi-drive"));
    assert_eq!(stored["time"], json!(12.5));
    let request = &stored["request"];
    assert_eq!(request["sample_time"], json!(0.02));
    assert_eq!(request["ego"]["steering_angle"], json!(0.01));
    assert_eq!(request["obstacles"][0]["id"], json!("101"));
    assert_eq!(
        request["road_edges"][1]["points"][1],
        json!({"x": 200.0, "y": -5.25})
    );
    // The stored request is a JSON snapshot: posting it answers the same.
    let again = answer(app.evaluate(request).await).await;
    let mut first = stored["response"].clone();
    first.as_object_mut().expect("an object").remove("id");
    assert_eq!(again, first);

    let original = app.get(&format!("{location}?original=true")).await;
    assert_eq!(original.status(), StatusCode::OK);
    assert_eq!(common::content_type(&original), OSI_PROTOBUF);
    assert_eq!(original.bytes().await.expect("a body").to_vec(), bytes);

    // The JSON mapping is kept byte for byte too.
    let text = fixture("readme_example.osi.json");
    let response = post(&app, "session=osi-drive", text.clone(), OSI_JSON).await;
    let location = response.headers()["location"]
        .to_str()
        .expect("text")
        .to_owned();
    let original = app.get(&format!("{location}?original=true")).await;
    assert_eq!(common::content_type(&original), OSI_JSON);
    assert_eq!(original.bytes().await.expect("a body").to_vec(), text);

    // A JSON snapshot has no original beside its request: the request is returned.
    let body = fixture("readme_example.expected.json");
    let response = app.evaluate_raw(body.clone(), "application/json").await;
    let location = response.headers()["location"]
        .to_str()
        .expect("text")
        .to_owned();
    let stored: Value = app.get(&location).await.json().await.expect("JSON");
    assert_eq!(stored["original_media_type"], Value::Null);
    let original = app.get(&format!("{location}?original=true")).await;
    assert_eq!(common::content_type(&original), "application/json");
    assert_eq!(original.bytes().await.expect("a body").to_vec(), body);

    let page: Value = app
        .get("/v1/sessions/osi-drive/evaluations")
        .await
        .json()
        .await
        .expect("JSON");
    // The protobuf post, its stored request posted again as JSON, the OSI JSON post.
    assert_eq!(page["evaluations"].as_array().expect("a list").len(), 3);
    let bad = common::parameter_problem(
        &app.client,
        reqwest::Method::GET,
        app.url(&format!("{location}?original=maybe")),
    )
    .await;
    assert_eq!(bad, ["/original"]);
}

#[tokio::test]
async fn query_parameters_stand_for_the_json_fields() {
    let app = TestApp::spawn().await;
    let bytes = fixture("readme_example.osi.pb");
    let response = post(&app, "store=false", bytes.clone(), OSI_PROTOBUF).await;
    let body: Value = response.json().await.expect("JSON");
    assert_eq!(body["id"], Value::Null);
    let body = problem(
        post(&app, "driver_id=nobody", bytes.clone(), OSI_PROTOBUF).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&body), ["/driver_id"]);
    let body = problem(
        post(&app, "sample_time=0&session=", bytes.clone(), OSI_PROTOBUF).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&body), ["/session", "/sample_time"]);
    let body = problem(
        post(&app, "store=perhaps", bytes, OSI_PROTOBUF).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&body), ["/store"]);
}

fn ground_truth(name: &str) -> GroundTruth {
    GroundTruth::decode(fixture(name).as_slice()).expect("the fixture decodes")
}

#[tokio::test]
async fn bad_osi_input_names_the_field() {
    let app = TestApp::spawn().await;
    let send = |gt: GroundTruth| post(&app, "", gt.encode_to_vec(), OSI_PROTOBUF);

    let mut gt = ground_truth("four_obstacles_two_edges.osi.pb");
    gt.host_vehicle_id = None;
    let body = problem(send(gt).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(pointers(&body), ["/host_vehicle_id"]);

    let mut gt = ground_truth("four_obstacles_two_edges.osi.pb");
    gt.host_vehicle_id = Some(Identifier { value: Some(201) });
    let body = problem(send(gt).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(pointers(&body), ["/host_vehicle_id/value"]);
    assert!(
        body["errors"][0]["detail"]
            .as_str()
            .is_some_and(|d| d.contains("201"))
    );

    // A road edge of one point; the lane boundaries are the two edges, then painted lines.
    let mut gt = ground_truth("four_obstacles_two_edges.osi.pb");
    gt.lane_boundary[1].boundary_line.truncate(1);
    // A painted line of one point is ignored, as painted lines are.
    gt.lane_boundary[2].boundary_line.truncate(1);
    // A non-positive width of an obstacle, and a duplicate id.
    if let Some(dimension) = gt.moving_object[2]
        .base
        .as_mut()
        .and_then(|b| b.dimension.as_mut())
    {
        dimension.width = Some(-1.0);
    }
    gt.moving_object[3].id = Some(Identifier { value: Some(101) });
    let body = problem(send(gt).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(
        pointers(&body),
        [
            "/moving_object/2/base/dimension/width",
            "/moving_object/3/id/value",
            "/lane_boundary/1/boundary_line"
        ]
    );

    let mut gt = ground_truth("four_obstacles_two_edges.osi.pb");
    gt.lane_boundary[0].boundary_line[1] = BoundaryPoint { position: None };
    let body = problem(send(gt).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(
        pointers(&body),
        ["/lane_boundary/0/boundary_line/1/position"]
    );

    // Malformed protobuf: cut inside a message, or a wrong wire type for a known field.
    let bytes = fixture("four_obstacles_two_edges.osi.pb");
    let body = problem(
        post(&app, "", bytes[..bytes.len() - 7].to_vec(), OSI_PROTOBUF).await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    assert_eq!(
        body["type"],
        json!("https://tdsteer.invalid/problems/malformed-protobuf")
    );
    assert_eq!(pointers(&body), [""]);
    let detail = body["detail"].as_str().expect("a detail");
    assert!(detail.contains("GroundTruth"), "{detail}");
    // Field 3 (host_vehicle_id) as a varint instead of a message.
    let body = problem(
        post(&app, "", vec![3 << 3, 1], OSI_PROTOBUF).await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    let detail = body["detail"].as_str().expect("a detail");
    assert!(detail.contains("host_vehicle_id"), "{detail}");

    // The JSON mapping: a pointer in the body's own spelling for a wrong shape.
    let mut text: Value =
        serde_json::from_slice(&fixture("readme_example.osi.json")).expect("JSON");
    text["laneBoundary"][0]["classification"]["type"] = json!("TYPE_KERB");
    text["hostVehicleId"]["value"] = json!("-3");
    let body = problem(
        post(&app, "", text.to_string().into_bytes(), OSI_JSON).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    // Every problem of the body in one answer (the enum name is not OSI's either).
    assert_eq!(
        pointers(&body),
        [
            "/hostVehicleId/value",
            "/laneBoundary/0/classification/type"
        ]
    );
    text["hostVehicleId"]["value"] = json!(9007199254740993u64);
    let body = problem(
        post(&app, "", text.to_string().into_bytes(), OSI_JSON).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(pointers(&body), ["/laneBoundary/0/classification/type"]);
    let body = problem(
        post(&app, "", b"{\"movingObject\": [".to_vec(), OSI_JSON).await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    assert_eq!(
        body["type"],
        json!("https://tdsteer.invalid/problems/malformed-json")
    );

    // Not the GroundTruth: the generic rules apply, and protobuf is not JSON.
    let bytes = fixture("readme_example.osi.pb");
    let body = problem(
        post(&app, "", bytes.clone(), "application/x-protobuf").await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;
    assert!(
        body["detail"]
            .as_str()
            .is_some_and(|d| d.contains(OSI_PROTOBUF))
    );
    let response = post(
        &app,
        "",
        bytes,
        "application/x-protobuf; proto=osi3.SensorView",
    )
    .await;
    assert_eq!(response.status(), StatusCode::UNSUPPORTED_MEDIA_TYPE);
}

#[tokio::test]
async fn enum_names_and_numbers_choose_the_road_edges() {
    let app = TestApp::spawn().await;
    let base: Value = serde_json::from_slice(&fixture("readme_example.osi.json")).expect("JSON");
    // The kerb, then the two painted lines.
    let kinds = |answer: &Value| -> Vec<String> {
        answer["obstacles"]
            .as_array()
            .expect("objects")
            .iter()
            .filter(|o| o["kind"] == json!("road_edge"))
            .map(|o| o["id"].as_str().expect("an id").to_owned())
            .collect()
    };
    for (kind, edge) in [
        (json!("TYPE_CURB"), true),
        (json!(12), true),
        (json!("12"), false),
        (json!("TYPE_SOUND_BARRIER"), true),
        (json!(7), true),
        (json!("TYPE_SOLID_LINE"), false),
        (json!(5), false),
        (json!(99), false),
        (Value::Null, false),
    ] {
        let mut body = base.clone();
        body["laneBoundary"][0]["classification"]["type"] = kind.clone();
        let response = post(&app, "store=false", body.to_string().into_bytes(), OSI_JSON).await;
        if kind == json!("12") {
            // A string must be a name.
            assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
            continue;
        }
        let answer = answer(response).await;
        let expected: Vec<String> = if edge {
            vec!["201".to_owned()]
        } else {
            Vec::new()
        };
        assert_eq!(kinds(&answer), expected, "{kind}");
    }
}
