//! A JSON fit body parsed in one streaming pass from a reader (the HTTP body as it
//! arrives): the samples go straight into each log's columns ([`JsonSamples`]), the small
//! parts (environments, `options`, `steering_timing`) into values, and nothing holds the
//! body whole. The same request shapes and errors as [`super::parse_json_logs`]: a body
//! that is not JSON is [`FitInputError::Syntax`]; a bad row is a field error at its pointer
//! (`/samples/12/t`, `/logs/1/samples/3/x`); a missing part names it. Unlike the buffered
//! parser, the first bad row ends the read (the rest of the body is not parsed), so only
//! that row's error is reported, with every environment error found before it.

use std::fmt;
use std::io::Read;

use serde::Deserializer as _;
use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde_json::Value;

use super::{FitInputError, MAX_LOGS, ParsedLog, TIMINGS, log_field_error, parse_environment};
use crate::model::fitting::{FitOptions, JsonSamples, Log, LogError};
use crate::model::scenario::FieldError;

/// One log object as read: its environment value and its samples.
#[derive(Default)]
struct RawLog {
    environment: Option<Value>,
    log: Log,
    samples_found: bool,
}

/// What the top level held.
#[derive(Default)]
struct RawBody {
    top: RawLog,
    logs: Option<Vec<RawLog>>,
    options: Option<Value>,
    steering_timing: Option<Value>,
}

/// Where a stored error came from: the log's index in `logs` (`None`: the top level).
struct Failure {
    index: Option<usize>,
    error: LogError,
}

struct Ctx<'a> {
    failure: &'a mut Option<Failure>,
    max_rows: usize,
}

fn read_log_map<'de, A: MapAccess<'de>>(
    mut map: A,
    out: &mut RawLog,
    ctx: &mut Ctx<'_>,
    index: Option<usize>,
    body: Option<&mut RawBody>,
) -> Result<(), A::Error> {
    let mut body = body;
    while let Some(key) = map.next_key::<String>()? {
        match key.as_str() {
            "environment" => out.environment = Some(map.next_value()?),
            "samples" => {
                if out.samples_found {
                    return Err(de::Error::custom("duplicate `samples`"));
                }
                out.samples_found = true;
                let mut error = None;
                let result = map.next_value_seed(JsonSamples {
                    log: &mut out.log,
                    error: &mut error,
                    max_rows: ctx.max_rows,
                });
                if let Some(error) = error {
                    *ctx.failure = Some(Failure { index, error });
                }
                result?;
            }
            other => match (other, body.as_deref_mut()) {
                ("logs", Some(b)) => {
                    let mut logs = Vec::new();
                    map.next_value_seed(LogsSeed {
                        logs: &mut logs,
                        ctx,
                    })?;
                    b.logs = Some(logs);
                }
                ("options", Some(b)) => b.options = Some(map.next_value()?),
                ("steering_timing", Some(b)) => b.steering_timing = Some(map.next_value()?),
                _ => {
                    map.next_value::<IgnoredAny>()?;
                }
            },
        }
    }
    Ok(())
}

struct BodySeed<'a, 'b> {
    body: &'a mut RawBody,
    ctx: &'a mut Ctx<'b>,
}

impl<'de> DeserializeSeed<'de> for BodySeed<'_, '_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for BodySeed<'_, '_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a log or `{\"logs\": [...]}`")
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<(), A::Error> {
        let body = self.body;
        let mut top = std::mem::take(&mut body.top);
        let result = read_log_map(map, &mut top, self.ctx, None, Some(&mut *body));
        body.top = top;
        result
    }
}

struct LogsSeed<'a, 'b> {
    logs: &'a mut Vec<RawLog>,
    ctx: &'a mut Ctx<'b>,
}

impl<'de> DeserializeSeed<'de> for LogsSeed<'_, '_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for LogsSeed<'_, '_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of logs")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        loop {
            let index = self.logs.len();
            if index == MAX_LOGS {
                // One log too many ends the read: the count is reported, not the rest parsed.
                if seq.next_element::<IgnoredAny>()?.is_some() {
                    self.logs.push(RawLog::default());
                }
                return Ok(());
            }
            let mut one = RawLog::default();
            let seed = OneLogSeed {
                out: &mut one,
                ctx: self.ctx,
                index,
            };
            match seq.next_element_seed(seed)? {
                Some(()) => self.logs.push(one),
                None => return Ok(()),
            }
        }
    }
}

struct OneLogSeed<'a, 'b> {
    out: &'a mut RawLog,
    ctx: &'a mut Ctx<'b>,
    index: usize,
}

impl<'de> DeserializeSeed<'de> for OneLogSeed<'_, '_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for OneLogSeed<'_, '_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a log object with `environment` and `samples`")
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<(), A::Error> {
        read_log_map(map, self.out, self.ctx, Some(self.index), None)
    }
}

/// Parse a JSON fit body from `reader` in one pass (module doc); `max_rows` rows at most
/// per log.
pub fn parse_json_stream<R: Read>(
    reader: R,
    max_rows: usize,
) -> Result<(Vec<ParsedLog>, FitOptions), FitInputError> {
    let mut body = RawBody::default();
    let mut failure = None;
    let result = {
        let mut de = serde_json::Deserializer::from_reader(std::io::BufReader::new(reader));
        let mut ctx = Ctx {
            failure: &mut failure,
            max_rows,
        };
        let seed = BodySeed {
            body: &mut body,
            ctx: &mut ctx,
        };
        de.deserialize_map(seed).and_then(|()| de.end())
    };
    let prefix_of = |index: Option<usize>| index.map_or(String::new(), |i| format!("/logs/{i}"));
    if let Some(Failure { index, error }) = failure {
        return Err(FitInputError::Fields(vec![log_field_error(
            &prefix_of(index),
            &error,
        )]));
    }
    if let Err(e) = result {
        return Err(match e.classify() {
            serde_json::error::Category::Syntax | serde_json::error::Category::Eof => {
                FitInputError::Syntax(e.to_string())
            }
            _ => FitInputError::Fields(vec![FieldError::new(
                "",
                format!("not a log or `{{\"logs\": [...]}}`: {e}"),
            )]),
        });
    }
    let mut options = match body.options {
        None => FitOptions::default(),
        Some(v) => serde_json::from_value(v).map_err(|e| {
            FitInputError::Fields(vec![FieldError::new(
                "",
                format!("not a log or `{{\"logs\": [...]}}`: {e}"),
            )])
        })?,
    };
    if let Some(raw_timing) = body.steering_timing {
        options.steering_timing = match raw_timing.as_str() {
            Some(text) => super::parse_timing(text)?,
            None => {
                return Err(FitInputError::Fields(vec![FieldError::new(
                    "/steering_timing",
                    format!("must be {TIMINGS}, got {raw_timing}"),
                )]));
            }
        };
    }
    let items: Vec<(String, RawLog)> = match body.logs {
        Some(logs) => {
            if logs.is_empty() || logs.len() > MAX_LOGS {
                return Err(FitInputError::Fields(vec![FieldError::new(
                    "/logs",
                    format!("must hold 1 to {MAX_LOGS} logs"),
                )]));
            }
            logs.into_iter()
                .enumerate()
                .map(|(i, l)| (format!("/logs/{i}"), l))
                .collect()
        }
        None => vec![(String::new(), body.top)],
    };
    let mut out = Vec::with_capacity(items.len());
    let mut errors = Vec::new();
    for (prefix, raw) in items {
        let environment = match raw.environment {
            None => Err(vec![FieldError::new(
                format!("{prefix}/environment"),
                "missing: the scenario spec whose road edges and obstacles the driver faced",
            )]),
            Some(v) => parse_environment(v, &prefix),
        };
        let log = if raw.samples_found {
            raw.log.check_has_rows().map(|()| raw.log)
        } else {
            Err(LogError {
                row: None,
                column: None,
                pointer: Some("/samples".to_owned()),
                message: "missing `samples` array".to_owned(),
            })
        }
        .map_err(|e| log_field_error(&prefix, &e));
        match (environment, log) {
            (Ok((environment_json, environment)), Ok(log)) => out.push(ParsedLog {
                environment_json,
                environment,
                log,
                prefix,
                json: true,
            }),
            (env, log) => {
                if let Err(e) = env {
                    errors.extend(e);
                }
                if let Err(e) = log {
                    errors.push(e);
                }
            }
        }
    }
    if errors.is_empty() {
        Ok((out, options))
    } else {
        Err(FitInputError::Fields(errors))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fitting::TimingChoice;

    fn sample(i: usize) -> Value {
        let t = i as f64 / 24.0;
        serde_json::json!({"t": t, "x": 16.0 * t, "y": 0.0, "yaw": 0.0, "vx": 16.0, "vy": 0.0,
                           "yaw_rate": 0.0, "steering_wheel_angle": 0.01 * i as f64})
    }

    fn log(rows: usize) -> Value {
        serde_json::json!({
            "environment": {"builtin": "ninety_degree_turn"},
            "samples": (0..rows).map(sample).collect::<Vec<_>>(),
        })
    }

    fn both(body: &Value) -> [Result<(Vec<ParsedLog>, FitOptions), FitInputError>; 2] {
        let bytes = serde_json::to_vec(body).expect("serializes");
        [
            super::super::parse_json_logs(&bytes),
            parse_json_stream(bytes.as_slice(), 1_000),
        ]
    }

    fn pointers(r: &Result<(Vec<ParsedLog>, FitOptions), FitInputError>) -> Vec<String> {
        match r {
            Err(FitInputError::Fields(f)) => f.iter().map(|e| e.pointer.clone()).collect(),
            Err(FitInputError::Syntax(_)) => vec!["<syntax>".to_owned()],
            Ok(_) => vec!["<ok>".to_owned()],
        }
    }

    #[test]
    fn valid_bodies_parse_as_the_buffered_parser_parses_them() {
        let mut one = log(30);
        one["steering_timing"] = serde_json::json!("measured");
        one["options"] = serde_json::json!({"min_samples": 5});
        let pooled = serde_json::json!({"logs": [log(30), log(40)], "steering_timing": "auto"});
        for body in [one, pooled] {
            let [buffered, streamed] = both(&body);
            let (b, bo) = buffered.expect("valid");
            let (s, so) = streamed.expect("valid");
            assert_eq!(bo, so);
            assert_eq!(b.len(), s.len());
            for (x, y) in b.iter().zip(&s) {
                assert_eq!(x.prefix, y.prefix);
                assert_eq!(x.environment_json, y.environment_json);
                assert_eq!(x.log.times(), y.log.times());
                assert_eq!(x.log.steering_wheel_angles(), y.log.steering_wheel_angles());
                assert!(y.json);
            }
        }
        let [_, streamed] = both(
            &serde_json::json!({"environment": {"builtin": "ninety_degree_turn"},
            "samples": (0..30).map(sample).collect::<Vec<_>>(), "steering_timing": "measured"}),
        );
        assert_eq!(
            streamed.expect("valid").1.steering_timing,
            TimingChoice::Measured
        );
    }

    #[test]
    fn bad_bodies_name_the_same_fields() {
        let mut bad_cell = log(10);
        bad_cell["samples"][2]["t"] = serde_json::json!("soon");
        let mut bad_pooled = serde_json::json!({"logs": [log(10), log(10)]});
        bad_pooled["logs"][1]["samples"][0]["x"] = serde_json::json!(null);
        let mut no_env = log(10);
        no_env
            .as_object_mut()
            .expect("object")
            .remove("environment");
        let mut timing = log(10);
        timing["steering_timing"] = serde_json::json!("sideways");
        let cases = [
            (bad_cell, "/samples/2/t"),
            (bad_pooled, "/logs/1/samples/0/x"),
            (no_env, "/environment"),
            (timing, "/steering_timing"),
            (serde_json::json!({"logs": []}), "/logs"),
            (
                serde_json::json!({"environment": {"builtin": "ninety_degree_turn"}}),
                "/samples",
            ),
            (serde_json::json!([1, 2]), ""),
        ];
        for (body, pointer) in cases {
            let [buffered, streamed] = both(&body);
            assert_eq!(pointers(&streamed), vec![pointer.to_owned()], "{body}");
            assert_eq!(pointers(&buffered), pointers(&streamed), "{body}");
        }
        let not_json = parse_json_stream(&b"{\"environment\": nope}"[..], 1_000);
        assert!(matches!(not_json, Err(FitInputError::Syntax(_))));
    }

    #[test]
    fn the_row_limit_holds_per_log() {
        let r = parse_json_stream(serde_json::to_vec(&log(11)).expect("json").as_slice(), 10);
        assert_eq!(pointers(&r), vec!["/samples/10".to_owned()]);
    }
}
