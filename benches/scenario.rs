//! Scenario speed: one 10 s closed-loop run, and the whole Table 1 scan.
//!
//! `cargo bench --bench scenario`. Targets: a 10 s run with the driver in the loop ≤ 5 ms
//! on one core; the Table 1 scan (20 cells × 231 speeds) ≤ 10 s on two cores.

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::scenario::builtins::TightGap;
use tdsteer::model::scenario::spec::{ScenarioSpec, Settings};
use tdsteer::model::scenario::{simulate, table1};

fn ten_seconds(c: &mut Criterion) {
    // The tight gap with a 2 m gap: no collision even without steering, so the run lasts
    // the full 10 s with the driver evaluating every T_s (240 evaluations).
    let spec = ScenarioSpec::from_json(
        r#"{"builtin": "tight_gap", "gap": 2.0, "dx": 40, "speed_kmh": 60, "duration": 10}"#,
    )
    .and_then(|s| s.resolve())
    .expect("the bench spec is valid");
    let check = simulate(&spec).expect("single track is available");
    assert!(
        !check.summary.collided && check.summary.final_time >= 10.0,
        "the bench run must last 10 s"
    );
    c.bench_function("tight_gap_10s_closed_loop", |b| {
        b.iter(|| simulate(std::hint::black_box(&spec)).expect("single track is available"))
    });
}

fn table1_scan(c: &mut Criterion) {
    let mut g = c.benchmark_group("table1");
    g.sample_size(10);
    g.bench_function("table1_full_scan", |b| {
        b.iter(|| {
            table1::table1(
                &TightGap::default(),
                &Settings::default(),
                20.0,
                250.0,
                1.0,
                None,
            )
            .expect("table 1 runs")
        })
    });
    g.finish();
}

criterion_group!(benches, ten_seconds, table1_scan);
criterion_main!(benches);
