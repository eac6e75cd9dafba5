//! `GET /v1/sessions/{session}/stream`: a WebSocket per drive. Each message is a snapshot,
//! each reply its evaluation in the shape `POST /v1/snapshots/evaluate` answers, in order.
//!
//! # Messages
//!
//! A text message is tdsteer's JSON snapshot, or with `?text=osi` an OSI GroundTruth in the
//! protobuf JSON mapping; a binary message is an OSI GroundTruth in protobuf binary. The
//! stream's query parameters stand for what OSI does not carry and fill what a JSON
//! snapshot omits: `sample_time`, `driver_id` (a profile, read once when the stream opens),
//! `store=false`. Every snapshot's session is the path's (a JSON `session` naming another is
//! refused) and it needs a `time` (OSI: `timestamp`) no earlier than the previous message's.
//!
//! # The driver's state
//!
//! The driver acts only when a message's time has advanced by at least `sample_time` since
//! its last step (less 1 ns, for times that are sums of rounded steps): a 100 Hz stream gets
//! the driver of the paper's 24 Hz sampling, not four times as many steering changes. In
//! between, the reply holds the angle: `steering_change` is 0 and `steering_angle` the
//! snapshot's; the per-object results are still evaluated. A message that omits the ego's
//! steering angle (JSON `ego.steering_angle`, OSI `steering_wheel_angle`) is evaluated with
//! the stream's: the `steering_angle` of its latest reply. The stored request is the
//! snapshot as evaluated (session, sample time and steering angle filled in), and the
//! message as received is its original (`GET /v1/evaluations/{id}?original=true`).
//!
//! # Assessments on the stream
//!
//! With `assess_every=N` the 1st, (N+1)-th, (2N+1)-th … evaluated message's reply also
//! carries `assessment`: the snapshot as evaluated (the stream's driver and steering angle
//! filled in) assessed as `POST /v1/snapshots/assess` answers it, over `horizon` seconds
//! (default 4) on `plant` (default `single_track`), and stored with the evaluation unless
//! `store=false`. The prediction runs on the jobs' low-priority simulation threads, so the
//! streams that only evaluate keep the runtime and the CPU first; this stream's reply waits
//! for its assessment.
//!
//! # Flow control and limits
//!
//! One message is handled at a time: the next is read only once the previous reply is sent,
//! and a stored evaluation is committed before its reply (as for the POST). A client that
//! sends faster than the service evaluates and commits is held back by TCP itself: its
//! unread messages wait in the socket buffers and then its own sends block. Nothing is
//! dropped or reordered. A message that is not a valid snapshot gets a problem+json reply
//! (a text message with `type`, `status`, `errors`, as an HTTP error body) and the stream
//! goes on, its state unchanged. A message over `--max-body-bytes` closes the stream with
//! code 1009; no message for `--stream-idle-timeout` (default 60 s) closes it with 1000;
//! when the service shuts down each stream finishes the message in hand and closes with
//! 1001.

use std::time::Duration;

use anyhow::Context;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use serde::Deserialize;
use tokio::sync::watch;

use super::assessments::{self, Pool};
use super::snapshots::{evaluate_and_store, prepare};
use crate::model::assess;
use crate::model::types::{DEFAULT_SAMPLE_TIME, DriverParameters};
use crate::service::assess_dto::{PlantDto, ValidAssessment};
use crate::service::dto::{EvaluateRequest, MAX_ID_BYTES};
use crate::service::error::{ApiError, Problem};
use crate::service::extract::{self, Path, Query};
use crate::service::osi::{self, Encoding, OsiQuery};
use crate::service::state::AppState;
use crate::service::store::evaluations::Received;

/// Slack on the driver's sample time, s: a step is due at `sample_time − STEP_SLACK`.
const STEP_SLACK: f64 = 1e-9;

/// Close codes (RFC 6455 §7.4.1).
const NORMAL: u16 = 1000;
const GOING_AWAY: u16 = 1001;
const PROTOCOL_ERROR: u16 = 1002;
const TOO_BIG: u16 = 1009;

/// What a text message holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextFormat {
    /// tdsteer's JSON snapshot (the default).
    #[default]
    Snapshot,
    /// An OSI GroundTruth in the protobuf JSON mapping.
    Osi,
}

/// The stream's query parameters.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct StreamQuery {
    /// What text messages hold.
    text: Option<TextFormat>,
    /// Driver sample time, s, for snapshots that do not give one (default 1/24).
    sample_time: Option<f64>,
    /// A driver profile for snapshots that name no driver.
    driver_id: Option<String>,
    /// `false`: evaluate without storing.
    store: Option<bool>,
    /// Assess every N-th evaluated message (the first, then every N-th after it).
    assess_every: Option<u64>,
    /// The assessments' horizon, s (default 4).
    horizon: Option<f64>,
    /// The assessments' plant (default `single_track`).
    plant: Option<PlantDto>,
}

/// Open a WebSocket stream of snapshots for one drive.
///
/// Each message is a snapshot: a text message tdsteer's JSON (or with `text=osi` an OSI
/// GroundTruth in the protobuf JSON mapping), a binary message an OSI GroundTruth in
/// protobuf binary. Each reply is a text message, the evaluation as `POST
/// /v1/snapshots/evaluate` answers it, or a problem+json body for a message that is not a
/// valid snapshot (the stream goes on). The stream keeps the driver: it acts only when the
/// snapshot's `time` has advanced by `sample_time` since its last step (the steering angle
/// is held in between) and the latest steering angle is used when a snapshot omits it.
/// Stored evaluations are committed before their reply. Without the upgrade headers, 426.
#[utoipa::path(get, path = "/v1/sessions/{session}/stream", tag = "evaluations",
    params(
        ("session" = String, Path, description = "The drive; every snapshot's session"),
        ("text" = Option<String>, Query, description = "What text messages hold: `snapshot` (default) or `osi`"),
        ("sample_time" = Option<f64>, Query, description = "Driver sample time, s, for snapshots without one (default 1/24)"),
        ("driver_id" = Option<String>, Query, description = "A driver profile for snapshots that name no driver"),
        ("store" = Option<bool>, Query, description = "`false`: evaluate without storing"),
        ("assess_every" = Option<u64>, Query, description = "Also assess the 1st and then every N-th evaluated message (reply field `assessment`, the shape of `POST /v1/snapshots/assess`)"),
        ("horizon" = Option<f64>, Query, description = "The assessments' horizon, s, within (0, 10] (default 4)"),
        ("plant" = Option<String>, Query, description = "The assessments' plant: `single_track` (default) or `fourteen_dof`"),
    ),
    responses(
        (status = 101, description = "Switching to the WebSocket protocol"),
        (status = 422, description = "Invalid path or query parameter, or an unknown driver profile", body = Problem,
            content_type = "application/problem+json"),
        (status = 426, description = "Not a WebSocket upgrade request", body = Problem,
            content_type = "application/problem+json"),
    ))]
pub async fn stream(
    State(state): State<AppState>,
    Path(session): Path<String>,
    Query(query): Query<StreamQuery>,
    upgrade: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let mut errors = Vec::new();
    if session.is_empty() || session.len() > MAX_ID_BYTES {
        errors.push(crate::service::error::FieldError::new(
            "/session",
            format!("must be 1 to {MAX_ID_BYTES} bytes"),
        ));
    }
    if let Some(ts) = query.sample_time
        && !(ts.is_finite() && ts > 0.0)
    {
        errors.push(crate::service::error::FieldError::new(
            "/sample_time",
            "must be positive",
        ));
    }
    if query.assess_every == Some(0) {
        errors.push(crate::service::error::FieldError::new(
            "/assess_every",
            "must be at least 1",
        ));
    }
    if let Some(h) = query.horizon {
        errors.extend(
            assess::problems(h)
                .into_iter()
                .map(|e| crate::service::error::FieldError::new(e.pointer, e.message)),
        );
    }
    ApiError::check(errors)?;
    let upgrade = upgrade.map_err(|rejection| ApiError::UpgradeRequired(rejection.body_text()))?;
    let driver = match &query.driver_id {
        Some(id) => Some(super::drivers::snapshot_driver(state.store.pool(), id).await?),
        None => None,
    };
    let limit = state.config.max_body_bytes;
    let stream = Stream {
        shutdown: state.shutdown.subscribe(),
        state,
        session,
        query,
        driver,
        driver_state: DriverState::default(),
        evaluated: 0,
    };
    Ok(upgrade
        .max_message_size(limit)
        .max_frame_size(limit)
        .read_buffer_size(READ_BUFFER_BYTES)
        .on_upgrade(move |socket| stream.run(socket)))
}

/// Bytes a WebSocket read asks the socket for. tungstenite zeroes that much of its buffer
/// before every read (and a message costs two: its own and the one that finds the socket
/// empty), so its default of 128 KiB wrote 256 kB of zeros a message, 3 % of the service's
/// CPU at 50 streams of 100 Hz; a snapshot is 1–2 kB, and a larger message takes a read
/// per 8 KiB.
const READ_BUFFER_BYTES: usize = 8 * 1024;

/// The driver's state along a stream.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriverState {
    /// Time of the driver's last step.
    last_step: Option<f64>,
    /// Time of the latest message answered.
    last_time: Option<f64>,
    /// The steering angle of the latest reply, rad.
    angle: Option<f64>,
}

impl DriverState {
    /// Whether the driver steps at `time` with sample time `sample_time`.
    pub fn steps_at(&self, time: f64, sample_time: f64) -> bool {
        self.last_step
            .is_none_or(|last| time - last >= sample_time - STEP_SLACK)
    }
}

struct Stream {
    state: AppState,
    shutdown: watch::Receiver<bool>,
    session: String,
    query: StreamQuery,
    /// The profile of `driver_id`, read when the stream opened.
    driver: Option<DriverParameters>,
    driver_state: DriverState,
    /// Messages answered with an evaluation so far.
    evaluated: u64,
}

/// A message's snapshot before the stream's state is applied.
struct Incoming {
    request: EvaluateRequest,
    origins: Option<osi::Origins>,
    /// The message as received, and its media type.
    original: (&'static str, Bytes),
}

fn close(code: u16, reason: &str) -> Message {
    Message::Close(Some(CloseFrame {
        code,
        reason: reason.into(),
    }))
}

impl Stream {
    async fn run(mut self, mut socket: WebSocket) {
        let idle: Duration = self.state.config.stream_idle_timeout;
        loop {
            let received = tokio::select! {
                biased;
                stopping = self.shutdown.wait_for(|stopping| *stopping) => {
                    // The guard is dropped here, before any await.
                    drop(stopping);
                    None
                }
                received = tokio::time::timeout(idle, socket.recv()) => Some(received),
            };
            let Some(received) = received else {
                let _ = socket
                    .send(close(GOING_AWAY, "the service is shutting down"))
                    .await;
                break;
            };
            let message = match received {
                Err(_) => {
                    let reason = format!("no message for {} s", idle.as_secs_f64());
                    let _ = socket.send(close(NORMAL, &reason)).await;
                    break;
                }
                Ok(None) => break,
                Ok(Some(Err(error))) => {
                    let text = error.to_string();
                    let code = if text.contains("Space limit exceeded") {
                        TOO_BIG
                    } else {
                        PROTOCOL_ERROR
                    };
                    tracing::debug!(%error, session = %self.session, "stream read failed");
                    let _ = socket.send(close(code, &truncate(&text, 120))).await;
                    break;
                }
                Ok(Some(Ok(message))) => message,
            };
            let reply = match message {
                Message::Text(text) => {
                    let encoding = match self.query.text.unwrap_or_default() {
                        TextFormat::Snapshot => None,
                        TextFormat::Osi => Some(Encoding::Json),
                    };
                    self.answer(encoding, Bytes::from(text)).await
                }
                Message::Binary(bytes) => self.answer(Some(Encoding::Protobuf), bytes).await,
                // Pings are answered by the WebSocket layer.
                Message::Ping(_) | Message::Pong(_) => continue,
                Message::Close(_) => break,
            };
            let text = match reply {
                Ok(body) => body,
                Err(error) => problem_text(&error),
            };
            if socket.send(Message::text(text)).await.is_err() {
                break;
            }
        }
    }

    /// The reply to one message: the evaluation's JSON, or the error.
    async fn answer(
        &mut self,
        encoding: Option<Encoding>,
        body: Bytes,
    ) -> Result<String, ApiError> {
        let incoming = self.read(encoding, body)?;
        let Incoming {
            mut request,
            origins,
            original,
        } = incoming;
        let at = |pointer: &str| match &origins {
            Some(o) => o.pointer(pointer),
            None => pointer.to_owned(),
        };

        let Some(time) = request.time else {
            return Err(ApiError::field(
                at("/time"),
                "a stream's snapshots need their time",
            ));
        };
        if let Some(last) = self.driver_state.last_time
            && time < last
        {
            return Err(ApiError::field(
                at("/time"),
                format!("{time} is earlier than the stream's previous snapshot at {last}"),
            ));
        }
        if request.ego.steering_angle.is_none() {
            request.ego.steering_angle = self.driver_state.angle;
        }

        // The stream's profile stands in for a snapshot without a driver of its own.
        let own_driver = request.driver.is_some() || request.driver_id.is_some();
        if !own_driver {
            request.driver_id.clone_from(&self.query.driver_id);
        }
        let valid = if own_driver || self.driver.is_none() {
            prepare(&self.state, &request, origins.as_ref()).await?
        } else {
            let mut valid = request.validate().map_err(|errors| {
                ApiError::Validation(match &origins {
                    Some(o) => o.translate(errors),
                    None => errors,
                })
            })?;
            if let Some(driver) = self.driver {
                valid.snapshot.driver = driver;
            }
            valid
        };
        let step = self.driver_state.steps_at(time, valid.snapshot.sample_time);
        let held_angle = valid.snapshot.ego.steering_angle;
        let stored = serde_json::to_vec(&request).context("failed to serialize a snapshot")?;
        let to_assess = self
            .query
            .assess_every
            .is_some_and(|n| self.evaluated % n == 0)
            .then(|| ValidAssessment {
                valid: valid.clone(),
                horizon: self.query.horizon.unwrap_or(assess::DEFAULT_HORIZON),
                plant: self.query.plant.map_or(assess::DEFAULT_PLANT, Into::into),
            });
        let original = Received {
            media_type: original.0,
            bytes: &original.1,
        };
        let answered = evaluate_and_store(&self.state, valid, &stored, Some(original), |e| {
            if !step {
                e.steering_change = 0.0;
                e.steering_angle = held_angle;
            }
        })
        .await?;
        if step {
            self.driver_state.last_step = Some(time);
        }
        self.driver_state.last_time = Some(time);
        self.driver_state.angle = Some(answered.steering_angle);
        self.evaluated += 1;
        let mut body = answered.body;
        if let Some(valid) = to_assess {
            let assessed =
                assessments::assess_and_store(&self.state, valid, &stored, Pool::Simulation)
                    .await?;
            // `{...evaluation}` becomes `{...evaluation,"assessment":{...}}`.
            if body.last() == Some(&b'}') {
                body.pop();
                body.extend_from_slice(b",\"assessment\":");
                body.extend_from_slice(&assessed.body);
                body.push(b'}');
            }
        }
        String::from_utf8(body)
            .context("a response is not UTF-8")
            .map_err(ApiError::Internal)
    }

    /// Decode a message and apply the stream's session, sample time, store flag.
    fn read(&self, encoding: Option<Encoding>, body: Bytes) -> Result<Incoming, ApiError> {
        let store = self.query.store.unwrap_or(true);
        match encoding {
            Some(encoding) => {
                let query = OsiQuery {
                    session: Some(self.session.clone()),
                    driver_id: None,
                    store: Some(store),
                    sample_time: self.query.sample_time,
                };
                let mapped = osi::read(encoding, body, &query)?;
                Ok(Incoming {
                    request: mapped.request,
                    origins: Some(mapped.origins),
                    original: (encoding.media_type(), mapped.original),
                })
            }
            None => {
                let mut request: EvaluateRequest = extract::parse(&body)?;
                match &request.session {
                    Some(session) if *session != self.session => {
                        return Err(ApiError::field(
                            "/session",
                            format!("this stream is session {:?}", self.session),
                        ));
                    }
                    _ => request.session = Some(self.session.clone()),
                }
                if request.sample_time.is_none() {
                    request.sample_time =
                        Some(self.query.sample_time.unwrap_or(DEFAULT_SAMPLE_TIME));
                }
                request.store = Some(store && request.store.unwrap_or(true));
                Ok(Incoming {
                    request,
                    origins: None,
                    original: ("application/json", body),
                })
            }
        }
    }
}

/// A problem+json body as a reply text; internal errors are logged, as over HTTP.
fn problem_text(error: &ApiError) -> String {
    match error {
        ApiError::Internal(e) => {
            tracing::error!(error = format!("{e:#}"), "internal error on a stream")
        }
        ApiError::Unavailable(detail) => tracing::warn!(detail, "service unavailable on a stream"),
        _ => {}
    }
    // A struct of strings and numbers serializes.
    serde_json::to_string(&error.problem()).unwrap_or_default()
}

/// At most `max` bytes of `text`, cut at a character boundary (a close reason's limit is
/// 123 bytes).
fn truncate(text: &str, max: usize) -> String {
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_driver_steps_once_a_sample_time_has_passed() {
        let ts = 1.0 / 24.0;
        let mut state = DriverState::default();
        assert!(state.steps_at(5.0, ts), "the first message is a step");
        state.last_step = Some(5.0);
        assert!(!state.steps_at(5.0 + 0.04, ts));
        assert!(state.steps_at(5.0 + ts, ts));
        // 24 Hz times accumulated in floating point fall a few ulps short of 1/24.
        let t = (0..5).fold(5.0, |t, _| t + ts);
        state.last_step = Some((0..4).fold(5.0, |t, _| t + ts));
        assert!(state.steps_at(t, ts));
        assert_eq!(truncate("ééé", 3), "é");
    }
}
