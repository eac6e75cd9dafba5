//! The service's fit of one log: a 60 s trace of the 90° turn at 100 Hz (driver 3 of
//! Table 4, 30 km/h, 14-DOF plant) parsed from CSV, fitted, and replayed open loop and
//! closed loop on the 14-DOF plant from the log's initial state (`fit_scenario_logs`).

use criterion::{Criterion, criterion_group, criterion_main};
use serde_json::json;
use tdsteer::model::fitting::{ClosedLoopReplay, Environment, FitOptions, Log};
use tdsteer::model::scenario::replay::{ScenarioEnvironment, fit_scenario_logs};
use tdsteer::model::scenario::{ScenarioSpec, simulate};

fn bench(c: &mut Criterion) {
    let env_spec = json!({"builtin": "ninety_degree_turn", "speed_kmh": 30.0,
                          "exit_length": 300.0, "duration": 60.0});
    let mut run_spec = env_spec.clone();
    run_spec["trace_step"] = json!(0.01);
    run_spec["driver"] = json!({"sensitivity_gain": 0.92, "min_difficulty": 0.05,
                                "max_steering_wheel_rate": 141f64.to_radians()});
    let resolved = ScenarioSpec::from_value(run_spec)
        .and_then(|s| s.resolve())
        .expect("a valid spec");
    let trace = simulate(&resolved).expect("runs").trace;
    let csv = trace.to_csv();
    let env = ScenarioEnvironment::new(
        ScenarioSpec::from_value(env_spec)
            .and_then(|s| s.resolve())
            .expect("a valid spec"),
    )
    .expect("the plant builds");
    let rows = Log::from_csv(csv.as_bytes(), 1_000_000)
        .expect("a valid log")
        .len();
    eprintln!("log: {rows} rows at 100 Hz");
    c.bench_function("fit 60 s at 100 Hz, CSV parse + closed-loop replay", |b| {
        b.iter(|| {
            let log = Log::from_csv(csv.as_bytes(), 1_000_000).expect("a valid log");
            fit_scenario_logs(vec![(log, &env)], &FitOptions::default()).expect("fits")
        })
    });
    // The closed-loop replay alone, for the split of the time above.
    let log = Log::from_csv(csv.as_bytes(), 1_000_000).expect("a valid log");
    let r = log.resample(env.sample_time());
    let driver = fit_scenario_logs(vec![(log, &env)], &FitOptions::default())
        .expect("fits")
        .result
        .parameters;
    c.bench_function("closed-loop replay alone (14-DOF, same log)", |b| {
        b.iter(|| {
            env.replay(&driver, &r.sample(0), r.times())
                .expect("replays")
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
