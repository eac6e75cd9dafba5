//! `tdsteer fit`: fit a driver's parameters from a log file and print the result JSON that
//! `POST /v1/drivers/{id}/fits` returns (without the ids).

use std::path::PathBuf;

use anyhow::Context;
use serde_json::Value;

use crate::fit::{self, FitInputError, MAX_LOG_ROWS};
use crate::model::fitting::{FitOptions, Log};

/// Arguments of `tdsteer fit`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// A JSON log `{"environment": spec, "samples": [...]}` or `{"logs": [...]}`.
    #[arg(required_unless_present = "samples", conflicts_with_all = ["environment", "samples"])]
    pub log: Option<PathBuf>,
    /// The environment spec (JSON), with `--samples`.
    #[arg(long, requires = "samples")]
    pub environment: Option<PathBuf>,
    /// The samples (CSV with the columns t, x, y, yaw, vx, vy, yaw_rate,
    /// steering_wheel_angle), with `--environment`.
    #[arg(long, requires = "environment")]
    pub samples: Option<PathBuf>,
    /// Which angle the rows hold: `commanded` (the command made at the row's time, as a
    /// trace exports it), `measured` (the angle in effect, as a sensor records it) or `auto`
    /// (fit both, keep the better). Overrides the JSON log's `steering_timing`.
    #[arg(long)]
    pub steering_timing: Option<String>,
}

/// A log that cannot be fitted: the CLI prints the problem and exits with code 2.
#[derive(Debug, thiserror::Error)]
#[error("{}", problem_text(.0))]
pub struct BadLog(pub FitInputError);

fn problem_text(e: &FitInputError) -> String {
    match e {
        FitInputError::Syntax(m) => format!("the log is not valid JSON: {m}"),
        FitInputError::Fields(fields) => {
            let mut out = format!("the log has {} invalid field(s)", fields.len());
            for f in fields {
                out.push_str(&format!("\n  {}: {}", f.pointer, f.message));
            }
            out
        }
    }
}

/// The fit's result JSON for the files named by `args`.
pub fn fit_files(args: &FitArgs) -> anyhow::Result<Value> {
    let (logs, options) = match (&args.log, &args.environment, &args.samples) {
        (Some(path), _, _) => {
            let raw =
                std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            fit::parse_json_logs(&raw).map_err(BadLog)?
        }
        (None, Some(env), Some(samples)) => {
            let text = std::fs::read_to_string(env)
                .with_context(|| format!("cannot read {}", env.display()))?;
            let file = std::fs::File::open(samples)
                .with_context(|| format!("cannot read {}", samples.display()))?;
            let log = Log::from_csv(std::io::BufReader::new(file), MAX_LOG_ROWS);
            let logs = fit::parts_log(Some(fit::parse_environment_text(&text)), Some(log))
                .map_err(BadLog)?;
            (logs, FitOptions::default())
        }
        _ => anyhow::bail!("give LOG.json, or --environment ENV.json --samples LOG.csv"),
    };
    let mut options = options;
    if let Some(t) = &args.steering_timing {
        options.steering_timing = fit::parse_timing(t).map_err(BadLog)?;
    }
    let fitted = fit::fit_logs(logs, &options).map_err(BadLog)?;
    Ok(serde_json::to_value(&fitted.report)?)
}

/// Run `tdsteer fit`: print the result JSON.
pub fn run(args: &FitArgs) -> anyhow::Result<()> {
    let value = fit_files(args)?;
    println!("{}", serde_json::to_string_pretty(&value)?);
    Ok(())
}
