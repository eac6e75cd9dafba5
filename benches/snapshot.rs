//! Cost of one snapshot evaluation (paper §2.4): one obstacle, and four obstacles with two
//! road edges. Target: ≤ 2 µs per obstacle.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::scenario::spec::ScenarioSpec;
use tdsteer::model::snapshot::{EgoState, ObstacleState, RoadEdge, Snapshot, evaluate};
use tdsteer::model::types::{
    BicycleParameters, DriverParameters, RoadEdgeMethod, SEDAN_LENGTH, SEDAN_WIDTH, Side, Vec2,
};

fn obstacle(id: &str, x: f64, y: f64, vx: f64, vy: f64, yaw: f64) -> ObstacleState {
    ObstacleState {
        id: id.to_owned(),
        position: Vec2::new(x, y),
        yaw,
        velocity: Vec2::new(vx, vy),
        acceleration: Vec2::new(0.0, 0.3),
        yaw_rate: 0.02,
        yaw_acceleration: 0.0,
        length: 3.6,
        width: 1.6,
    }
}

fn scene(obstacles: Vec<ObstacleState>, road_edges: Vec<RoadEdge>) -> Snapshot {
    Snapshot {
        ego: EgoState {
            position: Vec2::zeros(),
            yaw: 0.01,
            velocity: Vec2::new(22.0, 0.2),
            // From the bicycle model, as the scenario engine will usually ask.
            acceleration: None,
            yaw_rate: 0.01,
            yaw_acceleration: None,
            steering_angle: 0.01,
            length: SEDAN_LENGTH,
            width: SEDAN_WIDTH,
            vehicle: BicycleParameters::sedan(),
        },
        obstacles,
        road_edges,
        driver: DriverParameters::ideal(),
        sample_time: 1.0 / 24.0,
        road_edge_method: RoadEdgeMethod::Perpendicular,
    }
}

fn edge(id: &str, y: f64, side: Side) -> RoadEdge {
    RoadEdge {
        id: id.to_owned(),
        points: (0..8)
            .map(|k| {
                let x = -50.0 + 25.0 * f64::from(k);
                Vec2::new(x, y + 1e-3 * x * x / 50.0)
            })
            .collect(),
        side: Some(side),
    }
}

fn bench(c: &mut Criterion) {
    let one = scene(vec![obstacle("right", 2.0, -3.0, 22.0, 1.5, 0.05)], vec![]);
    c.bench_function("snapshot/one_obstacle", |b| {
        b.iter(|| evaluate(black_box(&one)))
    });

    let four = scene(
        vec![
            obstacle("right", 2.0, -3.0, 22.0, 1.5, 0.05),
            obstacle("ahead", 30.0, 0.2, 15.0, 0.0, 0.0),
            obstacle("left", -4.0, 3.4, 23.0, -0.8, -0.03),
            obstacle("behind", -25.0, -3.5, 26.0, 0.0, 0.0),
        ],
        vec![
            edge("left_edge", 5.5, Side::Left),
            edge("right_edge", -5.5, Side::Right),
        ],
    );
    c.bench_function("snapshot/four_obstacles_two_edges", |b| {
        b.iter(|| evaluate(black_box(&four)))
    });

    // The same scene with the declared road-edge preview (T_p 1.25 s, issue 12): two more
    // candidates per edge. Interleaved with the line above, so the two share the machine's
    // state.
    let mut preview = four.clone();
    preview.driver.preview_time = 1.25;
    c.bench_function("snapshot/four_obstacles_two_edges_preview", |b| {
        b.iter(|| evaluate(black_box(&preview)))
    });

    // The 90° turn's two edges (185 points each) at the turn's entry, preview off and on.
    let turn = |preview_time: f64| {
        let spec = ScenarioSpec::from_json(r#"{"builtin": "ninety_degree_turn"}"#)
            .and_then(|s| s.resolve())
            .expect("the turn resolves");
        let edges = spec.road_edges.iter().map(RoadEdge::from).collect();
        let mut s = scene(vec![], edges);
        s.ego.position = Vec2::new(195.0, 0.3);
        s.ego.velocity = Vec2::new(16.6, 0.0);
        s.driver.preview_time = preview_time;
        s
    };
    for (name, t) in [
        ("turn_edges_preview_off", 0.0),
        ("turn_edges_preview_1.25s", 1.25),
    ] {
        let s = turn(t);
        c.bench_function(&format!("snapshot/{name}"), |b| {
            b.iter(|| evaluate(black_box(&s)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
