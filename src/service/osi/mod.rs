//! ASAM OSI GroundTruth (3.x) as snapshot input: the two media types, decoding (protobuf
//! binary with prost, the protobuf JSON mapping with serde; [`proto`]) and the mapping to
//! the JSON snapshot ([`EvaluateRequest`]) that the rest of the service evaluates, stores
//! and answers exactly as a posted JSON snapshot.
//!
//! # Mapping
//!
//! | OSI | snapshot |
//! |---|---|
//! | `timestamp` (`seconds` + `nanos`/10⁹) | `time` |
//! | the `moving_object` whose `id` is `host_vehicle_id` | `ego` |
//! | its `base.position` x, y (the bounding box's centre) | `ego.position` (centre of mass and of the rectangle, as in the JSON form) |
//! | `base.orientation.yaw`, `base.velocity`, `base.acceleration`, `base.orientation_rate.yaw`, `base.orientation_acceleration.yaw` | `yaw`, `velocity`, `acceleration`, `yaw_rate`, `yaw_acceleration` |
//! | `base.dimension` length, width | `length`, `width` |
//! | `vehicle_attributes.steering_wheel_angle` ÷ the steering ratio (16) | `ego.steering_angle` (road wheel) |
//! | every other `moving_object`, every `stationary_object` with a `base` | `obstacles`, `id` = the OSI id in decimal |
//! | `lane_boundary` of type ROAD_EDGE, SNOW/GRASS/GRAVEL/SOIL_EDGE, GUARD_RAIL, CURB, STRUCTURE, BARRIER, SOUND_BARRIER | `road_edges`: `boundary_line[*].position` x, y; `id` in decimal |
//!
//! Painted and virtual lines (other lane boundary types), stationary objects without a base
//! and every field not named above are ignored; z, roll and pitch are dropped (the model is
//! planar). An absent acceleration or yaw acceleration of the ego is left to the bicycle
//! model, as an omitted one in JSON; absent rates and accelerations of obstacles are zero. A
//! stationary object has no velocity. `session`, `driver_id`, `store` and `sample_time`
//! come from the query string.
//!
//! # Errors
//!
//! Pointers name OSI fields by their .proto names, whichever spelling a JSON body used:
//! `/host_vehicle_id` when it is absent, `/host_vehicle_id/value` when it names no moving
//! object, `/lane_boundary/3/boundary_line` for a road edge of fewer than 2 points,
//! `/moving_object/2/base/dimension/length` for a non-positive length. The snapshot's own
//! checks ([`EvaluateRequest::validate`]) run on the mapped snapshot and their pointers are
//! translated back to the OSI field they came from ([`Origins::translate`]). A protobuf body
//! that does not decode is a 400 whose detail names the message and field where decoding
//! stopped (prost's trace); a JSON body that is not JSON is a 400, one of the wrong shape a
//! 422 at the field (in the body's spelling).

pub mod proto;

use bytes::Bytes;
use prost::Message;
use serde::Deserialize;

use crate::model::types::BicycleParameters;
use crate::service::dto::{EgoDto, EvaluateRequest, ObstacleDto, Point, RoadEdgeDto};
use crate::service::error::{ApiError, FieldError};
use crate::service::extract;
use proto::{GroundTruth, Vector3d};

/// Media type of a GroundTruth in protobuf binary: matched exactly (type and subtype in any
/// case, the `proto` parameter as written, spaces around `;` allowed).
pub const OSI_PROTOBUF: &str = "application/x-protobuf; proto=osi3.GroundTruth";
/// Media type of a GroundTruth in the protobuf JSON mapping (a `charset=utf-8` parameter is
/// allowed).
pub const OSI_JSON: &str = "application/vnd.asam.osi.groundtruth+json";

/// An OSI encoding of a GroundTruth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// [`OSI_PROTOBUF`].
    Protobuf,
    /// [`OSI_JSON`].
    Json,
}

impl Encoding {
    /// The media type this encoding is posted and stored with.
    pub fn media_type(self) -> &'static str {
        match self {
            Self::Protobuf => OSI_PROTOBUF,
            Self::Json => OSI_JSON,
        }
    }

    /// The OSI encoding a `Content-Type` names, if any. Anything else (including
    /// `application/x-protobuf` without `proto=osi3.GroundTruth`, or with another message)
    /// is not OSI and falls to the JSON rules.
    pub fn of_content_type(value: &str) -> Option<Self> {
        let mut parts = value.split(';').map(str::trim);
        let essence = parts.next()?.to_ascii_lowercase();
        let parameters: Vec<(String, &str)> = parts
            .filter(|p| !p.is_empty())
            .filter_map(|p| {
                let (name, value) = p.split_once('=')?;
                Some((name.trim().to_ascii_lowercase(), value.trim()))
            })
            .collect();
        match essence.as_str() {
            "application/x-protobuf" => {
                (parameters == [("proto".to_owned(), "osi3.GroundTruth")]).then_some(Self::Protobuf)
            }
            "application/vnd.asam.osi.groundtruth+json" => parameters
                .iter()
                .all(|(name, value)| name == "charset" && value.eq_ignore_ascii_case("utf-8"))
                .then_some(Self::Json),
            _ => None,
        }
    }
}

/// The query parameters of an OSI snapshot (the JSON form carries them in the body).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
pub struct OsiQuery {
    /// Groups the evaluations of one drive.
    pub session: Option<String>,
    /// A stored driver profile.
    pub driver_id: Option<String>,
    /// `false` evaluates without storing.
    pub store: Option<bool>,
    /// Driver sample time, s.
    pub sample_time: Option<f64>,
}

/// Decode a GroundTruth in `encoding`.
pub fn decode(encoding: Encoding, body: &[u8]) -> Result<GroundTruth, ApiError> {
    match encoding {
        Encoding::Protobuf => GroundTruth::decode(body)
            .map_err(|e| ApiError::MalformedProtobuf(format!("not an osi3.GroundTruth: {e}"))),
        Encoding::Json => extract::parse::<GroundTruth>(body),
    }
}

/// Where each object of a mapped snapshot came from in the GroundTruth, to point at OSI
/// fields.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Origins {
    /// The host's moving object, e.g. `/moving_object/0`.
    pub ego: String,
    /// Per obstacle, its object (`/moving_object/k` or `/stationary_object/k`).
    pub obstacles: Vec<String>,
    /// Per road edge, its lane boundary (`/lane_boundary/k`).
    pub road_edges: Vec<String>,
}

impl Origins {
    /// The OSI field a pointer into the mapped snapshot stands for (the pointer itself
    /// when it names a query parameter or the whole body).
    pub fn pointer(&self, pointer: &str) -> String {
        let mut parts = pointer.split('/').skip(1);
        let head = parts.next().unwrap_or_default();
        let rest: Vec<&str> = parts.collect();
        let indexed = |list: &[String], rest: &[&str]| -> Option<(String, Vec<String>)> {
            let (index, tail) = rest.split_first()?;
            let base = list.get(index.parse::<usize>().ok()?)?;
            Some((base.clone(), tail.iter().map(|s| (*s).to_owned()).collect()))
        };
        match head {
            "time" => "/timestamp".to_owned(),
            "ego" => format!(
                "{}{}",
                self.ego,
                object_field(&rest.iter().map(|s| (*s).to_owned()).collect::<Vec<_>>())
            ),
            "obstacles" => match indexed(&self.obstacles, &rest) {
                Some((base, tail)) => format!("{base}{}", object_field(&tail)),
                // The collection as a whole (too many obstacles).
                None => String::new(),
            },
            "road_edges" => match indexed(&self.road_edges, &rest) {
                Some((base, tail)) => format!("{base}{}", edge_field(&tail)),
                None => "/lane_boundary".to_owned(),
            },
            _ => pointer.to_owned(),
        }
    }

    /// [`Self::pointer`] applied to each error.
    pub fn translate(&self, errors: Vec<FieldError>) -> Vec<FieldError> {
        errors
            .into_iter()
            .map(|e| FieldError::new(self.pointer(&e.pointer), e.detail))
            .collect()
    }
}

/// The OSI path, under a moving or stationary object, of a field of an ego or obstacle.
fn object_field(tail: &[String]) -> String {
    let rest = |from: usize| -> String {
        tail.get(from..)
            .unwrap_or_default()
            .iter()
            .map(|s| format!("/{s}"))
            .collect()
    };
    match tail.first().map(String::as_str) {
        Some("id") => "/id/value".to_owned(),
        Some("position") => format!("/base/position{}", rest(1)),
        Some("velocity") => format!("/base/velocity{}", rest(1)),
        Some("acceleration") => format!("/base/acceleration{}", rest(1)),
        Some("yaw") => "/base/orientation/yaw".to_owned(),
        Some("yaw_rate") => "/base/orientation_rate/yaw".to_owned(),
        Some("yaw_acceleration") => "/base/orientation_acceleration/yaw".to_owned(),
        Some("length") => "/base/dimension/length".to_owned(),
        Some("width") => "/base/dimension/width".to_owned(),
        Some("steering_angle") => "/vehicle_attributes/steering_wheel_angle".to_owned(),
        _ => rest(0),
    }
}

/// The OSI path, under a lane boundary, of a field of a road edge.
fn edge_field(tail: &[String]) -> String {
    match tail {
        [id] if id == "id" => "/id/value".to_owned(),
        [points] if points == "points" => "/boundary_line".to_owned(),
        [points, j, rest @ ..] if points == "points" => {
            let rest: String = rest.iter().map(|s| format!("/{s}")).collect();
            format!("/boundary_line/{j}/position{rest}")
        }
        other => other.iter().map(|s| format!("/{s}")).collect(),
    }
}

fn point(v: Option<&Vector3d>) -> Option<Point> {
    v.map(|v| Point {
        x: v.x.unwrap_or(0.0),
        y: v.y.unwrap_or(0.0),
    })
}

fn zero() -> Point {
    Point { x: 0.0, y: 0.0 }
}

/// Map a GroundTruth and its query to the JSON snapshot it stands for, with the origin of
/// each object; the OSI-specific checks fail here (every one listed), the snapshot's own in
/// [`EvaluateRequest::validate`] after.
pub fn to_request(
    gt: &GroundTruth,
    query: &OsiQuery,
) -> Result<(EvaluateRequest, Origins), ApiError> {
    let mut errors = Vec::new();
    let host = match gt.host_vehicle_id.as_ref() {
        None => {
            errors.push(FieldError::new(
                "/host_vehicle_id",
                "required: the id of the moving object that is the ego",
            ));
            None
        }
        Some(id) => match id.value {
            None => {
                errors.push(FieldError::new("/host_vehicle_id/value", "required"));
                None
            }
            Some(value) => {
                let found = gt
                    .moving_object
                    .iter()
                    .position(|m| m.id.and_then(|i| i.value) == Some(value));
                if found.is_none() {
                    errors.push(FieldError::new(
                        "/host_vehicle_id/value",
                        format!("{value} is the id of no moving_object"),
                    ));
                }
                found
            }
        },
    };

    let mut origins = Origins::default();
    let mut ego = None;
    let mut obstacles = Vec::new();
    for (k, m) in gt.moving_object.iter().enumerate() {
        let at = format!("/moving_object/{k}");
        let Some(base) = m.base.as_ref() else {
            errors.push(FieldError::new(format!("{at}/base"), "required"));
            continue;
        };
        let Some(position) = point(base.position.as_ref()) else {
            errors.push(FieldError::new(format!("{at}/base/position"), "required"));
            continue;
        };
        let yaw = base.orientation.and_then(|o| o.yaw).unwrap_or(0.0);
        let velocity = point(base.velocity.as_ref()).unwrap_or_else(zero);
        let acceleration = point(base.acceleration.as_ref());
        let yaw_rate = base.orientation_rate.and_then(|o| o.yaw);
        let yaw_acceleration = base.orientation_acceleration.and_then(|o| o.yaw);
        let length = base.dimension.and_then(|d| d.length);
        let width = base.dimension.and_then(|d| d.width);
        if Some(k) == host {
            let ratio = BicycleParameters::sedan().steering_ratio;
            origins.ego = at;
            ego = Some(EgoDto {
                position,
                yaw,
                velocity,
                acceleration,
                yaw_rate,
                yaw_acceleration,
                steering_angle: m
                    .vehicle_attributes
                    .and_then(|v| v.steering_wheel_angle)
                    .map(|swa| swa / ratio),
                length,
                width,
                vehicle: None,
            });
            continue;
        }
        let Some(id) = m.id.and_then(|i| i.value) else {
            errors.push(FieldError::new(format!("{at}/id/value"), "required"));
            continue;
        };
        origins.obstacles.push(at);
        obstacles.push(ObstacleDto {
            id: id.to_string(),
            position,
            yaw,
            velocity,
            acceleration,
            yaw_rate,
            yaw_acceleration,
            // Absent: 0, which the snapshot's checks refuse at the OSI field.
            length: length.unwrap_or(0.0),
            width: width.unwrap_or(0.0),
        });
    }
    for (k, s) in gt.stationary_object.iter().enumerate() {
        let Some(base) = s.base.as_ref() else {
            continue;
        };
        let at = format!("/stationary_object/{k}");
        let Some(id) = s.id.and_then(|i| i.value) else {
            errors.push(FieldError::new(format!("{at}/id/value"), "required"));
            continue;
        };
        let Some(position) = point(base.position.as_ref()) else {
            errors.push(FieldError::new(format!("{at}/base/position"), "required"));
            continue;
        };
        origins.obstacles.push(at);
        obstacles.push(ObstacleDto {
            id: id.to_string(),
            position,
            yaw: base.orientation.and_then(|o| o.yaw).unwrap_or(0.0),
            velocity: zero(),
            acceleration: None,
            yaw_rate: None,
            yaw_acceleration: None,
            length: base.dimension.and_then(|d| d.length).unwrap_or(0.0),
            width: base.dimension.and_then(|d| d.width).unwrap_or(0.0),
        });
    }
    let mut road_edges = Vec::new();
    for (k, b) in gt.lane_boundary.iter().enumerate() {
        let kind = b.classification.and_then(|c| c.kind).unwrap_or(0);
        if !proto::is_physical_edge(kind) {
            continue;
        }
        let at = format!("/lane_boundary/{k}");
        let Some(id) = b.id.and_then(|i| i.value) else {
            errors.push(FieldError::new(format!("{at}/id/value"), "required"));
            continue;
        };
        let mut points = Vec::with_capacity(b.boundary_line.len());
        for (j, p) in b.boundary_line.iter().enumerate() {
            match point(p.position.as_ref()) {
                Some(p) => points.push(p),
                None => errors.push(FieldError::new(
                    format!("{at}/boundary_line/{j}/position"),
                    "required",
                )),
            }
        }
        origins.road_edges.push(at);
        road_edges.push(RoadEdgeDto {
            id: id.to_string(),
            points,
            side: None,
        });
    }

    let time = gt
        .timestamp
        .map(|t| t.seconds.unwrap_or(0) as f64 + f64::from(t.nanos.unwrap_or(0)) / 1e9);
    if let Some(t) = gt.timestamp
        && t.nanos.is_some_and(|n| n >= 1_000_000_000)
    {
        errors.push(FieldError::new(
            "/timestamp/nanos",
            "must be less than 1000000000",
        ));
    }
    match (ego, errors.is_empty()) {
        (Some(ego), true) => Ok((
            EvaluateRequest {
                session: query.session.clone(),
                time,
                sample_time: query.sample_time,
                store: query.store,
                road_edge_method: None,
                ego,
                obstacles,
                road_edges,
                driver: None,
                driver_id: query.driver_id.clone(),
            },
            origins,
        )),
        _ => Err(ApiError::Validation(errors)),
    }
}

/// A snapshot posted in an OSI encoding, decoded and mapped.
#[derive(Debug, Clone)]
pub struct OsiSnapshot {
    /// The mapped JSON snapshot.
    pub request: EvaluateRequest,
    /// Where its objects came from.
    pub origins: Origins,
    /// The encoding it was posted in.
    pub encoding: Encoding,
    /// The body as posted.
    pub original: Bytes,
}

/// Decode and map `body` posted as `encoding` with `query`.
pub fn read(encoding: Encoding, body: Bytes, query: &OsiQuery) -> Result<OsiSnapshot, ApiError> {
    let gt = decode(encoding, &body)?;
    let (request, origins) = to_request(&gt, query)?;
    Ok(OsiSnapshot {
        request,
        origins,
        encoding,
        original: body,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::*;

    #[test]
    fn media_types_match_exactly() {
        use Encoding::*;
        let of = Encoding::of_content_type;
        assert_eq!(of(OSI_PROTOBUF), Some(Protobuf));
        assert_eq!(
            of("Application/X-Protobuf;proto=osi3.GroundTruth"),
            Some(Protobuf)
        );
        assert_eq!(of("application/x-protobuf; proto=osi3.SensorView"), None);
        assert_eq!(of("application/x-protobuf"), None);
        assert_eq!(of("application/x-protobuf; proto=osi3.groundtruth"), None);
        assert_eq!(of(OSI_JSON), Some(Json));
        assert_eq!(of(&format!("{OSI_JSON}; charset=UTF-8")), Some(Json));
        assert_eq!(of(&format!("{OSI_JSON}; charset=latin1")), None);
        assert_eq!(of("application/json"), None);
        assert_eq!(of("application/vnd.other+json"), None);
    }

    fn v(x: f64, y: f64) -> Option<Vector3d> {
        Some(Vector3d {
            x: Some(x),
            y: Some(y),
            z: Some(0.5),
        })
    }

    fn moving(id: u64, x: f64) -> MovingObject {
        MovingObject {
            id: Some(Identifier { value: Some(id) }),
            base: Some(BaseMoving {
                dimension: Some(Dimension3d {
                    length: Some(4.0),
                    width: Some(2.0),
                }),
                position: v(x, 1.0),
                orientation: Some(Orientation3d { yaw: Some(0.1) }),
                velocity: v(10.0, 0.5),
                acceleration: v(0.25, -0.5),
                orientation_rate: Some(Orientation3d { yaw: Some(0.02) }),
                orientation_acceleration: Some(Orientation3d { yaw: Some(-0.01) }),
            }),
            vehicle_attributes: Some(VehicleAttributes {
                steering_wheel_angle: Some(0.32),
            }),
        }
    }

    fn boundary(id: u64, kind: i32, points: usize) -> LaneBoundary {
        LaneBoundary {
            id: Some(Identifier { value: Some(id) }),
            boundary_line: (0..points)
                .map(|i| BoundaryPoint {
                    position: v(i as f64 * 10.0, 3.0),
                })
                .collect(),
            classification: Some(LaneBoundaryClassification { kind: Some(kind) }),
        }
    }

    fn scene() -> GroundTruth {
        GroundTruth {
            timestamp: Some(Timestamp {
                seconds: Some(7),
                nanos: Some(250_000_000),
            }),
            host_vehicle_id: Some(Identifier {
                value: Some(u64::MAX),
            }),
            stationary_object: vec![StationaryObject {
                id: Some(Identifier { value: Some(5) }),
                base: None,
            }],
            moving_object: vec![moving(3, 20.0), moving(u64::MAX, 0.0)],
            lane_boundary: vec![boundary(8, 4, 3), boundary(9, 12, 2)],
        }
    }

    #[test]
    fn every_field_read_lands_where_the_mapping_says() {
        let query = OsiQuery {
            session: Some("s".to_owned()),
            sample_time: Some(0.05),
            ..OsiQuery::default()
        };
        let (request, origins) = to_request(&scene(), &query).expect("a valid scene");
        assert_eq!(request.time, Some(7.25));
        assert_eq!(request.session.as_deref(), Some("s"));
        assert_eq!(request.sample_time, Some(0.05));
        let ego = &request.ego;
        assert_eq!(ego.position, Point { x: 0.0, y: 1.0 });
        assert_eq!(ego.yaw, 0.1);
        assert_eq!(ego.velocity, Point { x: 10.0, y: 0.5 });
        assert_eq!(ego.acceleration, Some(Point { x: 0.25, y: -0.5 }));
        assert_eq!(ego.yaw_rate, Some(0.02));
        assert_eq!(ego.yaw_acceleration, Some(-0.01));
        assert_eq!(ego.steering_angle, Some(0.02), "0.32 rad of wheel / 16");
        assert_eq!((ego.length, ego.width), (Some(4.0), Some(2.0)));
        assert_eq!(
            request.obstacles.len(),
            1,
            "the stationary object has no base"
        );
        let o = &request.obstacles[0];
        assert_eq!(o.id, "3");
        assert_eq!(o.position, Point { x: 20.0, y: 1.0 });
        assert_eq!((o.length, o.width, o.yaw_rate), (4.0, 2.0, Some(0.02)));
        assert_eq!(request.road_edges.len(), 1, "the dashed line is ignored");
        assert_eq!(request.road_edges[0].id, "9");
        assert_eq!(origins.ego, "/moving_object/1");
        assert_eq!(origins.obstacles, ["/moving_object/0"]);
        assert_eq!(origins.road_edges, ["/lane_boundary/1"]);
        assert_eq!(
            origins.pointer("/ego/steering_angle"),
            "/moving_object/1/vehicle_attributes/steering_wheel_angle"
        );
        assert_eq!(
            origins.pointer("/obstacles/0/length"),
            "/moving_object/0/base/dimension/length"
        );
        assert_eq!(
            origins.pointer("/road_edges/0/points/1/x"),
            "/lane_boundary/1/boundary_line/1/position/x"
        );
        assert_eq!(origins.pointer("/session"), "/session");
        assert_eq!(origins.pointer("/time"), "/timestamp");
    }

    #[test]
    fn every_physical_edge_type_is_a_road_edge_and_no_line_is() {
        let edges: Vec<&str> = LANE_BOUNDARY_TYPES
            .iter()
            .filter(|(_, n)| is_physical_edge(*n))
            .map(|(name, _)| *name)
            .collect();
        assert_eq!(
            edges,
            [
                "TYPE_ROAD_EDGE",
                "TYPE_SNOW_EDGE",
                "TYPE_GRASS_EDGE",
                "TYPE_GRAVEL_EDGE",
                "TYPE_SOIL_EDGE",
                "TYPE_GUARD_RAIL",
                "TYPE_CURB",
                "TYPE_STRUCTURE",
                "TYPE_BARRIER",
                "TYPE_SOUND_BARRIER"
            ]
        );
        assert!(!is_physical_edge(16) && !is_physical_edge(-1));
    }

    #[test]
    fn protobuf_round_trip_skips_unknown_fields() {
        let gt = scene();
        let mut bytes = gt.encode_to_vec();
        // Field 13 (country_code, varint) and field 14 (proj_string, length-delimited),
        // which this subset does not declare.
        bytes.extend_from_slice(&[13 << 3, 0x94, 0x02, (14 << 3) | 2, 3, b'a', b'b', b'c']);
        let decoded = decode(Encoding::Protobuf, &bytes).expect("decodes");
        assert_eq!(decoded, gt);
        let truncated = &bytes[..bytes.len() / 2];
        match decode(Encoding::Protobuf, truncated) {
            Err(ApiError::MalformedProtobuf(detail)) => {
                assert!(detail.contains("GroundTruth"), "{detail}")
            }
            other => panic!("not a malformed protobuf: {other:?}"),
        }
    }

    #[test]
    fn json_takes_both_names_strings_numbers_and_enum_names() {
        let camel = br#"{"hostVehicleId": {"value": "18446744073709551615"},
            "timestamp": {"seconds": "7", "nanos": 250000000},
            "movingObject": [{"id": {"value": 18446744073709551615},
                "base": {"position": {"x": "1.5", "y": 2}, "orientationRate": {"yaw": "NaN"}},
                "vehicleAttributes": {"steeringWheelAngle": 0.16}, "unknownField": [1, {"a": 2}]}],
            "laneBoundary": [{"id": {"value": 4}, "classification": {"type": "TYPE_CURB"},
                "boundaryLine": [{"position": {"x": 0, "y": 3}}, {"position": {"x": 1e1, "y": 3}}]}],
            "stationary_object": null}"#;
        let gt = decode(Encoding::Json, camel).expect("valid");
        assert_eq!(gt.host_vehicle_id.and_then(|i| i.value), Some(u64::MAX));
        assert_eq!(gt.timestamp.and_then(|t| t.seconds), Some(7));
        let m = &gt.moving_object[0];
        let base = m.base.expect("a base");
        assert_eq!(base.position.and_then(|p| p.x), Some(1.5));
        assert!(
            base.orientation_rate
                .and_then(|o| o.yaw)
                .is_some_and(f64::is_nan)
        );
        assert_eq!(
            m.vehicle_attributes.and_then(|v| v.steering_wheel_angle),
            Some(0.16)
        );
        assert_eq!(
            gt.lane_boundary[0].classification.and_then(|c| c.kind),
            Some(12)
        );
        assert_eq!(gt.lane_boundary[0].boundary_line.len(), 2);

        let snake = br#"{"host_vehicle_id": {"value": 1}, "lane_boundary": [{"classification": {"type": 12}}]}"#;
        let gt = decode(Encoding::Json, snake).expect("valid");
        assert_eq!(gt.host_vehicle_id.and_then(|i| i.value), Some(1));
        assert_eq!(
            gt.lane_boundary[0].classification.and_then(|c| c.kind),
            Some(12)
        );

        let wrong = |body: &[u8]| match decode(Encoding::Json, body) {
            Err(ApiError::Validation(errors)) => errors[0].pointer.clone(),
            other => panic!("not a 422: {other:?}"),
        };
        assert_eq!(
            wrong(br#"{"laneBoundary": [{"classification": {"type": "TYPE_KERB"}}]}"#),
            "/laneBoundary/0/classification/type"
        );
        assert_eq!(
            wrong(br#"{"host_vehicle_id": {"value": -1}}"#),
            "/host_vehicle_id/value"
        );
        assert_eq!(
            wrong(br#"{"timestamp": {"seconds": 1.5}}"#),
            "/timestamp/seconds"
        );
        assert!(matches!(
            decode(Encoding::Json, b"{\"a\": "),
            Err(ApiError::MalformedJson(_))
        ));
    }

    #[test]
    fn osi_checks_name_their_fields() {
        let pointers = |gt: &GroundTruth| match to_request(gt, &OsiQuery::default()) {
            Err(ApiError::Validation(errors)) => {
                errors.into_iter().map(|e| e.pointer).collect::<Vec<_>>()
            }
            other => panic!("not a 422: {other:?}"),
        };
        let mut gt = scene();
        gt.host_vehicle_id = None;
        assert_eq!(pointers(&gt), ["/host_vehicle_id"]);
        gt.host_vehicle_id = Some(Identifier { value: Some(42) });
        assert_eq!(pointers(&gt), ["/host_vehicle_id/value"]);
        let mut gt = scene();
        gt.moving_object[0].base = None;
        gt.lane_boundary[1].boundary_line[0].position = None;
        gt.timestamp = Some(Timestamp {
            seconds: Some(1),
            nanos: Some(1_000_000_000),
        });
        assert_eq!(
            pointers(&gt),
            [
                "/moving_object/0/base",
                "/lane_boundary/1/boundary_line/0/position",
                "/timestamp/nanos"
            ]
        );
    }
}
