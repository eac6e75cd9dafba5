//! The one application state, shared by every handler through axum's `State`.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::config::Config;
use super::store::pg_evaluations::PgStore;
use super::store::{self, Database, Store};

/// Connections to a shared PostgreSQL job database: one per worker thread at most, and the
/// handlers'.
const JOB_CONNECTIONS: u32 = 8;
/// Connections to PostgreSQL when it holds everything (`--database postgres://…`): the
/// evaluation writer's batches in flight, the reads, the job queue's.
const DATABASE_CONNECTIONS: u32 = 16;

/// Everything a handler needs; cheap to clone.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The configuration the service was started with.
    pub config: Arc<Config>,
    /// The database (SQLite or PostgreSQL).
    pub store: Database,
    /// The jobs engine (queue, workers, limits).
    pub jobs: crate::service::jobs::Jobs,
    /// Tells long-lived connections (WebSocket streams) that the service is stopping.
    pub shutdown: Shutdown,
    /// API keys and the allowed hosts and origins.
    pub access: Arc<super::auth::Access>,
    /// The server's connection and timeout counters.
    pub server: Arc<super::server::ServerStats>,
    /// Request counts, latencies, the writer's and the jobs' figures.
    pub metrics: Arc<super::metrics::Metrics>,
    /// Permits of the fits running at once (`--max-concurrent-fits`).
    pub fits: Arc<tokio::sync::Semaphore>,
    /// The fits' memory budget (`--fit-memory-budget`) in KiB permits, each running fit
    /// holding its estimate; `None` without a budget.
    pub fit_memory: Option<Arc<tokio::sync::Semaphore>>,
    /// Permits of the assessments admitted at once on the request path
    /// (`--max-pending-assessments`).
    pub assessments: Arc<tokio::sync::Semaphore>,
}

/// The shutdown signal of the long-lived connections: each WebSocket stream holds a
/// [`Shutdown::subscribe`]d receiver, closes with a close frame when [`Shutdown::trigger`]
/// fires, and drops the receiver as it ends, which [`Shutdown::drained`] waits for.
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<watch::Sender<bool>>);

impl Default for Shutdown {
    fn default() -> Self {
        Self(Arc::new(watch::channel(false).0))
    }
}

impl Shutdown {
    /// A receiver that sees the trigger (at once, if it already fired).
    pub fn subscribe(&self) -> watch::Receiver<bool> {
        self.0.subscribe()
    }

    /// Tell every stream to close.
    pub fn trigger(&self) {
        self.0.send_replace(true);
    }

    /// Wait until every subscribed stream has ended, at most `limit`; whether they all did.
    pub async fn drained(&self, limit: Duration) -> bool {
        tokio::time::timeout(limit, self.0.closed()).await.is_ok()
    }
}

/// The permits of a fit memory budget of `bytes`: KiB, at least one, at most what one
/// `acquire_many` can take.
pub fn fit_memory_permits(bytes: usize) -> usize {
    (bytes / 1024).clamp(1, u32::MAX as usize)
}

impl AppState {
    /// Open the store (migrations applied, writer started) and start the retention task if
    /// the configuration asks for one. Needs a Tokio runtime.
    pub async fn start(config: Config) -> anyhow::Result<Self> {
        // The keys first: a bad keys file fails before the database is opened.
        let access = Arc::new(super::auth::Access::from_config(&config)?);
        // PostgreSQL first: an unreachable one fails before anything is created.
        let main_pool = if store::postgres::is_postgres_url(&config.database) {
            Some(
                store::postgres::connect(
                    &config.database,
                    &config.database_schema,
                    DATABASE_CONNECTIONS,
                )
                .await?,
            )
        } else {
            None
        };
        // A separate job database, when given; with `--database postgres://…` and none, the
        // jobs share that database.
        let jobs_pool = match &config.jobs_database {
            Some(url) => {
                Some(store::postgres::connect(url, &config.database_schema, JOB_CONNECTIONS).await?)
            }
            None => main_pool.clone(),
        };
        let store: Database = match main_pool {
            Some(pool) => PgStore::start(pool).into(),
            None => Store::open_retaining(&config.database, config.retain_evaluations)
                .await?
                .into(),
        };
        if let Some(retention) = config.retain_evaluations {
            store.spawn_retention(retention, config.retention_interval);
        }
        let jobs = match (jobs_pool, store.sqlite()) {
            (Some(pool), _) => crate::service::jobs::Jobs::postgres(
                pool,
                Some(store.pool().clone()),
                config.jobs.clone(),
            ),
            (None, Some(sqlite)) => crate::service::jobs::Jobs::sqlite(sqlite, config.jobs.clone()),
            // A PostgreSQL `--database` is the job database when no other is given.
            (None, None) => anyhow::bail!("no database for the jobs"),
        };
        let fits = Arc::new(tokio::sync::Semaphore::new(
            config.max_concurrent_fits.max(1),
        ));
        let fit_memory = (config.fit_memory_budget > 0).then(|| {
            Arc::new(tokio::sync::Semaphore::new(fit_memory_permits(
                config.fit_memory_budget,
            )))
        });
        let assessments = Arc::new(tokio::sync::Semaphore::new(
            config.max_pending_assessments.max(1),
        ));
        Ok(Self {
            fits,
            fit_memory,
            assessments,
            config: Arc::new(config),
            store,
            jobs,
            shutdown: Shutdown::default(),
            access,
            server: Arc::default(),
            metrics: Arc::default(),
        })
    }
}
