//! The fit pipeline behind `POST /v1/drivers/{id}/fits` and `tdsteer fit`: parse the logs
//! and their environments (errors as JSON pointers into the request), fit them
//! ([`fit_scenario_logs`]: align, resample to T_s, estimate, replay open and closed loop)
//! and build the result body. It knows nothing of HTTP or the database: the route wraps it
//! in problem+json and storage, the CLI in files and exit codes.
//!
//! A log is `{"environment": spec, "samples": [...]}` (JSON), or an environment spec and a
//! CSV with a header naming the eight columns (others are ignored); `{"logs": [log, ...]}`
//! pools several logs of one driver.

pub mod recovery;
pub mod report;
pub mod stream;

use serde::Deserialize;
use serde_json::Value;
use serde_json::value::RawValue;

use crate::model::fitting::prepare::{CLOCK_DISAGREEMENT_WARNING, check_clock, column_consistency};
use crate::model::fitting::{
    Environment, FitError, FitOptions, FitStatus, Log, LogError, TimingChoice,
};
use crate::model::scenario::replay::{
    ScenarioEnvironment, ScenarioFit, SteeringSeries, fit_scenario_logs,
};
use crate::model::scenario::{FieldError, ScenarioError, ScenarioSpec};
use crate::model::types::DriverParameters;

pub use report::{
    AccelerationSourceDto, FitReport, FitStatisticsDto, FitStatusDto, LogSummary, ParametersDto,
    StatisticsDto, SteeringTimingDto, SteeringTimingReport, SteeringTimingRequest, TimingTrialDto,
    VehicleReport,
};

/// Most rows of one log.
pub const MAX_LOG_ROWS: usize = 2_000_000;
/// Most logs pooled in one fit.
pub const MAX_LOGS: usize = 64;

/// Why a fit request cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitInputError {
    /// The body is not JSON.
    #[error("the body is not valid JSON: {0}")]
    Syntax(String),
    /// The body is JSON (or the parts arrived) but fields are bad: each with its JSON
    /// pointer into the request (`/samples/12/t`, `/logs/1/environment/speed_kmh`).
    #[error("{} invalid field(s)", .0.len())]
    Fields(Vec<FieldError>),
}

impl FitInputError {
    fn at(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Fields(vec![FieldError::new(pointer, message)])
    }
}

/// A parsed, validated log with its environment.
#[derive(Debug)]
pub struct ParsedLog {
    /// The environment spec as posted.
    pub environment_json: String,
    /// The resolved environment.
    pub environment: ScenarioEnvironment,
    /// The samples.
    pub log: Log,
    /// JSON pointer of the log in the request (`""`, or `/logs/3`).
    pub prefix: String,
    /// Whether the samples came as JSON (errors then point at `/samples/{row}/{column}`)
    /// rather than CSV (at `/samples`, the message naming the row and column).
    pub json: bool,
}

/// Parse and resolve an environment spec; errors point into it under `prefix`.
pub fn parse_environment(
    value: Value,
    prefix: &str,
) -> Result<(String, ScenarioEnvironment), Vec<FieldError>> {
    let text = value.to_string();
    let at = |pointer: &str| format!("{prefix}/environment{pointer}");
    let fields = |e: ScenarioError| -> Vec<FieldError> {
        e.field_errors()
            .into_iter()
            .map(|f| FieldError::new(at(&f.pointer), f.message))
            .collect()
    };
    let spec = ScenarioSpec::from_value(value).map_err(fields)?;
    // The environment's own driver plays no part in a fit: any profile it names is
    // accepted as the ideal driver.
    let resolved = spec
        .resolve_with(&|_| Some(DriverParameters::ideal()))
        .map_err(fields)?;
    let env = ScenarioEnvironment::new(resolved).map_err(fields)?;
    Ok((text, env))
}

/// Parse an environment spec given as text (a multipart part, a file).
pub fn parse_environment_text(
    text: &str,
) -> Result<(String, ScenarioEnvironment), Vec<FieldError>> {
    match serde_json::from_str::<Value>(text) {
        Ok(v) => parse_environment(v, ""),
        Err(e) => Err(vec![FieldError::new(
            "/environment",
            format!("not valid JSON: {e}"),
        )]),
    }
}

/// A log error as a field error under `prefix`: at its JSON pointer when it has one, else
/// at the log's `samples`.
pub fn log_field_error(prefix: &str, e: &LogError) -> FieldError {
    match (&e.pointer, e.row, &e.column) {
        (Some(p), _, _) => FieldError::new(format!("{prefix}{p}"), e.to_string()),
        (None, Some(_), _) | (None, _, Some(_)) => {
            FieldError::new(format!("{prefix}/samples"), e.to_string())
        }
        (None, None, None) => FieldError::new(format!("{prefix}/samples"), e.message.clone()),
    }
}

#[derive(Deserialize)]
struct OneLog<'a> {
    #[serde(borrow)]
    environment: Option<&'a RawValue>,
}

#[derive(Deserialize)]
struct FitBody<'a> {
    #[serde(borrow, default)]
    logs: Option<Vec<&'a RawValue>>,
    #[serde(default)]
    options: Option<FitOptions>,
    #[serde(borrow, default)]
    steering_timing: Option<&'a RawValue>,
}

/// The accepted values of `steering_timing`.
pub(crate) const TIMINGS: &str = "`commanded`, `measured` or `auto`";

/// Parse a `steering_timing` value (a multipart field, a CLI flag): an error at
/// `/steering_timing` naming the accepted values.
pub fn parse_timing(text: &str) -> Result<TimingChoice, FitInputError> {
    match text.trim() {
        "commanded" => Ok(TimingChoice::Commanded),
        "measured" => Ok(TimingChoice::Measured),
        "auto" => Ok(TimingChoice::Auto),
        other => Err(FitInputError::at(
            "/steering_timing",
            format!("must be {TIMINGS}, got {other:?}"),
        )),
    }
}

/// Parse a JSON fit body: one log `{"environment", "samples"}` or `{"logs": [...]}`, and
/// optional `options` (the fitting's options). [`FitInputError::Syntax`] when it is not
/// JSON; fields naming the row and column (a JSON pointer such as `/samples/12/t`) when a
/// log is bad.
pub fn parse_json_logs(raw: &[u8]) -> Result<(Vec<ParsedLog>, FitOptions), FitInputError> {
    // The syntax first, then the shape.
    serde_json::from_slice::<serde::de::IgnoredAny>(raw)
        .map_err(|e| FitInputError::Syntax(e.to_string()))?;
    let body: FitBody<'_> = serde_json::from_slice(raw)
        .map_err(|e| FitInputError::at("", format!("not a log or `{{\"logs\": [...]}}`: {e}")))?;
    let mut options = body.options.unwrap_or_default();
    if let Some(raw_timing) = body.steering_timing {
        options.steering_timing = match serde_json::from_str::<String>(raw_timing.get()) {
            Ok(text) => parse_timing(&text)?,
            Err(_) => {
                return Err(FitInputError::at(
                    "/steering_timing",
                    format!("must be {TIMINGS}, got {}", raw_timing.get()),
                ));
            }
        };
    }
    let items: Vec<(String, &[u8])> = match &body.logs {
        Some(logs) => {
            if logs.is_empty() || logs.len() > MAX_LOGS {
                return Err(FitInputError::at(
                    "/logs",
                    format!("must hold 1 to {MAX_LOGS} logs"),
                ));
            }
            logs.iter()
                .enumerate()
                .map(|(i, r)| (format!("/logs/{i}"), r.get().as_bytes()))
                .collect()
        }
        None => vec![(String::new(), raw)],
    };
    let mut out = Vec::with_capacity(items.len());
    let mut errors = Vec::new();
    for (prefix, bytes) in items {
        let one: OneLog<'_> = match serde_json::from_slice(bytes) {
            Ok(o) => o,
            Err(e) => {
                errors.push(FieldError::new(prefix.clone(), e.to_string()));
                continue;
            }
        };
        let environment = match one
            .environment
            .map(|r| serde_json::from_str::<Value>(r.get()))
        {
            None => Err(vec![FieldError::new(
                format!("{prefix}/environment"),
                "missing: the scenario spec whose road edges and obstacles the driver faced",
            )]),
            Some(Err(e)) => Err(vec![FieldError::new(
                format!("{prefix}/environment"),
                e.to_string(),
            )]),
            Some(Ok(v)) => parse_environment(v, &prefix),
        };
        let log = Log::from_json(bytes, MAX_LOG_ROWS).map_err(|e| log_field_error(&prefix, &e));
        match (environment, log) {
            (Ok((environment_json, environment)), Ok(log)) => out.push(ParsedLog {
                environment_json,
                environment,
                log,
                prefix,
                json: true,
            }),
            (env, log) => {
                if let Err(e) = env {
                    errors.extend(e);
                }
                if let Err(e) = log {
                    errors.push(e);
                }
            }
        }
    }
    if errors.is_empty() {
        Ok((out, options))
    } else {
        Err(FitInputError::Fields(errors))
    }
}

/// One log from its two parts, an environment spec and CSV samples (multipart, or the
/// CLI's two files), each already parsed; `None` for a part that is missing. Every
/// problem of both parts is reported.
pub fn parts_log(
    environment: Option<Result<(String, ScenarioEnvironment), Vec<FieldError>>>,
    samples: Option<Result<Log, LogError>>,
) -> Result<Vec<ParsedLog>, FitInputError> {
    let mut errors = Vec::new();
    let environment = match environment {
        None => {
            errors.push(FieldError::new(
                "/environment",
                "missing part `environment`",
            ));
            None
        }
        Some(Err(e)) => {
            errors.extend(e);
            None
        }
        Some(Ok(e)) => Some(e),
    };
    let log = match samples {
        None => {
            errors.push(FieldError::new("/samples", "missing part `samples` (CSV)"));
            None
        }
        Some(Err(e)) => {
            errors.push(log_field_error("", &e));
            None
        }
        Some(Ok(l)) => Some(l),
    };
    match (environment, log) {
        (Some((environment_json, environment)), Some(log)) if errors.is_empty() => {
            Ok(vec![ParsedLog {
                environment_json,
                environment,
                log,
                prefix: String::new(),
                json: false,
            }])
        }
        _ => Err(FitInputError::Fields(errors)),
    }
}

/// What [`fit_logs`] returns.
#[derive(Debug)]
pub struct FittedLogs {
    /// The result body, without ids.
    pub report: FitReport,
    /// The plot's series, one per log.
    pub series: Vec<SteeringSeries>,
    /// The logs back, each with its environment JSON, for storage.
    pub logs: Vec<(String, Log)>,
    /// Wall-clock seconds of the estimation, the open-loop replay and the closed-loop
    /// replay ([`ScenarioFit::phase_seconds`]).
    pub phase_seconds: [f64; 3],
}

/// The closed-loop replay's normalised mean |error| above which a fit is implausible
/// whatever §4.1's bounds say: the fitted driver, driving the plant from the log's first
/// state, no longer steers like the log (15% of the largest logged angle).
pub const MAX_CLOSED_LOOP_ERROR: f64 = 0.15;

/// A log's clock error as a field error: at `/samples/{row}/t` for a JSON log, at
/// `/samples` (the message naming row and column) for a CSV one.
fn clock_error(log: &ParsedLog, e: &LogError) -> FieldError {
    let mut e = e.clone();
    if log.json
        && let (Some(row), Some(column)) = (e.row, &e.column)
    {
        e.pointer = Some(format!("/samples/{}/{column}", row - 1));
    }
    log_field_error(&log.prefix, &e)
}

/// Fit parsed logs: the result body (without ids), the plot series and the logs back.
///
/// Before the fit every log's clock is checked against its environment's T_s
/// ([`check_clock`]: no log coarser than the driver). After it, the result is implausible
/// when §4.1's bounds fail or when the closed-loop replay's normalised mean |error| exceeds
/// [`MAX_CLOSED_LOOP_ERROR`], each with its reason.
pub fn fit_logs(logs: Vec<ParsedLog>, options: &FitOptions) -> Result<FittedLogs, FitInputError> {
    let clock: Vec<FieldError> = logs
        .iter()
        .filter_map(|l| {
            check_clock(&l.log, l.environment.sample_time())
                .err()
                .map(|e| clock_error(l, &e))
        })
        .collect();
    if !clock.is_empty() {
        return Err(FitInputError::Fields(clock));
    }
    // Columns that disagree with one another (a unit or a frame other than the documented
    // ones) make the fit meaningless however well it converges: said with the figures.
    let disagreements: Vec<String> = logs
        .iter()
        .enumerate()
        .flat_map(|(i, l)| {
            let v = l.environment.bicycle_parameters();
            column_consistency(&l.log, v.steering_ratio, v.cg_to_front + v.cg_to_rear)
                .disagreements()
                .into_iter()
                .map(move |d| format!("log {i}: {d}"))
        })
        .collect();
    let mut summaries: Vec<LogSummary> = logs
        .iter()
        .map(|l| LogSummary {
            rows: l.log.len(),
            duration: l.log.duration(),
            environment: l.environment.scenario().name.clone(),
            step: None,
            accelerations: None,
            half_window_rows: None,
            clock_disagreement: None,
        })
        .collect();
    let (meta, pairs): (Vec<(String, String, ScenarioEnvironment)>, Vec<Log>) = logs
        .into_iter()
        .map(|l| ((l.prefix, l.environment_json, l.environment), l.log))
        .unzip();
    let input: Vec<(Log, &ScenarioEnvironment)> = pairs
        .into_iter()
        .zip(meta.iter().map(|(_, _, e)| e))
        .collect();
    let fitted = match fit_scenario_logs(input, options) {
        Ok(f) => f,
        Err(e) => {
            let prefixes: Vec<&str> = meta.iter().map(|(p, _, _)| p.as_str()).collect();
            return Err(FitInputError::Fields(vec![fit_error_at(&prefixes, &e)]));
        }
    };
    for (s, p) in summaries.iter_mut().zip(&fitted.preparation) {
        s.step = Some(p.step);
        s.accelerations = Some(p.accelerations.into());
        s.half_window_rows = p.half_window_rows;
        s.clock_disagreement = p.clock_disagreement;
    }
    let envs: Vec<&ScenarioEnvironment> = meta.iter().map(|(_, _, e)| e).collect();
    let mut report = report_of(&fitted, &envs, options, summaries);
    if !disagreements.is_empty() {
        report.explanations.extend(disagreements);
        report.status = FitStatusDto::Implausible;
    }
    let logs = meta
        .into_iter()
        .zip(fitted.logs)
        .map(|((_, env, _), log)| (env, log))
        .collect();
    Ok(FittedLogs {
        report,
        series: fitted.series,
        logs,
        phase_seconds: fitted.phase_seconds,
    })
}

/// The vehicle of an environment, as the report names it.
pub fn vehicle_report(env: &ScenarioEnvironment) -> VehicleReport {
    let s = env.scenario();
    let p = env.bicycle_parameters();
    VehicleReport {
        plant: s.plant.name().to_owned(),
        preset: "sedan".to_owned(),
        stated: s.vehicle.keys().cloned().collect(),
        steering_ratio: p.steering_ratio,
        wheelbase: p.cg_to_front + p.cg_to_rear,
        mass: p.mass,
        cornering_stiffness: [p.front_cornering_stiffness, p.rear_cornering_stiffness],
    }
}

/// The result body of a scenario fit (without ids).
fn report_of(
    fitted: &ScenarioFit,
    envs: &[&ScenarioEnvironment],
    options: &FitOptions,
    summaries: Vec<LogSummary>,
) -> FitReport {
    let r = &fitted.result;
    let closed = r.closed_loop.unwrap_or(r.open_loop);
    let mut explanations = match &r.status {
        FitStatus::Plausible => Vec::new(),
        FitStatus::Implausible { reasons } => {
            reasons.iter().map(|x| x.explanation.clone()).collect()
        }
    };
    if let Some(e) = closed.normalized_mean_abs_error
        && e > MAX_CLOSED_LOOP_ERROR
    {
        explanations.push(format!(
            "the closed-loop replay is poor: its mean |error| is {:.1}% of the largest logged steering-wheel angle (more than {:.0}%), so the fitted driver does not reproduce the log's steering; the log may hold steering the model does not explain, or its environment, vehicle or steering timing may not be the ones driven",
            100.0 * e,
            100.0 * MAX_CLOSED_LOOP_ERROR
        ));
    }
    let mut warnings = Vec::new();
    for (i, s) in summaries.iter().enumerate() {
        if s.accelerations == Some(AccelerationSourceDto::BicycleModel) {
            warnings.push(format!(
                "log {i}: no ax, ay, yaw_acceleration columns and only {} rows, too few for \
                 the differentiator: the snapshots used the bicycle model's accelerations, \
                 which can bias K_sen and TD_min where the logged car's differ",
                s.rows
            ));
        }
        // Under two rows a driver step, a held step has too few rows for the
        // differentiator, whose window then spans a steering command: docs/fidelity.md
        // measured the yaw acceleration 21-42 % off the plant's on 24 Hz logs, K_sen 12-21 %
        // off (either way) and TD_min up to 0.12 1/s low.
        let sample_time = envs.get(i).map(|e| e.sample_time());
        if s.accelerations == Some(AccelerationSourceDto::Differentiated)
            && let (Some(step), Some(ts)) = (s.step, sample_time)
            && step > 0.5 * ts * (1.0 + 1e-6)
        {
            warnings.push(format!(
                "log {i}: no ax, ay, yaw_acceleration columns, and at {:.0} Hz ({:.1} rows a \
                 driver step of {:.4} s) the derivative of the logged motion spans steering \
                 commands: on such logs the differentiated yaw acceleration was 21-42% off, \
                 K_sen 12-21% off (either way) and TD_min up to 0.12 1/s low \
                 (docs/fidelity.md); log the accelerations, or log at twice the driver's rate \
                 or more (100 Hz logs fitted within 1.4%), for a sharper fit",
                1.0 / step,
                ts / step,
                ts
            ));
        }
        // Stamps that moved while the values kept the nominal clock: docs/fidelity.md
        // measured the built-in turn's K_sen (100 Hz, no acceleration columns) up to 3.9%
        // off at a disagreement of 0.41% of the step and up to 15% off at 0.82%.
        if let (Some(d), Some(step)) = (s.clock_disagreement, s.step)
            && step > 0.0
            && d > CLOCK_DISAGREEMENT_WARNING * step
        {
            warnings.push(format!(
                "log {i}: the stamps disagree with the logged motion by {:.3} ms RMS ({:.2}% \
                 of the log's step; each pair of rows' stamped step against the time its \
                 displacement takes at its mean velocity): stamps written on arrival, or \
                 noisy positions or velocities; the accelerations differentiated from the \
                 velocities then carry the error (at 100 Hz, stamps off by 1% of the step \
                 moved K_sen by up to 15%, docs/fidelity.md); log ax, ay and \
                 yaw_acceleration for a sharper fit",
                1e3 * d,
                100.0 * d / step
            ));
        }
    }
    for (i, s) in fitted.series.iter().enumerate() {
        let driven = s.closed_loop.len();
        if driven > 0 && driven < s.times.len() {
            let span = |k: usize| s.times[k] - s.times[0];
            warnings.push(format!(
                "log {i}: the closed-loop replay drove the first {:.1} s of the log's {:.1} s \
                 (options.closed_loop_max_seconds, default {:.0} s); the closed-loop statistics \
                 cover that stretch, the open-loop ones the whole log",
                span(driven - 1),
                span(s.times.len() - 1),
                crate::model::fitting::DEFAULT_CLOSED_LOOP_MAX_SECONDS,
            ));
        }
    }
    let vehicle = envs.first().map(|e| vehicle_report(e));
    if let Some(v) = &vehicle
        && v.stated.is_empty()
    {
        warnings.push(format!(
            "the environment states no vehicle: the fit used the default sedan's steering model (steering ratio {}, wheelbase {:.2} m); K_sen then absorbs any difference in steering gain between the logged car and the sedan (docs/fidelity.md gives its size for one pair)",
            v.steering_ratio, v.wheelbase
        ));
    }
    if envs
        .iter()
        .skip(1)
        .any(|e| Some(vehicle_report(e)) != vehicle)
    {
        warnings.push(
            "the logs' environments state different vehicles: `vehicle` names the first".to_owned(),
        );
    }
    if let Some(minimum) = r.preview.zero_within_interval_of {
        warnings.push(format!(
            "the preview time's profile has its minimum at {minimum:.3} s (1σ half-width \
             {:.3} s), but the logs do not reject T_p = 0 at the 5% level (likelihood ratio): \
             they cannot tell a preview from none, so the fit takes 0 (the paper's §2 driver) \
             and fits K_sen, TD_min and the rate at it",
            r.preview.uncertainty.unwrap_or(f64::NAN)
        ));
    }
    if !r.max_steering_wheel_rate.cap_observed {
        warnings.push(format!(
            "no rate cap observed: the log is explained better without one, so the fitted driver has none; the log's peak steering-wheel rate is {:.3} rad/s ({:.0}°/s)",
            r.max_steering_wheel_rate.maximum,
            r.max_steering_wheel_rate.maximum.to_degrees()
        ));
    }
    let estimator = serde_json::json!({
        "selected": r.selected,
        "estimators": r.estimators,
        "max_steering_wheel_rate": r.max_steering_wheel_rate,
        "samples": r.samples,
        "bounding_conditions": r.status,
    });
    FitReport {
        id: None,
        driver_id: None,
        created_at: None,
        parameters: ParametersDto {
            preview_time: r.preview.preview_time,
            preview_time_reason: r.preview.reason.clone(),
            ..r.parameters.into()
        },
        statistics: FitStatisticsDto {
            mean_abs_error_deg: closed.mean_abs_error_deg,
            std_error_deg: closed.std_error_deg,
            normalized_mean_abs_error: closed.normalized_mean_abs_error,
            normalized_std_error: closed.normalized_std_error,
            correlation: closed.correlation,
            samples: closed.samples,
            open_loop: r.open_loop.into(),
        },
        status: if explanations.is_empty() {
            FitStatusDto::Plausible
        } else {
            FitStatusDto::Implausible
        },
        explanations,
        estimator,
        logs: summaries,
        steering_timing: Some(SteeringTimingReport {
            requested: options.steering_timing.into(),
            used: fitted.timing.into(),
            both_read_alike: fitted.timings_coincide,
            trials: fitted
                .trials
                .iter()
                .map(|t| TimingTrialDto {
                    timing: t.timing.into(),
                    parameters: t.parameters.map(Into::into),
                    open_loop_mean_abs_error_deg: t.open_loop_mean_abs_error_deg,
                    error: t.error.clone(),
                })
                .collect(),
        }),
        vehicle,
        warnings,
    }
}

/// A fit error as a field error: at the offending log (its prefix in `prefixes`, in the
/// order the logs were fitted), or at `/logs` when it concerns them all.
fn fit_error_at(prefixes: &[&str], e: &FitError) -> FieldError {
    let prefix = |i: usize| prefixes.get(i).copied().unwrap_or_default();
    match e {
        FitError::Log { index, error } => log_field_error(prefix(*index), error),
        FitError::Environment { index, message } => {
            FieldError::new(format!("{}/environment", prefix(*index)), message.clone())
        }
        FitError::NoSteering
        | FitError::NoInformativeSamples
        | FitError::Estimation { .. }
        | FitError::NoLogs => {
            let pointer = if prefixes.len() == 1 {
                format!("{}/samples", prefix(0))
            } else {
                "/logs".to_owned()
            };
            FieldError::new(pointer, e.to_string())
        }
        FitError::Replay(_) | FitError::Statistics(_) => FieldError::new("", e.to_string()),
    }
}
