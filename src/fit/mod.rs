//! The fit pipeline behind `POST /v1/drivers/{id}/fits` and `tdsteer fit`: parse the logs
//! and their environments (errors as JSON pointers into the request), fit them
//! ([`fit_scenario_logs`]: align, resample to T_s, estimate, replay open and closed loop)
//! and build the result body. It knows nothing of HTTP or the database: the route wraps it
//! in problem+json and storage, the CLI in files and exit codes.
//!
//! A log is `{"environment": spec, "samples": [...]}` (JSON), or an environment spec and a
//! CSV with a header naming the eight columns (others are ignored); `{"logs": [log, ...]}`
//! pools several logs of one driver.

pub mod report;

use serde::Deserialize;
use serde_json::Value;
use serde_json::value::RawValue;

use crate::model::fitting::{FitError, FitOptions, FitStatus, Log, LogError};
use crate::model::scenario::replay::{ScenarioEnvironment, SteeringSeries, fit_scenario_logs};
use crate::model::scenario::{FieldError, ScenarioError, ScenarioSpec};
use crate::model::types::DriverParameters;

pub use report::{
    FitReport, FitStatisticsDto, FitStatusDto, LogSummary, ParametersDto, StatisticsDto,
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
    let options = body.options.unwrap_or_default();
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
}

/// Fit parsed logs: the result body (without ids), the plot series and the logs back.
pub fn fit_logs(logs: Vec<ParsedLog>, options: &FitOptions) -> Result<FittedLogs, FitInputError> {
    let summaries: Vec<LogSummary> = logs
        .iter()
        .map(|l| LogSummary {
            rows: l.log.len(),
            duration: l.log.duration(),
            environment: l.environment.scenario().name.clone(),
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
    let r = &fitted.result;
    let closed = r.closed_loop.unwrap_or(r.open_loop);
    let explanations = match &r.status {
        FitStatus::Plausible => Vec::new(),
        FitStatus::Implausible { reasons } => {
            reasons.iter().map(|x| x.explanation.clone()).collect()
        }
    };
    let estimator = serde_json::json!({
        "selected": r.selected,
        "estimators": r.estimators,
        "max_steering_wheel_rate": r.max_steering_wheel_rate,
        "samples": r.samples,
        "bounding_conditions": r.status,
    });
    let report = FitReport {
        id: None,
        driver_id: None,
        created_at: None,
        parameters: r.parameters.into(),
        statistics: FitStatisticsDto {
            mean_abs_error_deg: closed.mean_abs_error_deg,
            std_error_deg: closed.std_error_deg,
            normalized_mean_abs_error: closed.normalized_mean_abs_error,
            normalized_std_error: closed.normalized_std_error,
            correlation: closed.correlation,
            samples: closed.samples,
            open_loop: r.open_loop.into(),
        },
        status: if r.status.is_plausible() {
            FitStatusDto::Plausible
        } else {
            FitStatusDto::Implausible
        },
        explanations,
        estimator,
        logs: summaries,
    };
    let logs = meta
        .into_iter()
        .zip(fitted.logs)
        .map(|((_, env, _), log)| (env, log))
        .collect();
    Ok(FittedLogs {
        report,
        series: fitted.series,
        logs,
    })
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
