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

/// A multipart form of the example's parts: `samples` as a CSV file, the others as text.
fn form(parts: &Value) -> Form {
    let mut form = Form::new();
    for (name, text) in parts.as_object().expect("multipart parts") {
        let text = text.as_str().expect("a part's text").to_owned();
        let part = if name == "samples" {
            Part::text(text)
                .file_name("samples.csv")
                .mime_str("text/csv")
                .expect("a media type")
        } else {
            Part::text(text)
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
                    let url = app.url(&path.replace("{id}", driver_id));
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
                    // A response example of this status has the answer's shape.
                    let answers = &op["responses"][status.as_str()]["content"]["application/json"]
                        ["examples"];
                    for (answer_name, answer) in answers.as_object().into_iter().flatten() {
                        if let Err(e) = same_shape(&answer["value"], &body, "") {
                            panic!("{method} {path} response example {answer_name}: {e}");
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
