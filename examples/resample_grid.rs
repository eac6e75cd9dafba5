//! The cost of reading a 1,000,000-row log (10,000 s at 100 Hz, smooth synthetic motion)
//! onto the driver's 24 Hz grid as the fit reads it, three times each: without acceleration
//! columns (differentiated over each held step), with them (the held step's last two rows),
//! and the plain linear resampling for scale. docs/performance.md records the figures:
//!
//!     cargo run --release --example resample_grid
use tdsteer::model::fitting::{Log, LogSample, SteeringTiming};

fn main() {
    let n = 1_000_000;
    let row = |i: usize| {
        let t = i as f64 * 0.01;
        let sample = LogSample {
            t,
            x: 16.0 * t,
            y: (0.1 * t).sin(),
            yaw: 0.01 * (0.1 * t).cos(),
            vx: 16.0,
            vy: 0.1 * (0.1 * t).cos(),
            yaw_rate: -0.001 * (0.1 * t).sin(),
            steering_wheel_angle: 0.1 * (0.3 * t).sin(),
        };
        (
            sample,
            [0.0, -0.01 * (0.1 * t).sin(), -0.0001 * (0.1 * t).cos()],
        )
    };
    let without = Log::from_samples((0..n).map(|i| row(i).0)).expect("a valid log");
    let with = Log::from_samples_with_accelerations((0..n).map(row)).expect("a valid log");
    let ts = 1.0 / 24.0;
    let time = |f: &dyn Fn() -> usize| {
        let clock = std::time::Instant::now();
        let points = f();
        (clock.elapsed().as_secs_f64(), points)
    };
    for _ in 0..3 {
        let (d, points) = time(&|| {
            without
                .resample_for_fit(ts, SteeringTiming::Commanded, true)
                .len()
        });
        let (l, _) = time(&|| {
            with.resample_for_fit(ts, SteeringTiming::Commanded, false)
                .len()
        });
        let (r, _) = time(&|| with.resample(ts).len());
        println!(
            "{n} rows onto {points} grid points: differentiated {d:.3} s, logged {l:.3} s, \
             linear resampling {r:.3} s"
        );
    }
}
