//! The scenario spec: one JSON format for the CLI and the HTTP jobs.
//!
//! A spec is a flat JSON object: either `{"builtin": NAME, ...parameters, ...settings}` or a
//! custom scene `{"ego": ..., "road_edges": [...], "obstacles": [...], ...settings}`. The
//! settings (`plant`, `vehicle`, `driver`, `duration`, `sample_time`, `road_edge_method`,
//! `trace_step`, `hold_speed`, `speed_control`) are shared by both. Unknown fields are
//! rejected; errors carry a JSON pointer to the field. [`ScenarioSpec::resolve`] fills every
//! default and validates everything, collecting all problems.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::builtins::Builtin;
use super::trajectory::Trajectory;
use crate::model::single_track::SingleTrackParameters;
use crate::model::types::{
    DECLARED_PREVIEW_TIME, DEFAULT_SAMPLE_TIME, DRIVER_PRESET_NAMES, DriverParameters,
    DriverPreset, MAX_PREVIEW_TIME, RoadEdgeMethod, Side, Vec2,
};
use crate::model::vehicle::{VehicleError, VehicleParameters};

/// Longest simulated duration, s.
pub const MAX_DURATION: f64 = 600.0;
/// Most obstacles in one scenario.
pub const MAX_OBSTACLES: usize = 100;
/// Most points in one road edge.
pub const MAX_EDGE_POINTS: usize = 10_000;
/// Smallest trace step, s.
pub const MIN_TRACE_STEP: f64 = 1e-3;
/// Highest ego speed accepted, km/h.
pub const MAX_SPEED_KMH: f64 = 400.0;

/// One problem with a spec: where (a JSON pointer into the spec) and what.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldError {
    /// JSON pointer (RFC 6901) to the offending field, e.g. `/obstacles/2/length`.
    pub pointer: String,
    /// What is wrong.
    pub message: String,
}

impl FieldError {
    /// A problem at `pointer`.
    pub fn new(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            pointer: pointer.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = if self.pointer.is_empty() {
            "(root)"
        } else {
            &self.pointer
        };
        write!(f, "{p}: {}", self.message)
    }
}

/// Why a scenario cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The spec has problems; all of them are listed.
    #[error("invalid scenario spec: {}", join(.0))]
    Invalid(Vec<FieldError>),
    /// The chosen plant is not available in this build.
    #[error("/plant: the {0} plant is not yet available")]
    PlantUnavailable(String),
}

impl ScenarioError {
    /// The field errors (one for an unavailable plant).
    pub fn field_errors(&self) -> Vec<FieldError> {
        match self {
            ScenarioError::Invalid(v) => v.clone(),
            ScenarioError::PlantUnavailable(p) => vec![FieldError::new(
                "/plant",
                format!("the {p} plant is not yet available"),
            )],
        }
    }
}

fn join(errors: &[FieldError]) -> String {
    errors
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// Which vehicle model a scenario drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The 14-DOF vehicle (`crate::model::vehicle`).
    FourteenDof,
    /// The nonlinear single track ([`crate::model::single_track`]).
    SingleTrack,
}

impl PlantKind {
    /// The name used in specs.
    pub fn name(self) -> &'static str {
        match self {
            PlantKind::FourteenDof => "fourteen_dof",
            PlantKind::SingleTrack => "single_track",
        }
    }
}

/// The plant used when a spec names none: the 14-DOF vehicle of the paper's simulations (§3).
pub const DEFAULT_PLANT: PlantKind = PlantKind::FourteenDof;

/// The driver of a spec: parameters (missing ones from the ideal driver), or a stored
/// profile that the service resolves.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum DriverSpec {
    /// A stored driver profile, `{"profile": id}`.
    Profile {
        /// The profile's id.
        profile: String,
    },
    /// Explicit parameters.
    Parameters(DriverOverrides),
}

/// Driver parameters of a spec; absent ones are the preset's, or without a preset the
/// ideal driver's (§3). The 90° turn's default preview time is
/// [`DECLARED_PREVIEW_TIME`] for every driver given without one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverOverrides {
    /// A named driver ([`DriverPreset`]: `ideal`, `table4_driver_1`, `_2`, `_3`) whose
    /// parameters the other fields override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// Sensitivity gain K_sen (eq. 48); default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensitivity_gain: Option<f64>,
    /// Minimum noticeable difficulty TD_min (eq. 48), 1/s; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_difficulty: Option<f64>,
    /// Maximum steering-wheel rate (eq. 49), rad/s; default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steering_wheel_rate: Option<f64>,
    /// Road-edge preview time T_p, s, within [0, 5]; default 0 (the 90° turn:
    /// [`DECLARED_PREVIEW_TIME`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preview_time: Option<f64>,
}

/// The parameters a preset name stands for; an unknown name is an error at `pointer`
/// listing the presets.
pub fn driver_preset(name: &str, pointer: &str) -> Result<DriverParameters, FieldError> {
    DriverPreset::from_name(name)
        .map(DriverPreset::parameters)
        .ok_or_else(|| {
            FieldError::new(
                pointer,
                format!(
                    "unknown driver preset {name:?}; expected one of {}",
                    DRIVER_PRESET_NAMES.join(", ")
                ),
            )
        })
}

/// The problem with a preview time, if any: it must lie within [0, [`MAX_PREVIEW_TIME`]] s.
pub fn preview_time_problem(t: f64) -> Option<String> {
    (!(t.is_finite() && (0.0..=MAX_PREVIEW_TIME).contains(&t)))
        .then(|| format!("must be within [0, {MAX_PREVIEW_TIME}] s, got {t}"))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileRef {
    profile: String,
}

impl<'de> Deserialize<'de> for DriverSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = Value::deserialize(d)?;
        let mark = |e: FieldError| D::Error::custom(marked_error(&e.pointer, &e.message));
        if v.get("profile").is_some() {
            let p: ProfileRef = from_value_at(v, "").map_err(mark)?;
            Ok(DriverSpec::Profile { profile: p.profile })
        } else {
            let o: DriverOverrides = from_value_at(v, "").map_err(mark)?;
            Ok(DriverSpec::Parameters(o))
        }
    }
}

/// The longitudinal PI controller holding the initial speed through drive and brake torque:
/// F = m·(k_p·e + k_i·∫e) + ½·c_d·u² + 0.01·m·g, e = u_ref − u, torque = F·wheel_radius.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpeedControl {
    /// Proportional gain k_p, 1/s (default 2).
    pub proportional_gain: f64,
    /// Integral gain k_i, 1/s² (default 1).
    pub integral_gain: f64,
    /// Wheel radius used to turn the force into torque, m (default 0.31).
    pub wheel_radius: f64,
}

impl Default for SpeedControl {
    fn default() -> Self {
        Self {
            proportional_gain: 2.0,
            integral_gain: 1.0,
            wheel_radius: 0.31,
        }
    }
}

/// The settings shared by built-ins and custom scenes; `None` takes the default.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// Vehicle model; default [`DEFAULT_PLANT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantKind>,
    /// Overrides overlaid on the plant's preset parameters (a JSON object).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<Map<String, Value>>,
    /// The driver; default the ideal driver.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<DriverSpec>,
    /// Simulated time, s; default per built-in (10 s for a custom scene).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Driver sample time T_s, s; default 1/24.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_time: Option<f64>,
    /// How collision points on road edges are found; default perpendicular.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub road_edge_method: Option<RoadEdgeMethod>,
    /// Finer trace rows, s; default one row per driver step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_step: Option<f64>,
    /// Hold the initial speed with a PI controller; default true closed loop, false open loop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_speed: Option<bool>,
    /// Gains of the speed controller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_control: Option<SpeedControl>,
}

/// The keys of a spec that belong to [`Settings`].
pub const SETTINGS_KEYS: [&str; 9] = [
    "plant",
    "vehicle",
    "driver",
    "duration",
    "sample_time",
    "road_edge_method",
    "trace_step",
    "hold_speed",
    "speed_control",
];

/// The ego's initial state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoSpec {
    /// Centre of mass, m (`[x, y]` or `{x, y}`); default the origin.
    #[serde(default = "origin", deserialize_with = "super::point::one")]
    pub position: Vec2,
    /// Heading, rad; default 0.
    #[serde(default)]
    pub yaw: f64,
    /// Initial (and held) speed, km/h.
    pub speed_kmh: f64,
}

fn origin() -> Vec2 {
    Vec2::zeros()
}

/// A road edge of a custom scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeSpec {
    /// Name; default `edge_<index>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Polyline, world frame, m; 2 to 10 000 points, each `[x, y]` or `{x, y}`.
    #[serde(deserialize_with = "super::point::many")]
    pub points: Vec<Vec2>,
    /// Side of the ego; absent: by the side of the nearest point at each step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side: Option<Side>,
}

/// An obstacle of a custom scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Name; default `obstacle_<index>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Length, m.
    pub length: f64,
    /// Width, m.
    pub width: f64,
    /// Motion of the centre.
    #[serde(with = "crate::model::scenario::trajectory::tagged")]
    pub trajectory: Trajectory,
    /// The trajectory's x is written against the ego's nominal progress x₀ + v₀·t (its
    /// initial x and held speed); the simulated ego's departure from that along world x is
    /// added to the obstacle's position, velocity and acceleration, so the obstacle keeps
    /// its place relative to the simulated ego (Table 2's x_V(t), "the horizontal location
    /// of the vehicle"). Default false: the trajectory is absolute.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub follows_ego: bool,
}

/// An open-loop steering input replacing the driver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SteeringProfile {
    /// 0 until `start`, a linear ramp over `ramp_time` to the angle, then held.
    Step {
        /// Time the ramp begins, s.
        start: f64,
        /// Duration of the ramp, s (0 for a true step).
        ramp_time: f64,
        /// Final road-wheel angle, degrees.
        road_wheel_angle_deg: f64,
    },
}

impl SteeringProfile {
    /// Road-wheel angle at `t`, rad.
    pub fn angle(&self, t: f64) -> f64 {
        match *self {
            SteeringProfile::Step {
                start,
                ramp_time,
                road_wheel_angle_deg,
            } => {
                let full = road_wheel_angle_deg.to_radians();
                if t <= start {
                    0.0
                } else if ramp_time <= 0.0 || t >= start + ramp_time {
                    full
                } else {
                    full * (t - start) / ramp_time
                }
            }
        }
    }
}

/// A custom scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CustomScene {
    /// The ego's initial state.
    pub ego: EgoSpec,
    /// Road edges (obstacles for the driver, §2.2).
    #[serde(default)]
    pub road_edges: Vec<EdgeSpec>,
    /// Moving obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Open-loop steering instead of the driver.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steering: Option<SteeringProfile>,
}

/// What a spec describes.
#[derive(Debug, Clone, PartialEq)]
pub enum Scene {
    /// A built-in scenario with its parameters (defaults filled).
    Builtin(Builtin),
    /// A custom scene.
    Custom(CustomScene),
}

/// A parsed scenario spec.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec {
    /// The scene.
    pub scene: Scene,
    /// The shared settings.
    pub settings: Settings,
}

/// Separates a nested pointer from its message in errors raised inside a `Deserialize`
/// impl (where serde's own path ends); [`from_value_at`] splices it back.
const POINTER_MARK: char = '\u{1f}';

/// An error message carrying a pointer relative to the value being deserialised.
pub(crate) fn marked_error(pointer: &str, message: &str) -> String {
    format!("{POINTER_MARK}{pointer}{POINTER_MARK}{message}")
}

/// Deserialize `value` into `T`, turning the error into a [`FieldError`] whose pointer is
/// `prefix` + the path serde reached.
pub(crate) fn from_value_at<T: DeserializeOwned>(
    value: Value,
    prefix: &str,
) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let mut pointer = prefix.to_string();
        for seg in e.path().iter() {
            use serde_path_to_error::Segment;
            match seg {
                Segment::Seq { index } => pointer.push_str(&format!("/{index}")),
                Segment::Map { key } => {
                    pointer.push('/');
                    pointer.push_str(&key.replace('~', "~0").replace('/', "~1"));
                }
                Segment::Enum { .. } | Segment::Unknown => {}
            }
        }
        let message = e.inner().to_string();
        // A nested Deserialize impl marks its own path: splice it on.
        if let Some(rest) = message.strip_prefix(POINTER_MARK)
            && let Some((inner, msg)) = rest.split_once(POINTER_MARK)
        {
            pointer.push_str(inner);
            return FieldError::new(pointer, msg);
        }
        FieldError::new(pointer, message)
    })
}

/// The reads a value of a spec may take to list its problems ([`crate::model::input`]).
const MAX_READS: usize = 200;

/// Deserialize `value` into `T` like [`from_value_at`], and when it fails list every
/// problem (unknown fields, wrong types, missing fields), in the API's words.
pub(crate) fn from_value_all<T: DeserializeOwned>(
    value: Value,
    prefix: &str,
) -> Result<T, Vec<FieldError>> {
    crate::model::input::read_all(
        value,
        |v| from_value_at::<T>(v.clone(), "").map_err(|e| (e.pointer, e.message)),
        MAX_READS,
    )
    .map_err(|problems| {
        problems
            .into_iter()
            .map(|(pointer, message)| FieldError::new(format!("{prefix}{pointer}"), message))
            .collect()
    })
}

/// The fields of a custom scene (besides the settings).
pub const CUSTOM_SCENE_KEYS: [&str; 4] = ["ego", "road_edges", "obstacles", "steering"];

/// The names a spec's top level may have: `builtin` and the built-in's parameters, or the
/// custom scene's fields; then the settings. `None` for an unknown built-in.
fn top_level_names(builtin: Option<&str>) -> Option<Vec<String>> {
    let mut names: Vec<String> = match builtin {
        Some(name) => {
            let b = super::builtins::list_builtins()
                .into_iter()
                .find(|b| b.name == name)?;
            std::iter::once("builtin".to_owned())
                .chain(b.parameters.into_iter().map(|p| p.name))
                .collect()
        }
        None => CUSTOM_SCENE_KEYS.iter().map(|k| (*k).to_owned()).collect(),
    };
    names.extend(SETTINGS_KEYS.iter().map(|k| (*k).to_owned()));
    Some(names)
}

impl ScenarioSpec {
    /// Parse a spec from JSON text.
    pub fn from_json(text: &str) -> Result<Self, ScenarioError> {
        let value: Value = serde_json::from_str(text).map_err(|e| {
            ScenarioError::Invalid(vec![FieldError::new("", format!("not valid JSON: {e}"))])
        })?;
        Self::from_value(value)
    }

    /// Parse a spec from a JSON value. Collects the errors of the settings and the scene.
    pub fn from_value(value: Value) -> Result<Self, ScenarioError> {
        let Value::Object(mut map) = value else {
            return Err(ScenarioError::Invalid(vec![FieldError::new(
                "",
                "a scenario spec must be a JSON object",
            )]));
        };
        let mut errors = Vec::new();
        // Unknown names at the top level are told about every name a spec of this kind
        // takes: the scene's and the settings' (each part alone knows only its own).
        let builtin = map
            .get("builtin")
            .and_then(Value::as_str)
            .map(str::to_owned);
        let has_builtin = map.contains_key("builtin");
        if let Some(allowed) = top_level_names(builtin.as_deref())
            && (builtin.is_some() || !has_builtin)
        {
            for (key, message) in crate::model::input::unknown_keys(&map, &allowed) {
                map.remove(&key);
                errors.push(FieldError::new(
                    format!("/{}", key.replace('~', "~0").replace('/', "~1")),
                    message,
                ));
            }
        }
        let mut settings_map = Map::new();
        let mut scene_map = Map::new();
        for (k, v) in map {
            if SETTINGS_KEYS.contains(&k.as_str()) {
                settings_map.insert(k, v);
            } else {
                scene_map.insert(k, v);
            }
        }
        let settings = match from_value_all::<Settings>(Value::Object(settings_map), "") {
            Ok(s) => Some(s),
            Err(e) => {
                errors.extend(e);
                None
            }
        };
        let scene = if let Some(name) = scene_map.remove("builtin") {
            match name {
                Value::String(name) => match Builtin::from_params(&name, scene_map) {
                    Ok(b) => Some(Scene::Builtin(b)),
                    Err(e) => {
                        errors.extend(e);
                        None
                    }
                },
                _ => {
                    errors.push(FieldError::new("/builtin", "must be a string"));
                    None
                }
            }
        } else {
            match from_value_all::<CustomScene>(Value::Object(scene_map), "") {
                Ok(c) => Some(Scene::Custom(c)),
                Err(e) => {
                    errors.extend(e);
                    None
                }
            }
        };
        match (scene, settings) {
            (Some(scene), Some(settings)) if errors.is_empty() => Ok(Self { scene, settings }),
            _ => Err(ScenarioError::Invalid(errors)),
        }
    }

    /// The spec as the flat JSON object it was read from (built-in defaults filled).
    pub fn to_value(&self) -> Value {
        let mut map = match &self.scene {
            Scene::Builtin(b) => b.to_params(),
            Scene::Custom(c) => match serde_json::to_value(c) {
                Ok(Value::Object(m)) => m,
                _ => Map::new(),
            },
        };
        if let Ok(Value::Object(s)) = serde_json::to_value(&self.settings) {
            map.extend(s);
        }
        Value::Object(map)
    }

    /// Fill every default and validate; a driver profile is an error here (the service
    /// resolves profiles through [`ScenarioSpec::resolve_with`]).
    pub fn resolve(&self) -> Result<ResolvedScenario, ScenarioError> {
        self.resolve_with(&|_| None)
    }

    /// Fill every default and validate, looking driver profiles up with `profiles`.
    pub fn resolve_with(
        &self,
        profiles: &dyn Fn(&str) -> Option<DriverParameters>,
    ) -> Result<ResolvedScenario, ScenarioError> {
        let mut errors = Vec::new();
        let s = &self.settings;
        let (name, builtin, scene, default_duration, default_hold) = match &self.scene {
            Scene::Builtin(b) => {
                // A built-in's parameters are checked before it is expanded: the expansion
                // allocates from them (the arc's points), so it must not see unchecked ones.
                let problems = b.problems();
                if !problems.is_empty() {
                    return Err(ScenarioError::Invalid(problems));
                }
                let e = b.expand();
                (
                    b.name().to_string(),
                    Some(b.clone()),
                    e.scene,
                    e.duration,
                    e.hold_speed,
                )
            }
            Scene::Custom(c) => {
                let hold = c.steering.is_none();
                ("custom".to_string(), None, c.clone(), 10.0, hold)
            }
        };
        errors.extend(scene_problems(&scene));

        // The 90° turn drives every driver given without a preview time with the declared
        // one (§4.3: the paper's drivers see the edges seconds before the turn).
        let default_preview = match &builtin {
            Some(Builtin::NinetyDegreeTurn(_)) => DECLARED_PREVIEW_TIME,
            _ => 0.0,
        };
        let (driver, driver_profile) = match &s.driver {
            None => (
                DriverParameters {
                    preview_time: default_preview,
                    ..DriverParameters::ideal()
                },
                None,
            ),
            Some(DriverSpec::Parameters(o)) => {
                let base = match o.preset.as_deref() {
                    None => DriverParameters {
                        preview_time: default_preview,
                        ..DriverParameters::ideal()
                    },
                    Some(name) => driver_preset(name, "/driver/preset").unwrap_or_else(|e| {
                        errors.push(e);
                        DriverParameters::ideal()
                    }),
                };
                let d = DriverParameters {
                    sensitivity_gain: o.sensitivity_gain.unwrap_or(base.sensitivity_gain),
                    min_difficulty: o.min_difficulty.unwrap_or(base.min_difficulty),
                    max_steering_wheel_rate: o
                        .max_steering_wheel_rate
                        .or(base.max_steering_wheel_rate),
                    preview_time: o.preview_time.unwrap_or(base.preview_time),
                };
                if let Some(m) = preview_time_problem(d.preview_time) {
                    errors.push(FieldError::new("/driver/preview_time", m));
                }
                if !(d.sensitivity_gain.is_finite() && d.sensitivity_gain >= 0.0) {
                    errors.push(FieldError::new(
                        "/driver/sensitivity_gain",
                        "must be a non-negative number",
                    ));
                }
                if !(d.min_difficulty.is_finite() && d.min_difficulty >= 0.0) {
                    errors.push(FieldError::new(
                        "/driver/min_difficulty",
                        "must be a non-negative number",
                    ));
                }
                if let Some(r) = d.max_steering_wheel_rate
                    && !(r.is_finite() && r > 0.0)
                {
                    errors.push(FieldError::new(
                        "/driver/max_steering_wheel_rate",
                        "must be a positive number (rad/s)",
                    ));
                }
                (d, None)
            }
            Some(DriverSpec::Profile { profile }) => match profiles(profile) {
                Some(d) => (d, Some(profile.clone())),
                None => {
                    errors.push(FieldError::new(
                        "/driver/profile",
                        format!("unknown driver profile {profile:?}"),
                    ));
                    (DriverParameters::ideal(), Some(profile.clone()))
                }
            },
        };

        let duration = s.duration.unwrap_or(default_duration);
        if !(duration.is_finite() && duration > 0.0 && duration <= MAX_DURATION) {
            errors.push(FieldError::new(
                "/duration",
                format!("must be within (0, {MAX_DURATION}] s, got {duration}"),
            ));
        }
        let sample_time = s.sample_time.unwrap_or(DEFAULT_SAMPLE_TIME);
        if !(sample_time.is_finite() && sample_time > 0.0 && sample_time <= 1.0) {
            errors.push(FieldError::new(
                "/sample_time",
                format!("must be within (0, 1] s, got {sample_time}"),
            ));
        }
        if let Some(ts) = s.trace_step
            && !(ts.is_finite() && ts >= MIN_TRACE_STEP && ts <= sample_time)
        {
            errors.push(FieldError::new(
                "/trace_step",
                format!("must be within [{MIN_TRACE_STEP}, sample_time] s, got {ts}"),
            ));
        }
        let speed_control = s.speed_control.unwrap_or_default();
        for (name, v) in [
            ("proportional_gain", speed_control.proportional_gain),
            ("integral_gain", speed_control.integral_gain),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                errors.push(FieldError::new(
                    format!("/speed_control/{name}"),
                    "must be a non-negative number",
                ));
            }
        }
        if !(speed_control.wheel_radius.is_finite() && speed_control.wheel_radius > 0.0) {
            errors.push(FieldError::new(
                "/speed_control/wheel_radius",
                "must be a positive number",
            ));
        }
        let plant = s.plant.unwrap_or(DEFAULT_PLANT);
        let vehicle = s.vehicle.clone().unwrap_or_default();
        let plant_check = match plant {
            PlantKind::SingleTrack => single_track_parameters(&vehicle).map(|_| ()),
            PlantKind::FourteenDof => fourteen_dof_parameters(&vehicle).map(|_| ()),
        };
        if let Err(e) = plant_check {
            errors.extend(e);
        }

        if !errors.is_empty() {
            return Err(ScenarioError::Invalid(errors));
        }
        let road_edges = scene
            .road_edges
            .iter()
            .enumerate()
            .map(|(i, e)| ResolvedEdge {
                id: e.id.clone().unwrap_or_else(|| format!("edge_{i}")),
                points: e.points.clone(),
                side: e.side,
            })
            .collect();
        let obstacles = scene
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| ResolvedObstacle {
                id: o.id.clone().unwrap_or_else(|| format!("obstacle_{i}")),
                length: o.length,
                width: o.width,
                trajectory: o.trajectory.clone(),
                follows_ego: o.follows_ego,
            })
            .collect();
        Ok(ResolvedScenario {
            name,
            builtin,
            ego: scene.ego,
            road_edges,
            obstacles,
            open_loop_steering: scene.steering,
            driver,
            driver_profile,
            plant,
            vehicle,
            duration,
            sample_time,
            road_edge_method: s.road_edge_method.unwrap_or_default(),
            trace_step: s.trace_step,
            hold_speed: s.hold_speed.unwrap_or(default_hold),
            speed_control,
        })
    }
}

impl Serialize for ScenarioSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_value().serialize(s)
    }
}

impl<'de> Deserialize<'de> for ScenarioSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = Value::deserialize(d)?;
        ScenarioSpec::from_value(v).map_err(D::Error::custom)
    }
}

/// Overlay `overrides` on `base`, recursing into objects.
pub fn overlay(base: &mut Value, overrides: &Map<String, Value>) {
    if let Value::Object(b) = base {
        for (k, v) in overrides {
            match (b.get_mut(k), v) {
                (Some(slot @ Value::Object(_)), Value::Object(o)) => overlay(slot, o),
                _ => {
                    b.insert(k.clone(), v.clone());
                }
            }
        }
    }
}

/// A plant's parameters: its `preset` overlaid with the spec's `vehicle` object and read
/// back into the parameter struct; errors point into `/vehicle`. The 14-DOF arm of
/// `build_plant` uses it with `VehicleParameters::sedan()`.
pub fn overlay_parameters<T: Serialize + DeserializeOwned>(
    preset: &T,
    vehicle: &Map<String, Value>,
) -> Result<T, Vec<FieldError>> {
    let mut base = serde_json::to_value(preset)
        .map_err(|e| vec![FieldError::new("/vehicle", e.to_string())])?;
    overlay(&mut base, vehicle);
    from_value_all(base, "/vehicle")
}

/// The 14-DOF vehicle's parameters: the sedan preset overlaid with `vehicle`, validated.
pub fn fourteen_dof_parameters(
    vehicle: &Map<String, Value>,
) -> Result<VehicleParameters, Vec<FieldError>> {
    let p = overlay_parameters(&VehicleParameters::sedan(), vehicle)?;
    match p.validate() {
        Ok(()) => Ok(p),
        Err(VehicleError::InvalidParameters(bad)) => Err(bad
            .into_iter()
            .map(|b| FieldError::new(format!("/vehicle/{}", b.field), b.reason))
            .collect()),
    }
}

/// The single track's parameters: the sedan preset overlaid with `vehicle`, validated.
pub fn single_track_parameters(
    vehicle: &Map<String, Value>,
) -> Result<SingleTrackParameters, Vec<FieldError>> {
    let p = overlay_parameters(&SingleTrackParameters::sedan(), vehicle)?;
    let problems: Vec<FieldError> = p
        .problems()
        .into_iter()
        .map(|(f, m)| FieldError::new(format!("/vehicle/{f}"), m))
        .collect();
    if problems.is_empty() {
        Ok(p)
    } else {
        Err(problems)
    }
}

fn scene_problems(scene: &CustomScene) -> Vec<FieldError> {
    let mut out = Vec::new();
    let e = &scene.ego;
    if !(e.speed_kmh.is_finite() && e.speed_kmh > 0.0 && e.speed_kmh <= MAX_SPEED_KMH) {
        out.push(FieldError::new(
            "/ego/speed_kmh",
            format!(
                "must be within (0, {MAX_SPEED_KMH}] km/h, got {}",
                e.speed_kmh
            ),
        ));
    }
    if !(e.position.x.is_finite() && e.position.y.is_finite()) {
        out.push(FieldError::new("/ego/position", "must be finite"));
    }
    if !e.yaw.is_finite() {
        out.push(FieldError::new("/ego/yaw", "must be finite"));
    }
    if scene.obstacles.len() > MAX_OBSTACLES {
        out.push(FieldError::new(
            "/obstacles",
            format!(
                "at most {MAX_OBSTACLES} obstacles, got {}",
                scene.obstacles.len()
            ),
        ));
    }
    let mut ids = std::collections::HashSet::new();
    for (i, o) in scene.obstacles.iter().enumerate() {
        let at = format!("/obstacles/{i}");
        for (name, v) in [("length", o.length), ("width", o.width)] {
            if !(v.is_finite() && v > 0.0) {
                out.push(FieldError::new(
                    format!("{at}/{name}"),
                    format!("must be a positive number (m), got {v}"),
                ));
            }
        }
        for (p, m) in o.trajectory.problems() {
            out.push(FieldError::new(format!("{at}/trajectory{p}"), m));
        }
        let id = o.id.clone().unwrap_or_else(|| format!("obstacle_{i}"));
        if !ids.insert(id.clone()) {
            out.push(FieldError::new(
                format!("{at}/id"),
                format!("duplicate id {id:?}"),
            ));
        }
    }
    for (i, edge) in scene.road_edges.iter().enumerate() {
        let at = format!("/road_edges/{i}");
        let n = edge.points.len();
        if !(2..=MAX_EDGE_POINTS).contains(&n) {
            out.push(FieldError::new(
                format!("{at}/points"),
                format!("needs 2 to {MAX_EDGE_POINTS} points, got {n}"),
            ));
        }
        if let Some(j) = edge
            .points
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            out.push(FieldError::new(
                format!("{at}/points/{j}"),
                "must be finite",
            ));
        }
        let id = edge.id.clone().unwrap_or_else(|| format!("edge_{i}"));
        if !ids.insert(id.clone()) {
            out.push(FieldError::new(
                format!("{at}/id"),
                format!("duplicate id {id:?}"),
            ));
        }
    }
    if let Some(SteeringProfile::Step {
        start,
        ramp_time,
        road_wheel_angle_deg,
    }) = scene.steering
    {
        for (name, v) in [("start", start), ("ramp_time", ramp_time)] {
            if !(v.is_finite() && v >= 0.0) {
                out.push(FieldError::new(
                    format!("/steering/{name}"),
                    "must be a non-negative number (s)",
                ));
            }
        }
        if !(road_wheel_angle_deg.is_finite() && road_wheel_angle_deg.abs() <= 35.0) {
            out.push(FieldError::new(
                "/steering/road_wheel_angle_deg",
                "must be within ±35 degrees",
            ));
        }
    }
    out
}

/// A road edge with its id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedEdge {
    /// Name.
    pub id: String,
    /// Polyline, world frame, m.
    pub points: Vec<Vec2>,
    /// Side of the ego, or `None` to decide at each step.
    pub side: Option<Side>,
}

impl From<&ResolvedEdge> for crate::model::snapshot::RoadEdge {
    /// The edge as a snapshot takes it.
    fn from(e: &ResolvedEdge) -> Self {
        Self {
            id: e.id.clone(),
            points: e.points.clone(),
            side: e.side,
        }
    }
}

/// An obstacle with its id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedObstacle {
    /// Name.
    pub id: String,
    /// Length, m.
    pub length: f64,
    /// Width, m.
    pub width: f64,
    /// Motion of the centre.
    #[serde(with = "crate::model::scenario::trajectory::tagged")]
    pub trajectory: Trajectory,
    /// The trajectory's x is written against the ego's nominal progress x₀ + v₀·t (its
    /// initial x and held speed); the simulated ego's departure from that along world x is
    /// added to the obstacle's position, velocity and acceleration, so the obstacle keeps
    /// its place relative to the simulated ego (Table 2's x_V(t), "the horizontal location
    /// of the vehicle"). Default false: the trajectory is absolute.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub follows_ego: bool,
}

/// A scenario with every default filled: what is simulated, and the provenance of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedScenario {
    /// The built-in's name, or `custom`.
    pub name: String,
    /// The built-in and its parameters, when the spec was one.
    pub builtin: Option<Builtin>,
    /// The ego's initial state.
    pub ego: EgoSpec,
    /// Road edges.
    pub road_edges: Vec<ResolvedEdge>,
    /// Obstacles.
    pub obstacles: Vec<ResolvedObstacle>,
    /// Open-loop steering; `None`: the driver steers.
    pub open_loop_steering: Option<SteeringProfile>,
    /// The driver's parameters.
    pub driver: DriverParameters,
    /// The driver profile these came from, if any.
    pub driver_profile: Option<String>,
    /// Vehicle model.
    pub plant: PlantKind,
    /// Overrides of the plant's preset parameters.
    pub vehicle: Map<String, Value>,
    /// Simulated time, s.
    pub duration: f64,
    /// Driver sample time T_s, s.
    pub sample_time: f64,
    /// Road-edge collision point method.
    pub road_edge_method: RoadEdgeMethod,
    /// Finer trace rows, s.
    pub trace_step: Option<f64>,
    /// Whether the speed is held.
    pub hold_speed: bool,
    /// Speed controller gains.
    pub speed_control: SpeedControl,
}

impl ResolvedScenario {
    /// The initial speed, m/s.
    pub fn speed(&self) -> f64 {
        self.ego.speed_kmh / 3.6
    }
}
