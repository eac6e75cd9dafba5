//! Issue 12's fit recovery with the preview time: Table 4's three drivers with the declared
//! preview (the presets, T_p 1.25 s) on the built-in 90° turn at 60 km/h (14-DOF, T_s 1/24 s),
//! each trace fitted back through the whole pipeline (`fit_scenario_logs`: the T_p profile,
//! K_sen, TD_min, δ̇_max, the open- and closed-loop replays), noise-free and with 0.3° (σ) of
//! white noise on the logged steering-wheel angle over five seeds. Prints a Markdown table of
//! the recovered parameters and the closed-loop replay's Table 3 statistics beside the
//! paper's, then the seed RMS against the bands. Not a timing benchmark: the figures
//! are docs/fidelity.md's.
//!
//! `cargo bench --bench fit_preview`, or from the warm test binary:
//! `cargo test --release --test it fitting_recovery::preview_matrix -- --ignored --nocapture`.

use tdsteer::model::fitting::synthetic::Gaussian;
use tdsteer::model::fitting::{FitOptions, Log, TimingChoice};
use tdsteer::model::scenario::replay::{ScenarioEnvironment, ScenarioFit, fit_scenario_logs};
use tdsteer::model::scenario::{RunResult, ScenarioSpec, simulate};
use tdsteer::model::types::{DriverParameters, DriverPreset};

/// The drivers.
pub const DRIVERS: [DriverPreset; 3] = [
    DriverPreset::Table4Driver1,
    DriverPreset::Table4Driver2,
    DriverPreset::Table4Driver3,
];

/// The paper's Table 3 per driver: mean |error| (deg), STD (deg), normalised mean |error|,
/// normalised STD, correlation.
pub const PAPER_TABLE_3: [(f64, f64, f64, f64, f64); 3] = [
    (4.22, 5.86, 0.030, 0.041, 0.996),
    (7.05, 8.36, 0.067, 0.084, 0.988),
    (4.93, 5.27, 0.058, 0.062, 0.997),
];

/// Noise seeds.
pub const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

/// The built-in turn at 60 km/h.
pub fn environment() -> ScenarioEnvironment {
    let spec = ScenarioSpec::from_value(serde_json::json!({
        "builtin": "ninety_degree_turn",
        "speed_kmh": 60.0,
    }))
    .expect("a valid built-in spec");
    ScenarioEnvironment::new(spec.resolve().expect("resolves")).expect("plant builds")
}

/// A run of the turn by `driver`.
pub fn run(env: &ScenarioEnvironment, driver: &DriverParameters) -> RunResult {
    let mut s = env.scenario().clone();
    s.driver = *driver;
    simulate(&s).expect("the scenario runs")
}

/// The run's trace as a log (its CSV, the export path), with `noise_deg` (σ) of white noise
/// on the steering-wheel angle from `seed`.
pub fn log_of(result: &RunResult, noise_deg: f64, seed: u64) -> Log {
    let csv = result.trace.to_csv();
    let log = Log::from_csv(csv.as_bytes(), 1_000_000).expect("a trace is a valid log");
    if noise_deg == 0.0 {
        return log;
    }
    let mut g = Gaussian::new(seed);
    let noisy = log
        .steering_wheel_angles()
        .iter()
        .map(|a| a + noise_deg.to_radians() * g.sample())
        .collect();
    log.with_steering_wheel_angles(noisy)
        .expect("one finite angle per row")
}

/// The whole fit of one log, closed-loop replay included. The steering timing is the
/// trace's own (`commanded`: a trace row holds the command made from that row's state).
pub fn fit(env: &ScenarioEnvironment, log: Log) -> ScenarioFit {
    let options = FitOptions {
        steering_timing: TimingChoice::Commanded,
        ..FitOptions::default()
    };
    fit_scenario_logs(vec![(log, env)], &options).expect("the trace fits")
}

/// One fit's errors against the truth: (K_sen relative, TD_min 1/s, T_p s; `None` when
/// the fit could not tell T_p).
pub fn errors(f: &ScenarioFit, truth: &DriverParameters) -> (f64, f64, Option<f64>) {
    let p = &f.result.parameters;
    (
        p.sensitivity_gain / truth.sensitivity_gain - 1.0,
        p.min_difficulty - truth.min_difficulty,
        f.result
            .preview
            .preview_time
            .map(|t| t - truth.preview_time),
    )
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn row(label: &str, f: &ScenarioFit, truth: &DriverParameters) -> String {
    let p = &f.result.parameters;
    let (k, td, _) = errors(f, truth);
    let c = f.result.closed_loop.unwrap_or(f.result.open_loop);
    let pct = |x: Option<f64>| x.map_or("-".to_owned(), |x| format!("{:.1}%", 100.0 * x));
    format!(
        "| {label} | {:.4} ({:+.2}%) | {:.4} ({:+.4}) | {} | {} | {:.2} | {:.2} | {} | {} | {} |",
        p.sensitivity_gain,
        100.0 * k,
        p.min_difficulty,
        td,
        f.result
            .preview
            .preview_time
            .map_or("null".to_owned(), |t| format!(
                "{t:.3} ± {:.3}",
                f.result.preview.uncertainty.unwrap_or(f64::NAN)
            )),
        p.max_steering_wheel_rate
            .map_or("none".to_owned(), |r| format!("{:.1}", r.to_degrees())),
        c.mean_abs_error_deg,
        c.std_error_deg,
        pct(c.normalized_mean_abs_error),
        pct(c.normalized_std_error),
        c.correlation.map_or("-".to_owned(), |r| format!("{r:.4}")),
    )
}

/// Print the table and the bands.
pub fn print_matrix() {
    let env = environment();
    println!(
        "| driver / log | K_sen (err) | TD_min 1/s (err) | T_p s | rate °/s | mean abs err ° | STD ° | norm. mean | norm. STD | corr. |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut verdicts = Vec::new();
    for (i, preset) in DRIVERS.into_iter().enumerate() {
        let truth = preset.parameters();
        let result = run(&env, &truth);
        let name = preset.name();
        let clean = fit(&env, log_of(&result, 0.0, 0));
        println!("{}", row(&format!("{name} noise-free"), &clean, &truth));
        let (mut ks, mut tds, mut tps) = (Vec::new(), Vec::new(), Vec::new());
        let mut stats = Vec::new();
        for seed in SEEDS {
            let f = fit(&env, log_of(&result, 0.3, 100 * (i as u64 + 1) + seed));
            println!("{}", row(&format!("{name} 0.3° seed {seed}"), &f, &truth));
            let (k, td, tp) = errors(&f, &truth);
            ks.push(k);
            tds.push(td);
            tps.push(tp.unwrap_or(f64::NAN));
            stats.push(f.result.closed_loop.unwrap_or(f.result.open_loop));
        }
        let n = stats.len() as f64;
        let mean = |g: &dyn Fn(&tdsteer::model::fitting::FitStatistics) -> f64| {
            stats.iter().map(g).sum::<f64>() / n
        };
        let (pm, ps, pnm, pns, pc) = PAPER_TABLE_3[i];
        println!(
            "| {name} 0.3°, mean of 5 seeds | | | | | {:.2} | {:.2} | {:.1}% | {:.1}% | {:.4} |",
            mean(&|s| s.mean_abs_error_deg),
            mean(&|s| s.std_error_deg),
            100.0 * mean(&|s| s.normalized_mean_abs_error.unwrap_or(f64::NAN)),
            100.0 * mean(&|s| s.normalized_std_error.unwrap_or(f64::NAN)),
            mean(&|s| s.correlation.unwrap_or(f64::NAN)),
        );
        println!(
            "| {name}, paper's Table 3 (a human) | | | | | {pm:.2} | {ps:.2} | {:.1}% | {:.1}% | {pc:.3} |",
            100.0 * pnm,
            100.0 * pns
        );
        let worst = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let (rk, rtd, rtp) = (rms(&ks), rms(&tds), rms(&tps));
        let ok =
            rk <= 0.10 && worst(&ks) <= 0.15 && rtd <= 0.05 && worst(&tds) <= 0.1 && rtp <= 0.15;
        verdicts.push(format!(
            "{name}: K_sen RMS {:.2}% (worst {:.2}%), TD_min RMS {:.4} (worst {:.4}) 1/s, T_p RMS \
             {:.3} s (worst {:.3}) over {} seeds: {}",
            100.0 * rk,
            100.0 * worst(&ks),
            rtd,
            worst(&tds),
            rtp,
            worst(&tps),
            SEEDS.len(),
            if ok {
                "within the bands"
            } else {
                "MISSES a band"
            }
        ));
    }
    println!();
    for v in verdicts {
        println!("{v}");
    }
}

#[allow(dead_code)]
fn main() {
    print_matrix();
}
