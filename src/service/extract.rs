//! A JSON body extractor whose rejection is [`ApiError`], so malformed bodies get the same
//! problem+json shape as every other failure, with JSON pointers to the offending fields.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{StatusCode, header};
use serde::de::DeserializeOwned;

use super::error::{ApiError, FieldError};
use super::state::AppState;

/// A JSON body deserialized into `T`, with the raw bytes as received (for storage).
#[derive(Debug)]
pub struct JsonBody<T> {
    /// The deserialized body.
    pub value: T,
    /// The body exactly as received; valid JSON.
    pub raw: Bytes,
}

impl<T: DeserializeOwned> FromRequest<AppState> for JsonBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        check_content_type(&req)?;
        let raw = Bytes::from_request(req, state).await.map_err(|rejection| {
            if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::PayloadTooLarge(state.config.max_body_bytes)
            } else {
                ApiError::MalformedJson(rejection.body_text())
            }
        })?;
        let value = parse(&raw)?;
        Ok(Self { value, raw })
    }
}

/// The `format` query parameter of the endpoints that answer JSON or CSV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `json`, the default.
    Json,
    /// `csv`.
    Csv,
}

impl Format {
    /// `json` (or absent) or `csv`; anything else is added to `errors` at `/format` and read
    /// as JSON, so the other parameters are still checked.
    pub fn parse(value: Option<&str>, errors: &mut Vec<FieldError>) -> Self {
        match value {
            None | Some("json") => Self::Json,
            Some("csv") => Self::Csv,
            Some(_) => {
                errors.push(FieldError::new("/format", "must be json or csv"));
                Self::Json
            }
        }
    }
}

/// Accept `application/json` and any `application/*+json`, with parameters.
fn check_content_type(req: &Request) -> Result<(), ApiError> {
    let found = req
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap_or("<not text>").to_owned());
    let Some(found) = found else {
        return Err(ApiError::UnsupportedMediaType("no Content-Type".to_owned()));
    };
    let essence = found
        .split(';')
        .next()
        .unwrap_or_default()
        .trim()
        .to_ascii_lowercase();
    let json = essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"));
    if json {
        Ok(())
    } else {
        Err(ApiError::UnsupportedMediaType(found))
    }
}

/// Parse `raw` as `T`: 400 when it is not JSON, 422 with the field's pointer when it is JSON
/// of the wrong shape.
pub fn parse<T: DeserializeOwned>(raw: &[u8]) -> Result<T, ApiError> {
    // First the syntax alone, so a body broken after a wrongly typed field is still a 400.
    // `IgnoredAny` does not convert numbers, so a number out of range (1e999) is caught by
    // the typed pass below, which classifies it as syntax too.
    serde_json::from_slice::<serde::de::IgnoredAny>(raw)
        .map_err(|e| ApiError::MalformedJson(e.to_string()))?;
    let mut de = serde_json::Deserializer::from_slice(raw);
    // Trailing characters were rejected by the first pass.
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let pointer = pointer_of(e.path());
        let inner = e.into_inner();
        match inner.classify() {
            serde_json::error::Category::Data => {
                ApiError::Validation(vec![field_error(pointer, &inner)])
            }
            _ => ApiError::MalformedJson(inner.to_string()),
        }
    })
}

/// The JSON pointer (RFC 6901) of a serde path.
fn pointer_of(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut pointer = String::new();
    for segment in path.iter() {
        pointer.push('/');
        match segment {
            Segment::Seq { index } => pointer.push_str(&index.to_string()),
            Segment::Map { key } | Segment::Enum { variant: key } => {
                pointer.push_str(&escape(key));
            }
            Segment::Unknown => pointer.push('-'),
        }
    }
    pointer
}

fn escape(key: &str) -> String {
    key.replace('~', "~0").replace('/', "~1")
}

/// serde reports a missing field at the enclosing object with the field's name in the
/// message (serde's fixed wording "missing field `x`"); point at the field itself. An
/// unknown field's path already ends in its key.
fn field_error(pointer: String, error: &serde_json::Error) -> FieldError {
    let message = error.to_string();
    // serde_json appends " at line L column C"; the pointer says where.
    let message = match message.rfind(" at line ") {
        Some(i) => message[..i].to_owned(),
        None => message,
    };
    if let Some(rest) = message.strip_prefix("missing field `")
        && let Some(end) = rest.find('`')
    {
        let name = &rest[..end];
        return FieldError::new(format!("{pointer}/{}", escape(name)), message.clone());
    }
    FieldError::new(pointer, message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        x: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        items: Vec<Inner>,
    }

    fn pointer(err: ApiError) -> (u16, String) {
        match err {
            ApiError::Validation(errors) => (422, errors[0].pointer.clone()),
            other => (other.status().as_u16(), String::new()),
        }
    }

    #[test]
    fn pointers_of_missing_wrong_and_unknown_fields() {
        let p = |s: &str| pointer(parse::<Outer>(s.as_bytes()).expect_err("invalid on purpose"));
        assert_eq!(p(r#"{"items":[{"x":1},{}]}"#), (422, "/items/1/x".into()));
        assert_eq!(p(r#"{"items":[{"x":"a"}]}"#), (422, "/items/0/x".into()));
        assert_eq!(
            p(r#"{"items":[{"x":1,"a/b":2}]}"#),
            (422, "/items/0/a~1b".into())
        );
        assert_eq!(p(r#"{}"#), (422, "/items".into()));
        assert_eq!(p(r#"{"items":[{"x":1e999}]}"#).0, 400);
        assert_eq!(p(r#"{"items":[{"x":"a"}"#).0, 400);
        assert_eq!(p(r#"{"items":[]} x"#).0, 400);
        assert!(parse::<Outer>(br#"{"items":[{"x":2.5}]}"#).is_ok());
    }
}
