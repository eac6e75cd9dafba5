//! The scenario spec typed for the OpenAPI document: each built-in with its parameters
//! (their defaults and documentation from [`list_builtins`]), the custom scene, and the
//! settings both take. The model's spec types ([`crate::model::scenario::spec`]) parse by
//! hand (a spec is flat: settings and scene keys side by side, trajectories internally
//! tagged, points as `[x, y]` or `{x, y}`), so the schemas are written here, in the service
//! layer, and the model stays free of utoipa. The bounds are the model's validation's (the
//! constants are read from it); a value inside them can still be refused when fields depend
//! on one another (`outer_radius` larger than `inner_radius`), which the document says.

use serde_json::{Map, Value, json};

use crate::model::scenario::builtins::MIN_ARC_STEP_DEG;
use crate::model::scenario::list_builtins;
use crate::model::scenario::spec::{
    MAX_DURATION, MAX_EDGE_POINTS, MAX_OBSTACLES, MAX_SPEED_KMH, MIN_TRACE_STEP,
};
use crate::model::types::{DRIVER_PRESET_NAMES, MAX_PREVIEW_TIME};

/// The component holding the spec (`#/components/schemas/ScenarioSpec`).
pub const SPEC: &str = "ScenarioSpec";

fn reference(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn bounded(description: &str, bounds: Value) -> Value {
    let mut n = number(description);
    if let (Some(n), Some(b)) = (n.as_object_mut(), bounds.as_object()) {
        n.extend(b.clone());
    }
    n
}

/// `[x, y]` or `{x, y}`, metres unless said otherwise.
fn point() -> Value {
    json!({
        "description": "A point or vector, world frame: `[x, y]` or `{\"x\": x, \"y\": y}`.",
        "oneOf": [
            {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            {"type": "object", "required": ["x", "y"], "additionalProperties": false,
             "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
        ]
    })
}

/// A vector written only as `[x, y]` (trajectory velocities and amplitudes).
fn pair(description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
           "description": description})
}

/// The schema of a value like `default` (the vehicle's parameters): numbers, booleans,
/// strings, objects of them.
fn like(default: &Value) -> Value {
    match default {
        Value::Bool(_) => json!({"type": "boolean", "default": default}),
        Value::Number(_) => json!({"type": "number", "default": default}),
        Value::String(_) => json!({"type": "string", "default": default}),
        Value::Array(items) => match items.first() {
            Some(first) => json!({"type": "array", "items": like(first)}),
            None => json!({"type": "array"}),
        },
        Value::Object(fields) => {
            let properties: Map<String, Value> =
                fields.iter().map(|(k, v)| (k.clone(), like(v))).collect();
            json!({"type": "object", "properties": properties, "additionalProperties": false})
        }
        Value::Null => json!({}),
    }
}

/// The settings every spec may carry beside its scene.
fn settings() -> Map<String, Value> {
    let vehicle_default =
        serde_json::to_value(crate::model::vehicle::VehicleParameters::sedan()).unwrap_or_default();
    let mut vehicle = like(&vehicle_default);
    vehicle["description"] = json!(
        "Overrides of the plant's sedan parameters (VEHICLE.md), any subset, nested as \
         in the preset; the physical checks of the plant apply (positive masses, ...)."
    );
    let driver = json!({
        "description": "The driver: parameters (absent ones from the preset, or the ideal \
            driver, §3), or a stored profile.",
        "oneOf": [
            {"type": "object", "title": "DriverProfileRef", "required": ["profile"],
             "additionalProperties": false,
             "properties": {"profile": {"type": "string",
                 "description": "A driver profile's id (POST /v1/drivers)"}}},
            {"type": "object", "title": "DriverOverrides", "additionalProperties": false,
             "properties": {
                "preset": {"type": "string", "enum": DRIVER_PRESET_NAMES,
                    "description": "The parameters' base"},
                "sensitivity_gain": bounded("K_sen of eq. 45, 1/s per 1/s", json!({"minimum": 0})),
                "min_difficulty": bounded("TD_min of eq. 45, 1/s", json!({"minimum": 0})),
                "max_steering_wheel_rate": bounded(
                    "δ̇_max, steering-wheel rate limit, rad/s",
                    json!({"exclusiveMinimum": 0})),
                "preview_time": bounded("Road-edge preview time T_p, s",
                    json!({"minimum": 0, "maximum": MAX_PREVIEW_TIME}))
             }}
        ]
    });
    let mut m = Map::new();
    m.insert(
        "plant".into(),
        json!({"type": "string", "enum": ["fourteen_dof", "single_track"],
               "description": "The vehicle model; default fourteen_dof"}),
    );
    m.insert("vehicle".into(), vehicle);
    m.insert("driver".into(), driver);
    m.insert(
        "duration".into(),
        bounded(
            "Simulated time, s (interactive runs at most 30, jobs their limit); default the \
             scene's",
            json!({"exclusiveMinimum": 0, "maximum": MAX_DURATION}),
        ),
    );
    m.insert(
        "sample_time".into(),
        bounded(
            "The driver's sample time, s; default 1/24",
            json!({"exclusiveMinimum": 0, "maximum": 1}),
        ),
    );
    m.insert(
        "road_edge_method".into(),
        json!({"type": "string", "enum": ["perpendicular", "rays"],
               "description": "How road-edge collision points are found; default perpendicular"}),
    );
    m.insert(
        "trace_step".into(),
        bounded(
            "Trace row spacing, s, at most sample_time; default sample_time",
            json!({"minimum": MIN_TRACE_STEP, "maximum": 1}),
        ),
    );
    m.insert(
        "hold_speed".into(),
        json!({"type": "boolean", "description": "Hold the initial speed with the speed controller"}),
    );
    m.insert(
        "speed_control".into(),
        json!({"type": "object", "additionalProperties": false,
        "description": "The speed controller's PI gains",
        "properties": {
            "proportional_gain": bounded("N·m per m/s", json!({"minimum": 0})),
            "integral_gain": bounded("N·m per m", json!({"minimum": 0})),
            "wheel_radius": bounded("m", json!({"exclusiveMinimum": 0}))
        }}),
    );
    m
}

/// The values of a built-in's choice parameter (the model's enums, snake_case).
fn parameter_choices(builtin: &str, name: &str) -> Option<Value> {
    match (builtin, name) {
        ("multi_obstacle", "x_v") => Some(json!(["rear_bumper", "centre"])),
        ("multi_obstacle", "x_v_motion") => Some(json!(["simulated", "nominal"])),
        _ => None,
    }
}

/// The bounds of a built-in's parameter, as the model checks them.
fn parameter_bounds(builtin: &str, name: &str) -> Value {
    match (builtin, name) {
        (_, "speed_kmh") => json!({"exclusiveMinimum": 0, "maximum": MAX_SPEED_KMH}),
        ("tight_gap", "sigmoid_threshold") => {
            json!({"exclusiveMinimum": 0, "exclusiveMaximum": 0.5})
        }
        ("tight_gap", "edge_offset" | "lead_in" | "settle_time") => json!({"minimum": 0}),
        ("tight_gap", "longitudinal_offset") => json!({}),
        ("tight_gap", _) => json!({"exclusiveMinimum": 0}),
        ("multi_obstacle", "ego_length") => json!({"exclusiveMinimum": 0}),
        ("ninety_degree_turn", "arc_step_deg") => {
            json!({"minimum": MIN_ARC_STEP_DEG, "maximum": 10})
        }
        ("ninety_degree_turn", _) => json!({"exclusiveMinimum": 0}),
        ("step_steer", "start_time" | "ramp_time") => json!({"minimum": 0}),
        ("step_steer", "road_wheel_angle_deg") => json!({"minimum": -35, "maximum": 35}),
        _ => json!({}),
    }
}

fn schema_name(builtin: &str) -> String {
    let camel: String = builtin
        .split('_')
        .map(|w| {
            let mut c = w.chars();
            c.next()
                .map(|f| f.to_uppercase().chain(c).collect::<String>())
                .unwrap_or_default()
        })
        .collect();
    format!("Builtin{camel}Spec")
}

fn custom_scene(settings: &Map<String, Value>) -> Value {
    let trajectory = json!({
        "description": "The obstacle centre's motion, tagged by `type`.",
        "oneOf": [
            {"type": "object", "title": "ConstantVelocity", "additionalProperties": false,
             "required": ["type", "position"],
             "properties": {
                "type": {"type": "string", "enum": ["constant_velocity"]},
                "position": point(),
                "velocity": pair("m/s; default [0, 0]"),
                "yaw": number("Fixed yaw, rad; absent: along the velocity")
             }},
            {"type": "object", "title": "Sigmoid", "additionalProperties": false,
             "required": ["type", "start", "amplitude", "rate", "midpoint"],
             "properties": {
                "type": {"type": "string", "enum": ["sigmoid"]},
                "start": point(),
                "velocity": pair("Base motion, m/s; default [0, 0]"),
                "amplitude": pair("Displacement the sigmoid adds, m (eq. 47)"),
                "rate": number("The sigmoid's a of eq. 47, 1/s"),
                "midpoint": number("The sigmoid's b of eq. 47, s"),
                "yaw": number("Fixed yaw, rad; absent: along the path")
             }},
            {"type": "object", "title": "Waypoints", "additionalProperties": false,
             "required": ["type", "points"],
             "properties": {
                "type": {"type": "string", "enum": ["waypoints"]},
                "points": {"type": "array", "minItems": 2,
                    "description": "Strictly increasing times",
                    "items": {"type": "object", "additionalProperties": false,
                        "required": ["t", "position"],
                        "properties": {"t": number("s"), "position": point()}}},
                "yaw": number("Fixed yaw, rad; absent: along the path")
             }}
        ]
    });
    let mut properties = settings.clone();
    properties.insert(
        "ego".into(),
        json!({"type": "object", "additionalProperties": false, "required": ["speed_kmh"],
        "description": "The ego's initial state",
        "properties": {
            "position": point(),
            "yaw": number("Heading, rad; default 0"),
            "speed_kmh": bounded("Initial (and held) speed, km/h",
                json!({"exclusiveMinimum": 0, "maximum": MAX_SPEED_KMH}))
        }}),
    );
    properties.insert(
        "road_edges".into(),
        json!({"type": "array", "description": "Road edges (obstacles for the driver, §2.2)",
        "items": {"type": "object", "additionalProperties": false, "required": ["points"],
            "properties": {
                "id": {"type": "string"},
                "points": {"type": "array", "items": point(), "minItems": 2,
                           "maxItems": MAX_EDGE_POINTS, "description": "Polyline, m"},
                "side": {"type": "string", "enum": ["left", "right"],
                         "description": "Side of the ego; absent: by the nearest point"}
            }}}),
    );
    properties.insert(
        "obstacles".into(),
        json!({"type": "array", "maxItems": MAX_OBSTACLES, "description": "Moving obstacles",
        "items": {"type": "object", "additionalProperties": false,
            "required": ["length", "width", "trajectory"],
            "properties": {
                "id": {"type": "string"},
                "length": bounded("m", json!({"exclusiveMinimum": 0})),
                "width": bounded("m", json!({"exclusiveMinimum": 0})),
                "trajectory": trajectory,
                "follows_ego": {"type": "boolean", "description":
                    "The trajectory's x is relative to the ego's nominal progress"}
            }}}),
    );
    properties.insert(
        "steering".into(),
        json!({"type": "object", "additionalProperties": false,
        "description": "Open-loop steering instead of the driver",
        "required": ["type", "start", "ramp_time", "road_wheel_angle_deg"],
        "properties": {
            "type": {"type": "string", "enum": ["step"]},
            "start": bounded("s", json!({"minimum": 0})),
            "ramp_time": bounded("s", json!({"minimum": 0})),
            "road_wheel_angle_deg": bounded("degrees",
                json!({"minimum": -35, "maximum": 35}))
        }}),
    );
    json!({
        "type": "object",
        "title": "CustomScenarioSpec",
        "description": "A custom scene and its settings.",
        "required": ["ego"],
        "additionalProperties": false,
        "properties": properties
    })
}

/// The spec's component schemas: [`SPEC`] (one of the built-ins or the custom scene) and
/// each of its alternatives.
pub fn component_schemas() -> Vec<(String, Value)> {
    let settings = settings();
    let mut out = Vec::new();
    let mut alternatives = Vec::new();
    for builtin in list_builtins() {
        let mut properties = settings.clone();
        properties.insert(
            "builtin".into(),
            json!({"type": "string", "enum": [builtin.name.clone()]}),
        );
        for p in &builtin.parameters {
            let mut schema = like(&p.default);
            schema["description"] = json!(p.doc);
            if let Some(choices) = parameter_choices(&builtin.name, &p.name) {
                schema["enum"] = choices;
            }
            if let (Some(s), Some(b)) = (
                schema.as_object_mut(),
                parameter_bounds(&builtin.name, &p.name).as_object(),
            ) {
                if s.get("type") == Some(&json!("number")) {
                    s.extend(b.clone());
                }
            }
            properties.insert(p.name.clone(), schema);
        }
        let name = schema_name(&builtin.name);
        out.push((
            name.clone(),
            json!({
                "type": "object",
                "title": name,
                "description": builtin.doc,
                "required": ["builtin"],
                "additionalProperties": false,
                "properties": properties
            }),
        ));
        alternatives.push(reference(&name));
    }
    out.push(("CustomScenarioSpec".to_owned(), custom_scene(&settings)));
    alternatives.push(reference("CustomScenarioSpec"));
    out.push((
        SPEC.to_owned(),
        json!({
            "description": "A scenario spec, as for `tdsteer scenario run`: a built-in by \
                name with its parameters, or a custom scene; the settings beside either. \
                The bounds are the model's; a few checks relate fields (a built-in's \
                geometry, the vehicle's physics) and answer 422 naming the field.",
            "oneOf": alternatives
        }),
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_has_its_schema_with_its_parameters() {
        let schemas = component_schemas();
        for builtin in list_builtins() {
            let name = schema_name(&builtin.name);
            let (_, schema) = schemas
                .iter()
                .find(|(n, _)| *n == name)
                .expect("a schema per built-in");
            for p in &builtin.parameters {
                let property = &schema["properties"][&p.name];
                assert_eq!(property["default"], p.default, "{name}.{}", p.name);
            }
            assert_eq!(
                schema["properties"]["builtin"]["enum"][0],
                json!(builtin.name)
            );
        }
        assert_eq!(schema_name("tight_gap"), "BuiltinTightGapSpec");
    }

    /// The examples the README and the document use parse as specs and have only the keys
    /// their schema lists.
    #[test]
    fn the_custom_example_has_only_schema_keys() {
        let schemas = component_schemas();
        let (_, custom) = schemas
            .iter()
            .find(|(n, _)| n == "CustomScenarioSpec")
            .expect("the custom schema");
        let example: Value =
            serde_json::from_str(crate::service::examples::CUSTOM_SCENE).expect("JSON");
        for key in example.as_object().expect("an object").keys() {
            assert!(custom["properties"].get(key).is_some(), "{key}");
        }
    }
}
