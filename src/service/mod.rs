//! The HTTP service: configuration, state, errors, routes, the store and the OpenAPI
//! document. Async and I/O live here; the model stays pure in [`crate::model`].

pub mod assess_dto;
pub mod auth;
pub mod clock;
pub mod config;
pub mod contract;
pub mod dto;
pub mod error;
pub mod examples;
pub mod extract;
pub mod jobs;
pub mod metrics;
pub mod openapi;
pub mod osi;
pub mod paging;
pub mod probe;
pub mod routes;
pub mod server;
pub mod spec_schema;
pub mod state;
pub mod store;
pub mod worker;

use std::time::Duration;

use anyhow::Context;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use tower_http::catch_panic::CatchPanicLayer;
use utoipa_swagger_ui::SwaggerUi;

pub use config::Config;
pub use state::AppState;

/// The whole application: API routes, `/openapi.json`, the docs UI at `/docs`, problem+json
/// fallbacks for unknown paths and methods, the body limit, tracing and panic capture.
pub fn router(state: AppState) -> Router {
    let (api, mut document) = openapi::api_router().split_for_parts();
    examples::add_examples(&mut document);
    contract::add_contract(&mut document);
    api.merge(SwaggerUi::new(openapi::DOCS_PATH).url(openapi::OPENAPI_PATH, document))
        .fallback(routes::not_found)
        .method_not_allowed_fallback(routes::method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.max_body_bytes))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::guard,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            metrics::observe,
        ))
        .layer(CatchPanicLayer::custom(error::PanicProblem))
        .with_state(state)
}

/// Bind `config.addr`, then open the database and run the service until Ctrl-C or SIGTERM; in-flight requests finish (and their
/// evaluations commit) before it returns.
pub async fn serve(config: Config) -> anyhow::Result<()> {
    let addr = config.addr;
    let access = auth::Access::from_config(&config)?;
    if !access.requires_keys() && !auth::is_loopback(addr) && !config.insecure_no_auth {
        anyhow::bail!(
            "refusing to serve {addr} without API keys: anyone who reaches it could read and \
             delete everything. Give keys (--api-keys-file, TDSTEER_API_KEYS; `tdsteer keys \
             new` makes one), listen on loopback, or pass --insecure-no-auth"
        );
    }
    if !access.requires_keys() && !auth::is_loopback(addr) {
        tracing::warn!(%addr, "serving without API keys (--insecure-no-auth)");
    }
    // The address first: a port in use fails before the database is created or migrated.
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("failed to listen on {addr}"))?;
    let state = AppState::start(config).await?;
    state.jobs.start_workers(state.config.workers).await?;
    tracing::info!(
        addr = %listener.local_addr().unwrap_or(addr),
        database = %store::postgres::redact(&state.config.database),
        workers = state.config.workers,
        "tdsteer listening"
    );
    let limits = server::Limits::from_config(&state.config);
    tracing::info!(
        max_connections = limits.max_connections,
        header_read_timeout = ?limits.header_read_timeout,
        shutdown_timeout = ?limits.shutdown_timeout,
        "connection limits"
    );
    let streams = state.shutdown.clone();
    let stopping = streams.clone();
    let store = state.store.clone();
    let stats = state.server.clone();
    let signalled = std::sync::Arc::new(std::sync::OnceLock::new());
    let signal_time = signalled.clone();
    let finished = server::serve(listener, router(state), limits, stats, async move {
        shutdown_signal().await;
        let _ = signal_time.set(std::time::Instant::now());
        // Upgraded connections are not the server's to drain: the streams send their
        // close frames themselves.
        stopping.trigger();
    })
    .await;
    // The streams' close frames within what is left of the shutdown bound.
    let spent = signalled
        .get()
        .map_or(Duration::ZERO, std::time::Instant::elapsed);
    let left = limits
        .shutdown_timeout
        .saturating_sub(spent)
        .min(STREAM_DRAIN);
    if finished && !streams.drained(left).await {
        tracing::warn!("some streams did not close within {STREAM_DRAIN:?}");
    }
    // Every request is answered and every stream closed: no row is queued but a stream's
    // last. The database's connections close here, not on sqlx's threads as the process
    // exits, so SQLite's last close checkpoints and removes the WAL.
    if !store.close(STORE_CLOSE).await {
        tracing::warn!("the database did not close within {STORE_CLOSE:?}; its WAL stays");
    }
    Ok(())
}

/// How long `serve` waits, after the last request, for the WebSocket streams to finish the
/// message in hand and send their close frames.
const STREAM_DRAIN: Duration = Duration::from_secs(5);

/// How long `serve` waits, after the streams, for the database's connections to close.
const STORE_CLOSE: Duration = Duration::from_secs(5);

pub(crate) async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(error) = tokio::signal::ctrl_c().await {
            tracing::warn!(%error, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(error) => {
                tracing::warn!(%error, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
    tracing::info!("shutting down");
}
