//! Reading JSON input so that one answer lists every problem, in the API's words.
//!
//! serde stops at the first problem of a value and words it in Rust's terms (`invalid type:
//! string "a", expected f64`). [`read_all`] reads the value again after each problem with
//! the offending part set aside: an unknown field is removed, a missing or wrongly typed
//! one is replaced by a stand-in of the expected kind (a number, a string, an array, an
//! object, the first allowed name). Problems found inside a stand-in are its own and are
//! not reported. [`api_words`] rewrites serde's messages (`expected a number, found a
//! string`, `expected an object {x, y}`, `unknown field `plnt`; did you mean `plant`?`).
//!
//! Only a value that failed to read takes this path; a valid one is read once, as before.
//! Each pass reads the whole value, so the caller bounds the passes by the input's size.

use serde_json::{Map, Value, json};

/// Most problems listed for one value.
pub const MAX_PROBLEMS: usize = 50;

/// One problem: a JSON pointer into the value read, and the message.
pub type Problem = (String, String);

/// Read `value` with `read` (one problem at a time, with its pointer), and when it fails,
/// list every problem, at most `max_passes` reads and [`MAX_PROBLEMS`] problems. The
/// messages are passed through [`api_words`]. On failure the list is never empty.
pub fn read_all<T>(
    mut value: Value,
    read: impl Fn(&Value) -> Result<T, Problem>,
    max_passes: usize,
) -> Result<T, Vec<Problem>> {
    let mut problems: Vec<Problem> = Vec::new();
    // Pointers whose value is a stand-in, with the index of the next candidate to try.
    let mut stand_ins: Vec<(String, usize)> = Vec::new();
    for _ in 0..max_passes.max(1) {
        let (pointer, message) = match read(&value) {
            Ok(t) if problems.is_empty() => return Ok(t),
            Ok(_) => return Err(problems),
            Err(p) => p,
        };
        let (pointer, fix) = diagnose(&pointer, &message);
        let invented = stand_ins
            .iter()
            .any(|(p, _)| pointer == *p || pointer.starts_with(&format!("{p}/")));
        if !invented {
            if !problems.iter().any(|(p, _)| *p == pointer) {
                problems.push((pointer.clone(), api_words(&message)));
            }
            if problems.len() >= MAX_PROBLEMS {
                break;
            }
        }
        let fixed = match fix {
            Fix::Remove => remove_at(&mut value, &pointer),
            Fix::Replace(preferred) => {
                let slot = match stand_ins.iter().position(|(p, _)| *p == pointer) {
                    Some(i) => i,
                    None => {
                        stand_ins.push((pointer.clone(), 0));
                        stand_ins.len() - 1
                    }
                };
                let candidates: Vec<Value> = preferred.into_iter().chain(generic()).collect();
                let next = stand_ins[slot].1;
                stand_ins[slot].1 += 1;
                match candidates.get(next) {
                    Some(candidate) => set_at(&mut value, &pointer, candidate.clone()),
                    None => false,
                }
            }
        };
        if !fixed {
            break;
        }
    }
    if problems.is_empty() {
        // Only stand-ins failed, which cannot be: report the first read's problem as is.
        if let Err((pointer, message)) = read(&value) {
            problems.push((pointer, api_words(&message)));
        } else {
            problems.push((String::new(), "the value could not be read".to_owned()));
        }
    }
    Err(problems)
}

/// How to get past a problem.
enum Fix {
    /// Remove the key at the pointer (an unknown field).
    Remove,
    /// Put a stand-in at the pointer: these first, then the generic ones.
    Replace(Vec<Value>),
}

/// Stand-ins of every kind, tried in turn when the message does not say which is wanted.
fn generic() -> Vec<Value> {
    vec![
        json!(0.0),
        json!(""),
        json!([0.0, 0.0]),
        json!({}),
        json!(false),
        json!([]),
        json!(0),
        Value::Null,
    ]
}

/// The pointer the problem is about and how to get past it.
fn diagnose(pointer: &str, message: &str) -> (String, Fix) {
    if let Some(name) = quoted_after(message, "missing field `") {
        return (
            format!("{pointer}/{}", escape(name)),
            Fix::Replace(Vec::new()),
        );
    }
    if message.starts_with("unknown field `") {
        return (pointer.to_owned(), Fix::Remove);
    }
    if message.starts_with("unknown variant `") {
        let first = names_after(message, "expected ")
            .into_iter()
            .next()
            .map(Value::String);
        return (
            pointer.to_owned(),
            Fix::Replace(first.into_iter().collect()),
        );
    }
    let expected = message
        .split_once(", expected ")
        .map(|(_, e)| e)
        .unwrap_or("");
    (pointer.to_owned(), Fix::Replace(stand_ins_for(expected)))
}

/// Stand-ins matching serde's `expected ...` wording.
fn stand_ins_for(expected: &str) -> Vec<Value> {
    let e = expected;
    if ["f64", "f32", "a number"].iter().any(|w| e.starts_with(w)) {
        vec![json!(0.0)]
    } else if [
        "u8", "u16", "u32", "u64", "usize", "i8", "i16", "i32", "i64", "isize",
    ]
    .iter()
    .any(|w| e.starts_with(w))
    {
        vec![json!(0)]
    } else if e.contains("string") || e.starts_with("a character") {
        vec![json!("")]
    } else if e.starts_with("a boolean") {
        vec![json!(false)]
    } else if e.contains("matrix") || e.contains("sequence") || e.contains("tuple") {
        vec![json!([0.0, 0.0]), json!([])]
    } else if e.starts_with("struct ") || e.contains("map") {
        vec![json!({})]
    } else {
        Vec::new()
    }
}

/// serde's message in the API's words; other messages pass unchanged.
pub fn api_words(message: &str) -> String {
    // serde_json appends " at line L column C"; the pointer says where.
    let message = match message.rfind(" at line ") {
        Some(i) if message[i..].contains(" column ") => &message[..i],
        _ => message,
    };
    if let Some(rest) = message.strip_prefix("invalid type: ")
        && let Some((found, expected)) = rest.split_once(", expected ")
    {
        return format!(
            "expected {}, found {}",
            expected_words(expected),
            found_words(found)
        );
    }
    if let Some(rest) = message.strip_prefix("invalid value: ")
        && let Some((found, expected)) = rest.split_once(", expected ")
    {
        return format!(
            "expected {}, found {}",
            expected_words(expected),
            found_value(found)
        );
    }
    if let Some(rest) = message.strip_prefix("invalid length ")
        && let Some((n, expected)) = rest.split_once(", expected ")
    {
        return format!("expected {}, found {n} elements", expected_words(expected));
    }
    if let Some(name) = quoted_after(message, "unknown field `") {
        let allowed = names_after(message, "expected ");
        return unknown("field", name, &allowed);
    }
    if let Some(name) = quoted_after(message, "unknown variant `") {
        let allowed = names_after(message, "expected ");
        return unknown("value", name, &allowed);
    }
    if let Some(name) = quoted_after(message, "missing field `") {
        return format!("the required field `{name}` is missing");
    }
    if let Some(name) = quoted_after(message, "duplicate field `") {
        return format!("the field `{name}` is given twice");
    }
    message.to_owned()
}

/// `unknown field `x`; did you mean `y`? allowed: a, b, c`.
pub fn unknown(what: &str, name: &str, allowed: &[String]) -> String {
    let mut out = format!("unknown {what} `{name}`");
    if let Some(near) = nearest(name, allowed) {
        out.push_str(&format!("; did you mean `{near}`?"));
    }
    if allowed.is_empty() {
        out.push_str(&format!("; no {what}s are allowed here"));
    } else {
        out.push_str(&format!("; allowed: {}", allowed.join(", ")));
    }
    out
}

/// The allowed name closest to `name`, when it is close (a typo: at most a third of its
/// letters differ, at most 3, and not all of them).
pub fn nearest<'a>(name: &str, allowed: &'a [String]) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).clamp(1, 3);
    allowed
        .iter()
        .map(|a| (edit_distance(name, a), a))
        // Not a different name altogether (`y` is no typo of `x`).
        .filter(|(d, a)| *d <= limit && *d < name.chars().count().min(a.chars().count()))
        .min_by_key(|(d, _)| *d)
        .map(|(_, a)| a.as_str())
}

/// Levenshtein distance in characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (diagonal + usize::from(ca != *cb))
                .min(row[j] + 1)
                .min(above + 1);
            diagonal = above;
        }
    }
    row[b.len()]
}

/// What serde's `expected ...` means in the API's terms.
fn expected_words(expected: &str) -> String {
    let e = expected.trim();
    let words = match e {
        "f64" | "f32" => "a number",
        "u8" | "u16" | "u32" | "u64" | "usize" => "a non-negative whole number",
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number",
        "a string" | "a borrowed string" | "a character" => "a string",
        "a boolean" => "true or false",
        "a sequence" => "an array",
        "a matrix array" => "an array [x, y] of numbers",
        "struct Point" => "an object {x, y}",
        "a map" | "map" => "an object",
        _ => "",
    };
    if !words.is_empty() {
        return words.to_owned();
    }
    if e.starts_with("struct ") || e.starts_with("struct variant ") {
        return "an object".to_owned();
    }
    if e.starts_with("one of ") || e.starts_with('`') {
        let names = names_after(&format!("expected {e}"), "expected ");
        if !names.is_empty() {
            return format!("one of {}", names.join(", "));
        }
    }
    e.to_owned()
}

/// What serde's `found` part of an invalid type means.
fn found_words(found: &str) -> String {
    let f = found.trim();
    if let Some(text) = f.strip_prefix("string ") {
        format!("the string {text}")
    } else if let Some(v) = f
        .strip_prefix("integer `")
        .or_else(|| f.strip_prefix("floating point `"))
    {
        format!("the number {}", v.trim_end_matches('`'))
    } else if let Some(v) = f.strip_prefix("boolean `") {
        v.trim_end_matches('`').to_owned()
    } else if f == "map" {
        "an object".to_owned()
    } else if f == "sequence" {
        "an array".to_owned()
    } else if f == "unit value" || f == "null" {
        "null".to_owned()
    } else {
        f.to_owned()
    }
}

/// The value part of an invalid value (`integer `-1``).
fn found_value(found: &str) -> String {
    found_words(found)
}

/// The text between `prefix` and the next backtick.
fn quoted_after<'a>(message: &'a str, prefix: &str) -> Option<&'a str> {
    let start = message.find(prefix)? + prefix.len();
    let rest = &message[start..];
    rest.find('`').map(|end| &rest[..end])
}

/// The backticked names after `marker` (serde's "expected one of `a`, `b`").
fn names_after(message: &str, marker: &str) -> Vec<String> {
    let Some(at) = message.rfind(marker) else {
        return Vec::new();
    };
    message[at + marker.len()..]
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect()
}

/// RFC 6901 escaping of one reference token.
fn escape(token: &str) -> String {
    token.replace('~', "~0").replace('/', "~1")
}

fn unescape(token: &str) -> String {
    token.replace("~1", "/").replace("~0", "~")
}

/// The parent of `pointer` and its last token.
fn split_last(pointer: &str) -> Option<(&str, String)> {
    let at = pointer.rfind('/')?;
    Some((&pointer[..at], unescape(&pointer[at + 1..])))
}

/// Remove the key (or array element) at `pointer`; `false` when there is none.
fn remove_at(value: &mut Value, pointer: &str) -> bool {
    let Some((parent, last)) = split_last(pointer) else {
        return false;
    };
    match value.pointer_mut(parent) {
        Some(Value::Object(map)) => map.remove(&last).is_some(),
        Some(Value::Array(items)) => match last.parse::<usize>() {
            Ok(i) if i < items.len() => {
                items.remove(i);
                true
            }
            _ => false,
        },
        _ => false,
    }
}

/// Set `pointer` to `new`, adding the key to its object when missing; `false` when the
/// parent is not an object or array.
fn set_at(value: &mut Value, pointer: &str, new: Value) -> bool {
    if pointer.is_empty() {
        *value = new;
        return true;
    }
    let Some((parent, last)) = split_last(pointer) else {
        return false;
    };
    match value.pointer_mut(parent) {
        Some(Value::Object(map)) => {
            map.insert(last, new);
            true
        }
        Some(Value::Array(items)) => match last.parse::<usize>() {
            Ok(i) if i < items.len() => {
                items[i] = new;
                true
            }
            _ => false,
        },
        _ => false,
    }
}

/// The keys of `map` that are not in `allowed`, each with its message (and a suggestion
/// when one is close), in the map's order.
pub fn unknown_keys(map: &Map<String, Value>, allowed: &[String]) -> Vec<(String, String)> {
    map.keys()
        .filter(|k| !allowed.contains(k))
        .map(|k| (k.clone(), unknown("field", k, allowed)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Point {
        x: f64,
        y: f64,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "snake_case")]
    enum Kind {
        Car,
        Truck,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Thing {
        id: String,
        position: Point,
        kind: Kind,
        count: Option<u32>,
        points: Vec<Point>,
    }

    fn read(value: &Value) -> Result<Thing, Problem> {
        serde_path_to_error::deserialize(value).map_err(|e| {
            let pointer: String = e
                .path()
                .iter()
                .map(|s| match s {
                    serde_path_to_error::Segment::Seq { index } => format!("/{index}"),
                    serde_path_to_error::Segment::Map { key } => format!("/{}", escape(key)),
                    _ => String::new(),
                })
                .collect();
            (pointer, e.into_inner().to_string())
        })
    }

    /// The problems, sorted (the order of keys in a `Value` is not the body's).
    fn problems(value: Value) -> Vec<Problem> {
        let mut found = read_all(value, read, 100).expect_err("invalid on purpose");
        found.sort();
        found
    }

    fn p(pointer: &str, message: &str) -> Problem {
        (pointer.to_owned(), message.to_owned())
    }

    #[test]
    fn every_problem_of_a_value_is_listed_in_the_apis_words() {
        let found = problems(json!({
            "idd": "a",
            "position": {"x": "1", "y": 2.0, "z": 3.0},
            "kind": "bus",
            "count": -1,
            "points": [{"x": 0.0, "y": 0.0}, "p", {"x": 1.0}],
            "colour": "red"
        }));
        let all = "allowed: id, position, kind, count, points";
        let mut expected = vec![
            p(
                "/idd",
                &format!("unknown field `idd`; did you mean `id`?; {all}"),
            ),
            p("/position/x", "expected a number, found the string \"1\""),
            p("/position/z", "unknown field `z`; allowed: x, y"),
            p("/kind", "unknown value `bus`; allowed: car, truck"),
            p(
                "/count",
                "expected a non-negative whole number, found the number -1",
            ),
            p(
                "/points/1",
                "expected an object {x, y}, found the string \"p\"",
            ),
            p("/points/2/y", "the required field `y` is missing"),
            p("/colour", &format!("unknown field `colour`; {all}")),
            p("/id", "the required field `id` is missing"),
        ];
        expected.sort();
        assert_eq!(found, expected);
    }

    #[test]
    fn a_missing_object_is_one_problem_not_one_per_field() {
        let found = problems(json!({"id": "a", "kind": "car", "points": []}));
        assert_eq!(
            found,
            vec![p("/position", "the required field `position` is missing")]
        );
    }

    #[test]
    fn a_valid_value_reads_once_and_the_bound_holds() {
        let ok = json!({"id": "a", "position": {"x": 1.0, "y": 2.0}, "kind": "truck",
                        "points": []});
        let thing = read_all(ok, read, 1).expect("valid");
        assert_eq!(thing.kind, Kind::Truck);
        // One pass: only the first problem.
        let two = json!({"id": 1, "position": {"x": 1.0, "y": 2.0}, "kind": "van", "points": []});
        assert_eq!(
            read_all(two.clone(), read, 1).expect_err("invalid").len(),
            1
        );
        assert_eq!(read_all(two, read, 100).expect_err("invalid").len(), 2);
    }

    #[test]
    fn typos_are_matched_to_the_nearest_allowed_name() {
        let allowed: Vec<String> = ["plant", "vehicle", "driver", "duration"]
            .map(String::from)
            .to_vec();
        assert_eq!(nearest("plnt", &allowed), Some("plant"));
        assert_eq!(nearest("drivr", &allowed), Some("driver"));
        assert_eq!(nearest("speed", &allowed), None);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
    }

    #[test]
    fn serde_wordings_are_rewritten() {
        assert_eq!(
            api_words("invalid type: string \"a\", expected f64 at line 1 column 9"),
            "expected a number, found the string \"a\""
        );
        assert_eq!(
            api_words("invalid type: map, expected a matrix array"),
            "expected an array [x, y] of numbers, found an object"
        );
        assert_eq!(
            api_words("invalid type: floating point `1.5`, expected struct Point"),
            "expected an object {x, y}, found the number 1.5"
        );
        assert_eq!(
            api_words("invalid type: boolean `true`, expected a string"),
            "expected a string, found true"
        );
        assert_eq!(api_words("must be positive"), "must be positive");
    }
}
