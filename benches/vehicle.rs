//! Cost of the 14-DOF plant alone: a 10 s step steer at 80 km/h, stepped at the driver's
//! sample time (1/24 s) with the default integrator, and the RK4 baselines.
//!
//! `cargo bench --bench vehicle`

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::plant::{Controls, Plant};
use tdsteer::model::types::{DEFAULT_SAMPLE_TIME, Vec2};
use tdsteer::model::vehicle::{Integrator, Vehicle, VehicleParameters};

/// Runs the 10 s step steer (δ = 0.02 rad from t = 1 s, a constant 300 N·m of drive) and
/// returns the final position.
fn step_steer(integrator: Integrator) -> Vec2 {
    let mut car = Vehicle::new(VehicleParameters::sedan(), Vec2::zeros(), 0.0, 80.0 / 3.6)
        .with_integrator(integrator);
    let steps = (10.0 / DEFAULT_SAMPLE_TIME).round() as usize;
    for k in 0..steps {
        let t = k as f64 * DEFAULT_SAMPLE_TIME;
        let controls = Controls {
            road_wheel_angle: if t >= 1.0 { 0.02 } else { 0.0 },
            drive_torque: 300.0,
            brake_torque: 0.0,
        };
        car.step(black_box(&controls), DEFAULT_SAMPLE_TIME);
    }
    car.kinematics().position
}

/// CPU time this thread has run, from /proc/thread-self/schedstat (Linux), if readable. The
/// machine is shared: CPU time is robust to other processes taking the cores.
fn thread_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("vehicle_10s_step_steer_80kmh");
    group.bench_function("ros2_5ms_default", |b| {
        b.iter(|| step_steer(black_box(Integrator::default())))
    });
    group.bench_function("ros2_2.5ms", |b| {
        b.iter(|| step_steer(black_box(Integrator::Ros2 { max_step: 0.0025 })))
    });
    group.bench_function("rk4_1ms_baseline", |b| {
        b.iter(|| step_steer(black_box(Integrator::Rk4 { max_step: 0.001 })))
    });
    if thread_cpu_time().is_some() {
        group.bench_function("ros2_5ms_default_cpu_time", |b| {
            b.iter_custom(|iters| {
                let start = thread_cpu_time().unwrap_or_default();
                for _ in 0..iters {
                    black_box(step_steer(black_box(Integrator::default())));
                }
                thread_cpu_time().unwrap_or_default().saturating_sub(start)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
