//! The 10 s closed loop of `benches/scenario.rs`'s `turn_10s_closed_loop` group (the 90°
//! turn at 50 km/h, the ideal driver, 14-DOF), run N times with one preview time, for
//! instruction counts that do not depend on the machine's load: under callgrind, the
//! difference between N = 4 and N = 1 divided by 3 is one run's cost, free of the first
//! run's one-off work (lazily built tables, the allocator's first growth).
//!
//! ```sh
//! cargo build --release --example turn_closed_loop
//! valgrind --tool=callgrind target/release/examples/turn_closed_loop 1.25 4
//! ```

use tdsteer::model::scenario::{ScenarioSpec, simulate};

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
        .map_err(|e| format!("the number of runs: {e}"))?;
    let spec = ScenarioSpec::from_json(&format!(
        r#"{{"builtin": "ninety_degree_turn", "speed_kmh": 50, "duration": 10,
            "straight_length": 100, "driver": {{"preview_time": {preview_time}}}}}"#
    ))
    .and_then(|s| s.resolve())
    .map_err(|e| format!("the spec: {e:?}"))?;
    for _ in 0..runs {
        let run = simulate(std::hint::black_box(&spec)).map_err(|e| format!("{e:?}"))?;
        if run.summary.final_time < 10.0 || run.summary.collided {
            return Err("the run left the road before 10 s".to_owned());
        }
    }
    println!("{runs} runs of 10 s, preview time {preview_time} s");
    Ok(())
}
