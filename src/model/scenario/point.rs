//! Scene points in specs: `[x, y]` or `{"x": x, "y": y}` (m, world frame), the latter the
//! form snapshots use. Written back as `[x, y]`; a stored spec keeps the form it was posted
//! in (the raw JSON is the provenance).

use std::fmt;

use serde::Deserializer;
use serde::de::{self, MapAccess, SeqAccess, Visitor};

use crate::model::types::Vec2;

struct PointVisitor;

impl<'de> Visitor<'de> for PointVisitor {
    type Value = Vec2;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a point [x, y] or {\"x\": x, \"y\": y}")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec2, A::Error> {
        let x: f64 = seq
            .next_element()?
            .ok_or_else(|| de::Error::invalid_length(0, &self))?;
        let y: f64 = seq
            .next_element()?
            .ok_or_else(|| de::Error::invalid_length(1, &self))?;
        if seq.next_element::<de::IgnoredAny>()?.is_some() {
            return Err(de::Error::invalid_length(3, &self));
        }
        Ok(Vec2::new(x, y))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Vec2, A::Error> {
        let (mut x, mut y) = (None, None);
        while let Some(key) = map.next_key::<String>()? {
            let slot = match key.as_str() {
                "x" => &mut x,
                "y" => &mut y,
                other => return Err(de::Error::unknown_field(other, &["x", "y"])),
            };
            if slot.is_some() {
                return Err(de::Error::custom(format!("duplicate field `{key}`")));
            }
            *slot = Some(map.next_value::<f64>()?);
        }
        match (x, y) {
            (Some(x), Some(y)) => Ok(Vec2::new(x, y)),
            (None, _) => Err(de::Error::missing_field("x")),
            (_, None) => Err(de::Error::missing_field("y")),
        }
    }
}

/// Deserialize one point (`#[serde(deserialize_with = "point::one")]`).
pub fn one<'de, D: Deserializer<'de>>(d: D) -> Result<Vec2, D::Error> {
    d.deserialize_any(PointVisitor)
}

/// A point that deserializes from either form (for `Vec<Point>` fields).
#[derive(Debug, Clone, Copy)]
struct Point(Vec2);

impl<'de> serde::Deserialize<'de> for Point {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        one(d).map(Point)
    }
}

/// Deserialize a list of points (`#[serde(deserialize_with = "point::many")]`).
pub fn many<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec2>, D::Error> {
    let v: Vec<Point> = serde::Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|p| p.0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize)]
    struct One {
        #[serde(deserialize_with = "one")]
        p: Vec2,
    }

    #[derive(Deserialize)]
    struct Many {
        #[serde(deserialize_with = "many")]
        points: Vec<Vec2>,
    }

    #[test]
    fn both_forms_give_the_same_point() {
        let a: One = serde_json::from_str(r#"{"p": [1.5, -2]}"#).expect("array");
        let b: One = serde_json::from_str(r#"{"p": {"y": -2, "x": 1.5}}"#).expect("object");
        assert_eq!(a.p, b.p);
        assert_eq!(a.p, Vec2::new(1.5, -2.0));
        let m: Many =
            serde_json::from_str(r#"{"points": [[0, 0], {"x": 10, "y": 1}]}"#).expect("mixed");
        assert_eq!(m.points, vec![Vec2::new(0.0, 0.0), Vec2::new(10.0, 1.0)]);
    }

    #[test]
    fn malformed_points_say_what_is_expected() {
        for bad in [
            r#"{"p": [1]}"#,
            r#"{"p": [1, 2, 3]}"#,
            r#"{"p": {"x": 1}}"#,
            r#"{"p": {"x": 1, "y": 2, "z": 3}}"#,
            r#"{"p": 4}"#,
        ] {
            let e = serde_json::from_str::<One>(bad)
                .err()
                .expect(bad)
                .to_string();
            assert!(e.contains("point") || e.contains("field"), "{bad}: {e}");
        }
    }
}
