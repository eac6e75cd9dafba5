//! The benchmark snapshot, shared by the integration tests (through `common`) and the
//! benchmarks that post or assess it (benches/assess.rs and benches/assess_load.rs include
//! this file by its path), so that every figure and every test speaks of the same scene.
//! Only `serde_json` here: a bench includes it without the tests' harness.

use serde_json::{Value, json};

/// The benchmark's snapshot: four obstacles and two road edges around a straight drive.
pub fn four_obstacles_two_edges() -> Value {
    json!({
        "session": "drive-42",
        "time": 12.5,
        "ego": {
            "position": {"x": 0.0, "y": 0.0},
            "yaw": 0.0,
            "velocity": {"x": 20.0, "y": 0.0},
            "acceleration": {"x": 0.0, "y": 0.0},
            "yaw_rate": 0.0,
            "steering_angle": 0.01
        },
        "obstacles": [
            {"id": "lead", "position": {"x": 30.0, "y": 0.0}, "yaw": 0.0,
             "velocity": {"x": 10.0, "y": 0.0}, "length": 4.4, "width": 1.7},
            {"id": "left-lane", "position": {"x": 15.0, "y": 3.5}, "yaw": 0.0,
             "velocity": {"x": 18.0, "y": 0.0}, "length": 4.4, "width": 1.7},
            {"id": "right-lane", "position": {"x": 5.0, "y": -3.5}, "yaw": 0.0,
             "velocity": {"x": 22.0, "y": 0.0}, "length": 4.4, "width": 1.7},
            {"id": "oncoming", "position": {"x": 120.0, "y": 3.5}, "yaw": std::f64::consts::PI,
             "velocity": {"x": -20.0, "y": 0.0}, "length": 4.8, "width": 1.9}
        ],
        "road_edges": [
            {"id": "left-edge", "points": [{"x": -50.0, "y": 5.25}, {"x": 200.0, "y": 5.25}],
             "side": "left"},
            {"id": "right-edge", "points": [{"x": -50.0, "y": -5.25}, {"x": 200.0, "y": -5.25}],
             "side": "right"}
        ]
    })
}
