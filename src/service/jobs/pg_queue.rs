//! The PostgreSQL backend of the job queue (migrations/postgres/0002_jobs.sql), shared by
//! any number of `serve` and `worker` processes.
//!
//! - A claim takes the oldest claimable run with `FOR UPDATE SKIP LOCKED`, so concurrent
//!   claimers never wait on each other and never take the same run. A run is claimable when
//!   it is queued, or running with an expired lease (its worker was killed or cut off).
//! - The claim bumps `attempt` (the lease token) and sets `lease_until`; the worker's
//!   heartbeat renews it. A completion matches the run only with the same `attempt`, while
//!   it is running and before its lease expired, so a late writer stores nothing; the
//!   primary key of `run_results` refuses a second result in any case.
//! - A completion writes the result, marks the run and counts it on its job in one
//!   transaction.
//! - A cancel drops the queued runs; the heartbeat of each run in flight sees the job
//!   cancelled, marks the run cancelled and tells its worker to drop it (within one
//!   heartbeat).

use std::time::Duration;

use sqlx::postgres::PgPool;
use sqlx::{Postgres, Row, Transaction};
use uuid::Uuid;

use super::queue::{
    ClaimedRun, JobQueue, JobRecord, NewJob, QueueError, QueueFuture, RunOutput, RunRecord, Status,
    StoredTrace, Submitted,
};
use super::rows::{claim_of, corrupt, job_columns, job_of, run_of, status_of, trace_of};
use crate::service::clock::now_ms;

/// Key of the advisory lock that serialises submissions (the queue bound is then exact
/// across processes).
const SUBMIT_LOCK: i64 = 7_242_032;

/// The claimable queued run: the oldest job's lowest index.
const CLAIM_QUEUED: &str = "status = 'queued' ORDER BY job_seq, run_index LIMIT 1";
/// The claimable running run: the one whose lease expired first (`$1` is now).
const CLAIM_EXPIRED: &str = "status = 'running' AND lease_until < $1 ORDER BY lease_until LIMIT 1";

/// The job queue in a PostgreSQL database.
#[derive(Debug, Clone)]
pub struct PgJobQueue {
    pool: PgPool,
    lease: Duration,
    heartbeat: Duration,
}

impl PgJobQueue {
    /// A queue over `pool` (migrations applied) with the given lease and heartbeat period.
    pub fn new(pool: PgPool, lease: Duration, heartbeat: Duration) -> Self {
        Self {
            pool,
            lease,
            heartbeat,
        }
    }

    /// The pool (tests, diagnostics).
    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    fn lease_ms(&self) -> i64 {
        i64::try_from(self.lease.as_millis()).unwrap_or(i64::MAX)
    }
}

async fn job_by_seq(
    tx: &mut Transaction<'static, Postgres>,
    seq: i64,
) -> Result<Option<JobRecord>, QueueError> {
    let sql = concat!("SELECT ", job_columns!(), " FROM jobs WHERE seq = $1");
    let row = sqlx::query(sql).bind(seq).fetch_optional(&mut **tx).await?;
    row.as_ref().map(job_of).transpose()
}

/// Count one finished run on its job and close the job when it was the last one (as the
/// SQLite queue's `count_finished`).
async fn count_finished(
    tx: &mut Transaction<'static, Postgres>,
    job_seq: i64,
    succeeded: bool,
    error: Option<&str>,
    now: i64,
) -> Result<(), sqlx::Error> {
    // In an UPDATE every right-hand side reads the row as it was before the statement.
    let sql = "UPDATE jobs SET \
        completed = completed + $2, \
        failed = failed + $3, \
        error = COALESCE(error, $4), \
        status = CASE WHEN status IN ('queued', 'running') \
                       AND completed + failed + 1 >= total \
                  THEN CASE WHEN failed + $3 > 0 THEN 'failed' ELSE 'succeeded' END \
                  ELSE status END, \
        finished_at = CASE WHEN finished_at IS NULL AND completed + failed + 1 \
                         + (SELECT count(*) FROM job_runs r \
                            WHERE r.job_seq = $1 AND r.status = 'cancelled') >= total \
                       THEN $5 ELSE finished_at END \
        WHERE seq = $1";
    sqlx::query(sql)
        .bind(job_seq)
        .bind(i64::from(succeeded))
        .bind(i64::from(!succeeded))
        .bind(error)
        .bind(now)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// Mark the claimed run `status` (`succeeded` or `failed`) if the claim still holds: same
/// attempt, running, lease not expired. Returns whether it did.
async fn finish_claim(
    tx: &mut Transaction<'static, Postgres>,
    claim: &ClaimedRun,
    status: &str,
    error: Option<&str>,
    now: i64,
) -> Result<bool, sqlx::Error> {
    let n = sqlx::query(
        "UPDATE job_runs SET status = $4, finished_at = $5, error = $6, lease_until = NULL \
         WHERE job_seq = $1 AND run_index = $2 AND attempt = $3 AND status = 'running' \
           AND lease_until >= $5",
    )
    .bind(claim.job_key)
    .bind(i64::from(claim.index))
    .bind(claim.attempt)
    .bind(status)
    .bind(now)
    .bind(error)
    .execute(&mut **tx)
    .await?
    .rows_affected();
    Ok(n == 1)
}

impl JobQueue for PgJobQueue {
    fn submit(&self, job: NewJob, bound: u64) -> QueueFuture<'_, Submitted> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            sqlx::query("SELECT pg_advisory_xact_lock($1)")
                .bind(SUBMIT_LOCK)
                .execute(&mut *tx)
                .await?;
            // Under the lock, a key committed by any process is seen here.
            if let Some(key) = &job.idempotency_key {
                let sql = concat!(
                    "SELECT ",
                    job_columns!(),
                    ", request_hash FROM jobs WHERE idempotency_key = $1"
                );
                if let Some(row) = sqlx::query(sql).bind(key).fetch_optional(&mut *tx).await? {
                    let hash: Vec<u8> = row.try_get("request_hash")?;
                    let existing = job_of(&row)?;
                    tx.rollback().await?;
                    return Ok(if hash == job.request_hash {
                        Submitted::Existing(existing)
                    } else {
                        Submitted::KeyReused
                    });
                }
            }
            let queued: i64 =
                sqlx::query_scalar("SELECT count(*) FROM job_runs WHERE status = 'queued'")
                    .fetch_one(&mut *tx)
                    .await?;
            let queued = u64::try_from(queued).unwrap_or(0);
            let adding = job.runs.len() as u64;
            if queued.saturating_add(adding) > bound {
                tx.rollback().await?;
                return Ok(Submitted::Full { queued, bound });
            }
            let seq: i64 = sqlx::query_scalar(
                "INSERT INTO jobs (id, status, total, created_at, idempotency_key, request_hash) \
                 VALUES ($1, 'queued', $2, $3, $4, $5) RETURNING seq",
            )
            .bind(job.id.to_string())
            .bind(adding as i64)
            .bind(job.created_at_ms)
            .bind(job.idempotency_key.as_deref())
            .bind(job.request_hash.as_slice())
            .fetch_one(&mut *tx)
            .await?;
            // One statement for all the runs; `json` (not `jsonb`) keeps each run's text as
            // serialised.
            let works = serde_json::to_string(&job.runs)
                .map_err(|e| corrupt(format!("cannot serialize runs: {e}")))?;
            sqlx::query(
                "INSERT INTO job_runs (job_seq, run_index, kind, work, status) \
                 SELECT $1, t.ord - 1, t.value ->> 'kind', t.value::text, 'queued' \
                 FROM json_array_elements($2::json) WITH ORDINALITY AS t(value, ord)",
            )
            .bind(seq)
            .bind(works)
            .execute(&mut *tx)
            .await?;
            let record = job_by_seq(&mut tx, seq)
                .await?
                .ok_or_else(|| corrupt("a job vanished inside its transaction"))?;
            tx.commit().await?;
            Ok(Submitted::Created(record))
        })
    }

    fn claim_next(&self) -> QueueFuture<'_, Option<ClaimedRun>> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            // Runs whose lease expired first (a killed worker's run is redone at once rather
            // than after the queue drains), then the oldest job's lowest queued index.
            let mut row = None;
            for claimable in [CLAIM_EXPIRED, CLAIM_QUEUED] {
                let sql = sqlx::AssertSqlSafe(format!(
                    "WITH next AS (SELECT job_seq, run_index FROM job_runs WHERE {claimable} \
                     FOR UPDATE SKIP LOCKED) \
                     UPDATE job_runs r SET status = 'running', attempt = r.attempt + 1, \
                       claimed_at = $1, lease_until = $2 \
                     FROM next WHERE r.job_seq = next.job_seq AND r.run_index = next.run_index \
                     RETURNING r.job_seq, r.run_index, r.attempt, r.work"
                ));
                row = sqlx::query(sql)
                    .bind(now)
                    .bind(now.saturating_add(self.lease_ms()))
                    .fetch_optional(&mut *tx)
                    .await?;
                if row.is_some() {
                    break;
                }
            }
            let Some(row) = row else {
                tx.rollback().await?;
                return Ok(None);
            };
            let job_seq: i64 = row.try_get("job_seq")?;
            let index: i64 = row.try_get("run_index")?;
            let attempt: i64 = row.try_get("attempt")?;
            let work: String = row.try_get("work")?;
            // Only the first claim of a job writes its row: the other claims do not queue
            // behind each other on it.
            sqlx::query(
                "UPDATE jobs SET status = CASE WHEN status = 'queued' THEN 'running' \
                   ELSE status END, started_at = COALESCE(started_at, $2) \
                 WHERE seq = $1 AND (status = 'queued' OR started_at IS NULL)",
            )
            .bind(job_seq)
            .bind(now)
            .execute(&mut *tx)
            .await?;
            let id: String = sqlx::query_scalar("SELECT id FROM jobs WHERE seq = $1")
                .bind(job_seq)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            claim_of(&id, job_seq, index, attempt, &work).map(Some)
        })
    }

    fn complete_run<'a>(
        &'a self,
        claim: &'a ClaimedRun,
        output: RunOutput,
    ) -> QueueFuture<'a, bool> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            if !finish_claim(&mut tx, claim, "succeeded", None, now).await? {
                tx.rollback().await?;
                return Ok(false);
            }
            sqlx::query(
                "INSERT INTO run_results (job_seq, run_index, summary, trace, trace_rows) \
                 VALUES ($1, $2, $3, $4, $5)",
            )
            .bind(claim.job_key)
            .bind(i64::from(claim.index))
            .bind(output.summary)
            .bind(output.trace_gz)
            .bind(i64::try_from(output.trace_rows).unwrap_or(i64::MAX))
            .execute(&mut *tx)
            .await?;
            count_finished(&mut tx, claim.job_key, true, None, now).await?;
            tx.commit().await?;
            Ok(true)
        })
    }

    fn fail_run<'a>(&'a self, claim: &'a ClaimedRun, error: &'a str) -> QueueFuture<'a, bool> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            if !finish_claim(&mut tx, claim, "failed", Some(error), now).await? {
                tx.rollback().await?;
                return Ok(false);
            }
            let message = format!("run {}: {error}", claim.index);
            count_finished(&mut tx, claim.job_key, false, Some(&message), now).await?;
            tx.commit().await?;
            Ok(true)
        })
    }

    fn cancel(&self, id: Uuid) -> QueueFuture<'_, Option<JobRecord>> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            let row: Option<(i64, String)> =
                sqlx::query_as("SELECT seq, status FROM jobs WHERE id = $1 FOR UPDATE")
                    .bind(id.to_string())
                    .fetch_optional(&mut *tx)
                    .await?;
            let Some((seq, status)) = row else {
                tx.rollback().await?;
                return Ok(None);
            };
            if !status_of(&status)?.is_final() {
                let dropped = sqlx::query(
                    "UPDATE job_runs SET status = 'cancelled', finished_at = $2 \
                     WHERE job_seq = $1 AND status = 'queued'",
                )
                .bind(seq)
                .bind(now)
                .execute(&mut *tx)
                .await?
                .rows_affected();
                if dropped > 0 {
                    sqlx::query(
                        "UPDATE jobs SET status = 'cancelled', finished_at = \
                           CASE WHEN EXISTS (SELECT 1 FROM job_runs \
                                             WHERE job_seq = $1 AND status = 'running') \
                           THEN NULL ELSE $2 END \
                         WHERE seq = $1",
                    )
                    .bind(seq)
                    .bind(now)
                    .execute(&mut *tx)
                    .await?;
                }
            }
            let job = job_by_seq(&mut tx, seq).await?;
            tx.commit().await?;
            Ok(job)
        })
    }

    fn delete(&self, id: Uuid) -> QueueFuture<'_, bool> {
        Box::pin(async move {
            let n = sqlx::query("DELETE FROM jobs WHERE id = $1")
                .bind(id.to_string())
                .execute(&self.pool)
                .await?
                .rows_affected();
            Ok(n > 0)
        })
    }

    fn requeue_running(&self) -> QueueFuture<'_, u64> {
        // Other processes' runs are theirs while their leases hold; an expired lease is
        // claimable as it is. Nothing to do at start.
        Box::pin(async { Ok(0) })
    }

    fn queued_runs(&self) -> QueueFuture<'_, u64> {
        Box::pin(async move {
            let n: i64 =
                sqlx::query_scalar("SELECT count(*) FROM job_runs WHERE status = 'queued'")
                    .fetch_one(&self.pool)
                    .await?;
            Ok(u64::try_from(n).unwrap_or(0))
        })
    }

    fn get(&self, id: Uuid) -> QueueFuture<'_, Option<JobRecord>> {
        Box::pin(async move {
            let sql = concat!("SELECT ", job_columns!(), " FROM jobs WHERE id = $1");
            let row = sqlx::query(sql)
                .bind(id.to_string())
                .fetch_optional(&self.pool)
                .await?;
            row.as_ref().map(job_of).transpose()
        })
    }

    fn list(
        &self,
        status: Option<Status>,
        after: Option<i64>,
        limit: u32,
    ) -> QueueFuture<'_, Vec<JobRecord>> {
        Box::pin(async move {
            let sql = concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE seq < $1 \
                 AND ($2::text IS NULL OR status = $2::text) ORDER BY seq DESC LIMIT $3"
            );
            let rows = sqlx::query(sql)
                .bind(after.unwrap_or(i64::MAX))
                .bind(status.map(Status::as_str))
                .bind(i64::from(limit))
                .fetch_all(&self.pool)
                .await?;
            rows.iter().map(job_of).collect()
        })
    }

    fn runs(
        &self,
        id: Uuid,
        after: Option<u32>,
        limit: u32,
    ) -> QueueFuture<'_, Option<Vec<RunRecord>>> {
        Box::pin(async move {
            let seq: Option<i64> = sqlx::query_scalar("SELECT seq FROM jobs WHERE id = $1")
                .bind(id.to_string())
                .fetch_optional(&self.pool)
                .await?;
            let Some(seq) = seq else {
                return Ok(None);
            };
            let rows = sqlx::query(
                "SELECT r.run_index, r.status, r.work, r.error, s.summary \
                 FROM job_runs r LEFT JOIN run_results s \
                   ON s.job_seq = r.job_seq AND s.run_index = r.run_index \
                 WHERE r.job_seq = $1 AND r.run_index > $2 ORDER BY r.run_index LIMIT $3",
            )
            .bind(seq)
            .bind(after.map_or(-1, i64::from))
            .bind(i64::from(limit))
            .fetch_all(&self.pool)
            .await?;
            let runs = rows
                .iter()
                .map(run_of)
                .collect::<Result<Vec<_>, QueueError>>()?;
            Ok(Some(runs))
        })
    }

    fn trace(&self, id: Uuid, index: u32) -> QueueFuture<'_, Option<StoredTrace>> {
        Box::pin(async move {
            let row = sqlx::query(
                "SELECT s.summary, s.trace, s.trace_rows FROM run_results s \
                 JOIN jobs j ON j.seq = s.job_seq WHERE j.id = $1 AND s.run_index = $2",
            )
            .bind(id.to_string())
            .bind(i64::from(index))
            .fetch_optional(&self.pool)
            .await?;
            row.as_ref().map(trace_of).transpose()
        })
    }

    fn run_status(&self, id: Uuid, index: u32) -> QueueFuture<'_, Option<Status>> {
        Box::pin(async move {
            let status: Option<String> = sqlx::query_scalar(
                "SELECT r.status FROM job_runs r JOIN jobs j ON j.seq = r.job_seq \
                 WHERE j.id = $1 AND r.run_index = $2",
            )
            .bind(id.to_string())
            .bind(i64::from(index))
            .fetch_optional(&self.pool)
            .await?;
            status.as_deref().map(status_of).transpose()
        })
    }

    fn prune_finished(&self, before_ms: i64) -> QueueFuture<'_, u64> {
        Box::pin(async move {
            let n = sqlx::query(
                "DELETE FROM jobs WHERE finished_at IS NOT NULL AND finished_at < $1 \
                 AND status IN ('succeeded', 'failed', 'cancelled') \
                 AND NOT EXISTS (SELECT 1 FROM job_runs r \
                                 WHERE r.job_seq = jobs.seq AND r.status = 'running')",
            )
            .bind(before_ms)
            .execute(&self.pool)
            .await?
            .rows_affected();
            Ok(n)
        })
    }

    fn heartbeat_interval(&self) -> Option<Duration> {
        Some(self.heartbeat)
    }

    fn heartbeat<'a>(&'a self, claim: &'a ClaimedRun) -> QueueFuture<'a, bool> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            let job_status: Option<String> = sqlx::query_scalar(
                "UPDATE job_runs r SET lease_until = $4 \
                 WHERE r.job_seq = $1 AND r.run_index = $2 AND r.attempt = $3 \
                   AND r.status = 'running' \
                 RETURNING (SELECT j.status FROM jobs j WHERE j.seq = r.job_seq)",
            )
            .bind(claim.job_key)
            .bind(i64::from(claim.index))
            .bind(claim.attempt)
            .bind(now.saturating_add(self.lease_ms()))
            .fetch_optional(&mut *tx)
            .await?;
            let Some(job_status) = job_status else {
                tx.rollback().await?;
                return Ok(false);
            };
            if status_of(&job_status)? != Status::Cancelled {
                tx.commit().await?;
                return Ok(true);
            }
            // The job was cancelled: this run ends cancelled, and the job is finished when
            // it was the last one in flight.
            sqlx::query(
                "UPDATE job_runs SET status = 'cancelled', finished_at = $3, lease_until = NULL \
                 WHERE job_seq = $1 AND run_index = $2",
            )
            .bind(claim.job_key)
            .bind(i64::from(claim.index))
            .bind(now)
            .execute(&mut *tx)
            .await?;
            sqlx::query(
                "UPDATE jobs SET finished_at = $2 WHERE seq = $1 AND finished_at IS NULL \
                 AND NOT EXISTS (SELECT 1 FROM job_runs WHERE job_seq = $1 AND status = 'running')",
            )
            .bind(claim.job_key)
            .bind(now)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(false)
        })
    }
}
