//! Bodies of `POST /v1/snapshots/assess` and of the stored assessments, and their
//! conversion from the model's [`crate::model::assess`] types.

use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use utoipa::ToSchema;

use super::dto::{
    DriverDto, EgoDto, EvaluateRequest, ObstacleDto, RoadEdgeDto, RoadEdgeMethodDto, ValidRequest,
};
use super::error::FieldError;
use crate::model::assess::{
    self, Assessment, AssessmentInput, Clearance, DEFAULT_HORIZON, Prediction,
};
use crate::model::scenario::spec::PlantKind;
use crate::model::types::DriverParameters;

/// The vehicle model of a prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlantDto {
    /// The nonlinear single track, built from the snapshot's `ego.vehicle` (the default:
    /// what the snapshot describes, with no hidden state it lacks).
    SingleTrack,
    /// The 14-DOF vehicle of the paper's simulations (§3), the sedan's parameters with the
    /// snapshot's footprint; the states a snapshot lacks (roll, pitch, wheel hop and spin)
    /// start at their quasi-steady equilibrium with the measured ones.
    FourteenDof,
}

impl From<PlantDto> for PlantKind {
    fn from(p: PlantDto) -> Self {
        match p {
            PlantDto::SingleTrack => PlantKind::SingleTrack,
            PlantDto::FourteenDof => PlantKind::FourteenDof,
        }
    }
}

impl From<PlantKind> for PlantDto {
    fn from(p: PlantKind) -> Self {
        match p {
            PlantKind::SingleTrack => PlantDto::SingleTrack,
            PlantKind::FourteenDof => PlantDto::FourteenDof,
        }
    }
}

/// Body of `POST /v1/snapshots/assess`: a snapshot as `POST /v1/snapshots/evaluate` takes
/// it, with the horizon and the plant.
//
// (Not a doc comment: utoipa would put it in the OpenAPI description.) Its first ten
// fields are `EvaluateRequest`'s, declared again rather than embedded: serde's `flatten`
// does not work with `deny_unknown_fields` (an unknown field must stay a 422 naming it),
// and the descriptions the OpenAPI document shows differ (an assessment's obstacles are
// extrapolated, its session orders assessments). The two meet in one place each way,
// `AssessRequest::snapshot_request` and `AssessRequest::from_snapshot`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AssessRequest {
    /// Groups the assessments of one drive.
    #[serde(default)]
    pub session: Option<String>,
    /// Seconds within the session; orders the session's assessments.
    #[serde(default)]
    pub time: Option<f64>,
    /// Driver sample time T_s, s (default 1/24): the driver acts every T_s.
    #[serde(default)]
    pub sample_time: Option<f64>,
    /// `false` assesses without storing (default `true`).
    #[serde(default)]
    pub store: Option<bool>,
    /// How road-edge collision points are found (default `perpendicular`).
    #[serde(default)]
    pub road_edge_method: Option<RoadEdgeMethodDto>,
    /// The ego vehicle: the prediction's initial state.
    pub ego: EgoDto,
    /// Obstacles, extrapolated at constant acceleration and yaw rate.
    #[serde(default)]
    pub obstacles: Vec<ObstacleDto>,
    /// Road edges, fixed.
    #[serde(default)]
    pub road_edges: Vec<RoadEdgeDto>,
    /// The driver predicted (default: ideal); a `preset` or inline parameters.
    #[serde(default)]
    pub driver: Option<DriverDto>,
    /// A stored driver profile whose current parameters drive (instead of `driver`).
    #[serde(default)]
    pub driver_id: Option<String>,
    /// Predicted time, s, within (0, 10] (default 4).
    #[serde(default)]
    pub horizon: Option<f64>,
    /// The vehicle model (default `single_track`).
    #[serde(default)]
    pub plant: Option<PlantDto>,
}

/// A validated assessment request.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidAssessment {
    /// The snapshot part, validated as an evaluation's.
    pub valid: ValidRequest,
    /// Predicted time, s.
    pub horizon: f64,
    /// The plant.
    pub plant: PlantKind,
}

impl ValidAssessment {
    /// The model's input.
    pub fn input(&self) -> AssessmentInput {
        AssessmentInput {
            snapshot: self.valid.snapshot.clone(),
            horizon: self.horizon,
            plant: self.plant,
        }
    }
}

impl AssessRequest {
    /// The snapshot part as an evaluation request.
    pub fn snapshot_request(&self) -> EvaluateRequest {
        EvaluateRequest {
            session: self.session.clone(),
            time: self.time,
            sample_time: self.sample_time,
            store: self.store,
            road_edge_method: self.road_edge_method,
            ego: self.ego.clone(),
            obstacles: self.obstacles.clone(),
            road_edges: self.road_edges.clone(),
            driver: self.driver.clone(),
            driver_id: self.driver_id.clone(),
        }
    }

    /// The assessment of `snapshot` over `horizon` on `plant` (the inverse of
    /// [`AssessRequest::snapshot_request`]).
    pub fn from_snapshot(
        snapshot: EvaluateRequest,
        horizon: Option<f64>,
        plant: Option<PlantDto>,
    ) -> Self {
        let EvaluateRequest {
            session,
            time,
            sample_time,
            store,
            road_edge_method,
            ego,
            obstacles,
            road_edges,
            driver,
            driver_id,
        } = snapshot;
        Self {
            session,
            time,
            sample_time,
            store,
            road_edge_method,
            ego,
            obstacles,
            road_edges,
            driver,
            driver_id,
            horizon,
            plant,
        }
    }

    /// Check every field (the snapshot's as `POST /v1/snapshots/evaluate` does, then the
    /// horizon); on failure, every offending field with its JSON pointer.
    pub fn validate(&self) -> Result<ValidAssessment, Vec<FieldError>> {
        let snapshot = self.snapshot_request().validate();
        let horizon = self.horizon.unwrap_or(DEFAULT_HORIZON);
        let mut errors: Vec<FieldError> = assess::problems(horizon)
            .into_iter()
            .map(|e| FieldError::new(e.pointer, e.message))
            .collect();
        match snapshot {
            Ok(valid) if errors.is_empty() => Ok(ValidAssessment {
                valid,
                horizon,
                plant: self.plant.map_or(assess::DEFAULT_PLANT, Into::into),
            }),
            Ok(_) => Err(errors),
            Err(mut e) => {
                e.append(&mut errors);
                Err(e)
            }
        }
    }
}

/// A collision: the object hit and when.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CollisionDto {
    /// The obstacle's or road edge's id.
    pub object: String,
    /// Time from the snapshot, s.
    pub time: f64,
}

/// The minimum clearance to one object over the prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClearanceDto {
    /// The obstacle's or road edge's id.
    pub id: String,
    /// Smallest distance between the ego's rectangle and the object's, m (0: contact).
    pub distance: f64,
    /// When, s from the snapshot.
    pub time: f64,
}

/// One sample of the predicted ego trajectory (every `sample_time`, and at a collision).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SampleDto {
    /// Time from the snapshot, s.
    pub t: f64,
    /// Centre of mass x, m.
    pub x: f64,
    /// Centre of mass y, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw: f64,
    /// Speed along the body's x axis, m/s.
    pub speed: f64,
    /// Road-wheel angle commanded, rad.
    pub steering_angle: f64,
}

/// One driver's predicted outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OutcomeDto {
    /// No collision within the horizon.
    pub capable: bool,
    /// The first collision (the prediction stops there); null for none.
    pub collision: Option<CollisionDto>,
    /// Minimum clearance to each obstacle, then each road edge, in request order.
    pub min_clearance: Vec<ClearanceDto>,
    /// The ego's predicted trajectory.
    pub trajectory: Vec<SampleDto>,
}

/// A driver's parameters (eqs. 48–49).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DriverParametersDto {
    /// Sensitivity gain K_sen.
    pub sensitivity_gain: f64,
    /// Minimum noticeable difficulty TD_min, 1/s.
    pub min_difficulty: f64,
    /// Steering-wheel rate cap, rad/s; null: none.
    pub max_steering_wheel_rate: Option<f64>,
    /// Road-edge preview time T_p, s.
    pub preview_time: f64,
}

impl From<DriverParameters> for DriverParametersDto {
    fn from(d: DriverParameters) -> Self {
        Self {
            sensitivity_gain: d.sensitivity_gain,
            min_difficulty: d.min_difficulty,
            max_steering_wheel_rate: d.max_steering_wheel_rate,
            preview_time: d.preview_time,
        }
    }
}

/// How `intervene_by` was searched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SearchDto {
    /// Takeover predictions run (besides this driver's and the ideal driver's).
    pub runs: usize,
    /// Spacing of the coarse scan of takeover times, s (bisection follows in one bracket).
    pub coarse_step: f64,
    /// The coarse scan found a safe takeover after an unsafe one: the outcome is not
    /// monotone in the takeover time here, and `intervene_by` is the latest safe time of
    /// the scan's last safe bracket.
    pub non_monotone: bool,
}

/// Body of a successful `POST /v1/snapshots/assess`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AssessResponse {
    /// Id of the stored assessment; null when not stored.
    pub id: Option<String>,
    /// Version of the model.
    pub model_version: String,
    /// Predicted time, s.
    pub horizon: f64,
    /// The vehicle model predicted with.
    pub plant: PlantDto,
    /// Driver sample time T_s, s (the trajectory's spacing).
    pub sample_time: f64,
    /// No collision within the horizon for this driver (`driver`).
    pub capable: bool,
    /// The latest time from now, s, at which a takeover by the ideal driver still avoids
    /// the collision; null when the driver avoids it on their own, 0 when no takeover does
    /// or only an immediate one (`ideal.capable` tells which).
    pub intervene_by: Option<f64>,
    /// This driver's prediction.
    pub driver: OutcomeDto,
    /// The ideal driver's prediction from the same state (a takeover at 0).
    pub ideal: OutcomeDto,
    /// The driver that takes over: the ideal driver with this driver's preview time.
    pub takeover_driver: DriverParametersDto,
    /// The parameters of the driver predicted.
    pub driver_parameters: DriverParametersDto,
    /// The search behind `intervene_by`; null when none was needed.
    pub search: Option<SearchDto>,
}

fn clearance(c: &Clearance) -> ClearanceDto {
    ClearanceDto {
        id: c.id.clone(),
        // JSON has no infinity: an object never measured (a run that ended at once) is
        // reported at the largest finite distance.
        distance: if c.distance.is_finite() {
            c.distance
        } else {
            f64::MAX
        },
        time: c.time,
    }
}

impl From<&Prediction> for OutcomeDto {
    fn from(p: &Prediction) -> Self {
        Self {
            capable: p.collision.is_none(),
            collision: p.collision.as_ref().map(|c| CollisionDto {
                object: c.object.clone(),
                time: c.time,
            }),
            min_clearance: p.clearances.iter().map(clearance).collect(),
            trajectory: p
                .trajectory
                .iter()
                .map(|s| SampleDto {
                    t: s.t,
                    x: s.x,
                    y: s.y,
                    yaw: s.yaw,
                    speed: s.speed,
                    steering_angle: s.steering_angle,
                })
                .collect(),
        }
    }
}

impl AssessResponse {
    /// The response for an assessment of `input`, stored under `id` if any.
    pub fn new(id: Option<String>, input: &AssessmentInput, a: &Assessment) -> Self {
        Self {
            id,
            model_version: crate::model::MODEL_VERSION.to_owned(),
            horizon: input.horizon,
            plant: input.plant.into(),
            sample_time: input.snapshot.sample_time,
            capable: a.capable,
            intervene_by: a.intervene_by,
            driver: (&a.driver).into(),
            ideal: (&a.ideal).into(),
            takeover_driver: a.takeover_driver.into(),
            driver_parameters: input.snapshot.driver.into(),
            search: a.search.map(|s| SearchDto {
                runs: s.runs,
                coarse_step: s.coarse_step,
                non_monotone: s.non_monotone,
            }),
        }
    }
}

/// A stored assessment, as read back.
#[derive(Debug, Serialize, ToSchema)]
pub struct StoredAssessment {
    /// The assessment's id.
    pub id: String,
    /// The drive it belongs to.
    pub session: Option<String>,
    /// Seconds within the session.
    pub time: Option<f64>,
    /// When it was stored, RFC 3339 UTC.
    pub created_at: String,
    /// Version of the model that assessed it.
    pub model_version: String,
    /// The request body exactly as posted (a stream's message: the snapshot as assessed).
    #[schema(value_type = Object)]
    pub request: Box<RawValue>,
    /// The response exactly as returned.
    #[schema(value_type = AssessResponse)]
    pub response: Box<RawValue>,
}

/// One page of a session's assessments, in time order.
#[derive(Debug, Serialize, ToSchema)]
pub struct AssessmentPage {
    /// The session.
    pub session: String,
    /// The assessments of this page.
    pub assessments: Vec<StoredAssessment>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_snapshot_part_goes_out_and_back_unchanged() {
        let mut body = crate::service::examples::tight_gap_assessment("table4_driver_1");
        body["horizon"] = serde_json::json!(3.5);
        body["plant"] = serde_json::json!("fourteen_dof");
        let request: AssessRequest = serde_json::from_value(body).expect("a valid request");
        assert!(request.horizon.is_some() && request.plant.is_some() && request.driver.is_some());
        let snapshot = request.snapshot_request();
        assert_eq!(snapshot.ego, request.ego);
        assert_eq!(snapshot.session.as_deref(), Some("tight-gap"));
        let back = AssessRequest::from_snapshot(snapshot, request.horizon, request.plant);
        assert_eq!(back, request);
    }
}
