//! Extractors whose rejection is [`ApiError`], so a malformed body, query string or path
//! parameter gets the same problem+json shape as every other failure, with a pointer to the
//! offending field or parameter.
//!
//! # 400 or 422
//!
//! A body that is not JSON at all is a 400 (`malformed-json`): its syntax is broken before
//! any field can be named. Everything that can be named is a 422 (`validation`) with
//! `errors: [{pointer, detail}]`: a body field of the wrong shape (`/ego/yaw`), and every
//! query-string or path-parameter failure, because the request line always parses into
//! named parameters (percent-decoding is lossy for a query, and a path parameter that is
//! not UTF-8 once decoded is still named by its route). A parameter is pointed at as
//! `/<name>` (`/page_size`, `/format`, `/id`), the convention the hand-parsed parameters
//! already used.

use axum::body::Bytes;
use axum::extract::path::ErrorKind;
use axum::extract::rejection::PathRejection;
use axum::extract::{FromRequest, FromRequestParts, RawPathParams, Request};
use axum::http::request::Parts;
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
        let raw = read_body(req, state, ApiError::MalformedJson).await?;
        let value = parse(&raw)?;
        Ok(Self { value, raw })
    }
}

/// An encoding a body may take instead of JSON, told by its `Content-Type` (matched before
/// the JSON rules) and read as raw bytes by [`JsonOr`]; the OSI GroundTruth encodings
/// ([`crate::service::osi::Encoding`]) are the one there is.
pub trait OtherEncoding: Sized + Send {
    /// The encoding a `Content-Type` value names, if any.
    fn of_content_type(value: &str) -> Option<Self>;
    /// What a 415 adds after the media type it found, e.g. `(or … as …)`.
    fn also_accepted() -> String;
    /// The error for a body that could not be read (not for one over the limit).
    fn unreadable(detail: String) -> ApiError;
}

/// A body that is tdsteer's JSON `T`, or one in another encoding `E` with its query
/// parameters `Q` (which stand for the fields the JSON form carries in its body).
///
/// `E` is matched first on the `Content-Type`. Anything else goes to [`JsonBody`], whose
/// 415 then names `E`'s media types too. For `E`, the query is read first (a 422 at the
/// parameter), then the declared length is checked and the body read whole (a 413 over
/// the limit), and the bytes are left to the route to decode.
#[derive(Debug)]
pub enum JsonOr<T, E, Q> {
    /// A JSON body, parsed.
    Json(JsonBody<T>),
    /// A body in the other encoding, as received.
    Other {
        /// Its encoding.
        encoding: E,
        /// The body as received.
        body: Bytes,
        /// The query parameters.
        query: Q,
    },
}

impl<T, E, Q> FromRequest<AppState> for JsonOr<T, E, Q>
where
    T: DeserializeOwned,
    E: OtherEncoding,
    Q: DeserializeOwned + Send,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let encoding = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(E::of_content_type);
        let Some(encoding) = encoding else {
            return JsonBody::<T>::from_request(req, state)
                .await
                .map(Self::Json)
                .map_err(|e| match e {
                    ApiError::UnsupportedMediaType(found) => {
                        ApiError::UnsupportedMediaType(format!("{found} {}", E::also_accepted()))
                    }
                    other => other,
                });
        };
        let query: Q = parse_query(req.uri().query().unwrap_or_default())?;
        let body = read_body(req, state, E::unreadable).await?;
        Ok(Self::Other {
            encoding,
            body,
            query,
        })
    }
}

/// The whole body within the general limit: a declared `Content-Length` over it is a 413
/// before any of it is read, a body that passes it while arriving a 413 too, and any other
/// failure to read it `unreadable`'s error.
async fn read_body(
    req: Request,
    state: &AppState,
    unreadable: impl FnOnce(String) -> ApiError,
) -> Result<Bytes, ApiError> {
    check_content_length(&req, state.config.max_body_bytes)?;
    Bytes::from_request(req, state).await.map_err(|rejection| {
        if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(state.config.max_body_bytes)
        } else {
            unreadable(rejection.body_text())
        }
    })
}

/// A declared `Content-Length` over `limit` is a 413 before any of the body is read.
pub fn check_content_length(req: &Request, limit: usize) -> Result<(), ApiError> {
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    match declared {
        Some(n) if n > limit as u64 => Err(ApiError::PayloadTooLarge(limit)),
        _ => Ok(()),
    }
}

/// The query string deserialized into `T` (a struct of its parameters). A failure, such as
/// a parameter given twice or a value of the wrong type, is a 422 at `/<parameter>`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Query<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        parse_query(parts.uri.query().unwrap_or_default()).map(Self)
    }
}

/// Deserialize a query string (without the `?`) as `T`; a failure names its parameter.
pub fn parse_query<T: DeserializeOwned>(query: &str) -> Result<T, ApiError> {
    let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
    serde_path_to_error::deserialize(de).map_err(|e| {
        let pointer = pointer_of(e.path());
        let message = e.into_inner().to_string();
        ApiError::Validation(vec![field_error(pointer, message)])
    })
}

/// The route's path parameters deserialized into `T`. A parameter that is not UTF-8 once
/// percent-decoded, or that does not parse as `T` asks, is a 422 at `/<parameter>`; a route
/// whose parameters do not fit `T` is a bug (500).
#[derive(Debug, Clone, Copy, Default)]
pub struct Path<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for Path<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        match axum::extract::Path::<T>::from_request_parts(parts, state).await {
            Ok(axum::extract::Path(value)) => Ok(Self(value)),
            Err(rejection) => {
                // The names of the route's parameters, in order, for the failures that
                // carry only a position.
                let names: Vec<String> = RawPathParams::from_request_parts(parts, state)
                    .await
                    .map(|raw| raw.iter().map(|(name, _)| name.to_owned()).collect())
                    .unwrap_or_default();
                Err(path_error(rejection, &names))
            }
        }
    }
}

fn path_error(rejection: PathRejection, names: &[String]) -> ApiError {
    let PathRejection::FailedToDeserializePathParams(failure) = rejection else {
        return ApiError::Internal(anyhow::anyhow!(
            "a path extractor on a route without parameters: {}",
            rejection.body_text()
        ));
    };
    let at = |name: &str| format!("/{}", escape(name));
    let named = |index: usize| names.get(index).map_or_else(String::new, |n| at(n));
    match failure.kind() {
        ErrorKind::InvalidUtf8InPathParam { key } => {
            ApiError::field(at(key), "is not valid UTF-8 once percent-decoded")
        }
        ErrorKind::ParseErrorAtKey {
            key,
            value,
            expected_type,
        } => ApiError::field(
            at(key),
            format!("cannot parse {value:?} as {expected_type}"),
        ),
        ErrorKind::ParseErrorAtIndex {
            index,
            value,
            expected_type,
        } => ApiError::field(
            named(*index),
            format!("cannot parse {value:?} as {expected_type}"),
        ),
        ErrorKind::ParseError {
            value,
            expected_type,
        } => ApiError::field(
            named(0),
            format!("cannot parse {value:?} as {expected_type}"),
        ),
        ErrorKind::DeserializeError { key, message, .. } => {
            ApiError::field(at(key), message.clone())
        }
        ErrorKind::Message(message) => ApiError::field("", message.clone()),
        // The route and the extracted type disagree: a bug, not the client's.
        _ => ApiError::Internal(anyhow::anyhow!("path parameters: {}", failure.body_text())),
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
pub(crate) fn check_content_type(req: &Request) -> Result<(), ApiError> {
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
///
/// A well-formed body takes one plain typed pass. Only a body that fails it is parsed again
/// to say why: the syntax alone, then the typed pass with its path tracked. On the load
/// benchmark's snapshot the plain pass takes 2.3 µs and the careful two 7.0–8.0 µs
/// (benches/request.rs), which every well-formed body used to pay. A body the plain pass
/// accepts is one the careful passes accept with the same value (both are serde_json on the
/// same bytes, and the plain pass also rejects trailing characters), so the fast path
/// changes no answer.
pub fn parse<T: DeserializeOwned>(raw: &[u8]) -> Result<T, ApiError> {
    match serde_json::from_slice(raw) {
        Ok(value) => Ok(value),
        Err(_) => Err(parse_failure::<T>(raw)),
    }
}

/// Why `raw` does not parse as `T`: a 400 when it is not JSON, else a 422 at the field.
#[cold]
fn parse_failure<T: DeserializeOwned>(raw: &[u8]) -> ApiError {
    match parse_tracked::<T>(raw) {
        Err(error) => error,
        // serde_json is deterministic: the tracked pass cannot accept what the plain one
        // refused. Should it ever, the body is still not one this service can take.
        Ok(_) => ApiError::MalformedJson("the body could not be parsed".to_owned()),
    }
}

/// The careful parse: syntax first, then the typed pass with the failing field's path; what
/// [`parse`] falls back to for a body its plain pass refused.
pub fn parse_tracked<T: DeserializeOwned>(raw: &[u8]) -> Result<T, ApiError> {
    // First the syntax alone, so a body broken after a wrongly typed field is still a 400.
    // `IgnoredAny` does not convert numbers, so a number out of range (1e999) is caught by
    // the typed pass below, which classifies it as syntax too.
    serde_json::from_slice::<serde::de::IgnoredAny>(raw)
        .map_err(|e| ApiError::MalformedJson(e.to_string()))?;
    let mut de = serde_json::Deserializer::from_slice(raw);
    // Trailing characters were rejected by the first pass.
    let first = match serde_path_to_error::deserialize(&mut de) {
        Ok(value) => return Ok(value),
        Err(e) => {
            let pointer = pointer_of(e.path());
            let inner = e.into_inner();
            match inner.classify() {
                serde_json::error::Category::Data => field_error(pointer, inner.to_string()),
                _ => return Err(ApiError::MalformedJson(inner.to_string())),
            }
        }
    };
    Err(ApiError::Validation(all_problems::<T>(raw, first)))
}

/// Bytes of body the listing of a body's problems may read in all (each read takes the
/// whole body): a 2 MiB body gets 4 reads, a 4 KiB one the 200 of [`MAX_READS`], so that
/// a large invalid body cannot hold a runtime thread for long.
const READ_BUDGET: usize = 8 << 20;
/// Most reads of one body when listing its problems.
const MAX_READS: usize = 200;

/// Every problem of a body that does not read as `T`, `first` (the typed pass's, which
/// also catches a field given twice) first, then the others found by reading the body
/// again past each one ([`crate::model::input::read_all`]); one entry per pointer.
fn all_problems<T: DeserializeOwned>(raw: &[u8], first: FieldError) -> Vec<FieldError> {
    let mut errors = vec![first];
    let Ok(value) = serde_json::from_slice::<serde_json::Value>(raw) else {
        return errors;
    };
    let reads = (READ_BUDGET / raw.len().max(1)).clamp(1, MAX_READS);
    let read = |v: &serde_json::Value| {
        serde_path_to_error::deserialize::<_, T>(v)
            .map(|_| ())
            .map_err(|e| (pointer_of(e.path()), e.into_inner().to_string()))
    };
    if let Err(problems) = crate::model::input::read_all(value, read, reads) {
        for (pointer, detail) in problems {
            if !errors.iter().any(|e| e.pointer == pointer) {
                errors.push(FieldError::new(pointer, detail));
            }
        }
    }
    errors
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

/// serde reports a missing or repeated field at the enclosing object with the field's name
/// in the message (serde's fixed wordings "missing field `x`", "duplicate field `x`"); point
/// at the field itself. An unknown field's path already ends in its key.
fn field_error(pointer: String, message: String) -> FieldError {
    // serde_json appends " at line L column C"; the pointer says where.
    let message = match message.rfind(" at line ") {
        Some(i) => message[..i].to_owned(),
        None => message,
    };
    let named = ["missing field `", "duplicate field `"]
        .iter()
        .find_map(|prefix| message.strip_prefix(prefix));
    let words = crate::model::input::api_words(&message);
    if let Some(rest) = named
        && let Some(end) = rest.find('`')
    {
        let name = &rest[..end];
        return FieldError::new(format!("{pointer}/{}", escape(name)), words);
    }
    FieldError::new(pointer, words)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        x: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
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

    #[test]
    fn every_unknown_field_and_wrong_type_of_a_body_is_listed() {
        let body = br#"{"items":[{"x":"a"},{"x":1,"z":2},{"y":3},{"x":{}}],"extra":1}"#;
        let ApiError::Validation(errors) = parse::<Outer>(body).expect_err("invalid") else {
            panic!("not a 422");
        };
        let mut found: Vec<(&str, &str)> = errors
            .iter()
            .map(|e| (e.pointer.as_str(), e.detail.as_str()))
            .collect();
        // The typed pass's problem first, then the others.
        assert_eq!(
            found[0],
            ("/items/0/x", "expected a number, found the string \"a\"")
        );
        found.sort();
        assert_eq!(
            found,
            vec![
                ("/extra", "unknown field `extra`; allowed: items"),
                ("/items/0/x", "expected a number, found the string \"a\""),
                ("/items/1/z", "unknown field `z`; allowed: x"),
                ("/items/2/x", "the required field `x` is missing"),
                ("/items/2/y", "unknown field `y`; allowed: x"),
                ("/items/3/x", "expected a number, found an object"),
            ]
        );
    }

    /// The plain pass and the tracked passes agree: the same value for a body both accept,
    /// and a body the plain pass refuses is refused by the tracked ones too (which is what
    /// makes the fast path safe).
    #[test]
    fn the_plain_and_the_tracked_parse_agree() {
        let bodies = [
            r#"{"items":[{"x":2.5},{"x":-1e-3}]}"#,
            r#" {"items":[]} "#,
            r#"{"items":[{"x":1}],"items":[{"x":2}]}"#,
            r#"{"items":[{"x":1},{}]}"#,
            r#"{"items":[{"x":1e999}]}"#,
            r#"{"items":[{"x":1}]} x"#,
            r#"{"items":[{"x":1}"#,
            "",
        ];
        for body in bodies {
            let plain = serde_json::from_slice::<Outer>(body.as_bytes());
            let tracked = parse_tracked::<Outer>(body.as_bytes());
            match (&plain, &tracked) {
                (Ok(a), Ok(b)) => {
                    let xs = |o: &Outer| o.items.iter().map(|i| i.x).collect::<Vec<_>>();
                    assert_eq!(xs(a), xs(b), "{body}");
                }
                (Err(_), Err(_)) => {}
                _ => panic!("the passes disagree on {body:?}: {plain:?} / {tracked:?}"),
            }
        }
        let value: serde_json::Value =
            parse(br#"{"a":[1,2.5,"b",null,{"c":true}]}"#).expect("valid JSON");
        assert_eq!(value["a"][4]["c"], serde_json::Value::Bool(true));
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "snake_case")]
    enum Shade {
        Light,
        Dark,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    struct Params {
        n: Option<u32>,
        shade: Option<Shade>,
        name: Option<String>,
    }

    fn query_error(query: &str) -> (String, String) {
        match parse_query::<Params>(query).expect_err("invalid on purpose") {
            ApiError::Validation(errors) if errors.len() == 1 => {
                (errors[0].pointer.clone(), errors[0].detail.clone())
            }
            other => panic!("not one field error: {other:?}"),
        }
    }

    #[test]
    fn query_failures_name_their_parameter() {
        assert_eq!(
            parse_query::<Params>("n=3&shade=dark&name=a%20b&other=1").expect("valid"),
            Params {
                n: Some(3),
                shade: Some(Shade::Dark),
                name: Some("a b".to_owned()),
            }
        );
        assert_eq!(
            parse_query::<Params>("").expect("valid"),
            Params {
                n: None,
                shade: None,
                name: None
            }
        );
        assert_eq!(query_error("n=abc").0, "/n");
        assert_eq!(query_error("n=-1").0, "/n");
        let (pointer, detail) = query_error("shade=grey");
        assert_eq!(pointer, "/shade");
        assert!(detail.contains("grey"), "{detail}");
        assert_eq!(
            query_error("name=a&name=b"),
            (
                "/name".to_owned(),
                "the field `name` is given twice".to_owned()
            )
        );
    }

    /// The pointer and status of a GET of `uri` on a router whose handler extracts `T`
    /// from the route `/{a}/{b}`.
    async fn path_failure<T>(uri: &str) -> (u16, String)
    where
        T: DeserializeOwned + Send + 'static,
    {
        use tower::ServiceExt;
        let app =
            axum::Router::new().route("/{a}/{b}", axum::routing::get(|_: Path<T>| async { "ok" }));
        let request = Request::builder()
            .uri(uri)
            .body(axum::body::Body::empty())
            .expect("a valid request");
        let response = app.oneshot(request).await.expect("infallible");
        let status = response.status().as_u16();
        let body = axum::body::to_bytes(response.into_body(), 1 << 16)
            .await
            .expect("a body");
        let problem: serde_json::Value = serde_json::from_slice(&body).expect("problem+json");
        let pointer = problem["errors"][0]["pointer"]
            .as_str()
            .unwrap_or("-")
            .to_owned();
        (status, pointer)
    }

    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Named {
        a: String,
        b: u32,
    }

    #[tokio::test]
    async fn path_failures_name_their_parameter() {
        assert_eq!(
            path_failure::<(String, u32)>("/x/seven").await,
            (422, "/b".to_owned())
        );
        assert_eq!(
            path_failure::<Named>("/x/seven").await,
            (422, "/b".to_owned())
        );
        assert_eq!(
            path_failure::<(String, String)>("/%FF/y").await,
            (422, "/a".to_owned())
        );
        // A type that does not fit the route is the service's bug, not the client's.
        assert_eq!(path_failure::<String>("/x/y").await.0, 500);
        let app = axum::Router::new().route(
            "/{a}/{b}",
            axum::routing::get(
                |Path((a, b)): Path<(String, u32)>| async move { format!("{a}{b}") },
            ),
        );
        let ok = tower::ServiceExt::oneshot(
            app,
            Request::builder()
                .uri("/x/7")
                .body(axum::body::Body::empty())
                .expect("a valid request"),
        )
        .await
        .expect("infallible");
        assert_eq!(ok.status(), StatusCode::OK);
    }
}
