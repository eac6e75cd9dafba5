//! Every unknown field and type error of a body in one 422, in the API's words, with the
//! names that are allowed (issue 17).

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::common::{TestApp, empty_snapshot, problem};

/// (pointer, detail) of a problem's errors, sorted.
fn errors(problem: &Value) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = problem["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .map(|e| {
            (
                e["pointer"].as_str().expect("a pointer").to_owned(),
                e["detail"].as_str().expect("a detail").to_owned(),
            )
        })
        .collect();
    out.sort();
    out
}

#[tokio::test]
async fn a_snapshot_gets_every_typo_and_type_error_at_once() {
    let app = TestApp::spawn().await;
    let mut body = empty_snapshot();
    body["ego"]["yaw"] = json!("north");
    body["ego"]["velocty"] = body["ego"]["velocity"].clone();
    body["ego"]
        .as_object_mut()
        .expect("an object")
        .remove("velocity");
    body["obstacles"] = json!([{"id": "car", "position": [3.0], "yaw": 0.0,
        "velocity": {"x": 1.0, "y": 0.0}, "length": "long", "width": 1.7}]);
    body["stor"] = json!(false);
    let p = problem(app.evaluate(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    let found = errors(&p);
    let pointers: Vec<&str> = found.iter().map(|(p, _)| p.as_str()).collect();
    assert_eq!(
        pointers,
        [
            "/ego/velocity",
            "/ego/velocty",
            "/ego/yaw",
            "/obstacles/0/length",
            "/obstacles/0/position",
            "/stor",
        ],
        "{p}"
    );
    let detail = |pointer: &str| {
        found
            .iter()
            .find(|(p, _)| p == pointer)
            .map(|(_, d)| d.clone())
            .unwrap_or_default()
    };
    assert_eq!(
        detail("/ego/yaw"),
        "expected a number, found the string \"north\""
    );
    assert_eq!(
        detail("/obstacles/0/length"),
        "expected a number, found the string \"long\""
    );
    assert!(
        detail("/ego/velocty").starts_with("unknown field `velocty`; did you mean `velocity`?"),
        "{p}"
    );
    assert!(detail("/stor").contains("did you mean `store`?"), "{p}");
    // The full list of names an ego takes.
    for name in [
        "position",
        "yaw",
        "velocity",
        "acceleration",
        "vehicle",
        "width",
    ] {
        assert!(detail("/ego/velocty").contains(name), "{p}");
    }
    assert_eq!(
        detail("/ego/velocity"),
        "the required field `velocity` is missing"
    );
    assert!(
        detail("/obstacles/0/position").starts_with("expected "),
        "{p}"
    );
}

#[tokio::test]
async fn a_spec_is_told_about_the_settings_and_every_typo() {
    let app = TestApp::spawn().await;
    let body = json!({"scenarios": [
        {"builtin": "tight_gap", "plnt": "single_track", "gapp": 0.2, "duration": "long"},
        {"ego": {"speed_kmh": "fast"}, "drivr": {}, "obstacles": [
            {"length": 4.0, "width": 1.8, "trajectory":
                {"type": "constant_velocity", "position": [10.0, 0.0], "velocty": [1.0, 0.0]}}]}
    ]});
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&body)
        .send()
        .await
        .expect("sent");
    let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    let found = errors(&p);
    let detail = |pointer: &str| {
        found
            .iter()
            .find(|(p, _)| p == pointer)
            .map(|(_, d)| d.clone())
            .unwrap_or_else(|| panic!("no error at {pointer}: {p}"))
    };
    assert!(
        detail("/scenarios/0/plnt").contains("did you mean `plant`?"),
        "{p}"
    );
    assert!(
        detail("/scenarios/0/gapp").contains("did you mean `gap`?"),
        "{p}"
    );
    // A built-in's names are its parameters and the settings.
    for name in [
        "gap",
        "dx",
        "speed_kmh",
        "plant",
        "vehicle",
        "driver",
        "duration",
    ] {
        assert!(detail("/scenarios/0/plnt").contains(name), "{p}");
    }
    assert_eq!(
        detail("/scenarios/0/duration"),
        "expected a number, found the string \"long\""
    );
    assert!(
        detail("/scenarios/1/drivr").contains("did you mean `driver`?"),
        "{p}"
    );
    assert_eq!(
        detail("/scenarios/1/ego/speed_kmh"),
        "expected a number, found the string \"fast\""
    );
    assert!(
        detail("/scenarios/1/obstacles/0/trajectory/velocty").contains("did you mean `velocity`?"),
        "{p}"
    );
    assert_eq!(found.len(), 6, "{p}");
}

/// The top-level names a custom scene is told about are the scene's own fields.
#[test]
fn the_custom_scene_keys_are_the_scenes_fields() {
    use tdsteer::model::scenario::spec::{CUSTOM_SCENE_KEYS, CustomScene};
    let e = serde_json::from_value::<CustomScene>(json!({"zz": 0}))
        .expect_err("an unknown field")
        .to_string();
    let listed: Vec<&str> = e.split('`').skip(3).step_by(2).collect();
    assert_eq!(listed, CUSTOM_SCENE_KEYS, "{e}");
}

#[tokio::test]
async fn a_preview_time_outside_0_to_5_s_is_a_422_naming_the_field() {
    // Issue 12: preview_time T_p is a driver's time, 0 (no preview) to 5 s inclusive; a
    // negative or longer one is refused at /driver/preview_time over the real router.
    let app = TestApp::spawn().await;
    for bad in [-0.1, -1e-9, 5.000001, 12.0] {
        let mut body = empty_snapshot();
        body["driver"] = json!({"preview_time": bad});
        let p = problem(app.evaluate(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
        let found = errors(&p);
        assert_eq!(found.len(), 1, "{bad}: {found:?}");
        assert_eq!(found[0].0, "/driver/preview_time", "{bad}");
        assert!(found[0].1.contains("[0, 5]"), "{bad}: {}", found[0].1);
    }
    // A preset's preview overridden out of range is refused the same way.
    let mut body = empty_snapshot();
    body["driver"] = json!({"preset": "table4_driver_1", "preview_time": 6.0});
    let p = problem(app.evaluate(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(
        errors(&p).into_iter().map(|e| e.0).collect::<Vec<_>>(),
        ["/driver/preview_time"]
    );
    // The ends of the range are accepted.
    for good in [0.0, 5.0] {
        let mut body = empty_snapshot();
        body["driver"] = json!({"preview_time": good});
        let r = app.evaluate(&body).await;
        assert_eq!(r.status(), StatusCode::OK, "{good}");
    }
}

#[tokio::test]
async fn a_turn_with_a_vanishing_arc_step_is_refused_before_it_is_expanded() {
    // Found by schemathesis: arc_step_deg = 3e-282 made the expansion allocate 90/3e-282
    // points and the request never came back. The step is checked first, at its pointer.
    let app = TestApp::spawn().await;
    for bad in [3.146825388393916e-282, 0.0, 0.009, 10.5] {
        let body = json!({"scenarios": [{"builtin": "ninety_degree_turn",
            "inner_radius": 6.103515625e-05, "arc_step_deg": bad}]});
        let r = app
            .client
            .post(app.url("/v1/jobs?validate_only=true"))
            .json(&body)
            .send()
            .await
            .expect("the request is sent");
        let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        let found = errors(&p);
        assert!(
            found
                .iter()
                .any(|(pointer, detail)| pointer.ends_with("/arc_step_deg")
                    && detail.contains("[0.01, 10]")),
            "{bad}: {found:?}"
        );
    }
    // The finest step allowed expands within the edge's point limit.
    let body = json!({"scenarios": [{"builtin": "ninety_degree_turn", "arc_step_deg": 0.01}]});
    let r = app
        .client
        .post(app.url("/v1/jobs?validate_only=true&view=summary"))
        .json(&body)
        .send()
        .await
        .expect("the request is sent");
    assert_eq!(r.status(), StatusCode::OK);
}
