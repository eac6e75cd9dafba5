//! From a submitted body to the list of runs of a job: scenarios, the cartesian grid of a
//! sweep, and max-speed scans, every spec parsed, resolved and checked against the limits
//! at submission, every problem reported with its JSON pointer into the body. No I/O.

use std::collections::{BTreeMap, HashSet};

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use utoipa::ToSchema;

use crate::model::scenario::grid::{Axis, expand_grid, set_dotted};
use crate::model::scenario::spec::MAX_SPEED_KMH;
use crate::model::scenario::table1::{speed_count, speed_grid};
use crate::model::scenario::{ResolvedScenario, ScenarioSpec};
use crate::model::types::DriverParameters;
use crate::service::error::FieldError;

/// Most runs in one job.
pub const MAX_RUNS_PER_JOB: usize = 10_000;
/// Longest simulated duration of a run of a job, s.
pub const MAX_JOB_DURATION: f64 = 120.0;
/// Most rows in one run's trace.
pub const MAX_TRACE_ROWS: usize = 50_000;
/// Most speeds in one max-speed scan.
pub const MAX_SPEEDS_PER_SCAN: usize = 1_000;
/// Most simulations in one job (a scan counts each of its speeds).
pub const MAX_SIMULATIONS_PER_JOB: usize = 200_000;
/// Most field errors reported for one body.
const MAX_ERRORS: usize = 100;

/// The limits a submission is checked against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Most runs in one job.
    pub max_runs: usize,
    /// Longest simulated duration of one simulation, s.
    pub max_duration: f64,
    /// Most rows of one trace.
    pub max_trace_rows: usize,
    /// Most speeds of one scan.
    pub max_speeds: usize,
    /// Most simulations of one job.
    pub max_simulations: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_runs: MAX_RUNS_PER_JOB,
            max_duration: MAX_JOB_DURATION,
            max_trace_rows: MAX_TRACE_ROWS,
            max_speeds: MAX_SPEEDS_PER_SCAN,
            max_simulations: MAX_SIMULATIONS_PER_JOB,
        }
    }
}

/// `POST /v1/jobs`: any of the three parts, at least one run in all. Runs are indexed in
/// this order: the scenarios, then the sweep's grid, then the scan's grid (each grid in the
/// order of its `vary` keys sorted by name, the last varying fastest).
#[derive(Debug, Clone, Default, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmitJobRequest {
    /// Scenario specs, as for `tdsteer scenario run` (built-ins included).
    #[serde(default)]
    #[schema(value_type = Vec<Object>)]
    pub scenarios: Vec<Value>,
    /// A cartesian grid over a base spec.
    #[serde(default)]
    pub sweep: Option<SweepRequest>,
    /// One upward max-speed scan per grid cell (Table 1 is one such job).
    #[serde(default)]
    pub max_speed: Option<MaxSpeedRequest>,
}

/// A grid over a base spec.
#[derive(Debug, Clone, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepRequest {
    /// The spec every cell starts from.
    #[schema(value_type = Object)]
    pub base: Value,
    /// Field (dotted for nested ones, `driver.sensitivity_gain`) → its values.
    #[serde(default)]
    #[schema(value_type = Object)]
    pub vary: BTreeMap<String, Vec<Value>>,
}

/// Upward scans of the speed, one per cell of an optional grid.
#[derive(Debug, Clone, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MaxSpeedRequest {
    /// The spec every cell starts from.
    #[schema(value_type = Object)]
    pub base: Value,
    /// Field → values, as in a sweep; must not name the speed.
    #[serde(default)]
    #[schema(value_type = Object)]
    pub vary: BTreeMap<String, Vec<Value>>,
    /// Lowest speed scanned, km/h.
    pub min_kmh: f64,
    /// Highest speed scanned, km/h.
    pub max_kmh: f64,
    /// Speed step, km/h.
    pub resolution_kmh: f64,
}

/// What one run of a job does; stored as JSON with the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RunWork {
    /// Run one scenario.
    Scenario {
        /// The flat spec, defaults filled and driver profiles copied in.
        spec: Value,
        /// The grid assignments that made it (empty for a listed scenario).
        #[serde(default, skip_serializing_if = "Map::is_empty")]
        vary: Map<String, Value>,
    },
    /// Scan the speed upward for the last collision-free speed.
    MaxSpeed {
        /// The flat spec of the cell (its speed is replaced at each step).
        spec: Value,
        /// The grid assignments of the cell.
        #[serde(default, skip_serializing_if = "Map::is_empty")]
        vary: Map<String, Value>,
        /// Dotted field of the speed: `speed_kmh` (built-ins) or `ego.speed_kmh`.
        speed_field: String,
        /// Lowest speed, km/h.
        min_kmh: f64,
        /// Highest speed, km/h.
        max_kmh: f64,
        /// Step, km/h.
        resolution_kmh: f64,
    },
}

impl RunWork {
    /// `scenario` or `max_speed`.
    pub fn kind(&self) -> &'static str {
        match self {
            RunWork::Scenario { .. } => "scenario",
            RunWork::MaxSpeed { .. } => "max_speed",
        }
    }

    /// The run's flat spec.
    pub fn spec(&self) -> &Value {
        match self {
            RunWork::Scenario { spec, .. } | RunWork::MaxSpeed { spec, .. } => spec,
        }
    }

    /// The grid assignments of the run.
    pub fn vary(&self) -> &Map<String, Value> {
        match self {
            RunWork::Scenario { vary, .. } | RunWork::MaxSpeed { vary, .. } => vary,
        }
    }

    /// The speeds a scan runs (empty for a scenario).
    pub fn speeds(&self) -> Vec<f64> {
        match self {
            RunWork::Scenario { .. } => Vec::new(),
            RunWork::MaxSpeed {
                min_kmh,
                max_kmh,
                resolution_kmh,
                ..
            } => speed_grid(*min_kmh, *max_kmh, *resolution_kmh),
        }
    }

    /// The scenario of this run at `speed_kmh` (a scan's step), or as is.
    pub fn spec_at(&self, speed_kmh: Option<f64>) -> Value {
        let mut spec = self.spec().clone();
        if let (RunWork::MaxSpeed { speed_field, .. }, Some(v)) = (self, speed_kmh) {
            // The field was checked at submission; a spec object always takes it.
            let _ = set_dotted(&mut spec, speed_field, json!(v));
        }
        spec
    }
}

/// A validated submission.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The runs, in index order.
    pub runs: Vec<RunWork>,
    /// Each run's scenario resolved (a scan's at its lowest speed), for `validate_only`.
    pub resolved: Vec<ResolvedScenario>,
}

/// Driver profile ids named in the body's specs (`"driver": {"profile": id}`), for the
/// service to look up before [`plan`].
pub fn profile_ids(request: &SubmitJobRequest) -> Vec<String> {
    let mut ids = Vec::new();
    let mut add = |spec: &Value| {
        if let Some(id) = spec.pointer("/driver/profile").and_then(Value::as_str) {
            ids.push(id.to_owned());
        }
    };
    request.scenarios.iter().for_each(&mut add);
    if let Some(s) = &request.sweep {
        add(&s.base);
    }
    if let Some(m) = &request.max_speed {
        add(&m.base);
    }
    ids.sort();
    ids.dedup();
    ids
}

/// Collects field errors without duplicates, up to [`MAX_ERRORS`].
#[derive(Default)]
struct Errors {
    list: Vec<FieldError>,
    seen: HashSet<(String, String)>,
}

impl Errors {
    fn push(&mut self, pointer: String, detail: String) {
        if self.list.len() < MAX_ERRORS && self.seen.insert((pointer.clone(), detail.clone())) {
            self.list.push(FieldError::new(pointer, detail));
        }
    }

    fn full(&self) -> bool {
        self.list.len() >= MAX_ERRORS
    }
}

/// RFC 6901 escaping of one reference token.
fn escape(token: &str) -> String {
    token.replace('~', "~0").replace('/', "~1")
}

/// The number of runs a body asks for, saturating (checked before any grid is expanded).
fn run_count(request: &SubmitJobRequest) -> usize {
    let cells = |vary: &BTreeMap<String, Vec<Value>>| {
        vary.values()
            .fold(1usize, |n, values| n.saturating_mul(values.len()))
    };
    let mut n = request.scenarios.len();
    if let Some(s) = &request.sweep {
        n = n.saturating_add(cells(&s.vary));
    }
    if let Some(m) = &request.max_speed {
        n = n.saturating_add(cells(&m.vary));
    }
    n
}

/// Parse, resolve and check one spec; errors have pointers relative to the spec.
fn check_spec(
    value: &Value,
    profiles: &dyn Fn(&str) -> Option<DriverParameters>,
    limits: &Limits,
) -> Result<(Value, ResolvedScenario), Vec<(String, String)>> {
    let fields = |e: crate::model::scenario::ScenarioError| {
        e.field_errors()
            .into_iter()
            .map(|f| (f.pointer, f.message))
            .collect::<Vec<_>>()
    };
    let spec = ScenarioSpec::from_value(value.clone()).map_err(fields)?;
    let resolved = spec.resolve_with(profiles).map_err(fields)?;
    let mut errors = Vec::new();
    if resolved.duration > limits.max_duration {
        errors.push((
            "/duration".to_owned(),
            format!(
                "a job's runs simulate at most {} s, this one {} s",
                limits.max_duration, resolved.duration
            ),
        ));
    }
    let step = resolved.trace_step.unwrap_or(resolved.sample_time);
    let rows = (resolved.duration / step).ceil() + 2.0;
    if rows > limits.max_trace_rows as f64 {
        let pointer = if resolved.trace_step.is_some() {
            "/trace_step"
        } else {
            "/sample_time"
        };
        errors.push((
            pointer.to_owned(),
            format!(
                "the trace would have about {rows:.0} rows, more than the limit of {}",
                limits.max_trace_rows
            ),
        ));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let mut flat = spec.to_value();
    // A profile is copied into the job: later edits of the profile do not change it.
    if resolved.driver_profile.is_some()
        && let Value::Object(map) = &mut flat
    {
        let d = resolved.driver;
        let mut driver = Map::new();
        driver.insert("sensitivity_gain".into(), json!(d.sensitivity_gain));
        driver.insert("min_difficulty".into(), json!(d.min_difficulty));
        if let Some(rate) = d.max_steering_wheel_rate {
            driver.insert("max_steering_wheel_rate".into(), json!(rate));
        }
        map.insert("driver".into(), Value::Object(driver));
    }
    Ok((flat, resolved))
}

/// One grid cell: its assignments (field, value index, value) and its spec.
struct Cell {
    assignments: Vec<(String, usize, Value)>,
    spec: Value,
}

/// Expand a grid; bad `vary` keys are reported at `{prefix}/vary/{key}`.
fn cells(
    base: &Value,
    vary: &BTreeMap<String, Vec<Value>>,
    prefix: &str,
    errors: &mut Errors,
) -> Vec<Cell> {
    let mut ok = true;
    if !base.is_object() {
        errors.push(
            format!("{prefix}/base"),
            "a scenario spec must be a JSON object".into(),
        );
        ok = false;
    }
    for (key, values) in vary {
        let pointer = format!("{prefix}/vary/{}", escape(key));
        if key.is_empty() || key.split('.').any(str::is_empty) {
            errors.push(pointer, "a field path is names joined by dots".into());
            ok = false;
        } else if values.is_empty() {
            errors.push(pointer, "needs at least one value".into());
            ok = false;
        }
    }
    if !ok {
        return Vec::new();
    }
    let axes: Vec<Axis> = vary
        .iter()
        .map(|(path, values)| Axis {
            path: path.clone(),
            values: values.clone(),
        })
        .collect();
    match expand_grid(base, &axes) {
        Ok(points) => points
            .into_iter()
            .map(|(assign, spec)| Cell {
                assignments: assign
                    .into_iter()
                    .map(|(path, value)| {
                        let index = vary
                            .get(&path)
                            .and_then(|vs| vs.iter().position(|v| *v == value))
                            .unwrap_or(0);
                        (path, index, value)
                    })
                    .collect(),
                spec,
            })
            .collect(),
        Err(e) => {
            errors.push(format!("{prefix}/base{}", e.pointer), e.message);
            Vec::new()
        }
    }
}

/// Where a problem at `pointer` (inside a cell's spec) comes from: the varied value when
/// the field was varied, else the base.
fn cell_pointer(pointer: &str, cell: &Cell, prefix: &str) -> String {
    for (path, index, _) in &cell.assignments {
        let field: String = path.split('.').map(|p| format!("/{}", escape(p))).collect();
        if pointer == field || pointer.starts_with(&format!("{field}/")) {
            return format!("{prefix}/vary/{}/{index}", escape(path));
        }
    }
    format!("{prefix}/base{pointer}")
}

fn assignments_map(cell: &Cell) -> Map<String, Value> {
    cell.assignments
        .iter()
        .map(|(path, _, value)| (path.clone(), value.clone()))
        .collect()
}

/// Validate a submission and list its runs. Every problem is reported with a pointer into
/// the body (`/scenarios/3/obstacles/0/length`, `/sweep/vary/gap/2`, `/max_speed/min_kmh`).
pub fn plan(
    request: &SubmitJobRequest,
    profiles: &dyn Fn(&str) -> Option<DriverParameters>,
    limits: &Limits,
) -> Result<Plan, Vec<FieldError>> {
    let mut errors = Errors::default();
    let count = run_count(request);
    if count == 0 {
        return Err(vec![FieldError::new(
            "",
            "a job needs at least one run: scenarios, a sweep or a max_speed scan",
        )]);
    }
    if count > limits.max_runs {
        return Err(vec![FieldError::new(
            "",
            format!(
                "a job has at most {} runs, this one would have {count}",
                limits.max_runs
            ),
        )]);
    }
    let mut runs = Vec::with_capacity(count);
    let mut resolved = Vec::with_capacity(count);
    let mut simulations = 0usize;

    for (i, value) in request.scenarios.iter().enumerate() {
        if errors.full() {
            break;
        }
        match check_spec(value, profiles, limits) {
            Ok((spec, r)) => {
                runs.push(RunWork::Scenario {
                    spec,
                    vary: Map::new(),
                });
                resolved.push(r);
                simulations += 1;
            }
            Err(list) => {
                for (p, d) in list {
                    errors.push(format!("/scenarios/{i}{p}"), d);
                }
            }
        }
    }

    if let Some(sweep) = &request.sweep {
        for cell in cells(&sweep.base, &sweep.vary, "/sweep", &mut errors) {
            if errors.full() {
                break;
            }
            match check_spec(&cell.spec, profiles, limits) {
                Ok((spec, r)) => {
                    runs.push(RunWork::Scenario {
                        spec,
                        vary: assignments_map(&cell),
                    });
                    resolved.push(r);
                    simulations += 1;
                }
                Err(list) => {
                    for (p, d) in list {
                        errors.push(cell_pointer(&p, &cell, "/sweep"), d);
                    }
                }
            }
        }
    }

    if let Some(scan) = &request.max_speed {
        let (min, max, step) = (scan.min_kmh, scan.max_kmh, scan.resolution_kmh);
        let mut speeds_ok = true;
        if !(min.is_finite() && min > 0.0 && min <= MAX_SPEED_KMH) {
            errors.push(
                "/max_speed/min_kmh".into(),
                format!("must be within (0, {MAX_SPEED_KMH}] km/h"),
            );
            speeds_ok = false;
        }
        if !(max.is_finite() && max >= min && max <= MAX_SPEED_KMH) {
            errors.push(
                "/max_speed/max_kmh".into(),
                format!("must be within [min_kmh, {MAX_SPEED_KMH}] km/h"),
            );
            speeds_ok = false;
        }
        if !(step.is_finite() && step > 0.0) {
            errors.push(
                "/max_speed/resolution_kmh".into(),
                "must be a positive number of km/h".into(),
            );
            speeds_ok = false;
        }
        let n_speeds = if speeds_ok {
            speed_count(min, max, step)
        } else {
            0.0
        };
        if n_speeds > limits.max_speeds as f64 {
            errors.push(
                "/max_speed/resolution_kmh".into(),
                format!(
                    "the scan would run {} speeds, more than the limit of {}",
                    if n_speeds < 1e12 {
                        format!("{n_speeds:.0}")
                    } else {
                        format!("{n_speeds:.1e}")
                    },
                    limits.max_speeds
                ),
            );
            speeds_ok = false;
        }
        for cell in cells(&scan.base, &scan.vary, "/max_speed", &mut errors) {
            if errors.full() || !speeds_ok {
                break;
            }
            let speed_field = if cell.spec.get("builtin").is_some() {
                "speed_kmh"
            } else {
                "ego.speed_kmh"
            };
            if scan.vary.contains_key(speed_field) {
                errors.push(
                    format!("/max_speed/vary/{speed_field}"),
                    "the scan sets the speed; do not vary it".into(),
                );
                break;
            }
            let work = RunWork::MaxSpeed {
                spec: cell.spec.clone(),
                vary: assignments_map(&cell),
                speed_field: speed_field.to_owned(),
                min_kmh: min,
                max_kmh: max,
                resolution_kmh: step,
            };
            // Checked at both ends of the scan: a speed-dependent problem shows at one.
            let low = check_spec(&work.spec_at(Some(min)), profiles, limits);
            let high = check_spec(&work.spec_at(Some(max)), profiles, limits);
            match (low, high) {
                (Ok((spec, r)), Ok(_)) => {
                    // The flat spec of the cell at its lowest speed; the scan resets it.
                    let RunWork::MaxSpeed { vary, .. } = work else {
                        unreachable!("built as a scan above")
                    };
                    runs.push(RunWork::MaxSpeed {
                        spec,
                        vary,
                        speed_field: speed_field.to_owned(),
                        min_kmh: min,
                        max_kmh: max,
                        resolution_kmh: step,
                    });
                    resolved.push(r);
                    simulations += n_speeds as usize; // at most limits.max_speeds here
                }
                (low, high) => {
                    for (p, d) in [low.err(), high.err()].into_iter().flatten().flatten() {
                        let pointer = if p == format!("/{}", speed_field.replace('.', "/")) {
                            "/max_speed/max_kmh".to_owned()
                        } else {
                            cell_pointer(&p, &cell, "/max_speed")
                        };
                        errors.push(pointer, d);
                    }
                }
            }
        }
    }

    if errors.list.is_empty() && simulations > limits.max_simulations {
        errors.push(
            String::new(),
            format!(
                "a job runs at most {} simulations, this one would run {simulations}",
                limits.max_simulations
            ),
        );
    }
    if errors.list.is_empty() {
        Ok(Plan { runs, resolved })
    } else {
        Err(errors.list)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_profiles(_: &str) -> Option<DriverParameters> {
        None
    }

    fn request(body: Value) -> SubmitJobRequest {
        serde_json::from_value(body).expect("a request body")
    }

    fn pointers(r: Result<Plan, Vec<FieldError>>) -> Vec<String> {
        r.expect_err("invalid on purpose")
            .into_iter()
            .map(|e| e.pointer)
            .collect()
    }

    #[test]
    fn scenarios_then_sweep_then_scan_in_order() {
        let body = request(json!({
            "scenarios": [{"builtin": "step_steer", "duration": 2.0}],
            "sweep": {"base": {"builtin": "tight_gap", "duration": 3.0},
                      "vary": {"gap": [0.2, 0.4], "speed_kmh": [40, 60, 80]}},
            "max_speed": {"base": {"builtin": "tight_gap", "duration": 3.0},
                          "vary": {"dx": [20, 30]},
                          "min_kmh": 20, "max_kmh": 60, "resolution_kmh": 20},
        }));
        let plan = plan(&body, &no_profiles, &Limits::default()).expect("valid");
        assert_eq!(plan.runs.len(), 1 + 6 + 2);
        assert_eq!(plan.resolved.len(), plan.runs.len());
        assert_eq!(plan.runs[0].kind(), "scenario");
        // The last key varies fastest.
        assert_eq!(plan.runs[1].vary()["gap"], json!(0.2));
        assert_eq!(plan.runs[1].vary()["speed_kmh"], json!(40));
        assert_eq!(plan.runs[2].vary()["speed_kmh"], json!(60));
        assert_eq!(plan.runs[4].vary()["gap"], json!(0.4));
        assert_eq!(plan.resolved[2].ego.speed_kmh, 60.0);
        assert_eq!(plan.runs[7].kind(), "max_speed");
        assert_eq!(plan.runs[8].speeds(), vec![20.0, 40.0, 60.0]);
        assert_eq!(plan.runs[8].spec_at(Some(40.0))["speed_kmh"], json!(40.0));
    }

    #[test]
    fn bad_spec_is_reported_at_its_index_and_field() {
        let mut scenarios = vec![json!({"builtin": "step_steer", "duration": 1.0}); 5];
        scenarios[3] = json!({
            "ego": {"position": [0.0, 0.0], "yaw": 0.0, "speed_kmh": 50.0},
            "obstacles": [{"length": -1.0, "width": 1.6,
                           "trajectory": {"type": "constant_velocity",
                                          "position": [30.0, 0.0],
                                          "velocity": [0.0, 0.0]}}]
        });
        let found = pointers(plan(
            &request(json!({ "scenarios": scenarios })),
            &no_profiles,
            &Limits::default(),
        ));
        assert!(
            found
                .iter()
                .any(|p| p.starts_with("/scenarios/3/obstacles/0")),
            "{found:?}"
        );
        assert!(
            found.iter().all(|p| p.starts_with("/scenarios/3")),
            "{found:?}"
        );
    }

    #[test]
    fn a_bad_varied_value_points_at_the_value() {
        let body = request(json!({
            "sweep": {"base": {"builtin": "tight_gap", "duration": 3.0},
                      "vary": {"gap": [0.2, -5.0]}},
        }));
        let found = pointers(plan(&body, &no_profiles, &Limits::default()));
        assert_eq!(found, vec!["/sweep/vary/gap/1".to_owned()]);
        let body = request(json!({
            "sweep": {"base": {"builtin": "tight_gap", "duration": -3.0},
                      "vary": {"gap": [0.2, 0.4]}},
        }));
        let found = pointers(plan(&body, &no_profiles, &Limits::default()));
        assert_eq!(found, vec!["/sweep/base/duration".to_owned()]);
    }

    #[test]
    fn limits_are_field_errors() {
        let limits = Limits {
            max_runs: 3,
            ..Limits::default()
        };
        let spec = json!({"builtin": "step_steer", "duration": 1.0});
        let body = request(json!({"scenarios": [spec, spec, spec, spec]}));
        assert_eq!(
            pointers(plan(&body, &no_profiles, &limits)),
            vec![String::new()]
        );

        let body = request(json!({"scenarios": [{"builtin": "step_steer", "duration": 500.0}]}));
        assert_eq!(
            pointers(plan(&body, &no_profiles, &Limits::default())),
            vec!["/scenarios/0/duration".to_owned()]
        );
        let body = request(json!({"scenarios": [
            {"builtin": "step_steer", "duration": 100.0, "trace_step": 0.001}]}));
        assert_eq!(
            pointers(plan(&body, &no_profiles, &Limits::default())),
            vec!["/scenarios/0/trace_step".to_owned()]
        );
        let body = request(json!({"max_speed": {"base": {"builtin": "tight_gap"},
            "min_kmh": 20, "max_kmh": 250, "resolution_kmh": 0.01}}));
        assert_eq!(
            pointers(plan(&body, &no_profiles, &Limits::default())),
            vec!["/max_speed/resolution_kmh".to_owned()]
        );
        let body = request(json!({"max_speed": {"base": {"builtin": "tight_gap"},
            "vary": {"speed_kmh": [1]}, "min_kmh": 20, "max_kmh": 30, "resolution_kmh": 5}}));
        assert_eq!(
            pointers(plan(&body, &no_profiles, &Limits::default())),
            vec!["/max_speed/vary/speed_kmh".to_owned()]
        );
        assert_eq!(
            pointers(plan(
                &SubmitJobRequest::default(),
                &no_profiles,
                &Limits::default()
            )),
            vec![String::new()]
        );
    }

    #[test]
    fn a_driver_profile_is_copied_into_the_run() {
        let driver = DriverParameters {
            sensitivity_gain: 0.7,
            min_difficulty: 0.05,
            max_steering_wheel_rate: Some(4.0),
            preview_time: 0.0,
        };
        let lookup = |id: &str| (id == "cautious").then_some(driver);
        let body = request(json!({"scenarios": [
            {"builtin": "step_steer", "duration": 1.0, "driver": {"profile": "cautious"}}]}));
        assert_eq!(profile_ids(&body), vec!["cautious".to_owned()]);
        let plan = plan(&body, &lookup, &Limits::default()).expect("valid");
        let spec = plan.runs[0].spec();
        assert_eq!(spec["driver"]["sensitivity_gain"], json!(0.7));
        assert_eq!(spec["driver"].get("profile"), None);
        let again = ScenarioSpec::from_value(spec.clone())
            .and_then(|s| s.resolve())
            .expect("the stored spec resolves without the profile");
        assert_eq!(again.driver, driver);

        let unknown = request(json!({"scenarios": [
            {"builtin": "step_steer", "driver": {"profile": "nobody"}}]}));
        assert_eq!(
            pointers(super::plan(&unknown, &lookup, &Limits::default())),
            vec!["/scenarios/0/driver/profile".to_owned()]
        );
    }

    #[test]
    fn run_work_round_trips_through_json() {
        let work = RunWork::MaxSpeed {
            spec: json!({"builtin": "tight_gap"}),
            vary: [("gap".to_owned(), json!(0.4))].into_iter().collect(),
            speed_field: "speed_kmh".into(),
            min_kmh: 20.0,
            max_kmh: 30.0,
            resolution_kmh: 5.0,
        };
        let text = serde_json::to_string(&work).expect("serializes");
        assert_eq!(
            serde_json::from_str::<RunWork>(&text).expect("parses"),
            work
        );
    }
}
