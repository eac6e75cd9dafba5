//! Issue 13: logs as a user's simulator or test car writes them, fitted back to their
//! driver. Each case is simulated once with a fine trace and written out as a log the way
//! the issue lists (`tdsteer::fit::recovery`): complete at the driver's rate; without the
//! acceleration columns (the fit differentiates the velocities); with the measured angle;
//! at 100 Hz with the measured angle, no accelerations, 0.3° of noise and 10% clock jitter.
//! A representative subset runs here; `cargo bench --bench fit_recovery` runs every case
//! and five seeds (docs/fidelity.md).

use std::sync::OnceLock;

use tdsteer::fit::recovery::{self, Case, Variant};
use tdsteer::model::fitting::{AccelerationSource, SteeringTiming, TimingChoice};
use tdsteer::model::scenario::Trace;
use tdsteer::model::scenario::replay::ScenarioFit;
use tdsteer::model::types::DriverParameters;

/// The bands for noise-free logs.
const K_SEN_BAND: f64 = 0.02;
const K_SEN_BAND_COMPLETE: f64 = 0.005;
const TD_MIN_BAND: f64 = 0.02;
const RATE_BAND: f64 = 0.05;

fn case(i: usize) -> &'static (Case, Trace) {
    static CASES: OnceLock<Vec<OnceLock<(Case, Trace)>>> = OnceLock::new();
    let all = CASES.get_or_init(|| (0..5).map(|_| OnceLock::new()).collect());
    all[i].get_or_init(|| {
        let c = recovery::cases().swap_remove(i);
        let trace = recovery::simulate_case(&c);
        (c, trace)
    })
}

fn fit(i: usize, variant: Variant, timing: TimingChoice) -> ScenarioFit {
    let (c, trace) = case(i);
    let env = recovery::environment(c);
    recovery::fit_variant(&env, trace, variant, timing).expect("the log fits")
}

fn assert_recovered(label: &str, fit: &DriverParameters, truth: &DriverParameters, k_band: f64) {
    let (k, td, rate) = recovery::errors(fit, truth);
    assert!(k.abs() <= k_band, "{label}: K_sen {fit:?} vs {truth:?}");
    assert!(
        td.abs() <= TD_MIN_BAND,
        "{label}: TD_min {fit:?} vs {truth:?}"
    );
    let rate = rate.unwrap_or_else(|| panic!("{label}: no cap found, truth {truth:?}"));
    assert!(
        rate.abs() <= RATE_BAND,
        "{label}: rate {fit:?} vs {truth:?}"
    );
}

#[test]
fn complete_logs_fit_within_half_a_percent() {
    for i in [0, 4] {
        let f = fit(i, Variant::Complete, TimingChoice::Auto);
        let truth = case(i).0.driver;
        assert_recovered(
            case(i).0.name,
            &f.result.parameters,
            &truth,
            K_SEN_BAND_COMPLETE,
        );
        assert_eq!(f.timing, SteeringTiming::Commanded, "{}", case(i).0.name);
        assert_eq!(f.preparation[0].accelerations, AccelerationSource::Logged);
    }
}

#[test]
fn logs_without_accelerations_fit_on_differentiated_velocities() {
    // The driver (1.05, 0.25 1/s, 110°/s) at 50 km/h; at the driver's 24 Hz without the
    // acceleration columns the Table 4 drivers at 60 km/h and (0.85, 0.15, 250°/s) on the
    // 15 m turn miss the band (docs/fidelity.md: the differentiated yaw acceleration is
    // 21–42% off the plant's at 24 Hz).
    let i = 3;
    let f = fit(i, Variant::NoAccelerations, TimingChoice::Auto);
    assert_eq!(
        f.preparation[0].accelerations,
        AccelerationSource::Differentiated
    );
    assert_recovered(
        case(i).0.name,
        &f.result.parameters,
        &case(i).0.driver,
        K_SEN_BAND,
    );
}

#[test]
fn measured_angles_are_recognised_and_fit() {
    for i in [2, 4] {
        let f = fit(i, Variant::Measured, TimingChoice::Auto);
        assert_eq!(f.timing, SteeringTiming::Measured, "{}", case(i).0.name);
        assert_eq!(f.trials.len(), 2, "both timings tried");
        let residual = |t: SteeringTiming| {
            f.trials
                .iter()
                .find(|x| x.timing == t)
                .and_then(|x| x.open_loop_mean_abs_error_deg)
                .expect("fitted under both")
        };
        assert!(residual(SteeringTiming::Measured) < residual(SteeringTiming::Commanded));
        assert_recovered(
            case(i).0.name,
            &f.result.parameters,
            &case(i).0.driver,
            K_SEN_BAND,
        );
        // The same log declared as measured gives the same fit.
        let declared = fit(i, Variant::Measured, TimingChoice::Measured);
        assert_eq!(declared.result.parameters, f.result.parameters);
    }
}

#[test]
fn a_noisy_100_hz_measured_log_without_accelerations_stays_within_the_seed_band() {
    // One seed of one case here (the five-seed RMS is the bench's): each seed within 15%
    // of K_sen and 0.1 1/s of TD_min.
    let i = 3;
    let f = fit(i, Variant::Noisy100Hz(1), TimingChoice::Auto);
    assert_eq!(
        f.preparation[0].accelerations,
        AccelerationSource::Differentiated
    );
    assert_eq!(f.preparation[0].half_window_rows, Some(4));
    assert!(
        f.timings_coincide,
        "rows inside every driver step read alike"
    );
    let (k, td, _) = recovery::errors(&f.result.parameters, &case(i).0.driver);
    assert!(
        k.abs() <= 0.15 && td.abs() <= 0.1,
        "{:?}",
        f.result.parameters
    );
}

#[test]
fn a_100_hz_log_of_a_previewing_driver_fits_within_the_noise_free_bands() {
    // Table 4's driver 2 with its preview at 60 km/h, logged at 100 Hz with the measured
    // angle and no noise, with and without the acceleration columns. Before the fit read the
    // accelerations at the end of the step held before each driver step (interpolating the
    // logged ones across it, differentiating over 0.04 s whatever the step), K_sen came out
    // +14% and −18%.
    use tdsteer::model::fitting::FitOptions;
    use tdsteer::model::scenario::export::{LogExport, export_log};
    use tdsteer::model::scenario::replay::fit_scenario_logs_with;
    let i = 1;
    let (c, trace) = case(i);
    let env = recovery::environment(c);
    for (accelerations, source) in [
        (true, AccelerationSource::Logged),
        (false, AccelerationSource::Differentiated),
    ] {
        let how = LogExport {
            timing: SteeringTiming::Measured,
            accelerations,
            ..LogExport::at(100.0)
        };
        let log = export_log(trace, &how).expect("an exported trace is a valid log");
        let f = fit_scenario_logs_with(vec![(log, &env)], &FitOptions::default(), false)
            .expect("the log fits");
        assert_eq!(f.preparation[0].accelerations, source);
        let label = format!("{} at 100 Hz, {source:?}", c.name);
        assert_recovered(&label, &f.result.parameters, &c.driver, K_SEN_BAND);
        let tp = f.result.parameters.preview_time;
        assert!(
            (tp - c.driver.preview_time).abs() <= 0.05,
            "{label}: T_p {tp}"
        );
    }
}

#[test]
fn noisy_100_hz_logs_of_the_previewing_drivers_stay_within_the_seed_band() {
    // Seed 1 of Table 4's drivers 2 and 3 at 60 km/h with their preview (the five-seed RMS is
    // the bench's): driver 3's collapsed to K_sen 0.016 before the accelerations were read
    // from the held step.
    for i in [1, 2] {
        let f = fit(i, Variant::Noisy100Hz(1), TimingChoice::Auto);
        let (k, td, _) = recovery::errors(&f.result.parameters, &case(i).0.driver);
        assert!(
            k.abs() <= 0.15 && td.abs() <= 0.1,
            "{}: {:?}",
            case(i).0.name,
            f.result.parameters
        );
    }
}

#[test]
fn a_preview_a_noisy_log_cannot_tell_from_none_is_fitted_as_none() {
    // (1.05, 0.25 1/s, 110°/s) drives without preview. On its noisy 100 Hz logs of seeds 4
    // and 5 the T_p profile's minimum lies at about 0.1 s, and there TD_min came out 0.31 and
    // 0.22 1/s high; the logs do not reject T_p = 0 at the 5% level, so the fit takes 0 and
    // says so. (Seed 4's zero lay outside the minimum's 1σ level, the test used before.)
    let i = 3;
    for seed in [4, 5] {
        let f = fit(i, Variant::Noisy100Hz(seed), TimingChoice::Auto);
        let preview = &f.result.preview;
        let minimum = preview
            .zero_within_interval_of
            .unwrap_or_else(|| panic!("seed {seed}: the profile's minimum above 0"));
        assert!(minimum > 0.0, "seed {seed}: {preview:?}");
        assert_eq!(preview.preview_time, Some(0.0));
        assert_eq!(f.result.parameters.preview_time, 0.0);
        let (k, td, _) = recovery::errors(&f.result.parameters, &case(i).0.driver);
        assert!(
            k.abs() <= 0.05 && td.abs() <= 0.02,
            "seed {seed}: {:?}",
            f.result.parameters
        );
    }
    // A driver with a preview keeps it: Table 4's driver 1, complete log, T_p 1.25 s.
    let f = fit(0, Variant::Complete, TimingChoice::Auto);
    assert_eq!(f.result.preview.zero_within_interval_of, None);
    assert!((f.result.parameters.preview_time - 1.25).abs() < 0.05);
}

#[path = "../../benches/fit_recovery.rs"]
#[allow(dead_code)]
mod matrix;

#[test]
#[ignore = "the full matrix, a few minutes: cargo test --release --test it fitting_logs -- --ignored --nocapture"]
fn recovery_matrix() {
    if let Ok(dir) = std::env::var("TDSTEER_WRITE_EXAMPLE") {
        matrix::write_example(&dir);
        return;
    }
    if std::env::var("TDSTEER_VEHICLE_PAIR").is_ok() {
        matrix::vehicle_pair();
        return;
    }
    matrix::print_matrix(std::env::var("TDSTEER_CASE").ok());
}

/// examples/fit/ (the README's example) fits back to its driver through the pipeline the
/// route and the CLI share.
#[test]
fn the_example_log_fits_back_to_its_driver() {
    use tdsteer::fit;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/fit");
    let env = std::fs::read_to_string(format!("{dir}/environment.json")).expect("the example");
    let file = std::fs::File::open(format!("{dir}/log.csv")).expect("the example");
    let log = tdsteer::model::fitting::Log::from_csv(std::io::BufReader::new(file), 2_000_000);
    let logs = fit::parts_log(Some(fit::parse_environment_text(&env)), Some(log)).expect("valid");
    let fitted = fit::fit_logs(logs, &Default::default()).expect("fits");
    let r = &fitted.report;
    assert_eq!(
        r.logs[0].accelerations,
        Some(fit::AccelerationSourceDto::Differentiated)
    );
    // Table 4's driver 3 without preview at 50 km/h (the example as committed).
    let truth = recovery::cases()[2].driver;
    assert_recovered("example", &r.parameters.clone().into(), &truth, K_SEN_BAND);
    assert_eq!(
        r.status,
        fit::FitStatusDto::Plausible,
        "{:?}",
        r.explanations
    );
}

/// The 24 Hz logs without accelerations, diagnosed: each case fitted under each timing
/// (the choice `auto` makes aside), and the differentiated accelerations against the
/// plant's at the driver's grid (RMS over the rows), at 24 and 100 Hz, beside the logged
/// accelerations as the fit reads them. Prints only.
#[test]
#[ignore = "diagnosis: cargo test --release --test it fitting_logs::diagnose_24hz -- --ignored --nocapture"]
fn diagnose_24hz() {
    use tdsteer::model::fitting::Log;
    use tdsteer::model::scenario::export::{LogExport, export_log};
    for i in 0..5 {
        let (c, trace) = case(i);
        let env = recovery::environment(c);
        let ts = env.scenario().sample_time;
        for timing in [
            TimingChoice::Auto,
            TimingChoice::Commanded,
            TimingChoice::Measured,
        ] {
            match recovery::fit_variant(&env, trace, Variant::NoAccelerations, timing) {
                Ok(f) => {
                    let (k, td, rate) = recovery::errors(&f.result.parameters, &c.driver);
                    println!(
                        "{} no-acc {timing:?} -> {:?}: K_sen {:+.2}% TD_min {:+.4} rate {:?} T_p {:?}",
                        c.name,
                        f.timing,
                        100.0 * k,
                        td,
                        rate.map(|r| format!("{:+.2}%", 100.0 * r)),
                        f.result.preview.preview_time
                    );
                }
                Err(e) => println!("{} {timing:?}: {e}", c.name),
            }
        }
        // The plant's accelerations at the driver's grid: the complete 24 Hz log's rows.
        let plant = export_log(trace, &LogExport::at(1.0 / ts))
            .expect("a log")
            .resample(ts);
        for rate_hz in [1.0 / ts, 100.0] {
            let with = export_log(trace, &LogExport::at(rate_hz)).expect("a log");
            let without = export_log(
                trace,
                &LogExport {
                    accelerations: false,
                    ..LogExport::at(rate_hz)
                },
            )
            .expect("a log");
            let half = tdsteer::model::scenario::replay::log_preparation(&without, true, ts)
                .half_window_rows
                .unwrap_or(2);
            // The same rows with their stamps moved by up to 5% of the log's step (values
            // kept at the nominal clock, as a logger stamping on arrival writes them).
            let step = 1.0 / rate_hz;
            let mut draws = tdsteer::model::fitting::synthetic::Gaussian::new(7);
            let stamped = Log::from_samples((0..without.len()).map(|i| {
                let u = draws.uniform();
                let mut s = without.sample(i);
                if i > 0 {
                    s.t += (2.0 * u - 1.0) * 0.05 * step;
                }
                s
            }))
            .expect("a log");
            for (label, read) in [
                (
                    "logged",
                    with.resample_for_fit(ts, SteeringTiming::Commanded, false),
                ),
                (
                    "differentiated",
                    without.resample_for_fit(ts, SteeringTiming::Commanded, true),
                ),
                (
                    "differentiated, stamps off 5%",
                    stamped.resample_for_fit(ts, SteeringTiming::Commanded, true),
                ),
            ] {
                let mut sq = [0.0f64; 3];
                let mut norm = [0.0f64; 3];
                for k in 3..read.len().min(plant.len()) {
                    let d = read.acceleration(k).expect("accelerations");
                    let a = plant.acceleration(k).expect("logged accelerations");
                    for j in 0..3 {
                        sq[j] += (d[j] - a[j]).powi(2);
                        norm[j] += a[j].powi(2);
                    }
                }
                println!(
                    "{} {rate_hz:.0} Hz {label} (window rows before {half}) vs plant, relative RMS ax {:.4} ay {:.4} yaw_acc {:.4}",
                    c.name,
                    (sq[0] / norm[0]).sqrt(),
                    (sq[1] / norm[1]).sqrt(),
                    (sq[2] / norm[2]).sqrt()
                );
            }
        }
    }
}
