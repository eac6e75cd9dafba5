//! The snapshot of `benches/snapshot.rs`'s `snapshot/turn_edges_preview_*` benches (the 90°
//! turn's two edges, the ego at the turn's entry, no obstacles), evaluated N times with one
//! preview time, for instruction counts that do not depend on the machine's load: under
//! callgrind, the difference between N = 1001 and N = 1 over 1,000 is one evaluation's cost.
//!
//! ```sh
//! cargo build --release --example snapshot_turn
//! valgrind --tool=callgrind target/release/examples/snapshot_turn 1.25 1001
//! ```

use tdsteer::model::scenario::ScenarioSpec;
use tdsteer::model::snapshot::{EgoState, RoadEdge, Snapshot, evaluate};
use tdsteer::model::types::{
    BicycleParameters, DriverParameters, RoadEdgeMethod, SEDAN_LENGTH, SEDAN_WIDTH, Vec2,
};

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let preview_time: f64 = args
        .next()
        .unwrap_or_else(|| "0".to_owned())
        .parse()
        .map_err(|e| format!("the preview time: {e}"))?;
    let runs: usize = args
        .next()
        .unwrap_or_else(|| "1".to_owned())
        .parse()
        .map_err(|e| format!("the number of evaluations: {e}"))?;
    let spec = ScenarioSpec::from_json(r#"{"builtin": "ninety_degree_turn"}"#)
        .and_then(|s| s.resolve())
        .map_err(|e| format!("the spec: {e:?}"))?;
    let mut driver = DriverParameters::ideal();
    driver.preview_time = preview_time;
    let snapshot = Snapshot {
        ego: EgoState {
            position: Vec2::new(195.0, 0.3),
            yaw: 0.01,
            velocity: Vec2::new(16.6, 0.0),
            acceleration: None,
            yaw_rate: 0.01,
            yaw_acceleration: None,
            steering_angle: 0.01,
            length: SEDAN_LENGTH,
            width: SEDAN_WIDTH,
            vehicle: BicycleParameters::sedan(),
        },
        obstacles: vec![],
        road_edges: spec.road_edges.iter().map(RoadEdge::from).collect(),
        driver,
        sample_time: 1.0 / 24.0,
        road_edge_method: RoadEdgeMethod::Perpendicular,
    };
    let mut steering = 0.0;
    for _ in 0..runs {
        steering += evaluate(std::hint::black_box(&snapshot)).steering_change;
    }
    println!("{runs} evaluations, preview time {preview_time} s, steering change sum {steering}");
    Ok(())
}
