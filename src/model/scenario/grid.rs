//! Parameter grids over specs: dotted overrides (`driver.sensitivity_gain=0.9`) applied to
//! a spec's JSON, and their cartesian product (for `tdsteer sweep` and the HTTP jobs).

use serde_json::{Map, Value};

use super::spec::FieldError;

/// One varied field and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted path into the spec, e.g. `speed_kmh` or `driver.sensitivity_gain`.
    pub path: String,
    /// The values it takes.
    pub values: Vec<Value>,
}

/// Parse `name=v1,v2,...`; each value is JSON when it parses as JSON, a string otherwise.
pub fn parse_axis(text: &str) -> Result<Axis, String> {
    let (path, values) = text
        .split_once('=')
        .ok_or_else(|| format!("expected NAME=V1,V2,... in {text:?}"))?;
    let path = path.trim();
    if path.is_empty() || path.split('.').any(str::is_empty) {
        return Err(format!("bad field path {path:?}"));
    }
    let values: Vec<Value> = values
        .split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .map(|v| serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.to_string())))
        .collect();
    if values.is_empty() {
        return Err(format!("no values for {path}"));
    }
    Ok(Axis {
        path: path.to_string(),
        values,
    })
}

/// Set the field at dotted `path` in `spec` to `value`, creating objects on the way.
pub fn set_dotted(spec: &mut Value, path: &str, value: Value) -> Result<(), FieldError> {
    let mut cur = spec;
    let parts: Vec<&str> = path.split('.').collect();
    let mut pointer = String::new();
    for (i, part) in parts.iter().enumerate() {
        let Value::Object(map) = cur else {
            return Err(FieldError::new(pointer, "is not an object"));
        };
        pointer.push('/');
        pointer.push_str(part);
        if i + 1 == parts.len() {
            map.insert(part.to_string(), value);
            return Ok(());
        }
        cur = map
            .entry(part.to_string())
            .or_insert_with(|| Value::Object(Map::new()));
    }
    Ok(())
}

/// One grid point: the (path, value) assignments and the spec they give.
pub type GridPoint = (Vec<(String, Value)>, Value);

/// The cartesian product of `axes` applied to `base`: each point's assignments and spec.
pub fn expand_grid(base: &Value, axes: &[Axis]) -> Result<Vec<GridPoint>, FieldError> {
    let mut points: Vec<GridPoint> = vec![(Vec::new(), base.clone())];
    for axis in axes {
        let mut next = Vec::with_capacity(points.len() * axis.values.len());
        for (assign, spec) in &points {
            for v in &axis.values {
                let mut s = spec.clone();
                set_dotted(&mut s, &axis.path, v.clone())?;
                let mut a = assign.clone();
                a.push((axis.path.clone(), v.clone()));
                next.push((a, s));
            }
        }
        points = next;
    }
    Ok(points)
}
