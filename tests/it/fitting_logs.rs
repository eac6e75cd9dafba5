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
    for i in [1, 3] {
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
    let truth = recovery::cases()[2].driver;
    assert_recovered("example", &r.parameters.clone().into(), &truth, K_SEN_BAND);
    assert_eq!(
        r.status,
        fit::FitStatusDto::Plausible,
        "{:?}",
        r.explanations
    );
}
