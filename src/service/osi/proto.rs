//! The subset of ASAM OSI 3.8.0 (`osi3` package, proto2) that tdsteer reads, as prost
//! messages written against the field numbers of the .proto files (osi_groundtruth.proto,
//! osi_object.proto, osi_common.proto, osi_lane.proto at tag v3.8.0, commit 083481d; the
//! files were unchanged at the repository's head in June 2026). Fields and messages not
//! listed here are unknown fields to prost and skipped, whatever their wire type.
//!
//! The same structs read the protobuf JSON mapping through serde: every field under its
//! .proto name and its lowerCamelCase JSON name, `null` as absent, 64-bit and 32-bit
//! integers as numbers or strings, doubles as numbers or the strings `"NaN"`, `"Infinity"`,
//! `"-Infinity"` or a decimal, enums by name or number ([`json`]). Unknown keys are
//! skipped, as the binary decoder skips unknown fields.
//!
//! Enums are read as `int32`, their wire form; in proto2 an enum number the reader does not
//! know is an unknown field, which for the one enum read here
//! ([`lane_boundary_type`]) means "not a physical edge" either way.

use serde::Deserialize;

/// `osi3.GroundTruth`.
#[derive(Clone, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct GroundTruth {
    /// Field 2.
    #[prost(message, optional, tag = "2")]
    pub timestamp: Option<Timestamp>,
    /// Field 3.
    #[prost(message, optional, tag = "3")]
    #[serde(alias = "hostVehicleId")]
    pub host_vehicle_id: Option<Identifier>,
    /// Field 4.
    #[prost(message, repeated, tag = "4")]
    #[serde(alias = "stationaryObject", deserialize_with = "json::list")]
    pub stationary_object: Vec<StationaryObject>,
    /// Field 5.
    #[prost(message, repeated, tag = "5")]
    #[serde(alias = "movingObject", deserialize_with = "json::list")]
    pub moving_object: Vec<MovingObject>,
    /// Field 9.
    #[prost(message, repeated, tag = "9")]
    #[serde(alias = "laneBoundary", deserialize_with = "json::list")]
    pub lane_boundary: Vec<LaneBoundary>,
}

/// `osi3.Timestamp`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct Timestamp {
    /// Field 1, s.
    #[prost(int64, optional, tag = "1")]
    #[serde(deserialize_with = "json::int64")]
    pub seconds: Option<i64>,
    /// Field 2, ns.
    #[prost(uint32, optional, tag = "2")]
    #[serde(deserialize_with = "json::uint32")]
    pub nanos: Option<u32>,
}

/// `osi3.Identifier`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct Identifier {
    /// Field 1.
    #[prost(uint64, optional, tag = "1")]
    #[serde(deserialize_with = "json::uint64")]
    pub value: Option<u64>,
}

/// `osi3.Vector3d`, m, m/s or m/s².
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct Vector3d {
    /// Field 1.
    #[prost(double, optional, tag = "1")]
    #[serde(deserialize_with = "json::double")]
    pub x: Option<f64>,
    /// Field 2.
    #[prost(double, optional, tag = "2")]
    #[serde(deserialize_with = "json::double")]
    pub y: Option<f64>,
    /// Field 3.
    #[prost(double, optional, tag = "3")]
    #[serde(deserialize_with = "json::double")]
    pub z: Option<f64>,
}

/// `osi3.Dimension3d`, m.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct Dimension3d {
    /// Field 1.
    #[prost(double, optional, tag = "1")]
    #[serde(deserialize_with = "json::double")]
    pub length: Option<f64>,
    /// Field 2.
    #[prost(double, optional, tag = "2")]
    #[serde(deserialize_with = "json::double")]
    pub width: Option<f64>,
}

/// `osi3.Orientation3d`: rad, rad/s or rad/s²; only the yaw is read.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct Orientation3d {
    /// Field 3.
    #[prost(double, optional, tag = "3")]
    #[serde(deserialize_with = "json::double")]
    pub yaw: Option<f64>,
}

/// `osi3.BaseMoving`: the bounding box's centre and its motion, world frame.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct BaseMoving {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub dimension: Option<Dimension3d>,
    /// Field 2.
    #[prost(message, optional, tag = "2")]
    pub position: Option<Vector3d>,
    /// Field 3.
    #[prost(message, optional, tag = "3")]
    pub orientation: Option<Orientation3d>,
    /// Field 4.
    #[prost(message, optional, tag = "4")]
    pub velocity: Option<Vector3d>,
    /// Field 5.
    #[prost(message, optional, tag = "5")]
    pub acceleration: Option<Vector3d>,
    /// Field 6.
    #[prost(message, optional, tag = "6")]
    #[serde(alias = "orientationRate")]
    pub orientation_rate: Option<Orientation3d>,
    /// Field 8.
    #[prost(message, optional, tag = "8")]
    #[serde(alias = "orientationAcceleration")]
    pub orientation_acceleration: Option<Orientation3d>,
}

/// `osi3.BaseStationary`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct BaseStationary {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub dimension: Option<Dimension3d>,
    /// Field 2.
    #[prost(message, optional, tag = "2")]
    pub position: Option<Vector3d>,
    /// Field 3.
    #[prost(message, optional, tag = "3")]
    pub orientation: Option<Orientation3d>,
}

/// `osi3.StationaryObject`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct StationaryObject {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub id: Option<Identifier>,
    /// Field 2.
    #[prost(message, optional, tag = "2")]
    pub base: Option<BaseStationary>,
}

/// `osi3.MovingObject`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct MovingObject {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub id: Option<Identifier>,
    /// Field 2.
    #[prost(message, optional, tag = "2")]
    pub base: Option<BaseMoving>,
    /// Field 5.
    #[prost(message, optional, tag = "5")]
    #[serde(alias = "vehicleAttributes")]
    pub vehicle_attributes: Option<VehicleAttributes>,
}

/// `osi3.MovingObject.VehicleAttributes`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct VehicleAttributes {
    /// Field 8, rad of steering wheel, positive to the left.
    #[prost(double, optional, tag = "8")]
    #[serde(alias = "steeringWheelAngle", deserialize_with = "json::double")]
    pub steering_wheel_angle: Option<f64>,
}

/// `osi3.LaneBoundary`.
#[derive(Clone, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct LaneBoundary {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub id: Option<Identifier>,
    /// Field 2.
    #[prost(message, repeated, tag = "2")]
    #[serde(alias = "boundaryLine", deserialize_with = "json::list")]
    pub boundary_line: Vec<BoundaryPoint>,
    /// Field 3.
    #[prost(message, optional, tag = "3")]
    pub classification: Option<LaneBoundaryClassification>,
}

/// `osi3.LaneBoundary.BoundaryPoint`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct BoundaryPoint {
    /// Field 1.
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3d>,
}

/// `osi3.LaneBoundary.Classification`.
#[derive(Clone, Copy, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
pub struct LaneBoundaryClassification {
    /// Field 1, `osi3.LaneBoundary.Classification.Type`.
    #[prost(int32, optional, tag = "1")]
    #[serde(rename = "type", deserialize_with = "json::lane_boundary_type")]
    pub kind: Option<i32>,
}

/// `osi3.LaneBoundary.Classification.Type`, name and number, as in osi_lane.proto 3.8.0.
pub const LANE_BOUNDARY_TYPES: [(&str, i32); 16] = [
    ("TYPE_UNKNOWN", 0),
    ("TYPE_OTHER", 1),
    ("TYPE_NO_LINE", 2),
    ("TYPE_SOLID_LINE", 3),
    ("TYPE_DASHED_LINE", 4),
    ("TYPE_BOTTS_DOTS", 5),
    ("TYPE_ROAD_EDGE", 6),
    ("TYPE_SNOW_EDGE", 7),
    ("TYPE_GRASS_EDGE", 8),
    ("TYPE_GRAVEL_EDGE", 9),
    ("TYPE_SOIL_EDGE", 10),
    ("TYPE_GUARD_RAIL", 11),
    ("TYPE_CURB", 12),
    ("TYPE_STRUCTURE", 13),
    ("TYPE_BARRIER", 14),
    ("TYPE_SOUND_BARRIER", 15),
];

/// Whether a lane boundary of classification type `kind` is a physical edge of the road
/// (a road edge to the model) rather than a painted line, a virtual line or unknown.
pub fn is_physical_edge(kind: i32) -> bool {
    // ROAD_EDGE, SNOW/GRASS/GRAVEL/SOIL_EDGE, GUARD_RAIL, CURB, STRUCTURE, BARRIER,
    // SOUND_BARRIER.
    (6..=15).contains(&kind)
}

/// Deserializers of the protobuf JSON mapping's scalars.
pub mod json {
    use std::fmt;

    use serde::de::{self, Deserializer, Visitor};
    use serde::{Deserialize, de::Error as _};

    /// A repeated field: a list, or `null` for none.
    pub fn list<'de, D, T>(d: D) -> Result<Vec<T>, D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de>,
    {
        Ok(Option::<Vec<T>>::deserialize(d)?.unwrap_or_default())
    }

    /// A number of the mapping, kept as what it was written as.
    enum Scalar {
        Unsigned(u64),
        Signed(i64),
        Float(f64),
        Text(String),
        Null,
    }

    struct ScalarVisitor;

    impl<'de> Visitor<'de> for ScalarVisitor {
        type Value = Scalar;

        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a number, a string holding a number, or null")
        }
        fn visit_u64<E: de::Error>(self, v: u64) -> Result<Scalar, E> {
            Ok(Scalar::Unsigned(v))
        }
        fn visit_i64<E: de::Error>(self, v: i64) -> Result<Scalar, E> {
            Ok(Scalar::Signed(v))
        }
        fn visit_f64<E: de::Error>(self, v: f64) -> Result<Scalar, E> {
            Ok(Scalar::Float(v))
        }
        fn visit_str<E: de::Error>(self, v: &str) -> Result<Scalar, E> {
            Ok(Scalar::Text(v.to_owned()))
        }
        fn visit_unit<E: de::Error>(self) -> Result<Scalar, E> {
            Ok(Scalar::Null)
        }
        fn visit_none<E: de::Error>(self) -> Result<Scalar, E> {
            Ok(Scalar::Null)
        }
        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Scalar, D::Error> {
            d.deserialize_any(self)
        }
    }

    fn scalar<'de, D: Deserializer<'de>>(d: D) -> Result<Scalar, D::Error> {
        d.deserialize_any(ScalarVisitor)
    }

    /// An integer field read as `i128` (every 64-bit value fits), from a JSON integer, a
    /// float with no fraction (`1e3`) or a string of either.
    fn integer<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i128>, D::Error> {
        let exact = |v: f64| {
            (v.fract() == 0.0 && v.abs() < 2f64.powi(64))
                .then_some(v as i128)
                .ok_or_else(|| D::Error::custom(format!("{v} is not an integer")))
        };
        match scalar(d)? {
            Scalar::Null => Ok(None),
            Scalar::Unsigned(v) => Ok(Some(i128::from(v))),
            Scalar::Signed(v) => Ok(Some(i128::from(v))),
            Scalar::Float(v) => exact(v).map(Some),
            Scalar::Text(s) => match s.trim().parse::<i128>() {
                Ok(v) => Ok(Some(v)),
                Err(_) => match s.trim().parse::<f64>() {
                    Ok(v) if v.is_finite() => exact(v).map(Some),
                    _ => Err(D::Error::custom(format!("{s:?} is not an integer"))),
                },
            },
        }
    }

    fn ranged<'de, D, T>(d: D, what: &str) -> Result<Option<T>, D::Error>
    where
        D: Deserializer<'de>,
        T: TryFrom<i128>,
    {
        integer(d)?
            .map(|v| {
                T::try_from(v)
                    .map_err(|_| D::Error::custom(format!("{v} is out of range for {what}")))
            })
            .transpose()
    }

    /// `uint64`.
    pub fn uint64<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u64>, D::Error> {
        ranged(d, "uint64")
    }

    /// `int64`.
    pub fn int64<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i64>, D::Error> {
        ranged(d, "int64")
    }

    /// `uint32`.
    pub fn uint32<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u32>, D::Error> {
        ranged(d, "uint32")
    }

    /// `double`: a number, or a string holding one or `NaN`, `Infinity`, `-Infinity`.
    pub fn double<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        match scalar(d)? {
            Scalar::Null => Ok(None),
            Scalar::Unsigned(v) => Ok(Some(v as f64)),
            Scalar::Signed(v) => Ok(Some(v as f64)),
            Scalar::Float(v) => Ok(Some(v)),
            Scalar::Text(s) => match s.as_str() {
                "NaN" => Ok(Some(f64::NAN)),
                "Infinity" => Ok(Some(f64::INFINITY)),
                "-Infinity" => Ok(Some(f64::NEG_INFINITY)),
                text => text
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|_| D::Error::custom(format!("{s:?} is not a number"))),
            },
        }
    }

    /// `osi3.LaneBoundary.Classification.Type`: a name of [`super::LANE_BOUNDARY_TYPES`]
    /// or any `int32` number.
    pub fn lane_boundary_type<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i32>, D::Error> {
        match scalar(d)? {
            Scalar::Text(name) => super::LANE_BOUNDARY_TYPES
                .iter()
                .find(|(n, _)| *n == name)
                .map(|&(_, v)| Some(v))
                .ok_or_else(|| {
                    D::Error::custom(format!(
                        "unknown osi3.LaneBoundary.Classification.Type {name:?}"
                    ))
                }),
            Scalar::Null => Ok(None),
            Scalar::Unsigned(v) => i32::try_from(v)
                .map(Some)
                .map_err(|_| D::Error::custom(format!("{v} is out of range for an enum"))),
            Scalar::Signed(v) => i32::try_from(v)
                .map(Some)
                .map_err(|_| D::Error::custom(format!("{v} is out of range for an enum"))),
            Scalar::Float(v) => Err(D::Error::custom(format!("{v} is not an enum number"))),
        }
    }
}
