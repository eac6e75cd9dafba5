//! The HTTP service: configuration, state, errors, routes, the store and the OpenAPI
//! document. Async and I/O live here; the model stays pure in [`crate::model`].

pub mod assess_dto;
pub mod config;
pub mod dto;
pub mod error;
pub mod examples;
pub mod extract;
pub mod jobs;
pub mod openapi;
pub mod osi;
pub mod paging;
pub mod probe;
pub mod routes;
pub mod state;
pub mod store;

use anyhow::Context;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::trace::TraceLayer;
use utoipa_swagger_ui::SwaggerUi;

pub use config::Config;
pub use state::AppState;

/// The whole application: API routes, `/openapi.json`, the docs UI at `/docs`, problem+json
/// fallbacks for unknown paths and methods, the body limit, tracing and panic capture.
pub fn router(state: AppState) -> Router {
    let (api, mut document) = openapi::api_router().split_for_parts();
    examples::add_examples(&mut document);
    api.merge(SwaggerUi::new(openapi::DOCS_PATH).url(openapi::OPENAPI_PATH, document))
        .fallback(routes::not_found)
        .method_not_allowed_fallback(routes::method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.max_body_bytes))
        .layer(TraceLayer::new_for_http())
        .layer(CatchPanicLayer::custom(error::PanicProblem))
        .with_state(state)
}

/// Bind `config.addr`, then open the database and run the service until Ctrl-C or SIGTERM; in-flight requests finish (and their
/// evaluations commit) before it returns.
pub async fn serve(config: Config) -> anyhow::Result<()> {
    let addr = config.addr;
    // The address first: a port in use fails before the database is created or migrated.
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("failed to listen on {addr}"))?;
    let state = AppState::start(config).await?;
    state.jobs.start_workers(state.config.workers).await?;
    tracing::info!(
        addr = %listener.local_addr().unwrap_or(addr),
        database = %state.config.database,
        "tdsteer listening"
    );
    let streams = state.shutdown.clone();
    let stopping = streams.clone();
    axum::serve(listener, router(state))
        .with_graceful_shutdown(async move {
            shutdown_signal().await;
            // Upgraded connections are not the server's to drain: the streams send their
            // close frames themselves.
            stopping.trigger();
        })
        .await
        .context("the server failed")?;
    if !streams.drained(STREAM_DRAIN).await {
        tracing::warn!("some streams did not close within {STREAM_DRAIN:?}");
    }
    Ok(())
}

/// How long `serve` waits, after the last request, for the WebSocket streams to finish the
/// message in hand and send their close frames.
const STREAM_DRAIN: std::time::Duration = std::time::Duration::from_secs(5);

async fn shutdown_signal() {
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
