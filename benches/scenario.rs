//! Scenario speed: one 10 s closed-loop run on the 14-DOF (the default plant), and the whole
//! Table 1 scan.
//!
//! `cargo bench --bench scenario`. Targets: a 10 s run with the driver in the loop ≤ 5 ms
//! on one core; the Table 1 scan (20 cells × 231 speeds) ≤ 10 s on two cores. The machine
//! is shared, so each figure also has a CPU-time twin: the thread's CPU time for the single
//! run, the process's CPU time (all rayon workers) for the scan, which divided by the two
//! cores is the scan's wall time on an otherwise idle machine.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::scenario::builtins::TightGap;
use tdsteer::model::scenario::spec::{PlantKind, ScenarioSpec, Settings};
use tdsteer::model::scenario::{simulate, table1};

/// CPU time this thread has run, from /proc/thread-self/schedstat (Linux), if readable.
fn thread_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// CPU time of every thread of this process (user + system), from /proc/self/stat (Linux,
/// in clock ticks of 10 ms), if readable.
fn process_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name's closing parenthesis: state is field 3, utime 14 and
    // stime 15 (proc(5)).
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<u64>().ok());
    let total = ticks(11)? + ticks(12)?;
    Some(Duration::from_millis(total * 10))
}

fn ten_seconds(c: &mut Criterion) {
    // The tight gap with a 2 m gap: no collision even without steering, so the run lasts
    // the full 10 s with the driver evaluating every T_s (240 evaluations).
    let spec = ScenarioSpec::from_json(
        r#"{"builtin": "tight_gap", "gap": 2.0, "dx": 40, "speed_kmh": 60, "duration": 10}"#,
    )
    .and_then(|s| s.resolve())
    .expect("the bench spec is valid");
    assert_eq!(spec.plant, PlantKind::FourteenDof);
    let check = simulate(&spec).expect("the 14-DOF is available");
    assert!(
        !check.summary.collided && check.summary.final_time >= 10.0,
        "the bench run must last 10 s"
    );
    assert!(
        check.summary.max_steering_wheel_angle > 0.0,
        "the driver must steer"
    );
    c.bench_function("tight_gap_10s_closed_loop", |b| {
        b.iter(|| simulate(std::hint::black_box(&spec)).expect("the 14-DOF is available"))
    });
    if thread_cpu_time().is_some() {
        c.bench_function("tight_gap_10s_closed_loop_cpu_time", |b| {
            b.iter_custom(|iters| {
                let start = thread_cpu_time().unwrap_or_default();
                for _ in 0..iters {
                    std::hint::black_box(
                        simulate(std::hint::black_box(&spec)).expect("the 14-DOF is available"),
                    );
                }
                thread_cpu_time().unwrap_or_default().saturating_sub(start)
            })
        });
    }
}

/// 10 s of the 90° turn at 50 km/h (the 100 m straight and most of the arc) with the ideal
/// driver, preview off (T_p 0) and on (the declared 1.25 s): interleaved, one group. At
/// 50 km/h both stay on the road for the 10 s (at 60 km/h the preview-off driver leaves it
/// at 7.56 s, which made the two runs simulate different times).
fn turn_ten_seconds(c: &mut Criterion) {
    let mut g = c.benchmark_group("turn_10s_closed_loop");
    for (name, t) in [("preview_off", 0.0), ("preview_1.25s", 1.25)] {
        let spec = ScenarioSpec::from_json(&format!(
            r#"{{"builtin": "ninety_degree_turn", "speed_kmh": 50, "duration": 10,
                "straight_length": 100,
                "driver": {{"preview_time": {t}}}}}"#
        ))
        .and_then(|s| s.resolve())
        .expect("the bench spec is valid");
        let check = simulate(&spec).expect("the 14-DOF is available");
        assert!(
            check.summary.final_time >= 10.0 && !check.summary.collided,
            "the bench run stays on the road for 10 s"
        );
        g.bench_function(name, |b| {
            b.iter(|| simulate(std::hint::black_box(&spec)).expect("the 14-DOF is available"))
        });
    }
    g.finish();
}

fn scan() -> table1::Table1 {
    table1::table1(
        &TightGap::default(),
        &Settings::default(),
        20.0,
        250.0,
        1.0,
        None,
    )
    .expect("table 1 runs")
}

fn table1_scan(c: &mut Criterion) {
    let mut g = c.benchmark_group("table1");
    g.sample_size(10);
    g.bench_function("table1_full_scan", |b| b.iter(scan));
    if process_cpu_time().is_some() {
        g.bench_function("table1_full_scan_process_cpu_time", |b| {
            b.iter_custom(|iters| {
                let start = process_cpu_time().unwrap_or_default();
                for _ in 0..iters {
                    std::hint::black_box(scan());
                }
                process_cpu_time().unwrap_or_default().saturating_sub(start)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, ten_seconds, turn_ten_seconds, table1_scan);
criterion_main!(benches);
