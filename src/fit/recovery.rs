//! The recovery cases of issue 13: five drivers, each on its turn, each logged four ways as
//! a user's simulator or test car would log it, fitted back. `tests/fitting_logs.rs` runs a
//! subset; `benches/fit_recovery.rs` the whole matrix with five noise seeds, whose figures
//! docs/fidelity.md records.

use serde_json::{Value, json};

use crate::model::fitting::{FitError, FitOptions, SteeringTiming, TimingChoice};
use crate::model::scenario::export::{LogExport, export_log};
use crate::model::scenario::replay::{ScenarioEnvironment, ScenarioFit, fit_scenario_logs_with};
use crate::model::scenario::{ScenarioSpec, Trace, simulate};
use crate::model::types::DriverParameters;

/// One driver on one road.
#[derive(Debug, Clone)]
pub struct Case {
    /// A short name.
    pub name: &'static str,
    /// The logged driver (the truth).
    pub driver: DriverParameters,
    /// The environment spec (without a driver).
    pub environment: Value,
}

fn driver(k_sen: f64, td_min: f64, rate_deg_s: f64) -> DriverParameters {
    DriverParameters {
        sensitivity_gain: k_sen,
        min_difficulty: td_min,
        max_steering_wheel_rate: Some(rate_deg_s.to_radians()),
        // The paper's §2 driver, no preview: the two drivers outside Table 4.
        preview_time: 0.0,
    }
}

/// The five cases: Table 4's drivers 1–3 as the presets (their parameters and the declared
/// preview, 1.25 s) on the built-in 90° turn at 60 km/h, the paper's speed; a driver
/// (K_sen 1.05, TD_min 0.25 1/s, 110°/s, no preview) on the built-in turn at 50 km/h; and a
/// driver (0.85, 0.15 1/s, 250°/s, no preview) on a turn of inner radius 15 m (road 8 m
/// wide, as the built-in's) at 35 km/h.
pub fn cases() -> Vec<Case> {
    use crate::model::types::DriverPreset;
    let turn_50 = json!({"builtin": "ninety_degree_turn", "speed_kmh": 50.0});
    let turn_60 = json!({"builtin": "ninety_degree_turn", "speed_kmh": 60.0});
    vec![
        Case {
            name: "table4_driver1",
            driver: DriverPreset::Table4Driver1.parameters(),
            environment: turn_60.clone(),
        },
        Case {
            name: "table4_driver2",
            driver: DriverPreset::Table4Driver2.parameters(),
            environment: turn_60.clone(),
        },
        Case {
            name: "table4_driver3",
            driver: DriverPreset::Table4Driver3.parameters(),
            environment: turn_60,
        },
        Case {
            name: "k1.05_td0.25_110",
            driver: driver(1.05, 0.25, 110.0),
            environment: turn_50,
        },
        Case {
            name: "k0.85_td0.15_250_r15",
            driver: driver(0.85, 0.15, 250.0),
            environment: json!({"builtin": "ninety_degree_turn", "speed_kmh": 35.0,
                                "inner_radius": 15.0, "outer_radius": 23.0}),
        },
    ]
}

/// The four logs of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// At the driver's rate, the command made at each row's time, with `ax`, `ay`,
    /// `yaw_acceleration`.
    Complete,
    /// As `Complete` without the acceleration columns.
    NoAccelerations,
    /// As `Complete` with the angle in effect at each row's time (a sensor's).
    Measured,
    /// 100 Hz, the measured angle, no acceleration columns, 0.3° of noise on the angle and
    /// 10% jitter on the clock, with a seed.
    Noisy100Hz(u64),
}

impl Variant {
    /// A short name.
    pub fn name(self) -> String {
        match self {
            Variant::Complete => "complete".to_owned(),
            Variant::NoAccelerations => "no accelerations".to_owned(),
            Variant::Measured => "measured angle".to_owned(),
            Variant::Noisy100Hz(seed) => format!("100 Hz noisy seed {seed}"),
        }
    }

    /// How the log is written, for a driver at sample time `ts`.
    pub fn export(self, ts: f64) -> LogExport {
        let base = LogExport::at(1.0 / ts);
        match self {
            Variant::Complete => base,
            Variant::NoAccelerations => LogExport {
                accelerations: false,
                ..base
            },
            Variant::Measured => LogExport {
                timing: SteeringTiming::Measured,
                ..base
            },
            Variant::Noisy100Hz(seed) => LogExport {
                rate_hz: 100.0,
                timing: SteeringTiming::Measured,
                accelerations: false,
                noise_deg: 0.3,
                jitter: 0.1,
                seed,
            },
        }
    }
}

/// Steps of the simulation's trace per driver step (the logs are interpolated from it).
pub const TRACE_ROWS_PER_STEP: f64 = 10.0;

/// The case's environment.
pub fn environment(case: &Case) -> ScenarioEnvironment {
    let spec = ScenarioSpec::from_value(case.environment.clone())
        .and_then(|s| s.resolve())
        .expect("the cases' specs are valid");
    ScenarioEnvironment::new(spec).expect("the plant builds")
}

/// The case's run with a trace ten times finer than the driver's steps.
pub fn simulate_case(case: &Case) -> Trace {
    let env = environment(case);
    let mut s = env.scenario().clone();
    s.driver = case.driver;
    s.trace_step = Some(s.sample_time / TRACE_ROWS_PER_STEP);
    simulate(&s).expect("the case runs").trace
}

/// Fit one log of a case under `timing` (without the closed-loop replay).
pub fn fit_variant(
    env: &ScenarioEnvironment,
    trace: &Trace,
    variant: Variant,
    timing: TimingChoice,
) -> Result<ScenarioFit, FitError> {
    let log = export_log(trace, &variant.export(env.scenario().sample_time))
        .expect("an exported trace is a valid log");
    let options = FitOptions {
        steering_timing: timing,
        ..FitOptions::default()
    };
    fit_scenario_logs_with(vec![(log, env)], &options, false)
}

/// Errors of a fit against the truth: (K_sen relative, TD_min absolute 1/s, rate relative;
/// the rate `None` when the fit found no cap).
pub fn errors(fit: &DriverParameters, truth: &DriverParameters) -> (f64, f64, Option<f64>) {
    (
        fit.sensitivity_gain / truth.sensitivity_gain - 1.0,
        fit.min_difficulty - truth.min_difficulty,
        fit.max_steering_wheel_rate
            .zip(truth.max_steering_wheel_rate)
            .map(|(a, b)| a / b - 1.0),
    )
}
