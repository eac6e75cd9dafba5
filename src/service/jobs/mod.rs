//! Scenario batch jobs: the queue ([`queue::JobQueue`]), the plan of a submission
//! ([`plan`]), the execution of a run ([`runner`]) and the worker pool ([`worker`]).
//!
//! The queue and every result live in the database; the workers run simulations on the
//! blocking pool. On start, runs a crash left `running` are queued again, and a run's
//! result is committed with its completion, so each run is stored exactly once.

pub mod pg_queue;
pub mod plan;
pub mod queue;
mod rows;
pub mod runner;
pub mod sqlite_queue;
pub mod worker;

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use futures::future::BoxFuture;
use tokio::sync::Notify;

use crate::model::types::DriverParameters;
use crate::service::clock::now_ms;
pub use crate::service::config::{DEFAULT_MAX_QUEUED_RUNS, JobsConfig};
use crate::service::store::Store;
use sqlite_queue::SqliteJobQueue;

pub use plan::{Limits, Plan, RunWork, SubmitJobRequest};
pub use queue::{JobQueue, JobRecord, QueueError, Status, Submitted};

/// Where driver profiles named in specs (`"driver": {"profile": id}`) come from. The
/// parameters are copied into the job at submission.
pub trait DriverProfiles: Send + Sync + std::fmt::Debug + 'static {
    /// The parameters of each of `ids` that exists.
    fn lookup<'a>(
        &'a self,
        ids: &'a [String],
    ) -> BoxFuture<'a, anyhow::Result<HashMap<String, DriverParameters>>>;
}

/// No stored profiles: every named profile is unknown (422 at `/driver/profile`).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProfiles;

impl DriverProfiles for NoProfiles {
    fn lookup<'a>(
        &'a self,
        _ids: &'a [String],
    ) -> BoxFuture<'a, anyhow::Result<HashMap<String, DriverParameters>>> {
        Box::pin(async { Ok(HashMap::new()) })
    }
}

/// The driver profiles of the service's store (`/v1/drivers`): a job copies their current
/// parameters at submission, so deleting a profile later leaves the job's copy intact.
#[derive(Debug, Clone)]
pub struct StoredProfiles(pub crate::service::store::Pool);

impl DriverProfiles for StoredProfiles {
    fn lookup<'a>(
        &'a self,
        ids: &'a [String],
    ) -> BoxFuture<'a, anyhow::Result<HashMap<String, DriverParameters>>> {
        Box::pin(async move {
            Ok(crate::service::store::drivers::lookup_parameters(&self.0, ids).await?)
        })
    }
}

/// The jobs engine's handle in the application state; cheap to clone.
#[derive(Debug, Clone)]
pub struct Jobs {
    /// The queue and result store.
    pub queue: Arc<dyn JobQueue>,
    /// Driver profile lookup for submissions.
    pub profiles: Arc<dyn DriverProfiles>,
    /// Wakes idle workers when work is queued.
    pub wake: Arc<Notify>,
    /// The configuration.
    pub config: JobsConfig,
    /// Submission limits.
    pub limits: Limits,
}

impl Jobs {
    /// The engine over the service's SQLite store (no workers yet: [`Jobs::start_workers`]);
    /// driver profiles named in specs are looked up in the same store.
    pub fn sqlite(store: &Store, config: JobsConfig) -> Self {
        Self {
            queue: Arc::new(SqliteJobQueue::new(store.pool().clone())),
            profiles: Arc::new(StoredProfiles(crate::service::store::Pool::Sqlite(
                store.pool().clone(),
            ))),
            wake: Arc::new(Notify::new()),
            config,
            limits: Limits::default(),
        }
    }

    /// The engine over a PostgreSQL queue shared with other processes (leases and heartbeats
    /// from `config`); driver profiles named in specs are looked up in `profiles` (the
    /// service's database, SQLite or this PostgreSQL).
    pub fn postgres(
        pool: sqlx::PgPool,
        profiles: Option<crate::service::store::Pool>,
        config: JobsConfig,
    ) -> Self {
        let profiles: Arc<dyn DriverProfiles> = match profiles {
            Some(pool) => Arc::new(StoredProfiles(pool)),
            None => Arc::new(NoProfiles),
        };
        Self {
            queue: Arc::new(pg_queue::PgJobQueue::new(
                pool,
                config.lease,
                config.heartbeat,
            )),
            profiles,
            wake: Arc::new(Notify::new()),
            config,
            limits: Limits::default(),
        }
    }

    /// Requeue what a previous process left running, then start `workers` workers and,
    /// when configured, the retention task. Call once per process.
    pub async fn start_workers(&self, workers: usize) -> anyhow::Result<()> {
        let requeued = self.queue.requeue_running().await?;
        if requeued > 0 {
            tracing::warn!(
                requeued,
                "runs left running by a previous process were requeued"
            );
        }
        worker::spawn_workers(self.queue.clone(), self.wake.clone(), workers);
        tracing::info!(workers, "job workers started");
        if let Some(age) = self.config.retain_jobs {
            tokio::spawn(retention(self.queue.clone(), age));
        }
        Ok(())
    }
}

/// Delete jobs finished longer than `age` ago, every minute (or every `age` if shorter).
async fn retention(queue: Arc<dyn JobQueue>, age: Duration) {
    let period = age
        .min(Duration::from_secs(60))
        .max(Duration::from_millis(50));
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticker.tick().await;
        let cutoff = now_ms().saturating_sub(i64::try_from(age.as_millis()).unwrap_or(i64::MAX));
        match queue.prune_finished(cutoff).await {
            Ok(0) => {}
            Ok(n) => tracing::info!(deleted = n, "retention deleted finished jobs"),
            Err(error) => tracing::warn!(%error, "job retention failed; retrying"),
        }
    }
}
