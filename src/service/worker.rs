//! `tdsteer worker`: a process without HTTP that runs the runs of a shared PostgreSQL job
//! queue (see [`crate::service::jobs::pg_queue`] for the claim, the lease and the heartbeat).
//! Start as many as the machines have cores; kill any of them at any time: its runs are
//! claimed again when their leases expire.

use std::sync::Arc;

use tokio::sync::Notify;

use super::config::JobsConfig;
use super::jobs::pg_queue::PgJobQueue;
use super::jobs::worker::{set_simulation_threads, spawn_workers};
use super::store::postgres;

/// Configuration of `tdsteer worker`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerConfig {
    /// The shared job database, `postgres://user:password@host:port/db`.
    #[arg(long, env = "TDSTEER_JOBS_DATABASE_URL")]
    pub database: String,

    /// The PostgreSQL schema of tdsteer's tables.
    #[arg(long, env = "TDSTEER_DATABASE_SCHEMA", default_value = postgres::DEFAULT_SCHEMA)]
    pub database_schema: String,

    /// Runs executed at once, and threads of the simulation pool (a max-speed scan's speeds
    /// run in parallel on them); default: one per core.
    #[arg(long, env = "TDSTEER_WORKER_THREADS")]
    pub threads: Option<usize>,

    /// Lease and heartbeat (the queue bound and retention are `serve`'s).
    #[command(flatten)]
    pub jobs: JobsConfig,
}

/// Run the worker until SIGTERM or Ctrl-C. Fails within seconds, with one line, when the
/// database cannot be reached or refuses the credentials.
pub async fn run(config: WorkerConfig) -> anyhow::Result<()> {
    if !postgres::is_postgres_url(&config.database) {
        anyhow::bail!(
            "tdsteer worker needs a PostgreSQL job database (postgres://…), not {}",
            postgres::redact(&config.database)
        );
    }
    if config.jobs.heartbeat >= config.jobs.lease {
        anyhow::bail!(
            "--heartbeat ({:?}) must be shorter than --lease ({:?})",
            config.jobs.heartbeat,
            config.jobs.lease
        );
    }
    let threads = config
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    set_simulation_threads(threads);
    let connections = u32::try_from(threads).unwrap_or(u32::MAX).saturating_add(2);
    let pool = postgres::connect(&config.database, &config.database_schema, connections).await?;
    let queue = PgJobQueue::new(pool, config.jobs.lease, config.jobs.heartbeat);
    spawn_workers(Arc::new(queue), Arc::new(Notify::new()), threads);
    tracing::info!(
        threads,
        database = %postgres::redact(&config.database),
        lease = ?config.jobs.lease,
        heartbeat = ?config.jobs.heartbeat,
        "tdsteer worker running"
    );
    super::shutdown_signal().await;
    // Runs in flight are not waited for: their leases expire and other workers take them.
    Ok(())
}
