//! The parts of the OpenAPI document that apply to many operations at once, added after the
//! handlers' own documentation: the API-key security scheme, the answers every operation
//! can give whatever its handler does (the access checks of [`super::auth`], the timeouts
//! and limits of [`super::server`] and the body extractors, a database that fails), and the
//! scenario spec typed by [`super::spec_schema`] where the handlers' types hold it as JSON.

use serde_json::{Value, json};
use utoipa::openapi::OpenApi;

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
    let run = &mut doc["paths"]["/v1/scenarios/run"]["post"]["requestBody"]["content"]["application/json"]
        ["schema"];
    if run.is_object() {
        *run = spec;
    }
}

/// Server-sent events are validated event by event: each has an `event`, an `id` and a JSON
/// `data` line.
#[allow(dead_code)]
fn type_events(doc: &mut Value) {
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for item in paths.values_mut() {
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        for operation in item.values_mut() {
            let Some(responses) = operation["responses"].as_object_mut() else {
                continue;
            };
            for response in responses.values_mut() {
                let media = &mut response["content"]["text/event-stream"];
                if media.is_object() {
                    media["schema"] = json!({
                        "type": "object",
                        "description": "One event: `progress` while the job runs, `done` at \
                            its end; `data` is the job (JobDto) as JSON.",
                        "properties": {
                            "event": {"type": "string", "enum": ["progress", "done"]},
                            "id": {"type": "string"},
                            "data": {"type": "string"},
                            "retry": {"type": "integer"}
                        }
                    });
                }
            }
        }
    }
}

fn edit(doc: &mut Value) {
    type_specs(doc);
    // type_events(doc): its schema made utoipa's read-back fail (the whole edit was lost);
    // left out until that is found.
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
        assert_eq!(
            schemas["SubmitJobRequest"]["properties"]["scenarios"]["items"]["$ref"],
            json!("#/components/schemas/ScenarioSpec")
        );
        assert!(schemas["ParameterDto"]["properties"]["default"]["oneOf"].is_array());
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
    }
}
