//! The OpenAPI document's examples: a request body for every operation that takes one
//! (Swagger's "Try it out" starts from the first), and the answers of the main ones.
//!
//! They live here rather than in the handlers' attributes so that one file holds them all,
//! and the files of `examples/` (the README's CLI examples) are the same bodies. The
//! integration test `examples::every_example_in_the_document_is_accepted` posts each one to
//! the real router and expects success, so they stay true as the API changes.

use serde_json::{Map, Value, json};
use utoipa::openapi::example::Example;
use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, Schema, SchemaFormat, Type};
use utoipa::openapi::{Content, OpenApi, RefOr};

use crate::model::snapshot;
use crate::service::dto::{EvaluateRequest, EvaluateResponse};

/// `examples/scenario-custom.json`: a custom scene.
pub const CUSTOM_SCENE: &str = include_str!("../../examples/scenario-custom.json");
/// `examples/sweep.json`: the spec the README sweeps.
pub const SWEEP_SPEC: &str = include_str!("../../examples/sweep.json");
/// `examples/fit-environment.json`: the scene a logged driver faced.
pub const FIT_ENVIRONMENT: &str = include_str!("../../examples/fit-environment.json");
/// `examples/fit-samples.csv`: the log of that drive.
pub const FIT_SAMPLES: &str = include_str!("../../examples/fit-samples.csv");
/// The README's snapshot as an ASAM OSI GroundTruth in the protobuf JSON mapping (made by
/// tests/fixtures/osi/make_fixtures.py, a copy of its `readme_example.osi.json`).
pub const OSI_GROUNDTRUTH_JSON: &str = include_str!("../../examples/osi-groundtruth.json");

/// One request body example of an operation.
#[derive(Debug, Clone)]
pub struct BodyExample {
    /// The operation's method, lower case.
    pub method: &'static str,
    /// The operation's path as in the document (`/v1/drivers/{id}/fits`).
    pub path: &'static str,
    /// `application/json` or `multipart/form-data`.
    pub content_type: &'static str,
    /// The example's name (its key in the document).
    pub name: &'static str,
    /// One line on what it shows.
    pub summary: &'static str,
    /// The body; for multipart, an object of the parts' texts.
    pub value: Value,
}

/// One response example.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct ResponseExample {
    /// The operation's method, lower case.
    pub method: String,
    /// The operation's path.
    pub path: String,
    /// The status code.
    pub status: String,
    /// The example's name.
    pub name: String,
    /// The body.
    pub value: Value,
}

/// The answers of the other operations, as the service gave them to the request examples
/// above, arrays of objects cut to two elements and numbers to six digits
/// (`response-examples.json` beside this file). The integration test
/// `examples::every_json_answer_has_an_example_of_its_shape` asks the real service the same
/// and checks that each example has the answer's keys, recursively.
const RECORDED_ANSWERS: &str = include_str!("response-examples.json");

fn parse(name: &str, text: &str) -> Value {
    // The files are committed and checked by the tests; a broken one shows as its text.
    serde_json::from_str(text)
        .unwrap_or_else(|e| json!({ "unreadable_example": name, "error": e.to_string() }))
}

/// The README's snapshot: a car closing in from the right, a kerb on the left.
pub fn snapshot() -> Value {
    json!({
        "session": "drive-42",
        "time": 12.5,
        "ego": {"position": {"x": 0.0, "y": 0.0}, "yaw": 0.0, "velocity": {"x": 20.0, "y": 0.0}},
        "obstacles": [{"id": "car", "position": {"x": 3.0, "y": -2.6}, "yaw": 0.0,
                       "velocity": {"x": 20.0, "y": 1.5}, "length": 4.4, "width": 1.7}],
        "road_edges": [{"id": "kerb", "points": [{"x": -50.0, "y": 2.5}, {"x": 100.0, "y": 2.5}]}]
    })
}

/// The README's assessment: the tight gap (§3.1) at 110 km/h the moment the sedan on the
/// right starts to close in (its sigmoid at 5%, t = 2 s of the built-in, shifted so that
/// the ego is at the origin), with `driver` as the driver predicted.
pub fn tight_gap_assessment(driver: &str) -> Value {
    json!({
        "session": "tight-gap",
        "time": 2.0,
        "horizon": 4.0,
        "ego": {"position": {"x": 0.0, "y": 0.0}, "yaw": 0.0, "velocity": {"x": 30.56, "y": 0.0}},
        "obstacles": [{"id": "sedan", "position": {"x": 0.0, "y": -4.77}, "yaw": 0.026,
                       "velocity": {"x": 30.56, "y": 0.79}, "acceleration": {"x": 0.0, "y": 2.57},
                       "yaw_rate": 0.084, "length": 3.6, "width": 1.6}],
        "road_edges": [{"id": "road_edge", "side": "left",
                        "points": [{"x": -50.0, "y": 2.35}, {"x": 400.0, "y": 2.35}]}],
        "driver": {"preset": driver}
    })
}

/// A snapshot with every optional part: a human driver, the paper's rays, not stored.
fn snapshot_full() -> Value {
    json!({
        "session": "drive-43",
        "time": 3.0,
        "sample_time": 0.041666666666666664,
        "store": false,
        "road_edge_method": "rays",
        "ego": {
            "position": {"x": 10.0, "y": 0.5}, "yaw": 0.02, "velocity": {"x": 22.0, "y": 0.4},
            "acceleration": {"x": 0.0, "y": 0.3}, "yaw_rate": 0.01, "yaw_acceleration": 0.0,
            "steering_angle": 0.005, "length": 4.4, "width": 1.7,
            "vehicle": {"mass": 1500.0, "steering_ratio": 16.0}
        },
        "obstacles": [{"id": "van", "position": {"x": 30.0, "y": 2.5}, "yaw": 0.0,
                       "velocity": {"x": 15.0, "y": -0.5}, "acceleration": {"x": 0.0, "y": 0.0},
                       "yaw_rate": 0.0, "length": 5.0, "width": 2.0}],
        "road_edges": [
            {"id": "left", "points": [{"x": 0.0, "y": 4.5}, {"x": 200.0, "y": 4.5}], "side": "left"},
            {"id": "right", "points": [{"x": 0.0, "y": -3.5}, {"x": 200.0, "y": -3.5}], "side": "right"}
        ],
        "driver": {"sensitivity_gain": 0.8, "min_difficulty": 0.1, "max_steering_wheel_rate": 6.0}
    })
}

/// The built-ins with their defaults, one per example.
const BUILTINS: [(&str, &str); 4] = [
    (
        "tight_gap",
        "§3.1: a sedan closes in from the right beside the road edge",
    ),
    (
        "multi_obstacle",
        "§3.2, Table 2: bus, motorcycle, sedan and van",
    ),
    (
        "ninety_degree_turn",
        "§4.3: a 90° left turn at 60 km/h, every driver with the declared 1.25 s preview",
    ),
    ("step_steer", "open loop: a ramp to a road-wheel angle"),
];

/// The fit's log as JSON: the environment and the CSV's rows as objects.
pub fn fit_log() -> Value {
    let mut lines = FIT_SAMPLES.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let samples: Vec<Value> = lines
        .map(|line| {
            let row: Map<String, Value> = header
                .iter()
                .zip(line.split(','))
                .map(|(name, cell)| {
                    let v = cell.trim().parse::<f64>().map_or(Value::Null, |x| json!(x));
                    ((*name).to_owned(), v)
                })
                .collect();
            Value::Object(row)
        })
        .collect();
    json!({"environment": parse("fit-environment.json", FIT_ENVIRONMENT), "samples": samples})
}

/// Every request body example. The document keeps an operation's examples by name, and
/// Swagger's "Try it out" fills in the first name.
pub fn request_examples() -> Vec<BodyExample> {
    let json = "application/json";
    let custom = parse("scenario-custom.json", CUSTOM_SCENE);
    let sweep = parse("sweep.json", SWEEP_SPEC);
    let mut out = vec![
        BodyExample {
            method: "post",
            path: "/v1/snapshots/evaluate",
            content_type: json,
            name: "car_and_kerb",
            summary: "A car closing in from the right, a kerb on the left (the README's)",
            value: snapshot(),
        },
        BodyExample {
            method: "post",
            path: "/v1/snapshots/evaluate",
            content_type: json,
            name: "every_field",
            summary: "Every optional field: a human driver, the paper's rays, not stored",
            value: snapshot_full(),
        },
    ];
    for (name, driver, summary) in [
        (
            "tight_gap_ideal",
            "ideal",
            "The tight gap as the sedan starts to close in, the ideal driver (the README's)",
        ),
        (
            "tight_gap_table4_driver_1",
            "table4_driver_1",
            "The same moment with Table 4's driver 1 (the README's)",
        ),
    ] {
        out.push(BodyExample {
            method: "post",
            path: "/v1/snapshots/assess",
            content_type: json,
            name,
            summary,
            value: tight_gap_assessment(driver),
        });
    }
    out.push(BodyExample {
        method: "post",
        path: "/v1/snapshots/evaluate",
        content_type: crate::service::osi::OSI_JSON,
        name: "osi_groundtruth",
        summary: "The README's snapshot as an ASAM OSI GroundTruth (protobuf JSON mapping)",
        value: parse("osi-groundtruth.json", OSI_GROUNDTRUTH_JSON),
    });
    out.push(BodyExample {
        method: "post",
        path: "/v1/snapshots/assess",
        content_type: crate::service::osi::OSI_JSON,
        name: "osi_groundtruth",
        summary: "The same GroundTruth assessed for the ideal driver over the default horizon",
        value: parse("osi-groundtruth.json", OSI_GROUNDTRUTH_JSON),
    });
    for (name, summary) in BUILTINS {
        out.push(BodyExample {
            method: "post",
            path: "/v1/scenarios/run",
            content_type: json,
            name,
            summary,
            value: json!({ "builtin": name }),
        });
    }
    out.push(BodyExample {
        method: "post",
        path: "/v1/scenarios/run",
        content_type: json,
        name: "custom_scene",
        summary: "A custom scene: road edges and a cutting-in car on a sigmoid (examples/)",
        value: custom.clone(),
    });
    out.extend([
        BodyExample {
            method: "post",
            path: "/v1/jobs",
            content_type: json,
            name: "scenarios",
            summary: "Listed scenarios: a built-in with a human driver, and a custom scene",
            value: json!({"scenarios": [
                {"builtin": "tight_gap", "gap": 0.4, "speed_kmh": 70,
                 "driver": {"sensitivity_gain": 0.8, "max_steering_wheel_rate": 8.0}},
                custom,
            ]}),
        },
        BodyExample {
            method: "post",
            path: "/v1/jobs",
            content_type: json,
            name: "sweep",
            summary: "A sweep: the cartesian grid of `vary` over a base spec (6 runs)",
            value: json!({"sweep": {"base": sweep,
                "vary": {"speed_kmh": [60, 70, 80], "gap": [0.2, 0.4]}}}),
        },
        BodyExample {
            method: "post",
            path: "/v1/jobs",
            content_type: json,
            name: "max_speed",
            summary: "Max-speed scans of the tight gap, one per gap (Table 1's rows)",
            value: json!({"max_speed": {
                "base": {"builtin": "tight_gap", "dx": 50},
                "vary": {"gap": [0.2, 0.4]},
                "min_kmh": 40, "max_kmh": 120, "resolution_kmh": 5}}),
        },
        BodyExample {
            method: "post",
            path: "/v1/drivers",
            content_type: json,
            name: "driver",
            summary: "A driver profile (the ideal driver until a fit)",
            value: json!({"name": "Driver A", "notes": "simulator study, session 1"}),
        },
        BodyExample {
            method: "post",
            path: "/v1/drivers/{id}/fits",
            content_type: json,
            name: "json_log",
            summary: "One log as JSON: the environment and the samples (examples/)",
            value: fit_log(),
        },
        BodyExample {
            method: "post",
            path: "/v1/drivers/{id}/fits",
            content_type: "multipart/form-data",
            name: "multipart_csv",
            summary: "Multipart: `environment` (a spec) and `samples` (CSV), as in examples/",
            value: json!({
                "environment": parse("fit-environment.json", FIT_ENVIRONMENT),
                "samples": FIT_SAMPLES
            }),
        },
    ]);
    out
}

/// The answer of the evaluate example, computed by the model (the id is an example's).
fn evaluate_answer() -> Value {
    let request: Option<EvaluateRequest> = serde_json::from_value(snapshot()).ok();
    let Some(valid) = request.and_then(|r| r.validate().ok()) else {
        return json!({});
    };
    let evaluation = snapshot::evaluate(&valid.snapshot);
    let id = Some("01936f5e-7c2a-7b10-8a4e-2f9d4c1b0a17".to_owned());
    serde_json::to_value(EvaluateResponse::from_evaluation(id, &evaluation)).unwrap_or_default()
}

/// A job as answered at submission.
fn job_answer() -> Value {
    json!({
        "id": "2b0c9a4e-6d1f-4c3b-9e8a-5f7d2c1b0a93",
        "status": "queued",
        "progress": {"completed": 0, "failed": 0, "cancelled": 0, "total": 6},
        "created_at": "2026-12-17T10:30:00.000Z",
        "started_at": null,
        "finished_at": null,
        "error": null
    })
}

/// A validation problem (the answer to a body with typos).
fn problem_answer() -> Value {
    json!({
        "type": "https://tdsteer.invalid/problems/validation",
        "title": "Invalid request",
        "status": 422,
        "detail": "the request has 2 invalid field(s)",
        "errors": [
            {"pointer": "/ego/velocity/z",
             "detail": "unknown field `z`; allowed: x, y"},
            {"pointer": "/ego/yaw", "detail": "expected a number, found the string \"0\""}
        ]
    })
}

/// The response examples: the computed ones, then the recorded answers.
pub fn response_examples() -> Vec<ResponseExample> {
    let computed =
        |method: &str, path: &str, status: &str, name: &str, value: Value| ResponseExample {
            method: method.to_owned(),
            path: path.to_owned(),
            status: status.to_owned(),
            name: name.to_owned(),
            value,
        };
    let mut out = vec![
        computed(
            "post",
            "/v1/snapshots/evaluate",
            "200",
            "car_and_kerb",
            evaluate_answer(),
        ),
        computed(
            "post",
            "/v1/snapshots/evaluate",
            "422",
            "typos",
            problem_answer(),
        ),
        computed("post", "/v1/jobs", "202", "queued", job_answer()),
        computed("get", "/v1/jobs/{id}", "200", "queued", job_answer()),
    ];
    // A broken file shows as one example saying so (the tests read every example).
    match serde_json::from_str::<Vec<ResponseExample>>(RECORDED_ANSWERS) {
        Ok(recorded) => out.extend(recorded),
        Err(e) => out.push(computed(
            "get",
            "/healthz",
            "200",
            "unreadable_examples",
            json!({ "error": e.to_string() }),
        )),
    }
    out
}

fn example(summary: &str, value: Value) -> RefOr<Example> {
    Example::builder()
        .summary(summary)
        .value(Some(value))
        .build()
        .into()
}

fn operation<'a>(
    doc: &'a mut OpenApi,
    method: &str,
    path: &str,
) -> Option<&'a mut utoipa::openapi::path::Operation> {
    let item = doc.paths.paths.get_mut(path)?;
    match method {
        "get" => item.get.as_mut(),
        "post" => item.post.as_mut(),
        "put" => item.put.as_mut(),
        "delete" => item.delete.as_mut(),
        _ => None,
    }
}

/// The multipart fit body's parts, so that Swagger shows a form with a file field.
fn multipart_schema() -> RefOr<Schema> {
    let text = |description: &str| {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some(description))
    };
    RefOr::T(Schema::Object(
        ObjectBuilder::new()
            .schema_type(Type::Object)
            .property(
                "environment",
                text("The scenario spec the driver faced (JSON, as for `scenario run`)"),
            )
            .property(
                "samples",
                text("CSV with the columns t, x, y, yaw, vx, vy, yaw_rate, steering_wheel_angle")
                    .format(Some(SchemaFormat::KnownFormat(KnownFormat::Binary))),
            )
            .required("environment")
            .required("samples")
            .build(),
    ))
}

/// Add the examples (and the multipart form's parts) to `doc`.
pub fn add_examples(doc: &mut OpenApi) {
    for e in request_examples() {
        let Some(op) = operation(doc, e.method, e.path) else {
            continue;
        };
        let Some(RefOr::T(body)) = op.request_body.as_mut() else {
            continue;
        };
        let content = body
            .content
            .entry(e.content_type.to_owned())
            .or_insert_with(|| RefOr::T(Content::new(None::<RefOr<Schema>>)));
        if let RefOr::T(content) = content {
            if e.content_type == "multipart/form-data" {
                content.schema = Some(multipart_schema());
            }
            content
                .examples
                .insert(e.name.to_owned(), example(e.summary, e.value));
        }
    }
    for e in response_examples() {
        let Some(op) = operation(doc, &e.method, &e.path) else {
            continue;
        };
        let Some(RefOr::T(response)) = op.responses.responses.get_mut(&e.status) else {
            continue;
        };
        // tdsteer's JSON only: an operation's CSV, SVG and OSI variants have other bodies.
        for (media_type, content) in response.content.iter_mut() {
            if media_type != "application/json" && media_type != "application/problem+json" {
                continue;
            }
            if let RefOr::T(content) = content {
                content
                    .examples
                    .insert(e.name.clone(), example(&e.name, e.value.clone()));
            }
        }
    }
}
