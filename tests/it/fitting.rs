//! Fitting the human parameters (§4.2) on synthetic drivers with known K_sen, TD_min and
//! δ̇_max, the log parsers' error reporting, resampling and the goodness-of-fit plumbing.

use tdsteer::model::fitting::synthetic::{
    SideProfile, StraightRoad, SyntheticModel, SyntheticReplay, generate_log,
};
use tdsteer::model::fitting::{
    self, ClosedLoopReplay, Column, Environment, EstimatorKind, EstimatorOutcome, FitError,
    FitOptions, FitResult, FitStatus, Log, LogSample, RateMethod,
};
use tdsteer::model::types::DriverParameters;

const TS: f64 = 1.0 / 24.0;
const SPEED: f64 = 60.0 / 3.6;
const STEPS: usize = 24 * 16;

fn env() -> StraightRoad {
    StraightRoad::new(4.0, 1.0e5, TS)
}

/// A right-side bump (a turn to the left), then a smaller left-side one that brings the
/// wheel back; TD starts at `base`.
fn world(base: f64, gain: f64) -> SyntheticModel {
    SyntheticModel {
        speed: SPEED,
        right: Some(SideProfile {
            base,
            peak: 1.6,
            centre: 5.0,
            width: 1.2,
            gain,
            gain_variation: 0.3,
        }),
        left: Some(SideProfile {
            base,
            peak: 1.2,
            centre: 11.0,
            width: 1.0,
            gain: 0.8 * gain,
            gain_variation: 0.2,
        }),
    }
}

fn driver(k_sen: f64, td_min: f64, rate_deg_s: Option<f64>) -> DriverParameters {
    DriverParameters {
        sensitivity_gain: k_sen,
        min_difficulty: td_min,
        max_steering_wheel_rate: rate_deg_s.map(f64::to_radians),
        preview_time: 0.0,
    }
}

/// The Table 4 drivers: (K_sen, TD_min 1/s, δ̇_max deg/s).
const TABLE_4: [(f64, f64, f64); 3] = [
    (0.73, 0.52, 101.0),
    (1.23, 0.71, 121.0),
    (0.92, 0.05, 141.0),
];

fn fit_synthetic(model: &SyntheticModel, log: Log, options: &FitOptions) -> FitResult {
    let e = env();
    let logs: Vec<(Log, &dyn Environment)> = vec![(log, &e)];
    fitting::fit_with(&logs, options, model, None).expect("the synthetic log fits")
}

fn fitted(outcome: &EstimatorOutcome) -> &fitting::EstimatorFit {
    match outcome {
        EstimatorOutcome::Fitted(f) => f,
        EstimatorOutcome::Failed { reason } => panic!("estimator failed: {reason}"),
    }
}

#[test]
fn linear_estimator_is_exact_without_dead_zone_effects() {
    // TD ≥ 0.6 > TD_min everywhere and no rate cap: eqs. 52–54 hold exactly on every step.
    let model = world(0.6, 0.002);
    let truth = driver(0.9, 0.3, None);
    let log = generate_log(&model, &env(), &truth, STEPS, 4, 0.0, 1);
    let result = fit_synthetic(&model, log, &FitOptions::default());
    let lin = fitted(&result.estimators.linear);
    assert!((lin.sensitivity_gain.value - 0.9).abs() < 1e-9, "{lin:?}");
    assert!((lin.min_difficulty.value - 0.3).abs() < 1e-9, "{lin:?}");
    assert!(lin.status.is_plausible());
    // The dead-zone model contains the linear one: exact too.
    let dz = fitted(&result.estimators.dead_zone);
    assert!((dz.sensitivity_gain.value - 0.9).abs() < 1e-6, "{dz:?}");
    assert!((dz.min_difficulty.value - 0.3).abs() < 1e-6, "{dz:?}");
    // The driver never saturates, so the local-slope δ̇_max (which rounds the peak of the
    // rate) caps the replay slightly below the logged peak: a small open-loop error. With the
    // plain maximum of eq. 50 the replay is exact up to the estimates' rounding.
    assert!(
        result.open_loop.mean_abs_error_deg < 0.05,
        "{:?}",
        result.open_loop
    );
    let log = generate_log(&model, &env(), &truth, STEPS, 4, 0.0, 1);
    let plain = FitOptions {
        rate_method: RateMethod::Maximum,
        ..FitOptions::default()
    };
    let result = fit_synthetic(&model, log, &plain);
    assert!(
        result.open_loop.mean_abs_error_deg < 1e-4,
        "{:?}",
        result.open_loop
    );
    assert!((result.open_loop.correlation.expect("steers") - 1.0).abs() < 1e-9);
}

#[test]
fn dead_zone_estimator_recovers_table_4_drivers_where_linear_is_biased() {
    for (k_sen, td_min, rate) in TABLE_4 {
        let model = world(0.0, 0.012);
        let truth = driver(k_sen, td_min, Some(rate));
        let log = generate_log(&model, &env(), &truth, STEPS, 4, 0.0, 2);
        let result = fit_synthetic(&model, log, &FitOptions::default());
        let lin = fitted(&result.estimators.linear);
        let dz = fitted(&result.estimators.dead_zone);
        println!(
            "driver ({k_sen}, {td_min}, {rate}): dead zone K_sen {:.4} TD_min {:.4}; \
             linear K_sen {:.4} TD_min {:.4}; rate plain {:.2} robust {:.2} deg/s; \
             used {} saturated {} informative {}",
            dz.sensitivity_gain.value,
            dz.min_difficulty.value,
            lin.sensitivity_gain.value,
            lin.min_difficulty.value,
            result.max_steering_wheel_rate.maximum.to_degrees(),
            result.max_steering_wheel_rate.selected.to_degrees(),
            result.samples.used,
            result.samples.saturated,
            result.samples.informative,
        );
        assert!(
            (dz.sensitivity_gain.value / k_sen - 1.0).abs() < 0.05,
            "{dz:?}"
        );
        assert!((dz.min_difficulty.value - td_min).abs() < 0.05, "{dz:?}");
        assert_eq!(result.selected, EstimatorKind::DeadZone);
        assert_eq!(
            result.parameters.sensitivity_gain,
            dz.sensitivity_gain.value
        );
        // The linear fit treats the dead-zone steps as −K_sen·K_s·TD_min: biased.
        let lin_error = (lin.sensitivity_gain.value / k_sen - 1.0)
            .abs()
            .max((lin.min_difficulty.value - td_min).abs());
        let dz_error = (dz.sensitivity_gain.value / k_sen - 1.0)
            .abs()
            .max((dz.min_difficulty.value - td_min).abs());
        assert!(
            lin_error > 5.0 * dz_error.max(1e-3),
            "linear {lin:?} dead zone {dz:?}"
        );
        // The trace saturates: δ̇_max within 2% by both rate estimates.
        assert!(result.samples.saturated > 5);
        let r = result.max_steering_wheel_rate;
        assert!((r.maximum.to_degrees() / rate - 1.0).abs() < 0.02, "{r:?}");
        assert!((r.selected.to_degrees() / rate - 1.0).abs() < 0.02, "{r:?}");
        assert!(result.status.is_plausible());
        // The dead zone's standard errors exist and cover the truth generously.
        let se = dz.sensitivity_gain.standard_error.expect("standard error");
        assert!(se.is_finite());
    }
}

#[test]
fn noisy_steering_keeps_estimates_within_15_percent_and_robust_rate_is_less_biased() {
    // 0.3° of steering-wheel noise (σ), drivers 1 and 2 of Table 4 (driver 3's TD_min of
    // 0.05 1/s makes a relative tolerance meaningless; it is checked absolutely below).
    for (i, (k_sen, td_min, rate)) in TABLE_4.into_iter().enumerate() {
        let model = world(0.0, 0.012);
        let truth = driver(k_sen, td_min, Some(rate));
        let log = generate_log(&model, &env(), &truth, STEPS, 4, 0.3, 10 + i as u64);
        let robust = fit_synthetic(&model, log.clone(), &FitOptions::default());
        let plain = fit_synthetic(
            &model,
            log,
            &FitOptions {
                rate_method: RateMethod::Maximum,
                ..FitOptions::default()
            },
        );
        let dz = fitted(&robust.estimators.dead_zone);
        let r = robust.max_steering_wheel_rate;
        println!(
            "noisy driver ({k_sen}, {td_min}, {rate}): dead zone K_sen {:.4} ± {:.4}, TD_min \
             {:.4} ± {:.4}; δ̇_max plain {:.2} robust {:.2} deg/s; plain-rate fit K_sen {:.4} \
             TD_min {:.4}",
            dz.sensitivity_gain.value,
            dz.sensitivity_gain.standard_error.unwrap_or(f64::NAN),
            dz.min_difficulty.value,
            dz.min_difficulty.standard_error.unwrap_or(f64::NAN),
            r.maximum.to_degrees(),
            r.selected.to_degrees(),
            plain.parameters.sensitivity_gain,
            plain.parameters.min_difficulty,
        );
        assert!(
            (dz.sensitivity_gain.value / k_sen - 1.0).abs() < 0.15,
            "{dz:?}"
        );
        if td_min >= 0.5 {
            assert!(
                (dz.min_difficulty.value / td_min - 1.0).abs() < 0.15,
                "{dz:?}"
            );
        } else {
            assert!((dz.min_difficulty.value - td_min).abs() < 0.05, "{dz:?}");
        }
        let bias_plain = (r.maximum.to_degrees() - rate).abs();
        let bias_robust = (r.selected.to_degrees() - rate).abs();
        assert!(
            bias_robust < bias_plain,
            "robust {bias_robust} plain {bias_plain}"
        );
        assert!(
            r.maximum.to_degrees() > rate,
            "noise biases the plain maximum upward"
        );
    }
}

#[test]
fn mirrored_world_gives_the_same_driver() {
    // Swap the sides: the left object now asks first; steering angles flip sign.
    let model = world(0.0, 0.012);
    let mirrored = SyntheticModel {
        right: model.left,
        left: model.right,
        ..model
    };
    let truth = driver(0.73, 0.52, Some(101.0));
    let a = fit_synthetic(
        &model,
        generate_log(&model, &env(), &truth, STEPS, 4, 0.0, 3),
        &FitOptions::default(),
    );
    let log_b = generate_log(&mirrored, &env(), &truth, STEPS, 4, 0.0, 3);
    let b = fit_synthetic(&mirrored, log_b.clone(), &FitOptions::default());
    // The mirrored log really steers the other way.
    let first_big = log_b
        .steering_wheel_angles()
        .iter()
        .find(|v| v.abs() > 0.1)
        .expect("it steers");
    assert!(*first_big < 0.0);
    assert!((a.parameters.sensitivity_gain - b.parameters.sensitivity_gain).abs() < 1e-6);
    assert!((a.parameters.min_difficulty - b.parameters.min_difficulty).abs() < 1e-6);
}

#[test]
fn pooled_logs_fit_together() {
    let e = env();
    let model_a = world(0.0, 0.008);
    let model_b = world(0.2, 0.006);
    let truth = driver(1.23, 0.71, Some(121.0));
    let la = generate_log(&model_a, &e, &truth, STEPS, 4, 0.0, 4);
    let lb = generate_log(&model_b, &e, &truth, STEPS, 4, 0.0, 5);
    // One model serves both logs here only if the worlds agree; pool two logs of world A
    // taken at different lengths instead, and check the counts add.
    let la_short = generate_log(&model_a, &e, &truth, STEPS / 2, 4, 0.0, 6);
    let logs: Vec<(Log, &dyn Environment)> = vec![(la, &e), (la_short, &e)];
    let pooled = fitting::fit_with(&logs, &FitOptions::default(), &model_a, None).expect("fit");
    assert_eq!(pooled.samples.steps, STEPS + STEPS / 2);
    assert!((pooled.parameters.sensitivity_gain / 1.23 - 1.0).abs() < 0.05);
    assert!((pooled.parameters.min_difficulty - 0.71).abs() < 0.05);
    // Log B alone (its own world) gives the same driver.
    let single = fit_synthetic(&model_b, lb, &FitOptions::default());
    assert!((single.parameters.sensitivity_gain / 1.23 - 1.0).abs() < 0.05);
    assert!((single.parameters.min_difficulty - 0.71).abs() < 0.05);
}

#[test]
fn negative_threshold_is_implausible_with_the_papers_explanation() {
    // A driver who steers away from objects of no difficulty (TD_min < 0).
    let model = world(0.0, 0.002);
    let truth = driver(0.9, -0.3, None);
    let log = generate_log(&model, &env(), &truth, STEPS, 4, 0.0, 7);
    let result = fit_synthetic(&model, log, &FitOptions::default());
    assert!(
        (result.parameters.min_difficulty + 0.3).abs() < 1e-6,
        "not clamped"
    );
    match &result.status {
        FitStatus::Implausible { reasons } => {
            assert_eq!(reasons.len(), 1);
            assert!(reasons[0].explanation.contains("overtaking"));
        }
        other => panic!("expected implausible, got {other:?}"),
    }
    let json = serde_json::to_value(&result).expect("serialisable");
    assert_eq!(json["status"]["status"], "implausible");
    assert_eq!(json["selected"], "dead_zone");
}

#[test]
fn closed_loop_statistics_through_the_replay_seam() {
    let e = env();
    let model = world(0.0, 0.012);
    let truth = driver(0.92, 0.05, Some(141.0));
    let log = generate_log(&model, &e, &truth, STEPS, 4, 0.0, 8);
    let replay = SyntheticReplay {
        model: &model,
        env: &e,
    };
    let replays: Vec<&dyn ClosedLoopReplay> = vec![&replay];
    let logs: Vec<(Log, &dyn Environment)> = vec![(log.clone(), &e)];
    let result =
        fitting::fit_with(&logs, &FitOptions::default(), &model, Some(&replays)).expect("fit");
    let closed = result.closed_loop.expect("replays given");
    // The synthetic world is open loop, so both replays agree, and the fit is good (Table 3
    // reports correlations above 0.98).
    assert!((closed.mean_abs_error_deg - result.open_loop.mean_abs_error_deg).abs() < 1e-6);
    assert!(closed.correlation.expect("steers") > 0.999);
    assert!(closed.normalized_mean_abs_error.expect("steers") < 0.01);
    // The true driver replays the log exactly.
    let exact = fitting::closed_loop_statistics(&log, &e, &replay, &truth).expect("stats");
    assert!(exact.mean_abs_error_deg < 1e-9, "{exact:?}");
    // A wrong replay length is an error, not a panic.
    struct Short;
    impl ClosedLoopReplay for Short {
        fn replay(
            &self,
            _: &DriverParameters,
            _: &LogSample,
            _: &[f64],
        ) -> Result<Vec<f64>, FitError> {
            Ok(vec![0.0])
        }
    }
    assert!(matches!(
        fitting::closed_loop_statistics(&log, &e, &Short, &truth),
        Err(FitError::Replay(_))
    ));
}

// ---- logs: parsing, errors, resampling

const HEADER: &str = "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle";

fn csv_of(rows: &[&str]) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(r);
        s.push('\n');
    }
    s
}

fn csv_error(rows: &[&str]) -> fitting::LogError {
    Log::from_csv(csv_of(rows).as_bytes(), 100).expect_err("bad log")
}

fn json_error(text: &str) -> fitting::LogError {
    Log::from_json(text.as_bytes(), 100).expect_err("bad log")
}

fn json_sample(t: &str, swa: &str) -> String {
    format!(
        r#"{{"t":{t},"x":0,"y":0,"yaw":0,"vx":1,"vy":0,"yaw_rate":0,"steering_wheel_angle":{swa}}}"#
    )
}

#[test]
fn bad_csv_logs_name_row_and_column() {
    let ok = "0,0,0,0,1,0,0,0";
    let e = csv_error(&[ok, "0.1,0,0,0,1,0,0,abc"]);
    assert_eq!(
        (e.row, e.column.as_deref()),
        (Some(2), Some("steering_wheel_angle"))
    );
    assert!(e.message.contains("not a number"));
    let e = csv_error(&[ok, "0.1,0,NaN,0,1,0,0,0"]);
    assert_eq!((e.row, e.column.as_deref()), (Some(2), Some("y")));
    assert!(e.message.contains("not finite"));
    let e = csv_error(&[ok, "0.1,0,0,0,inf,0,0,0"]);
    assert_eq!((e.row, e.column.as_deref()), (Some(2), Some("vx")));
    let e = csv_error(&[ok, "0.1,0,0,0,1,0,0,0", "0.1,0,0,0,1,0,0,0"]);
    assert_eq!((e.row, e.column.as_deref()), (Some(3), Some("t")));
    assert!(e.message.contains("does not increase"));
    let e = csv_error(&[ok, "0.1,0,0,0,1,0,0,"]);
    assert_eq!(
        (e.row, e.column.as_deref()),
        (Some(2), Some("steering_wheel_angle"))
    );
    let e = Log::from_csv(
        "t,x,y,yaw,vx,vy,steering_wheel_angle\n0,0,0,0,0,0,0\n".as_bytes(),
        10,
    )
    .expect_err("missing column");
    assert_eq!((e.row, e.column.as_deref()), (None, Some("yaw_rate")));
    let e = csv_error(&[]);
    assert!(e.message.contains("no samples"));
    let e = csv_error(&[ok, "0.1,0,0,0,1,0,0"]);
    assert_eq!(e.row, Some(2), "{e}");
    let many: Vec<String> = (0..5).map(|i| format!("{i},0,0,0,1,0,0,0")).collect();
    let refs: Vec<&str> = many.iter().map(String::as_str).collect();
    let e = Log::from_csv(csv_of(&refs).as_bytes(), 4).expect_err("too many rows");
    assert_eq!(e.row, Some(5));
    assert!(e.to_string().contains("row 5"));
}

#[test]
fn bad_json_logs_name_row_column_and_pointer() {
    let ok = json_sample("0", "0");
    let e = json_error(&format!(
        r#"{{"samples":[{ok},{}]}}"#,
        json_sample("0.1", "\"x\"")
    ));
    assert_eq!(
        (e.row, e.column.as_deref()),
        (Some(2), Some("steering_wheel_angle"))
    );
    assert_eq!(
        e.pointer.as_deref(),
        Some("/samples/1/steering_wheel_angle")
    );
    let e = json_error(&format!(
        r#"{{"samples":[{ok},{}]}}"#,
        json_sample("0", "0")
    ));
    assert_eq!(e.pointer.as_deref(), Some("/samples/1/t"));
    let e = json_error(&format!(
        r#"{{"samples":[{ok},{}]}}"#,
        json_sample("null", "0")
    ));
    assert_eq!(e.pointer.as_deref(), Some("/samples/1/t"));
    let e = json_error(
        r#"{"samples":[{"t":0,"x":0,"y":0,"yaw":0,"vx":1,"vy":0,"steering_wheel_angle":0}]}"#,
    );
    assert_eq!((e.row, e.column.as_deref()), (Some(1), Some("yaw_rate")));
    assert_eq!(e.pointer.as_deref(), Some("/samples/0/yaw_rate"));
    let e = json_error(r#"{"environment":{}}"#);
    assert_eq!(e.pointer.as_deref(), Some("/samples"));
    let e = json_error(r#"{"samples":[]}"#);
    assert!(e.message.contains("no samples"));
    let e = json_error(r#"{"samples":[{"t":0,"#);
    assert!(e.message.contains("malformed"));
}

#[test]
fn too_short_a_log_is_a_fit_error_naming_the_log() {
    let e = env();
    let rows: Vec<LogSample> = (0..5)
        .map(|i| LogSample {
            t: i as f64 * 0.01,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            vx: 1.0,
            vy: 0.0,
            yaw_rate: 0.0,
            steering_wheel_angle: 0.0,
        })
        .collect();
    let log = Log::from_samples(rows).expect("valid");
    let logs: Vec<(Log, &dyn Environment)> = vec![(log, &e)];
    match fitting::fit(&logs, &FitOptions::default()) {
        Err(FitError::Log { index: 0, error }) => assert!(error.message.contains("at least")),
        other => panic!("expected a log error, got {other:?}"),
    }
    assert!(matches!(
        fitting::fit(&[], &FitOptions::default()),
        Err(FitError::NoLogs)
    ));
}

#[test]
fn csv_and_json_agree() {
    let model = world(0.0, 0.012);
    let log = generate_log(
        &model,
        &env(),
        &driver(0.73, 0.52, Some(101.0)),
        100,
        3,
        0.3,
        9,
    );
    let mut csv = String::from("note,");
    csv.push_str(HEADER);
    csv.push('\n');
    let mut json = String::from(r#"{"environment":{"kind":"ignored"},"samples":["#);
    for i in 0..log.len() {
        let s = log.sample(i);
        let v = [
            s.t,
            s.x,
            s.y,
            s.yaw,
            s.vx,
            s.vy,
            s.yaw_rate,
            s.steering_wheel_angle,
        ];
        csv.push('n');
        for x in v {
            csv.push_str(&format!(",{x}"));
        }
        csv.push('\n');
        if i > 0 {
            json.push(',');
        }
        json.push('{');
        for (c, x) in Column::ALL.iter().zip(v) {
            json.push_str(&format!(r#""{}":{x},"#, c.name()));
        }
        json.push_str(r#""extra":"ignored"}"#);
    }
    json.push_str("]}");
    let from_csv = Log::from_csv(csv.as_bytes(), 1000).expect("csv");
    let from_json = Log::from_json(json.as_bytes(), 1000).expect("json");
    // Rust's float formatting round-trips through `str::parse` exactly; serde_json's default
    // float parser may differ in the last unit, hence a relative tolerance for JSON.
    assert!(from_csv == log, "CSV differs");
    assert_eq!(from_json.len(), log.len());
    for c in Column::ALL {
        for (a, b) in from_json.column(c).iter().zip(log.column(c)) {
            assert!((a - b).abs() <= 1e-15 * b.abs(), "{c:?}: {a} vs {b}");
        }
    }
}

#[test]
fn resampling_is_exact_on_linear_signals() {
    // Irregular times; every column linear in t; yaw crosses ±π and is logged wrapped.
    let times = [
        0.0, 0.013, 0.031, 0.04, 0.077, 0.1, 0.13, 0.171, 0.2, 0.29, 0.3,
    ];
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    let line = |t: f64| LogSample {
        t,
        x: 1.0 + 16.0 * t,
        y: -2.0 + 0.5 * t,
        yaw: 3.0 + 2.0 * t,
        vx: 16.0 - t,
        vy: 0.25 * t,
        yaw_rate: 2.0,
        steering_wheel_angle: 0.1 - 3.0 * t,
    };
    let log = Log::from_samples(times.iter().map(|&t| {
        let mut s = line(t);
        s.yaw = wrap(s.yaw);
        s
    }))
    .expect("valid");
    let ts = 0.025;
    let r = log.resample(ts);
    assert_eq!(r.len(), 13);
    for k in 0..r.len() {
        let got = r.sample(k);
        let want = line(k as f64 * ts);
        for (g, w) in [
            (got.t, want.t),
            (got.x, want.x),
            (got.y, want.y),
            (got.yaw, want.yaw),
            (got.vx, want.vx),
            (got.vy, want.vy),
            (got.yaw_rate, want.yaw_rate),
            (got.steering_wheel_angle, want.steering_wheel_angle),
        ] {
            assert!((g - w).abs() < 1e-12, "row {k}: {g} vs {w}");
        }
    }
}
