//! The HTTP/1.1 server: its own accept loop over hyper's connection builder, so that every
//! connection has bounds whatever the client does.
//!
//! - **Header read** (`--header-read-timeout`, default 10 s): hyper's timer, started each time
//!   a connection waits for a request head, new or kept alive; a client that has not sent a
//!   whole head by then (slowloris, or an idle keep-alive connection) is disconnected. It is
//!   therefore also the keep-alive idle timeout.
//! - **Body read** (`--body-read-timeout`, default 10 s): the longest wait for the next piece
//!   of a request body; a stalled upload gets 408 and the connection is closed.
//! - **Request** (`--request-timeout`, default 120 s): from the head until the response's
//!   head; beyond it a body still arriving gets 408, a handler still working 503 with
//!   `Retry-After`. A streamed response body (job events) and a WebSocket are not bounded
//!   by it (their own idle timeouts apply).
//! - **Connections** (`--max-connections`, default the descriptor limit less 128, at least
//!   32): at the cap, the connection idle the longest (no request in progress) is closed to
//!   make room; when none is idle, new connections wait in the listen backlog.
//! - **Shutdown** (`--shutdown-timeout`, default 30 s): no new connections, idle ones closed
//!   at once, in-flight requests finish; after the bound whatever is left is dropped.

use std::collections::HashMap;
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderValue, Request, header};
use axum::response::IntoResponse;
use bytes::Bytes;
use hyper::body::{Body as HttpBody, Frame, Incoming, SizeHint};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::TcpListener;
use tokio::sync::{Notify, Semaphore, watch};
use tower::ServiceExt;

use super::error::ApiError;

/// The server's bounds (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Longest wait for a whole request head (also the keep-alive idle timeout).
    pub header_read_timeout: Duration,
    /// Longest wait for the next piece of a request body.
    pub body_read_timeout: Duration,
    /// Longest time from a request's head to its response's head.
    pub request_timeout: Duration,
    /// Most connections open at once.
    pub max_connections: usize,
    /// Longest graceful shutdown.
    pub shutdown_timeout: Duration,
}

impl Limits {
    /// The limits of a configuration (`max_connections` 0: from the descriptor limit).
    pub fn from_config(config: &super::Config) -> Self {
        Self {
            header_read_timeout: config.header_read_timeout,
            body_read_timeout: config.body_read_timeout,
            request_timeout: config.request_timeout,
            max_connections: if config.max_connections == 0 {
                default_max_connections()
            } else {
                config.max_connections
            },
            shutdown_timeout: config.shutdown_timeout,
        }
    }
}

/// The open-descriptor soft limit less 128 (the database, the jobs, the logs), at least 32.
pub fn default_max_connections() -> usize {
    descriptor_limit()
        .map_or(1024, |n| n.saturating_sub(128))
        .max(32)
}

/// The soft `RLIMIT_NOFILE`, where there is one.
pub fn descriptor_limit() -> Option<usize> {
    #[cfg(unix)]
    {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes the struct it is given and nothing else.
        let rc = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) };
        if rc == 0 {
            return Some(usize::try_from(limit.rlim_cur).unwrap_or(usize::MAX));
        }
    }
    None
}

/// Counters the server keeps (read by `/metrics`).
#[derive(Debug, Default)]
pub struct ServerStats {
    /// Connections open now.
    pub open: AtomicU64,
    /// Connections accepted since the start.
    pub accepted: AtomicU64,
    /// Idle connections closed to make room under the cap.
    pub evicted: AtomicU64,
    /// Requests answered 408 because their body stalled or was too slow.
    pub body_timeouts: AtomicU64,
    /// Requests answered 503 because the handler overran the request timeout.
    pub request_timeouts: AtomicU64,
}

/// The connections that have no request in progress, by when they became idle.
#[derive(Debug, Default)]
struct IdleSet {
    next_id: AtomicU64,
    idle: Mutex<HashMap<u64, (Instant, Arc<Notify>)>>,
}

impl IdleSet {
    fn set(&self, id: u64, idle: Option<&Arc<Notify>>) {
        let Ok(mut map) = self.idle.lock() else {
            return;
        };
        match idle {
            Some(notify) => {
                map.insert(id, (Instant::now(), notify.clone()));
            }
            None => {
                map.remove(&id);
            }
        }
    }

    /// Tell the connection idle the longest to close; whether there was one.
    fn evict_oldest(&self) -> bool {
        let Ok(mut map) = self.idle.lock() else {
            return false;
        };
        let oldest = map
            .iter()
            .min_by_key(|(_, (since, _))| *since)
            .map(|(id, _)| *id);
        match oldest.and_then(|id| map.remove(&id)) {
            Some((_, notify)) => {
                notify.notify_one();
                true
            }
            None => false,
        }
    }
}

/// One connection's count of requests in progress, which keeps its entry in the idle set.
#[derive(Debug)]
struct Activity {
    id: u64,
    in_flight: AtomicU64,
    notify: Arc<Notify>,
    idle: Arc<IdleSet>,
}

impl Activity {
    fn begin(self: &Arc<Self>) -> InFlight {
        if self.in_flight.fetch_add(1, Ordering::AcqRel) == 0 {
            self.idle.set(self.id, None);
        }
        InFlight(self.clone())
    }

    fn is_idle(&self) -> bool {
        self.in_flight.load(Ordering::Acquire) == 0
    }
}

/// A request in progress: until its response body has been sent (or dropped).
#[derive(Debug)]
struct InFlight(Arc<Activity>);

impl Drop for InFlight {
    fn drop(&mut self) {
        let a = &self.0;
        if a.in_flight.fetch_sub(1, Ordering::AcqRel) == 1 {
            a.idle.set(a.id, Some(&a.notify));
        }
    }
}

/// Why a request body stopped.
#[derive(Debug, thiserror::Error)]
pub enum BodyTimeout {
    /// No piece of the body arrived for this long.
    #[error("no part of the request body arrived for {0:?} (--body-read-timeout)")]
    Stalled(Duration),
    /// The request's whole time ran out while its body was still arriving.
    #[error("the request body was still arriving after {0:?} (--request-timeout)")]
    TooSlow(Duration),
}

/// A request body with the stall and total bounds.
struct TimedBody {
    inner: Incoming,
    stall: Duration,
    total: Duration,
    stall_timer: Pin<Box<tokio::time::Sleep>>,
    total_timer: Pin<Box<tokio::time::Sleep>>,
    watch: Arc<Mutex<BodyWatch>>,
}

/// What the server learns of a request's body while the handler reads it.
#[derive(Debug, Default)]
struct BodyWatch {
    /// Set when the body timed out: the response becomes a 408 whatever the handler made
    /// of the failed read.
    timed_out: Option<BodyTimeout>,
    /// The whole body has arrived (or there is none).
    complete: bool,
}

impl TimedBody {
    fn new(inner: Incoming, limits: &Limits, watch: Arc<Mutex<BodyWatch>>) -> Self {
        if inner.is_end_stream()
            && let Ok(mut w) = watch.lock()
        {
            w.complete = true;
        }
        Self {
            inner,
            stall: limits.body_read_timeout,
            total: limits.request_timeout,
            stall_timer: Box::pin(tokio::time::sleep(limits.body_read_timeout)),
            total_timer: Box::pin(tokio::time::sleep(limits.request_timeout)),
            watch,
        }
    }
}

impl HttpBody for TimedBody {
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        let this = &mut *self;
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(frame) => {
                let deadline = tokio::time::Instant::now() + this.stall;
                this.stall_timer.as_mut().reset(deadline);
                if (frame.is_none() || this.inner.is_end_stream())
                    && let Ok(mut w) = this.watch.lock()
                {
                    w.complete = true;
                }
                Poll::Ready(frame.map(|f| f.map_err(Into::into)))
            }
            Poll::Pending => {
                let timeout = if this.total_timer.as_mut().poll(cx).is_ready() {
                    Some(BodyTimeout::TooSlow(this.total))
                } else if this.stall_timer.as_mut().poll(cx).is_ready() {
                    Some(BodyTimeout::Stalled(this.stall))
                } else {
                    None
                };
                match timeout {
                    Some(t) => {
                        let message = t.to_string();
                        if let Ok(mut w) = this.watch.lock() {
                            w.timed_out = Some(t);
                        }
                        Poll::Ready(Some(Err(message.into())))
                    }
                    None => Poll::Pending,
                }
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// A response body that holds its request's [`InFlight`] until sent.
struct TrackedBody {
    inner: Body,
    _in_flight: InFlight,
}

impl HttpBody for TrackedBody {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// Serve `app` on `listener` until `shutdown` resolves, then shut down gracefully within
/// `limits.shutdown_timeout`. Returns whether every connection finished within the bound.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    stats: Arc<ServerStats>,
    shutdown: impl Future<Output = ()> + Send,
) -> bool {
    let permits = Arc::new(Semaphore::new(limits.max_connections));
    let idle = Arc::new(IdleSet::default());
    // Every connection task holds a receiver; `closed()` resolves once all have ended.
    let (stop, _) = watch::channel(false);
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout)
        .keep_alive(true);
    tokio::pin!(shutdown);
    loop {
        // A free slot first, closing the longest-idle connection when there is none.
        let permit = match permits.clone().try_acquire_owned() {
            Ok(permit) => permit,
            Err(_) => {
                if idle.evict_oldest() {
                    stats.evicted.fetch_add(1, Ordering::Relaxed);
                }
                tokio::select! {
                    permit = permits.clone().acquire_owned() => match permit {
                        Ok(permit) => permit,
                        Err(_) => break,
                    },
                    () = &mut shutdown => break,
                }
            }
        };
        let accepted = tokio::select! {
            accepted = listener.accept() => accepted,
            () = &mut shutdown => break,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(error) => {
                // Out of descriptors or a connection reset before it was accepted: keep
                // serving the connections there are.
                tracing::warn!(%error, "accept failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        stats.accepted.fetch_add(1, Ordering::Relaxed);
        stats.open.fetch_add(1, Ordering::Relaxed);
        let activity = Arc::new(Activity {
            id: idle.next_id.fetch_add(1, Ordering::Relaxed),
            in_flight: AtomicU64::new(0),
            notify: Arc::new(Notify::new()),
            idle: idle.clone(),
        });
        idle.set(activity.id, Some(&activity.notify));
        let connection = Connection {
            app: app.clone(),
            limits,
            stats: stats.clone(),
            activity,
        };
        let stopping = stop.subscribe();
        let builder = builder.clone();
        tokio::spawn(async move {
            connection.run(&builder, stream, stopping).await;
            drop(permit);
        });
    }
    drop(listener);
    stop.send_replace(true);
    let finished = tokio::time::timeout(limits.shutdown_timeout, stop.closed())
        .await
        .is_ok();
    if !finished {
        tracing::warn!(
            open = stats.open.load(Ordering::Relaxed),
            "connections still open after the shutdown timeout of {:?}: dropped",
            limits.shutdown_timeout
        );
    }
    finished
}

struct Connection {
    app: Router,
    limits: Limits,
    stats: Arc<ServerStats>,
    activity: Arc<Activity>,
}

impl Connection {
    async fn run(
        self,
        builder: &hyper::server::conn::http1::Builder,
        stream: tokio::net::TcpStream,
        mut stopping: watch::Receiver<bool>,
    ) {
        let Self {
            app,
            limits,
            stats,
            activity,
        } = self;
        let service = {
            let activity = activity.clone();
            let stats = stats.clone();
            hyper::service::service_fn(move |request: Request<Incoming>| {
                let app = app.clone();
                let in_flight = activity.begin();
                let stats = stats.clone();
                async move {
                    let watch = Arc::new(Mutex::new(BodyWatch::default()));
                    let request =
                        request.map(|b| Body::new(TimedBody::new(b, &limits, watch.clone())));
                    let mut response =
                        match tokio::time::timeout(limits.request_timeout, app.oneshot(request))
                            .await
                        {
                            Ok(Ok(response)) => response,
                            Ok(Err(never)) => match never {},
                            Err(_) => {
                                let arriving = watch.lock().is_ok_and(|w| !w.complete);
                                if arriving {
                                    // The body's own deadline is the same instant: a body
                                    // still arriving is the client's slowness, a 408.
                                    if let Ok(mut w) = watch.lock() {
                                        w.timed_out.get_or_insert(BodyTimeout::TooSlow(
                                            limits.request_timeout,
                                        ));
                                    }
                                } else {
                                    stats.request_timeouts.fetch_add(1, Ordering::Relaxed);
                                }
                                overran(limits.request_timeout)
                            }
                        };
                    let timeout = watch.lock().ok().and_then(|mut w| w.timed_out.take());
                    if let Some(timeout) = timeout {
                        stats.body_timeouts.fetch_add(1, Ordering::Relaxed);
                        response = body_timeout_response(&timeout);
                    }
                    Ok::<_, Infallible>(response.map(|inner| TrackedBody {
                        inner,
                        _in_flight: in_flight,
                    }))
                }
            })
        };
        let connection = builder
            .serve_connection(TokioIo::new(stream), service)
            .with_upgrades();
        tokio::pin!(connection);
        let notify = activity.notify.clone();
        let mut draining = false;
        loop {
            tokio::select! {
                result = connection.as_mut() => {
                    if let Err(error) = result {
                        tracing::debug!(%error, "connection ended with an error");
                    }
                    break;
                }
                changed = stopping.changed(), if !draining => {
                    draining = true;
                    let _ = changed;
                    connection.as_mut().graceful_shutdown();
                    if activity.is_idle() {
                        break;
                    }
                }
                () = notify.notified() => {
                    // Evicted to make room: closed at once if still idle.
                    if activity.is_idle() {
                        break;
                    }
                }
            }
        }
        activity.idle.set(activity.id, None);
        stats.open.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The answer to a handler that overran the request timeout: 503 with `Retry-After`.
fn overran(timeout: Duration) -> axum::response::Response {
    let mut response = super::error::problem_response(&super::metrics::overload_problem(format!(
        "the request took longer than the request timeout of {:?} (--request-timeout)",
        timeout
    )));
    let headers = response.headers_mut();
    headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
    headers.insert(
        header::RETRY_AFTER,
        HeaderValue::from(super::error::RETRY_AFTER_UNAVAILABLE_SECONDS),
    );
    response
}

/// The answer to a request whose body timed out: 408, and the connection closed.
fn body_timeout_response(timeout: &BodyTimeout) -> axum::response::Response {
    let mut response = ApiError::RequestTimeout(timeout.to_string()).into_response();
    response
        .headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    response
}
