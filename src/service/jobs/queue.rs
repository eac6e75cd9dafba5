//! The queue behind the jobs API: one small trait, so the handlers and the workers do not
//! know which database holds it: [`super::sqlite_queue::SqliteJobQueue`] (one
//! process) or [`super::pg_queue::PgJobQueue`] (shared by many processes,
//! with leases).

use futures::future::BoxFuture;
use serde::{Deserialize, Serialize};
use uuid::Uuid;

use super::plan::RunWork;

/// State of a job, and of each of its runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Waiting for a worker.
    Queued,
    /// At least one run has been claimed (job), or a worker runs it (run).
    Running,
    /// Every run finished without error (job), or the run finished (run).
    Succeeded,
    /// At least one run failed (job), or the run failed (run).
    Failed,
    /// Cancelled before it finished.
    Cancelled,
}

impl Status {
    /// The name stored and shown.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Running => "running",
            Status::Succeeded => "succeeded",
            Status::Failed => "failed",
            Status::Cancelled => "cancelled",
        }
    }

    /// Parse a stored or queried name.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "queued" => Status::Queued,
            "running" => Status::Running,
            "succeeded" => Status::Succeeded,
            "failed" => Status::Failed,
            "cancelled" => Status::Cancelled,
            _ => return None,
        })
    }

    /// Whether nothing more will happen to it.
    pub fn is_final(self) -> bool {
        matches!(self, Status::Succeeded | Status::Failed | Status::Cancelled)
    }
}

/// A job to enqueue: its runs, already validated.
#[derive(Debug, Clone)]
pub struct NewJob {
    /// The public id.
    pub id: Uuid,
    /// The client's `Idempotency-Key`, if any.
    pub idempotency_key: Option<String>,
    /// SHA-256 of the canonical request body (to tell a replay from a reuse of the key).
    pub request_hash: [u8; 32],
    /// The runs, in index order.
    pub runs: Vec<RunWork>,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
}

/// A job as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// The public id.
    pub id: Uuid,
    /// Its state.
    pub status: Status,
    /// Number of runs.
    pub total: u64,
    /// Runs that succeeded.
    pub completed: u64,
    /// Runs that failed.
    pub failed: u64,
    /// Runs dropped by a cancel before they started.
    pub cancelled: u64,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
    /// When the first run was claimed.
    pub started_at_ms: Option<i64>,
    /// When its last run ended (for a cancelled job: when the runs in flight at the cancel
    /// ended).
    pub finished_at_ms: Option<i64>,
    /// The first run error, for a failed job.
    pub error: Option<String>,
    /// Position in the listing order (opaque to clients).
    pub cursor: i64,
}

/// The outcome of [`JobQueue::submit`].
#[derive(Debug, Clone, PartialEq)]
pub enum Submitted {
    /// A new job was queued.
    Created(JobRecord),
    /// The key was used before with the same body: that job.
    Existing(JobRecord),
    /// The key was used before with a different body.
    KeyReused,
    /// Queuing the job would put more than the bound of runs in the queue.
    Full {
        /// Runs queued now.
        queued: u64,
        /// The bound.
        bound: u64,
    },
}

/// A run claimed by a worker; `attempt` is its lease token.
#[derive(Debug, Clone)]
pub struct ClaimedRun {
    /// The job's public id.
    pub job_id: Uuid,
    /// Internal key of the job.
    pub job_key: i64,
    /// Index of the run in its job.
    pub index: u32,
    /// Lease token: the claim is void once another claim bumped it.
    pub attempt: i64,
    /// What to run.
    pub work: RunWork,
}

/// What a finished run stores.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The summary, JSON text.
    pub summary: String,
    /// The trace, gzip'd CSV ([`super::runner::encode_trace`]).
    pub trace_gz: Vec<u8>,
    /// Rows of the trace.
    pub trace_rows: u64,
}

/// One run as listed.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// Index in its job.
    pub index: u32,
    /// Its state.
    pub status: Status,
    /// What it runs.
    pub work: RunWork,
    /// Its summary (JSON text) once succeeded.
    pub summary: Option<String>,
    /// Its error once failed.
    pub error: Option<String>,
}

/// A stored trace.
#[derive(Debug, Clone)]
pub struct StoredTrace {
    /// The gzip'd CSV.
    pub trace_gz: Vec<u8>,
    /// The run's summary, JSON text.
    pub summary: String,
    /// Rows.
    pub rows: u64,
}

/// Failure of the queue's backend.
#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    /// The database failed.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// Stored data could not be decoded.
    #[error("corrupt stored job data: {0}")]
    Corrupt(String),
}

/// A boxed future of a queue operation.
pub type QueueFuture<'a, T> = BoxFuture<'a, Result<T, QueueError>>;

/// The job queue and result store. Every method is one transaction, so a crash between
/// two calls leaves a consistent state; [`JobQueue::requeue_running`] recovers the runs
/// that were in flight.
pub trait JobQueue: Send + Sync + std::fmt::Debug + 'static {
    /// Enqueue `job` unless its idempotency key says otherwise or the queue is full
    /// (`bound` queued runs at most).
    fn submit(&self, job: NewJob, bound: u64) -> QueueFuture<'_, Submitted>;
    /// Claim the oldest queued run of the oldest job; marks the job running.
    fn claim_next(&self) -> QueueFuture<'_, Option<ClaimedRun>>;
    /// Store the run's output and mark it succeeded, atomically; `false` when the claim is
    /// void (requeued, cancelled while queued, job deleted) and nothing was stored.
    fn complete_run<'a>(
        &'a self,
        claim: &'a ClaimedRun,
        output: RunOutput,
    ) -> QueueFuture<'a, bool>;
    /// [`JobQueue::complete_run`], then [`JobQueue::claim_next`] for the worker's next run:
    /// whether the completion's claim held, and the next claim. A queue may do both in one
    /// round trip (PostgreSQL does); this default makes two calls, and a failed claim after
    /// a stored completion is logged and answered as no claim (the worker's next
    /// [`JobQueue::claim_next`] tries again with its back-off).
    fn complete_and_claim<'a>(
        &'a self,
        claim: &'a ClaimedRun,
        output: RunOutput,
    ) -> QueueFuture<'a, (bool, Option<ClaimedRun>)> {
        Box::pin(async move {
            let stored = self.complete_run(claim, output).await?;
            let next = match self.claim_next().await {
                Ok(next) => next,
                Err(error) => {
                    tracing::warn!(%error, "claiming the next run after a completion failed");
                    None
                }
            };
            Ok((stored, next))
        })
    }
    /// Mark the run failed with `error`; `false` when the claim is void.
    fn fail_run<'a>(&'a self, claim: &'a ClaimedRun, error: &'a str) -> QueueFuture<'a, bool>;
    /// Cancel the job's queued runs. Runs in flight finish and are kept. The job becomes
    /// `cancelled` when at least one run was dropped; a job whose runs have all started is
    /// left as it is and ends as its runs say.
    /// `None` when there is no such job.
    fn cancel(&self, id: Uuid) -> QueueFuture<'_, Option<JobRecord>>;
    /// Delete the job and everything stored for it; `false` when there is no such job.
    fn delete(&self, id: Uuid) -> QueueFuture<'_, bool>;
    /// Put every `running` run back to `queued` (at start, after a crash); returns how many.
    fn requeue_running(&self) -> QueueFuture<'_, u64>;
    /// Runs queued now.
    fn queued_runs(&self) -> QueueFuture<'_, u64>;
    /// The job `id`.
    fn get(&self, id: Uuid) -> QueueFuture<'_, Option<JobRecord>>;
    /// Up to `limit` jobs after `after` (newest first), optionally of one status.
    fn list(
        &self,
        status: Option<Status>,
        after: Option<i64>,
        limit: u32,
    ) -> QueueFuture<'_, Vec<JobRecord>>;
    /// Up to `limit` runs of job `id` with index > `after`; `None` when there is no such job.
    fn runs(
        &self,
        id: Uuid,
        after: Option<u32>,
        limit: u32,
    ) -> QueueFuture<'_, Option<Vec<RunRecord>>>;
    /// The stored trace of run `index` of job `id`, if it succeeded.
    fn trace(&self, id: Uuid, index: u32) -> QueueFuture<'_, Option<StoredTrace>>;
    /// The state of run `index` of job `id`, if it exists.
    fn run_status(&self, id: Uuid, index: u32) -> QueueFuture<'_, Option<Status>>;
    /// Delete jobs that finished before `before_ms`; returns how many.
    fn prune_finished(&self, before_ms: i64) -> QueueFuture<'_, u64>;
    /// How often a worker renews the lease of a run it holds ([`JobQueue::heartbeat`]);
    /// `None` for a queue without leases (SQLite: one process, runs requeued at start).
    fn heartbeat_interval(&self) -> Option<std::time::Duration> {
        None
    }
    /// Renew the lease of `claim`. `false` when the worker should drop the run: the claim is
    /// void (its lease expired and another worker took it, or the job was deleted), or its
    /// job was cancelled, in which case the run is marked cancelled.
    fn heartbeat<'a>(&'a self, _claim: &'a ClaimedRun) -> QueueFuture<'a, bool> {
        Box::pin(async { Ok(true) })
    }
}
