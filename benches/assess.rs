//! Cost of one assessment (`POST /v1/snapshots/assess`, issue 18): the benchmark snapshot of
//! the evaluate endpoint (four obstacles, two road edges, `tests/it/common`'s
//! `four_obstacles_two_edges`) over a 4 s horizon, with a driver who collides so that the
//! `intervene_by` search runs, on the single track and on the 14-DOF.
//!
//! `cargo bench --bench assess`. Targets: ≤ 5 ms single track, ≤ 20 ms 14-DOF, in-process,
//! the search included. Each figure has a CPU-time twin (the thread's, from
//! /proc/thread-self/schedstat) for a shared machine.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::assess::{AssessmentInput, assess};
use tdsteer::service::assess_dto::AssessRequest;

fn thread_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// The benchmark snapshot, as the service validates it.
pub fn input(plant: &str, driver: &str) -> AssessmentInput {
    let body = serde_json::json!({
        "store": false,
        "horizon": 4.0,
        "plant": plant,
        "driver": {"preset": driver},
        "ego": {"position": {"x": 0.0, "y": 0.0}, "yaw": 0.0, "velocity": {"x": 20.0, "y": 0.0},
                "acceleration": {"x": 0.0, "y": 0.0}, "yaw_rate": 0.0, "steering_angle": 0.01},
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
    });
    let request: AssessRequest = serde_json::from_value(body).expect("the bench body parses");
    request.validate().expect("the bench body is valid").input()
}

fn assessments(c: &mut Criterion) {
    let mut g = c.benchmark_group("assess_4s");
    for plant in ["single_track", "fourteen_dof"] {
        for driver in ["table4_driver_1", "ideal"] {
            let input = input(plant, driver);
            let check = assess(&input).expect("assessable");
            eprintln!(
                "{plant} {driver}: capable {}, collision {:?}, intervene_by {:?}, search {:?}",
                check.capable, check.driver.collision, check.intervene_by, check.search
            );
            g.bench_function(format!("{plant}/{driver}"), |b| {
                b.iter(|| assess(black_box(&input)).expect("assessable"))
            });
            if thread_cpu_time().is_some() {
                g.bench_function(format!("{plant}/{driver}/cpu_time"), |b| {
                    b.iter_custom(|iters| {
                        let start = thread_cpu_time().unwrap_or_default();
                        for _ in 0..iters {
                            black_box(assess(black_box(&input)).expect("assessable"));
                        }
                        thread_cpu_time().unwrap_or_default().saturating_sub(start)
                    })
                });
            }
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(4));
    targets = assessments
}
criterion_main!(benches);
