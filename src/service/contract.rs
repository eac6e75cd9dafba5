//! The parts of the OpenAPI document that apply to many operations at once, added after the
//! handlers' own documentation: the API-key security scheme, the answers every operation
//! can give whatever its handler does (the access checks of [`super::auth`], the timeouts
//! and limits of [`super::server`] and the body extractors, a database that fails), and the
//! scenario spec typed by [`super::spec_schema`] where the handlers' types hold it as JSON.

use serde_json::{Value, json};
use utoipa::openapi::OpenApi;

use super::paging::{DriverToken, JobToken, PageToken, RunToken};
use super::store::Cursor;
use crate::fit::MAX_LOGS;
use crate::model::scenario::spec::MAX_SPEED_KMH;

/// The security scheme's name in the document.
pub const SECURITY_SCHEME: &str = "api_key";

fn problem(description: &str) -> Value {
    json!({
        "description": description,
        "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
    })
}

/// Add the security scheme, each operation's security requirement and the shared answers.
pub fn add_contract(document: &mut OpenApi) {
    let Ok(mut value) = serde_json::to_value(&*document) else {
        return;
    };
    edit(&mut value);
    // The edit adds only what the document's types describe; reading it back cannot fail,
    // and if it ever did the document stays as generated.
    if let Ok(edited) = serde_json::from_value::<OpenApi>(value) {
        *document = edited;
    }
}

fn retry_after() -> Value {
    json!({"retry-after": {"description": "Seconds", "schema": {"type": "integer"}}})
}

/// Point the places that carry a scenario spec at its schema.
fn type_specs(doc: &mut Value) {
    for (name, schema) in super::spec_schema::component_schemas() {
        doc["components"]["schemas"][name] = schema;
    }
    let spec = json!({ "$ref": format!("#/components/schemas/{}", super::spec_schema::SPEC) });
    let schemas = &mut doc["components"]["schemas"];
    if schemas["SubmitJobRequest"]["properties"]["scenarios"].is_object() {
        schemas["SubmitJobRequest"]["properties"]["scenarios"]["items"] = spec.clone();
    }
    for holder in ["SweepRequest", "MaxSpeedRequest"] {
        let base = &mut schemas[holder]["properties"]["base"];
        if base.is_object() {
            let description = base["description"].clone();
            *base = spec.clone();
            base["description"] = description;
        }
    }
    // A built-in parameter's default is a number, or a string for a choice
    // (multi_obstacle's `x_v_reference`).
    if schemas["ParameterDto"]["properties"]["default"].is_object() {
        schemas["ParameterDto"]["properties"]["default"] = json!({"oneOf": [{"type": "number"}, {"type": "string"}],
                   "description": "Default value."});
    }
    type_batches(schemas);
    type_fits(doc);
    let run = &mut doc["paths"]["/v1/scenarios/run"]["post"]["requestBody"]["content"]["application/json"]
        ["schema"];
    if run.is_object() {
        *run = spec;
    }
}

/// What `POST /v1/jobs` checks of a batch beyond its parts' types: at least one run (a
/// non-empty `scenarios`, a `sweep` or a `max_speed` scan), the scan's speeds within
/// (0, [`MAX_SPEED_KMH`]] km/h with a positive step, and every `vary` entry a list.
fn type_batches(schemas: &mut Value) {
    let speed = |what: &str| {
        json!({"type": "number", "exclusiveMinimum": 0, "maximum": MAX_SPEED_KMH,
            "description": what})
    };
    let scan = &mut schemas["MaxSpeedRequest"]["properties"];
    if scan.is_object() {
        scan["min_kmh"] = speed("Lowest speed scanned, km/h.");
        scan["max_kmh"] = speed("Highest speed scanned, km/h; at least `min_kmh`.");
        scan["resolution_kmh"] = json!({"type": "number", "exclusiveMinimum": 0,
            "description": "Speed step, km/h."});
    }
    for holder in ["SweepRequest", "MaxSpeedRequest"] {
        let vary = &mut schemas[holder]["properties"]["vary"];
        if vary.is_object() {
            vary["additionalProperties"] = json!({"type": "array", "minItems": 1,
                "items": {"type": ["number", "string", "boolean", "object"]}});
        }
    }
    let batch = &mut schemas["SubmitJobRequest"];
    if batch.is_object() {
        let parts = batch.clone();
        let part = |name: &str, schema: Value| json!({"type": "object", "required": [name], "properties": {name: schema}});
        *batch = json!({
            "description": parts["description"].clone(),
            "allOf": [parts, {"anyOf": [
                part("scenarios", json!({"type": "array", "minItems": 1})),
                part("sweep", json!({"type": "object"})),
                part("max_speed", json!({"type": "object"})),
            ]}],
        });
    }
}

/// The fewest rows of a one-log fit body: the estimator needs three usable driver steps, so
/// four grid points, and three rows, each step at most 1.1·T_s (the accepted jitter), span
/// at most 2.2·T_s: three grid points.
pub const MIN_ONE_LOG_ROWS: usize = 4;

/// What `POST /v1/drivers/{id}/fits` reads, as the parser of [`crate::fit::stream`] takes it:
/// one log (`environment` and `samples`, both required) or pooled logs (`logs`, 1 to
/// [`MAX_LOGS`]), `steering_timing` and `options` beside either and never `null`; each
/// environment a scenario spec; and the multipart form's parts, `environment` as a JSON
/// spec. The handler's types hold these as optional JSON values so that it can name each
/// missing or wrong field itself; the document says what it accepts.
fn type_fits(doc: &mut Value) {
    let spec = |description: &Value| {
        json!({"$ref": format!("#/components/schemas/{}", super::spec_schema::SPEC),
            "description": description})
    };
    let timing = json!({"$ref": "#/components/schemas/SteeringTimingRequest",
        "description": "Which angle the rows hold; default `auto`."});
    let schemas = &mut doc["components"]["schemas"];
    let Some(request) = schemas["FitRequestDto"]["properties"].as_object().cloned() else {
        return;
    };
    let options = json!({"type": "object", "description": request["options"]["description"]});
    let log = &mut schemas["LogDto"]["properties"];
    if log.is_object() {
        log["environment"] = spec(&log["environment"]["description"]);
        log["samples"]["minItems"] = json!(1);
    }
    let mut samples = request["samples"].clone();
    let environment = log["environment"]["description"].clone();
    if let Some(s) = samples.as_object_mut() {
        s.insert("type".into(), json!("array"));
        s.insert("minItems".into(), json!(MIN_ONE_LOG_ROWS));
    }
    schemas["FitOneLogRequest"] = json!({
        "type": "object",
        "title": "FitOneLogRequest",
        "description": "One log: the environment the driver faced and the rows.",
        "required": ["environment", "samples"],
        "properties": {
            "environment": spec(&environment),
            "samples": samples,
            "steering_timing": timing.clone(),
            "options": options.clone(),
        }
    });
    schemas["FitPooledRequest"] = json!({
        "type": "object",
        "title": "FitPooledRequest",
        "description": "Several logs of one driver, pooled into one fit.",
        "required": ["logs"],
        "properties": {
            "logs": {"type": "array", "minItems": 1, "maxItems": MAX_LOGS,
                "items": {"$ref": "#/components/schemas/LogDto"},
                "description": request["logs"]["description"]},
            "steering_timing": timing.clone(),
            "options": options,
        }
    });
    let description = schemas["FitRequestDto"]["description"].clone();
    schemas["FitRequestDto"] = json!({
        "description": description,
        "oneOf": [
            {"$ref": "#/components/schemas/FitOneLogRequest"},
            {"$ref": "#/components/schemas/FitPooledRequest"},
        ]
    });
    let form = &mut doc["paths"]["/v1/drivers/{id}/fits"]["post"]["requestBody"]["content"]["multipart/form-data"];
    if form["schema"]["properties"].is_object() {
        let parts = &mut form["schema"]["properties"];
        parts["environment"] = spec(&parts["environment"]["description"]);
        parts["samples"]["contentMediaType"] = json!("text/csv");
        parts["steering_timing"] = timing;
        // (`headers` because utoipa's reader requires the key; it is not written out.)
        form["encoding"] = json!({
            "environment": {"contentType": "application/json", "headers": {}},
            "samples": {"contentType": "text/csv", "headers": {}},
            "steering_timing": {"contentType": "text/plain", "headers": {}},
        });
    }
}

/// The page limits and token pattern of the listing at `path`, if it is one.
fn listing(path: &str) -> Option<(u32, &'static str)> {
    fn of<T: PageToken>() -> Option<(u32, &'static str)> {
        Some((T::MAX_SIZE, T::PATTERN))
    }
    match path {
        "/v1/sessions/{session}/evaluations" | "/v1/sessions/{session}/assessments" => {
            of::<Cursor>()
        }
        "/v1/drivers" => of::<DriverToken>(),
        "/v1/jobs" => of::<JobToken>(),
        "/v1/jobs/{id}/runs" => of::<RunToken>(),
        _ => None,
    }
}

/// The query parameters' schemas as tight as the handlers check them (the handlers read
/// them as strings, so their generated schemas say only `string` or `integer`): page sizes
/// and tokens from [`super::paging`], the choices of `format`, `view`, `plant` and `text`,
/// the ranges of the stream's numbers. A client generating values from the document is
/// then refused only for what the document says.
fn type_parameters(doc: &mut Value) {
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for (path, item) in paths.iter_mut() {
        let page = listing(path);
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        for operation in item.values_mut() {
            let Some(parameters) = operation["parameters"].as_array_mut() else {
                continue;
            };
            for parameter in parameters {
                if parameter["in"] == "header" && parameter["name"] == "Idempotency-Key" {
                    parameter["schema"] = json!({"type": "string", "pattern": "^[!-~]{1,255}$"});
                    continue;
                }
                if parameter["in"] == "path" && parameter["name"] == "plot" {
                    parameter["schema"] = json!({"type": "string",
                        "enum": ["trajectory.svg", "steering.svg", "task_difficulty.svg"]});
                    continue;
                }
                if parameter["in"] != "query" {
                    continue;
                }
                let schema = match (parameter["name"].as_str(), page) {
                    (Some("page_size"), Some((max, _))) => {
                        json!({"type": "integer", "minimum": 1, "maximum": max})
                    }
                    (Some("page_token"), Some((_, pattern))) => {
                        json!({"type": "string", "pattern": pattern})
                    }
                    (Some("format"), _) => json!({"type": "string", "enum": ["json", "csv"]}),
                    (Some("view"), _) => json!({"type": "string", "enum": ["full", "summary"]}),
                    (Some("plant"), _) => {
                        json!({"type": "string", "enum": ["single_track", "fourteen_dof"]})
                    }
                    (Some("text"), _) => json!({"type": "string", "enum": ["snapshot", "osi"]}),
                    (Some("horizon"), _) => json!({"type": "number", "exclusiveMinimum": 0,
                        "maximum": crate::model::assess::MAX_HORIZON}),
                    (Some("assess_every"), _) => json!({"type": "integer", "minimum": 1}),
                    (Some("sample_time"), _) => {
                        json!({"type": "number", "exclusiveMinimum": 0})
                    }
                    _ => continue,
                };
                parameter["schema"] = schema;
            }
        }
    }
}

fn edit(doc: &mut Value) {
    type_specs(doc);
    type_parameters(doc);
    doc["components"]["securitySchemes"][SECURITY_SCHEME] = json!({
        "type": "http",
        "scheme": "bearer",
        "description": "An API key (`tdsteer keys new`) as `Authorization: Bearer <key>`. \
            Needed only when the service is started with keys; `read` keys may `GET`, \
            `write` keys may do everything. The probes and the docs need none."
    });
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for (path, item) in paths.iter_mut() {
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        let probe = super::auth::is_probe(path);
        for (method, operation) in item.iter_mut() {
            if !matches!(
                method.as_str(),
                "get" | "put" | "post" | "delete" | "patch" | "head" | "options"
            ) {
                continue;
            }
            if probe {
                continue;
            }
            operation["security"] = json!([{ SECURITY_SCHEME: [] }]);
            let responses = &mut operation["responses"];
            set_default(
                responses,
                "401",
                problem("No API key, or one the service does not know (only when it has keys)"),
            );
            set_default(
                responses,
                "403",
                problem(
                    "The key's scope does not allow this method, or the request's Origin is \
                     not the service's own nor an allowed one",
                ),
            );
            set_default(
                responses,
                "421",
                problem("The Host is not one the service answers for (--allowed-hosts)"),
            );
            let mut unavailable = problem(
                "The database failed, or the request overran --request-timeout; retry after \
                 the given seconds",
            );
            unavailable["headers"] = retry_after();
            set_default(responses, "503", unavailable);
            if responses
                .get("503")
                .is_some_and(|r| r.get("headers").is_none())
            {
                responses["503"]["headers"] = retry_after();
            }
            if operation.get("requestBody").is_some() {
                let responses = &mut operation["responses"];
                set_default(
                    responses,
                    "400",
                    problem("The body is not what its Content-Type says"),
                );
                set_default(
                    responses,
                    "408",
                    problem(
                        "The body stalled (--body-read-timeout) or was still arriving at \
                        --request-timeout",
                    ),
                );
                set_default(
                    responses,
                    "413",
                    problem("The body is larger than the limit"),
                );
                set_default(
                    responses,
                    "415",
                    problem("The Content-Type is not one the operation takes"),
                );
            }
        }
    }
}

fn set_default(responses: &mut Value, status: &str, response: Value) {
    if let Some(map) = responses.as_object_mut() {
        map.entry(status.to_owned()).or_insert(response);
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    /// The edit survives the round trip through utoipa's types (a schema they cannot read
    /// back would leave the document as generated, silently).
    #[test]
    fn the_document_types_the_spec_and_every_shared_answer() {
        let doc = serde_json::to_value(crate::service::openapi::document()).expect("JSON");
        let schemas = &doc["components"]["schemas"];
        assert!(
            schemas["ScenarioSpec"]["oneOf"].is_array(),
            "no ScenarioSpec"
        );
        assert!(schemas["BuiltinTightGapSpec"]["properties"]["gap"].is_object());
        assert!(schemas["CustomScenarioSpec"]["properties"]["obstacles"].is_object());
        let batch = &schemas["SubmitJobRequest"]["allOf"];
        assert_eq!(
            batch[0]["properties"]["scenarios"]["items"]["$ref"],
            json!("#/components/schemas/ScenarioSpec")
        );
        assert_eq!(batch[1]["anyOf"][0]["required"], json!(["scenarios"]));
        assert_eq!(
            schemas["MaxSpeedRequest"]["properties"]["min_kmh"]["maximum"].as_f64(),
            Some(400.0)
        );
        assert!(schemas["ParameterDto"]["properties"]["default"]["oneOf"].is_array());
        // A log's steering wheel as far as the parser takes it.
        let wheel = &schemas["LogSampleDto"]["properties"]["steering_wheel_angle"];
        assert_eq!(
            (wheel["minimum"].as_f64(), wheel["maximum"].as_f64()),
            (
                Some(-crate::model::fitting::log::MAX_STEERING_WHEEL_ANGLE),
                Some(crate::model::fitting::log::MAX_STEERING_WHEEL_ANGLE)
            )
        );
        let run = &doc["paths"]["/v1/scenarios/run"]["post"];
        assert_eq!(
            run["requestBody"]["content"]["application/json"]["schema"]["$ref"],
            json!("#/components/schemas/ScenarioSpec")
        );
        for status in ["400", "401", "403", "408", "413", "415", "421", "503"] {
            assert!(run["responses"][status].is_object(), "{status}");
        }
        assert_eq!(
            doc["components"]["securitySchemes"]["api_key"]["scheme"],
            json!("bearer")
        );
        // The query parameters as tight as the handlers check them.
        let param = |path: &str, method: &str, name: &str| {
            doc["paths"][path][method]["parameters"]
                .as_array()
                .and_then(|ps| ps.iter().find(|p| p["name"] == name))
                .map(|p| p["schema"].clone())
                .unwrap_or_else(|| panic!("no {name} on {method} {path}"))
        };
        assert_eq!(
            param("/v1/jobs", "get", "page_token")["pattern"],
            json!(<crate::service::paging::JobToken as crate::service::paging::PageToken>::PATTERN)
        );
        assert_eq!(
            param("/v1/drivers", "get", "page_size"),
            json!({"type": "integer", "minimum": 1, "maximum": 500})
        );
        assert_eq!(
            param("/v1/jobs/{id}/runs", "get", "format")["enum"],
            json!(["json", "csv"])
        );
        assert_eq!(
            param("/v1/jobs", "post", "view")["enum"],
            json!(["full", "summary"])
        );
        // The fit's bodies: one log or pooled logs, each environment a spec, the form's parts
        // typed and encoded.
        let one_of = &schemas["FitRequestDto"]["oneOf"];
        assert_eq!(
            one_of,
            &json!([{"$ref": "#/components/schemas/FitOneLogRequest"},
                {"$ref": "#/components/schemas/FitPooledRequest"}])
        );
        assert_eq!(
            schemas["FitOneLogRequest"]["required"],
            json!(["environment", "samples"])
        );
        assert_eq!(schemas["FitPooledRequest"]["required"], json!(["logs"]));
        assert_eq!(
            schemas["FitPooledRequest"]["properties"]["logs"]["maxItems"],
            json!(crate::fit::MAX_LOGS)
        );
        for schema in [&schemas["FitOneLogRequest"], &schemas["LogDto"]] {
            assert_eq!(
                schema["properties"]["environment"]["$ref"],
                json!("#/components/schemas/ScenarioSpec")
            );
        }
        let form = &doc["paths"]["/v1/drivers/{id}/fits"]["post"]["requestBody"]["content"]["multipart/form-data"];
        assert_eq!(
            form["schema"]["properties"]["environment"]["$ref"],
            json!("#/components/schemas/ScenarioSpec")
        );
        assert_eq!(
            form["encoding"]["environment"]["contentType"],
            json!("application/json")
        );
    }
}
