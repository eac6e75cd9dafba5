//! The OpenAPI document's examples are accepted as they are, and the committed
//! `examples/` files the README names are valid.

use reqwest::StatusCode;
use reqwest::multipart::{Form, Part};
use serde_json::{Value, json};

use crate::common::TestApp;

/// Whether `actual` has the shape of `example`: the same keys, recursively (arrays by
/// their first elements); `null` in either stands for any value.
fn same_shape(example: &Value, actual: &Value, at: &str) -> Result<(), String> {
    match (example, actual) {
        (Value::Null, _) | (_, Value::Null) => Ok(()),
        (Value::Object(e), Value::Object(a)) => {
            let mut ek: Vec<&String> = e.keys().collect();
            let mut ak: Vec<&String> = a.keys().collect();
            ek.sort();
            ak.sort();
            if ek != ak {
                return Err(format!("{at}: example keys {ek:?}, answer keys {ak:?}"));
            }
            for (k, v) in e {
                same_shape(v, &a[k], &format!("{at}/{k}"))?;
            }
            Ok(())
        }
        (Value::Array(e), Value::Array(a)) => match (e.first(), a.first()) {
            (Some(e), Some(a)) => same_shape(e, a, &format!("{at}/0")),
            _ => Ok(()),
        },
        (e, a) if std::mem::discriminant(e) == std::mem::discriminant(a) => Ok(()),
        (e, a) => Err(format!("{at}: example {e}, answer {a}")),
    }
}

/// A multipart form of the example's parts as the document encodes them: `samples` as a
/// CSV file, an object (the environment) as JSON, the others as text.
fn form(parts: &Value) -> Form {
    let mut form = Form::new();
    for (name, value) in parts.as_object().expect("multipart parts") {
        let part = if name == "samples" {
            let text = value.as_str().expect("the CSV's text").to_owned();
            Part::text(text)
                .file_name("samples.csv")
                .mime_str("text/csv")
                .expect("a media type")
        } else if value.is_object() {
            Part::text(value.to_string())
                .mime_str("application/json")
                .expect("a media type")
        } else {
            Part::text(value.as_str().expect("a part's text").to_owned())
        };
        form = form.part(name.clone(), part);
    }
    form
}

#[tokio::test]
async fn every_example_in_the_document_is_accepted() {
    let app = TestApp::spawn().await;
    let doc: Value = app
        .get("/openapi.json")
        .await
        .json()
        .await
        .expect("the document");
    let driver: Value = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": "examples"}))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a profile");
    let driver_id = driver["id"].as_str().expect("an id");

    let mut posted = Vec::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for (method, op) in item.as_object().expect("operations") {
            let Some(content) = op["requestBody"]["content"].as_object() else {
                continue;
            };
            for (content_type, media) in content {
                // A protobuf body is binary, not a JSON example: tests/it/osi.rs posts the
                // committed fixtures in that encoding.
                if content_type.starts_with("application/x-protobuf") {
                    continue;
                }
                let examples = media["examples"].as_object();
                assert!(
                    examples.is_some_and(|e| !e.is_empty()),
                    "{method} {path} {content_type} has no example"
                );
                for (name, example) in examples.into_iter().flatten() {
                    // A job is validated in full but not run: its runs would hold the
                    // process's one simulation pool, shared with the other tests, for
                    // minutes on a loaded machine (a scan's started runs finish even when
                    // cancelled). The next test submits and runs one.
                    let query = if path == "/v1/jobs" {
                        "?validate_only=true"
                    } else {
                        ""
                    };
                    let url = app.url(&format!("{}{query}", path.replace("{id}", driver_id)));
                    let method = reqwest::Method::from_bytes(method.to_uppercase().as_bytes())
                        .expect("a method");
                    let request = app.client.request(method.clone(), url);
                    let value = &example["value"];
                    let request = if content_type == "multipart/form-data" {
                        request.multipart(form(value))
                    } else {
                        request
                            .header(reqwest::header::CONTENT_TYPE, content_type.as_str())
                            .body(value.to_string())
                    };
                    let response = request.send().await.expect("sent");
                    let status = response.status();
                    let body: Value = response.json().await.unwrap_or(Value::Null);
                    assert!(
                        status.is_success(),
                        "{method} {path} example {name}: {status} {body}"
                    );
                    // The response example of this status and name has the answer's shape
                    // (others answer other requests: a scene's objects are keys).
                    let answer = &op["responses"][status.as_str()]["content"]["application/json"]["examples"]
                        [name.as_str()];
                    if !answer.is_null() {
                        if let Err(e) = same_shape(&answer["value"], &body, "") {
                            panic!("{method} {path} response example {name}: {e}");
                        }
                    }
                    posted.push(format!("{method} {path} {name}"));
                }
            }
        }
    }
    // A snapshot (2), each built-in and a custom scene (5), scenarios, a sweep and a scan
    // (3), a driver (1), a fit as JSON and as multipart (2).
    assert!(posted.len() >= 13, "{posted:#?}");
}

#[tokio::test]
async fn the_evaluate_answer_example_is_what_the_service_answers() {
    let app = TestApp::spawn().await;
    let examples = tdsteer::service::examples::response_examples();
    let example = examples
        .iter()
        .find(|e| e.path == "/v1/snapshots/evaluate" && e.status == "200")
        .expect("an evaluate example");
    let mut answer: Value = app
        .evaluate(&tdsteer::service::examples::snapshot())
        .await
        .json()
        .await
        .expect("an answer");
    let mut expected = example.value.clone();
    answer["id"] = Value::Null;
    expected["id"] = Value::Null;
    assert_eq!(answer, expected);

    // The 422 example is what two problems of a snapshot get.
    let mut body = tdsteer::service::examples::snapshot();
    body["ego"]["yaw"] = json!("0");
    body["ego"]["velocity"]["z"] = json!(0.0);
    let response = app.evaluate(&body).await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let problem: Value = response.json().await.expect("a problem");
    let typos = examples
        .iter()
        .find(|e| e.path == "/v1/snapshots/evaluate" && e.status == "422")
        .expect("a 422 example");
    assert_eq!(problem, typos.value);
}

/// The files the README's command lines use.
#[test]
fn the_committed_examples_are_valid() {
    use tdsteer::model::scenario::ScenarioSpec;
    use tdsteer::service::examples::{CUSTOM_SCENE, FIT_ENVIRONMENT, FIT_SAMPLES, SWEEP_SPEC};
    for (name, text) in [
        ("scenario-custom.json", CUSTOM_SCENE),
        ("sweep.json", SWEEP_SPEC),
        ("fit-environment.json", FIT_ENVIRONMENT),
    ] {
        let spec = ScenarioSpec::from_json(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        spec.resolve().unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let log = tdsteer::model::fitting::Log::from_csv(FIT_SAMPLES.as_bytes(), 100_000)
        .expect("examples/fit-samples.csv reads as a log");
    assert!(log.len() > 24, "at least a second of samples");
}

/// The first request example of `path`'s `method` in the document (by name when given).
fn request_example(doc: &Value, method: &str, path: &str, name: Option<&str>) -> Value {
    let examples =
        doc["paths"][path][method]["requestBody"]["content"]["application/json"]["examples"]
            .as_object()
            .unwrap_or_else(|| panic!("{method} {path} has JSON request examples"));
    let example = match name {
        Some(name) => &examples[name],
        None => examples.values().next().expect("one example"),
    };
    example["value"].clone()
}

/// POST `body` (none: an empty body) to `path`; the JSON answer, which must be a success.
async fn post(app: &TestApp, path: &str, body: Option<Value>) -> Value {
    let request = app.client.post(app.url(path));
    let request = match body {
        Some(body) => request.json(&body),
        None => request,
    };
    let response = request.send().await.expect("sent");
    let status = response.status();
    let body: Value = response.json().await.expect("a JSON answer");
    assert!(status.is_success(), "POST {path}: {status} {body}");
    body
}

/// Every operation's JSON success answer has an example in the document, and every example
/// has the keys of what the service answers the request examples (the same drive: a
/// profile fitted to the example log, the README's snapshot, the sweep example run, the
/// max-speed example cancelled).
#[tokio::test]
async fn every_json_answer_has_an_example_of_its_shape() {
    let app = TestApp::spawn().await;
    app.state
        .jobs
        .start_workers(1)
        .await
        .expect("a worker starts");
    let doc: Value = app
        .get("/openapi.json")
        .await
        .json()
        .await
        .expect("the document");
    let driver = post(
        &app,
        "/v1/drivers",
        Some(request_example(&doc, "post", "/v1/drivers", None)),
    )
    .await;
    let driver_id = driver["id"].as_str().expect("a driver id").to_owned();
    let fits_path = format!("/v1/drivers/{driver_id}/fits");
    let fit = post(
        &app,
        &fits_path,
        Some(request_example(
            &doc,
            "post",
            "/v1/drivers/{id}/fits",
            Some("json_log"),
        )),
    )
    .await;
    let fit_id = fit["id"].as_str().expect("a fit id").to_owned();
    let evaluation = post(
        &app,
        "/v1/snapshots/evaluate",
        Some(tdsteer::service::examples::snapshot()),
    )
    .await;
    let evaluation_id = evaluation["id"].as_str().expect("an id").to_owned();
    let sweep = request_example(&doc, "post", "/v1/jobs", Some("sweep"));
    let job = post(&app, "/v1/jobs", Some(sweep.clone())).await;
    let job_id = job["id"].as_str().expect("a job id").to_owned();
    // Six short runs (seconds); a minute allowed for a busy machine.
    let mut finished = Value::Null;
    for _ in 0..1200 {
        finished = app
            .get(&format!("/v1/jobs/{job_id}"))
            .await
            .json()
            .await
            .expect("a job");
        if finished["finished_at"].is_string() {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(finished["status"], "succeeded", "{finished}");
    let assessment = post(
        &app,
        "/v1/snapshots/assess",
        Some(request_example(
            &doc,
            "post",
            "/v1/snapshots/assess",
            Some("tight_gap_ideal"),
        )),
    )
    .await;
    let assessment_id = assessment["id"].as_str().expect("an id").to_owned();
    let scan = request_example(&doc, "post", "/v1/jobs", Some("max_speed"));
    let cancelled = post(&app, "/v1/jobs", Some(scan)).await;
    let cancelled_id = cancelled["id"].as_str().expect("a job id").to_owned();

    let mut checked = Vec::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for (method, op) in item.as_object().expect("operations") {
            for (status, response) in op["responses"].as_object().expect("responses") {
                if !status.starts_with('2') {
                    continue;
                }
                let Some(media) = response["content"].get("application/json") else {
                    continue;
                };
                let examples = media["examples"].as_object();
                assert!(
                    examples.is_some_and(|e| !e.is_empty()),
                    "{method} {path} {status} has no answer example"
                );
                let id = if path.starts_with("/v1/drivers") {
                    &driver_id
                } else if path.starts_with("/v1/fits") {
                    &fit_id
                } else if path.starts_with("/v1/evaluations") {
                    &evaluation_id
                } else if path.starts_with("/v1/assessments") {
                    &assessment_id
                } else if path.ends_with("/cancel") {
                    &cancelled_id
                } else {
                    &job_id
                };
                let url = path.replace("{id}", id).replace("{index}", "0").replace(
                    "{session}",
                    if path.ends_with("/assessments") {
                        "tight-gap"
                    } else {
                        "drive-42"
                    },
                );
                let answer = match (method.as_str(), path.as_str(), status.as_str()) {
                    ("get", _, _) => {
                        let response = app.get(&url).await;
                        assert_eq!(response.status().as_str(), status, "GET {url}");
                        response.json().await.expect("a JSON answer")
                    }
                    ("post", "/v1/jobs", "200") => {
                        post(&app, "/v1/jobs?validate_only=true", Some(sweep.clone())).await
                    }
                    ("post", "/v1/jobs/{id}/cancel", _) => post(&app, &url, None).await,
                    // The request examples' answers, checked by the test above; here only
                    // that the ones posted for the ids have their examples' shape.
                    ("post", "/v1/drivers", _) => driver.clone(),
                    ("post", "/v1/drivers/{id}/fits", _) => fit.clone(),
                    ("post", "/v1/snapshots/evaluate", _) => evaluation.clone(),
                    ("post", "/v1/jobs", _) => job.clone(),
                    ("post", _, _) => {
                        // The request of the answer example's name (a scene's objects are
                        // its answer's keys), else the first.
                        let named = examples
                            .into_iter()
                            .flatten()
                            .map(|(name, _)| name.as_str())
                            .find(|name| {
                                !doc["paths"][path]["post"]["requestBody"]["content"]
                                    ["application/json"]["examples"][*name]
                                    .is_null()
                            });
                        let body = request_example(&doc, "post", path, named);
                        post(&app, &url, Some(body)).await
                    }
                    (method, path, _) => panic!("no request for {method} {path}"),
                };
                for (name, example) in examples.into_iter().flatten() {
                    if let Err(e) = same_shape(&example["value"], &answer, "") {
                        panic!("{method} {path} {status} example {name}: {e}");
                    }
                }
                checked.push(format!("{method} {path} {status}"));
            }
        }
    }
    // Every JSON success of the document: 2 health, 6 drivers and fits, 2 evaluations, 3
    // assessments, 2 scenarios, 6 jobs.
    assert!(checked.len() >= 21, "{checked:#?}");
}
