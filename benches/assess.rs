//! Cost of one assessment (`POST /v1/snapshots/assess`, issue 18): the benchmark snapshot of
//! the evaluate endpoint (four obstacles, two road edges, tests/it/common/snapshot.rs's
//! `four_obstacles_two_edges`, included here) over a 4 s horizon, with a driver who collides so that the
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

#[path = "../tests/it/common/snapshot.rs"]
mod snapshot;

fn thread_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// The benchmark snapshot, without its session and time, as the service validates it.
pub fn input(plant: &str, driver: &str) -> AssessmentInput {
    let mut body = snapshot::four_obstacles_two_edges();
    let fields = body.as_object_mut().expect("the snapshot is an object");
    fields.remove("session");
    fields.remove("time");
    fields.insert("store".to_owned(), false.into());
    fields.insert("horizon".to_owned(), 4.0.into());
    fields.insert("plant".to_owned(), plant.into());
    fields.insert("driver".to_owned(), serde_json::json!({"preset": driver}));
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
