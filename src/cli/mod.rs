//! Command-line subcommands other than `serve` (scenario runs, Table 1, sweeps, fits).

pub mod fit;

use std::io::{IsTerminal, Read};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Subcommand, ValueEnum};
use serde_json::{Value, json};

use crate::model::scenario::builtins::TightGap;
use crate::model::scenario::grid::{expand_grid, parse_axis};
use crate::model::scenario::spec::Settings;
use crate::model::scenario::table1::{self, max_speed_scan};
use crate::model::scenario::{
    RunResult, ScenarioError, ScenarioSpec, build_plant, list_builtins, run as run_scenario,
};
use crate::report;

/// Subcommands flattened into the `tdsteer` binary's command list beside `serve`.
#[derive(Debug, Subcommand)]
pub enum CliCommand {
    /// Print the model version.
    ModelVersion,
    /// Run or list scenarios.
    Scenario {
        /// What to do.
        #[command(subcommand)]
        command: ScenarioCommand,
    },
    /// Reproduce Table 1: the highest collision-free speed of the tight gap per gap and d_x.
    Table1 {
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
        /// Lowest speed scanned, km/h.
        #[arg(long, default_value_t = 20.0)]
        min: f64,
        /// Highest speed scanned, km/h.
        #[arg(long, default_value_t = 250.0)]
        max: f64,
        /// Speed step, km/h.
        #[arg(long, default_value_t = 1.0)]
        step: f64,
    },
    /// Fit a driver's K_sen, TD_min and δ̇_max from a log; print the result JSON.
    Fit(fit::FitArgs),
    /// Run a spec over a grid of field values, one summary row per point.
    Sweep {
        /// The spec file (`-` for stdin).
        spec: String,
        /// `FIELD=V1,V2,...`, dotted for nested fields (`driver.sensitivity_gain`); repeatable.
        #[arg(long)]
        vary: Vec<String>,
        /// `MIN:MAX:STEP` km/h: at each point, scan the speed upward for the max speed.
        #[arg(long)]
        max_speed: Option<String>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

/// `tdsteer scenario ...`.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Run a spec; write summary.json, trace.csv and the plots to DIR.
    Run {
        /// The spec file (`-` for stdin).
        spec: String,
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
    },
    /// List the built-in scenarios with their parameters and defaults.
    List {
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Human-readable text.
    Text,
    /// JSON.
    Json,
}

/// A spec that cannot be run: the CLI exits with code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadSpec(pub ScenarioError);

/// The process exit code for an error of [`run`]: 2 for a bad spec, 1 otherwise.
pub fn exit_code(error: &anyhow::Error) -> i32 {
    if error.downcast_ref::<BadSpec>().is_some() || error.downcast_ref::<fit::BadLog>().is_some() {
        2
    } else {
        1
    }
}

/// Run one of the [`CliCommand`]s.
pub fn run(command: CliCommand) -> anyhow::Result<()> {
    match command {
        CliCommand::Fit(args) => fit::run(&args),
        CliCommand::ModelVersion => {
            println!("{}", crate::model::MODEL_VERSION);
            Ok(())
        }
        CliCommand::Scenario {
            command: ScenarioCommand::Run { spec, out },
        } => {
            let text = read_spec(&spec)?;
            let result = run_spec_text(&text)?;
            write_outputs(&result, &out)?;
            println!("{}", summary_text(&result));
            println!("wrote {}", out.display());
            Ok(())
        }
        CliCommand::Scenario {
            command: ScenarioCommand::List { format },
        } => {
            println!("{}", list_text(format)?);
            Ok(())
        }
        CliCommand::Table1 {
            format,
            min,
            max,
            step,
        } => table1_command(format, min, max, step),
        CliCommand::Sweep {
            spec,
            vary,
            max_speed,
            format,
        } => {
            let text = read_spec(&spec)?;
            let rows = sweep(&text, &vary, max_speed.as_deref())?;
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&rows)?),
                Format::Text => {
                    for r in &rows {
                        println!("{}", row_text(r));
                    }
                }
            }
            Ok(())
        }
    }
}

fn read_spec(path: &str) -> anyhow::Result<String> {
    if path == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("reading the spec from stdin")?;
        Ok(s)
    } else {
        std::fs::read_to_string(path).with_context(|| format!("reading spec {path}"))
    }
}

/// Parse, resolve and run a spec's JSON text; a bad spec is a [`BadSpec`] error.
pub fn run_spec_text(text: &str) -> anyhow::Result<RunResult> {
    let spec = ScenarioSpec::from_json(text).map_err(BadSpec)?;
    let resolved = spec.resolve().map_err(BadSpec)?;
    let mut plant = build_plant(&resolved).map_err(BadSpec)?;
    Ok(run_scenario(&resolved, plant.as_mut(), None))
}

/// Write summary.json, trace.csv, trajectory.svg, steering.svg and task_difficulty.svg.
pub fn write_outputs(result: &RunResult, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let files = [
        (
            "summary.json",
            serde_json::to_string_pretty(&result.summary)?,
        ),
        ("trace.csv", result.trace.to_csv()),
        ("trajectory.svg", report::trajectory_svg(result)),
        ("steering.svg", report::steering_svg(result)),
        ("task_difficulty.svg", report::task_difficulty_svg(result)),
    ];
    for (name, content) in files {
        let path = dir.join(name);
        std::fs::write(&path, content).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// A few lines describing a run.
pub fn summary_text(result: &RunResult) -> String {
    let s = &result.summary;
    let mut out = format!(
        "scenario {} ({} plant, {:.2} s simulated)\n",
        s.scenario.name,
        s.scenario.plant.name(),
        s.final_time
    );
    match &s.collision {
        Some(c) => out.push_str(&format!("COLLISION with {} at {:.3} s\n", c.object, c.time)),
        None => out.push_str("no collision\n"),
    }
    for (id, d) in &s.min_clearance {
        out.push_str(&format!("  min clearance {id}: {d:.3} m\n"));
    }
    out.push_str(&format!(
        "max task difficulty {:.3} 1/s, steering wheel {:.1} deg, {:.1} deg/s, lateral acceleration {:.2} m/s², slip {:.2} deg",
        s.max_task_difficulty,
        s.max_steering_wheel_angle.to_degrees(),
        s.max_steering_wheel_rate.to_degrees(),
        s.max_lateral_acceleration,
        s.max_slip_angle.to_degrees()
    ));
    out
}

/// The built-ins as text or JSON.
pub fn list_text(format: Format) -> anyhow::Result<String> {
    let list = list_builtins();
    if format == Format::Json {
        return Ok(serde_json::to_string_pretty(&list)?);
    }
    let mut out = String::new();
    for b in list {
        out.push_str(&format!("{}\n  {}\n", b.name, b.doc));
        for p in b.parameters {
            out.push_str(&format!(
                "    {:<22} = {:<14} {}\n",
                p.name,
                p.default.to_string(),
                p.doc
            ));
        }
    }
    Ok(out)
}

fn table1_command(format: Format, min: f64, max: f64, step: f64) -> anyhow::Result<()> {
    let speeds = table1::speed_count(min, max, step);
    if speeds > 100_000.0 {
        anyhow::bail!("the scan from {min} to {max} km/h by {step} would run {speeds:.1e} speeds");
    }
    let n = speeds as usize * table1::TABLE1_GAPS.len() * table1::TABLE1_DX.len();
    let bar = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(n as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let tick = || bar.inc(1);
    let table = table1::table1(
        &TightGap::default(),
        &Settings::default(),
        min,
        max,
        step,
        Some(&tick),
    )
    .map_err(BadSpec)?;
    bar.finish_and_clear();
    match format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&table)?),
        Format::Text => {
            println!(
                "Table 1: max speed (km/h) before the first collision, ours/paper [windows above]"
            );
            for c in &table.cells {
                let ours = c
                    .max_speed_kmh
                    .map_or("-".to_string(), |v| format!("{v:.0}"));
                let ratio = c
                    .max_speed_kmh
                    .map_or(String::new(), |v| format!(" ({:.2})", v / c.paper_kmh));
                let windows: Vec<String> = c
                    .windows_kmh
                    .iter()
                    .map(|[a, b]| format!("{a:.0}-{b:.0}"))
                    .collect();
                println!(
                    "gap {:.1} m, dx {:>2.0} m: {:>4}/{:.0}{}{}",
                    c.gap,
                    c.dx,
                    ours,
                    c.paper_kmh,
                    ratio,
                    if windows.is_empty() {
                        String::new()
                    } else {
                        format!(" [{}]", windows.join(", "))
                    }
                );
            }
        }
    }
    Ok(())
}

/// Run a sweep: one JSON row per grid point with its assignments and either the summary's
/// figures or, with `max_speed` = `MIN:MAX:STEP`, the speed scan.
pub fn sweep(text: &str, vary: &[String], max_speed: Option<&str>) -> anyhow::Result<Vec<Value>> {
    let base: Value = serde_json::from_str(text).map_err(|e| {
        BadSpec(ScenarioError::Invalid(vec![
            crate::model::scenario::FieldError::new("", format!("not valid JSON: {e}")),
        ]))
    })?;
    let axes = vary
        .iter()
        .map(|v| parse_axis(v))
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let points = expand_grid(&base, &axes).map_err(|e| BadSpec(ScenarioError::Invalid(vec![e])))?;
    let scan = match max_speed {
        None => None,
        Some(s) => {
            let parts: Vec<f64> = s
                .split(':')
                .map(|p| p.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--max-speed {s:?}: expected MIN:MAX:STEP"))?;
            let [a, b, c] = parts[..] else {
                anyhow::bail!("--max-speed {s:?}: expected MIN:MAX:STEP");
            };
            Some((a, b, c))
        }
    };
    let mut rows = Vec::new();
    for (assign, spec_value) in points {
        let mut row = serde_json::Map::new();
        for (k, v) in assign {
            row.insert(k, v);
        }
        let spec = ScenarioSpec::from_value(spec_value.clone()).map_err(BadSpec)?;
        let resolved = spec.resolve().map_err(BadSpec)?;
        match scan {
            None => {
                let mut plant = build_plant(&resolved).map_err(BadSpec)?;
                let r = run_scenario(&resolved, plant.as_mut(), None);
                let s = r.summary;
                let clearance = s
                    .min_clearance
                    .values()
                    .copied()
                    .fold(f64::INFINITY, f64::min);
                row.insert("collided".into(), json!(s.collided));
                row.insert("collision".into(), json!(s.collision));
                row.insert(
                    "min_clearance".into(),
                    json!(if clearance.is_finite() {
                        Some(clearance)
                    } else {
                        None
                    }),
                );
                row.insert("max_task_difficulty".into(), json!(s.max_task_difficulty));
                row.insert(
                    "max_steering_wheel_angle_deg".into(),
                    json!(s.max_steering_wheel_angle.to_degrees()),
                );
                row.insert(
                    "max_lateral_acceleration".into(),
                    json!(s.max_lateral_acceleration),
                );
            }
            Some((a, b, c)) => {
                let speed_path = if spec_value.get("builtin").is_some() {
                    "speed_kmh"
                } else {
                    "ego.speed_kmh"
                };
                let result = max_speed_scan(
                    |v| {
                        let mut s = spec_value.clone();
                        crate::model::scenario::grid::set_dotted(&mut s, speed_path, json!(v))
                            .map_err(|e| ScenarioError::Invalid(vec![e]))?;
                        ScenarioSpec::from_value(s)?.resolve()
                    },
                    a,
                    b,
                    c,
                )
                .map_err(BadSpec)?;
                row.insert("max_speed_kmh".into(), json!(result.max_speed_kmh));
                row.insert("windows_kmh".into(), json!(result.windows_kmh));
            }
        }
        rows.push(Value::Object(row));
    }
    Ok(rows)
}

fn row_text(row: &Value) -> String {
    match row {
        Value::Object(m) => m
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" "),
        other => other.to_string(),
    }
}
