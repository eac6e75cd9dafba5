//! The SQLite backend of the job queue (migrations/0002_jobs.sql).
//!
//! Every write is one `BEGIN IMMEDIATE` transaction: it takes SQLite's write lock first,
//! so two writers wait on each other (busy timeout) instead of failing on a lock upgrade.
//! SQLite has one writer at a time, so claims are serialized by the database itself and two
//! workers never claim the same run; the claim's `attempt` is a lease token checked on
//! completion, so a claim voided by a requeue cannot store a result.

use sqlx::sqlite::SqlitePool;
use sqlx::{Row, Sqlite, Transaction};
use uuid::Uuid;

use super::queue::{
    ClaimedRun, JobQueue, JobRecord, NewJob, QueueError, QueueFuture, RunOutput, RunRecord, Status,
    StoredTrace, Submitted,
};
use super::rows::{claim_of, corrupt, job_columns, job_of, run_of, status_of, trace_of};

use crate::service::clock::now_ms;

/// The job queue in the service's SQLite database.
#[derive(Debug, Clone)]
pub struct SqliteJobQueue {
    pool: SqlitePool,
}

impl SqliteJobQueue {
    /// A queue over `pool` (migrations already applied).
    pub fn new(pool: SqlitePool) -> Self {
        Self { pool }
    }

    async fn write(&self) -> Result<Transaction<'static, Sqlite>, QueueError> {
        Ok(self.pool.begin_with("BEGIN IMMEDIATE").await?)
    }
}

async fn job_by_seq(
    tx: &mut Transaction<'static, Sqlite>,
    seq: i64,
) -> Result<Option<JobRecord>, QueueError> {
    let sql = concat!("SELECT ", job_columns!(), " FROM jobs WHERE seq = ?");
    let row = sqlx::query(sql).bind(seq).fetch_optional(&mut **tx).await?;
    row.as_ref().map(job_of).transpose()
}

/// Count one finished run on its job and close the job when it was the last one.
/// `succeeded` says which counter; a cancelled job stays cancelled, and its `finished_at`
/// is set when the last of the runs that were in flight at the cancel ends. Runs are
/// cancelled only with their job, so the scan that counts them runs only on a cancelled
/// job, and a completion does not cost more on a larger job.
async fn count_finished(
    tx: &mut Transaction<'static, Sqlite>,
    job_seq: i64,
    succeeded: bool,
    error: Option<&str>,
    now: i64,
) -> Result<(), sqlx::Error> {
    // In an UPDATE every right-hand side reads the row as it was before the statement.
    let sql = "UPDATE jobs SET \
        completed = completed + ?2, \
        failed = failed + ?3, \
        error = COALESCE(error, ?4), \
        status = CASE WHEN status IN ('queued', 'running') \
                       AND completed + failed + 1 >= total \
                  THEN CASE WHEN failed + ?3 > 0 THEN 'failed' ELSE 'succeeded' END \
                  ELSE status END, \
        finished_at = CASE WHEN finished_at IS NULL AND completed + failed + 1 \
                         + CASE WHEN status = 'cancelled' THEN \
                             (SELECT count(*) FROM job_runs r \
                              WHERE r.job_seq = ?1 AND r.status = 'cancelled') \
                           ELSE 0 END >= total \
                       THEN ?5 ELSE finished_at END \
        WHERE seq = ?1";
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

impl JobQueue for SqliteJobQueue {
    fn submit(&self, job: NewJob, bound: u64) -> QueueFuture<'_, Submitted> {
        Box::pin(async move {
            let mut tx = self.write().await?;
            if let Some(key) = &job.idempotency_key {
                let sql = concat!(
                    "SELECT ",
                    job_columns!(),
                    ", request_hash FROM jobs WHERE idempotency_key = ?"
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
                 VALUES (?, 'queued', ?, ?, ?, ?) RETURNING seq",
            )
            .bind(job.id.to_string())
            .bind(adding as i64)
            .bind(job.created_at_ms)
            .bind(job.idempotency_key.as_deref())
            .bind(job.request_hash.as_slice())
            .fetch_one(&mut *tx)
            .await?;
            // One statement for all the runs: the array is expanded by SQLite's json_each,
            // so a 1,000-run job is one round trip instead of a thousand.
            let works = serde_json::to_string(&job.runs)
                .map_err(|e| corrupt(format!("cannot serialize runs: {e}")))?;
            sqlx::query(
                "INSERT INTO job_runs (job_seq, run_index, kind, work, status) \
                 SELECT ?1, key, json_extract(value, '$.kind'), value, 'queued' \
                 FROM json_each(?2)",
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
            // An idle worker asks every 250 ms. A read answers "nothing queued" without the
            // write lock; `BEGIN IMMEDIATE` took it on every poll, and the evaluation writer,
            // finding it held, slept in SQLite's busy handler (1, 2, 5 ms and longer): batches
            // of 10–40 ms and the p99 at 5,000 evaluations/s (docs/performance.md, fifth
            // stop). The claim below still decides, under the lock, which run is taken.
            let queued: Option<i64> =
                sqlx::query_scalar("SELECT 1 FROM job_runs WHERE status = 'queued' LIMIT 1")
                    .fetch_optional(&self.pool)
                    .await?;
            if queued.is_none() {
                return Ok(None);
            }
            let now = now_ms();
            let mut tx = self.write().await?;
            let row = sqlx::query(
                "UPDATE job_runs SET status = 'running', attempt = attempt + 1, claimed_at = ?1 \
                 WHERE (job_seq, run_index) = \
                   (SELECT job_seq, run_index FROM job_runs WHERE status = 'queued' \
                    ORDER BY job_seq, run_index LIMIT 1) \
                 RETURNING job_seq, run_index, attempt, work",
            )
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row) = row else {
                tx.rollback().await?;
                return Ok(None);
            };
            let job_seq: i64 = row.try_get("job_seq")?;
            let index: i64 = row.try_get("run_index")?;
            let attempt: i64 = row.try_get("attempt")?;
            let work: String = row.try_get("work")?;
            let id: String = sqlx::query_scalar(
                "UPDATE jobs SET status = CASE WHEN status = 'queued' THEN 'running' \
                   ELSE status END, started_at = COALESCE(started_at, ?2) \
                 WHERE seq = ?1 RETURNING id",
            )
            .bind(job_seq)
            .bind(now)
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
            let mut tx = self.write().await?;
            let claimed = sqlx::query(
                "UPDATE job_runs SET status = 'succeeded', finished_at = ?4 \
                 WHERE job_seq = ?1 AND run_index = ?2 AND attempt = ?3 AND status = 'running'",
            )
            .bind(claim.job_key)
            .bind(i64::from(claim.index))
            .bind(claim.attempt)
            .bind(now)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if claimed == 0 {
                tx.rollback().await?;
                return Ok(false);
            }
            sqlx::query(
                "INSERT INTO run_results (job_seq, run_index, summary, trace, trace_rows) \
                 VALUES (?, ?, ?, ?, ?)",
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
            let mut tx = self.write().await?;
            let claimed = sqlx::query(
                "UPDATE job_runs SET status = 'failed', finished_at = ?4, error = ?5 \
                 WHERE job_seq = ?1 AND run_index = ?2 AND attempt = ?3 AND status = 'running'",
            )
            .bind(claim.job_key)
            .bind(i64::from(claim.index))
            .bind(claim.attempt)
            .bind(now)
            .bind(error)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if claimed == 0 {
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
            let mut tx = self.write().await?;
            let row: Option<(i64, String)> =
                sqlx::query_as("SELECT seq, status FROM jobs WHERE id = ?")
                    .bind(id.to_string())
                    .fetch_optional(&mut *tx)
                    .await?;
            let Some((seq, status)) = row else {
                tx.rollback().await?;
                return Ok(None);
            };
            // A final job is left as it is. Otherwise the runs not yet started are dropped;
            // only when there was one is the job cancelled, so that its status never
            // contradicts its runs (a job whose runs had all started ends as they do).
            if !status_of(&status)?.is_final() {
                let dropped = sqlx::query(
                    "UPDATE job_runs SET status = 'cancelled', finished_at = ?2 \
                     WHERE job_seq = ?1 AND status = 'queued'",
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
                                             WHERE job_seq = ?1 AND status = 'running') \
                           THEN NULL ELSE ?2 END \
                         WHERE seq = ?1",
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
            let mut tx = self.write().await?;
            let n = sqlx::query("DELETE FROM jobs WHERE id = ?")
                .bind(id.to_string())
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
            Ok(n > 0)
        })
    }

    fn requeue_running(&self) -> QueueFuture<'_, u64> {
        Box::pin(async move {
            let mut tx = self.write().await?;
            let n = sqlx::query("UPDATE job_runs SET status = 'queued' WHERE status = 'running'")
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
            Ok(n)
        })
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
            let sql = concat!("SELECT ", job_columns!(), " FROM jobs WHERE id = ?");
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
                " FROM jobs WHERE seq < ?1 AND (?2 IS NULL OR status = ?2) \
                 ORDER BY seq DESC LIMIT ?3"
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
            let seq: Option<i64> = sqlx::query_scalar("SELECT seq FROM jobs WHERE id = ?")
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
                 WHERE r.job_seq = ?1 AND r.run_index > ?2 ORDER BY r.run_index LIMIT ?3",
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
                 JOIN jobs j ON j.seq = s.job_seq WHERE j.id = ? AND s.run_index = ?",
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
                 WHERE j.id = ? AND r.run_index = ?",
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
            // As in `claim_next`: look before taking the write lock.
            let due: Option<i64> = sqlx::query_scalar(
                "SELECT 1 FROM jobs WHERE finished_at IS NOT NULL AND finished_at < ? LIMIT 1",
            )
            .bind(before_ms)
            .fetch_optional(&self.pool)
            .await?;
            if due.is_none() {
                return Ok(0);
            }
            let mut tx = self.write().await?;
            let n = sqlx::query(
                "DELETE FROM jobs WHERE finished_at IS NOT NULL AND finished_at < ? \
                 AND status IN ('succeeded', 'failed', 'cancelled') \
                 AND NOT EXISTS (SELECT 1 FROM job_runs r \
                                 WHERE r.job_seq = jobs.seq AND r.status = 'running')",
            )
            .bind(before_ms)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            tx.commit().await?;
            Ok(n)
        })
    }
}

#[cfg(test)]
mod tests {
    use sqlx::Connection;

    use super::*;
    use crate::service::store::Store;

    #[tokio::test]
    async fn an_idle_poll_does_not_wait_for_the_write_lock() {
        // Another connection holds SQLite's write lock, as the evaluation writer does for
        // every batch. Taking the lock to find an empty queue would wait out the busy
        // timeout and fail "database is locked"; the read answers at once.
        let dir = tempfile::tempdir().expect("a temporary directory");
        let url = format!("sqlite://{}", dir.path().join("jobs.db").display());
        let store = Store::open(&url).await.expect("the store opens");
        let queue = SqliteJobQueue::new(store.pool().clone());
        let mut holder = sqlx::SqliteConnection::connect(&url)
            .await
            .expect("a second connection");
        sqlx::query("BEGIN IMMEDIATE")
            .execute(&mut holder)
            .await
            .expect("the write lock");
        let claim = queue.claim_next().await.expect("no lock is needed");
        assert!(claim.is_none(), "nothing is queued");
        let pruned = queue
            .prune_finished(now_ms())
            .await
            .expect("no lock is needed");
        assert_eq!(pruned, 0);
        sqlx::query("ROLLBACK")
            .execute(&mut holder)
            .await
            .expect("the lock released");
    }
}
