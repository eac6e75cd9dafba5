//! The PostgreSQL backend of the job queue (migrations/postgres/0002_jobs.sql and
//! 0006_claim_tokens.sql), shared by any number of `serve` and `worker` processes.
//!
//! - A claim takes the oldest claimable run with `FOR UPDATE SKIP LOCKED`, so concurrent
//!   claimers never wait on each other and never take the same run. A run is claimable when
//!   it is queued, or running with an expired lease (its worker was killed or cut off).
//! - The claim sets `attempt` (the lease token) to a new value and `lease_until`; the
//!   worker's heartbeat renews it. A completion matches the run only with the same
//!   `attempt`, while it is running and before its lease expired, so a late writer stores
//!   nothing; the primary key of `run_results` refuses a second result in any case.
//! - A completion writes the result, marks the run and counts it on its job in one
//!   statement (one round trip, one transaction); a worker's completion also claims its
//!   next run in that statement ([`COMPLETE_AND_CLAIM`]), so a run costs the database one
//!   durable round trip, plus a heartbeat per heartbeat period while it runs.
//! - A cancel drops the queued runs; the heartbeat of each run in flight sees the job
//!   cancelled, marks the run cancelled and tells its worker to drop it (within one
//!   heartbeat).
//! - A cancelled job is finished (`finished_at`) once no run of it is in flight. Which
//!   commit ends the last run is a race: two heartbeats dropping the last two runs at once,
//!   or a completion beside a drop, each read the other's run as still running (a
//!   statement sees only what was committed when it began) and neither closed the job.
//!   Every party that may end a cancelled job's last run (the cancel, a heartbeat's drop, a
//!   completion or a failure whose job it finds cancelled) therefore runs
//!   [`CLOSE_IF_IDLE`] after its own commit, in a statement of its own: the last of them to
//!   commit begins that statement after every other commit and sees no run in flight.
//! - Locks are taken in one order, runs before their job, by claims, completions, cancels
//!   and deletes alike, so that none of them deadlocks another (a cancel used to lock the
//!   job first and a claim its run first).
//!
//! # Which commits wait for the disk
//!
//! Every connection has `synchronous_commit = on` (src/service/store/postgres.rs): a commit
//! returns once its WAL is on disk. A claim and a renewing heartbeat are the exceptions:
//! their statement sets `synchronous_commit` off for its own transaction
//! (`set_config(…, true)`), so they return once visible to every other session, and reach
//! the disk within a few `wal_writer_delay`s, or earlier with the next durable commit, which
//! flushes all WAL before its own. Why nothing is lost when a PostgreSQL crash drops them:
//!
//! - Nothing a client was told rests on them: a claim writes only a lease (and the job's
//!   `running`/`started_at`, which the next claim writes again); a renewal only moves a
//!   lease. Results, completions, failures, submissions and cancels stay durable, and the
//!   heartbeat's own cancel path (the run marked cancelled, then the job closed) is durable.
//! - A completion's durable commit flushes the claim it depends on first (WAL is flushed in
//!   order), so a stored result never refers to a claim the crash undid.
//! - A lost renewal leaves the older, shorter lease: another worker may claim the run once
//!   that expires, with a new token, and the first worker's completion is then refused. The
//!   cost is a run done twice.
//! - A lost claim puts the run back as it was (queued, or running under an expired lease)
//!   while a worker already simulates it. The next claim of that run must not hand out the
//!   lost claim's token again, or two workers would hold one lease: with `attempt + 1` it
//!   would. So the token is the server's clock in microseconds at the claim
//!   (`GREATEST(attempt + 1, clock)`): a claim after the restart reads a later clock than any
//!   claim before the crash, and the lost claim's holder is refused at its next heartbeat or
//!   its completion, as a late writer is. This holds while the server's clock is not set
//!   back by more than the crash-and-restart took; even then, the completion's checks
//!   (`status = 'running'`, one `run_results` row per run) store one result and count it
//!   once, and a run's result does not depend on which worker computed it (the simulation is
//!   deterministic). `claims` counts the claims of a run (what `attempt` counted before).
//!
//! tests/it/postgres_jobs.rs crashes a real server (`pg_ctl -m immediate`) after a claim
//! whose WAL was not yet flushed and checks the claim was lost and the next token is larger.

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

/// The common table expressions of a claim, `$now` the time and `$until` the lease's end
/// (placeholders of the statement that includes them): the run whose lease expired first
/// (a killed worker's run is redone at once rather than after the queue drains), else the
/// oldest job's lowest queued index. The job becomes `running` on its first claim; only
/// that claim writes the job's row, so the other claims do not queue behind each other on
/// it. `$guard` adds a condition on the job row `j` that `started` may write. `claimed`
/// holds the claim, or no row.
macro_rules! claim_next {
    ($now:literal, $until:literal, $guard:literal) => {
        concat!(
            "expired AS ( \
               SELECT job_seq, run_index FROM job_runs \
               WHERE status = 'running' AND lease_until < ", $now, " \
               ORDER BY lease_until LIMIT 1 FOR UPDATE SKIP LOCKED), \
             queued AS ( \
               SELECT job_seq, run_index FROM job_runs \
               WHERE status = 'queued' AND NOT EXISTS (SELECT 1 FROM expired) \
               ORDER BY job_seq, run_index LIMIT 1 FOR UPDATE SKIP LOCKED), \
             claimed AS ( \
               UPDATE job_runs r SET status = 'running', \
                 attempt = GREATEST(r.attempt + 1, \
                                    (extract(epoch FROM clock_timestamp()) * 1000000)::bigint), \
                 claims = r.claims + 1, claimed_at = ", $now, ", lease_until = ", $until, " \
               FROM (SELECT * FROM expired UNION ALL SELECT * FROM queued) AS next \
               WHERE r.job_seq = next.job_seq AND r.run_index = next.run_index \
               RETURNING r.job_seq, r.run_index, r.attempt, r.work), \
             started AS ( \
               UPDATE jobs j SET status = CASE WHEN j.status = 'queued' THEN 'running' \
                   ELSE j.status END, \
                 started_at = COALESCE(j.started_at, ", $now, ") \
               FROM claimed c \
               WHERE j.seq = c.job_seq AND (j.status = 'queued' OR j.started_at IS NULL)", $guard, ")"
        )
    };
}

/// Claim one run (`$1` now, `$2` the lease's end), in one statement and without waiting
/// for the disk (see the module doc). Returns the claim and the job's public id, or no row.
const CLAIM: &str = concat!(
    "WITH ",
    claim_next!("$1", "$2", ""),
    " SELECT c.job_seq, c.run_index, c.attempt, c.work, j.id, \
       set_config('synchronous_commit', 'off', true) AS commit_mode \
     FROM claimed c JOIN jobs j ON j.seq = c.job_seq"
);

/// The first part of a completion or a failure: mark the claimed run `$4` (`succeeded` or
/// `failed`, `$6` its error) at `$5` if the claim still holds: same attempt, running, lease
/// not expired.
macro_rules! finish_claim {
    () => {
        "finished AS ( \
           UPDATE job_runs SET status = $4, finished_at = $5, error = $6, lease_until = NULL \
           WHERE job_seq = $1 AND run_index = $2 AND attempt = $3 AND status = 'running' \
             AND lease_until >= $5 \
           RETURNING job_seq, run_index)"
    };
}

/// The last part: count the finished run on its job (`$7` succeeded, `$8` failed, 0 or 1;
/// `$9` the job's error if it is the first) and close the job when it was the last one, as
/// the SQLite queue's `count_finished`. Every right-hand side reads the row as it was
/// before the statement; a concurrent completion of the same job waits for the row and
/// then reads it as that one left it. A run is cancelled only with its job (a cancel, or a
/// heartbeat that found the job cancelled), so the cancelled runs, a scan of all the job's
/// runs, are counted only on a cancelled job: elsewhere a completion costs the same whatever
/// the job's size (before, every completion of a 2,000-run job read its 2,000 runs).
macro_rules! count_finished {
    () => {
        "counted AS ( \
           UPDATE jobs SET \
             completed = completed + $7, \
             failed = failed + $8, \
             error = COALESCE(error, $9), \
             status = CASE WHEN status IN ('queued', 'running') \
                            AND completed + failed + 1 >= total \
                       THEN CASE WHEN failed + $8 > 0 THEN 'failed' ELSE 'succeeded' END \
                       ELSE status END, \
             finished_at = CASE WHEN finished_at IS NULL AND completed + failed + 1 \
                              + CASE WHEN status = 'cancelled' THEN \
                                  (SELECT count(*) FROM job_runs r \
                                   WHERE r.job_seq = $1 AND r.status = 'cancelled') \
                                ELSE 0 END >= total \
                            THEN $5 ELSE finished_at END \
           WHERE seq = $1 AND EXISTS (SELECT 1 FROM finished) \
           RETURNING status, finished_at)"
    };
}

/// The end of a completion or a failure: whether the claim held, and whether its job is
/// cancelled and not yet finished (then [`CLOSE_IF_IDLE`] follows the commit).
macro_rules! finish_result {
    () => {
        " SELECT (SELECT count(*) FROM finished) AS finished, \
           EXISTS (SELECT 1 FROM counted \
                   WHERE status = 'cancelled' AND finished_at IS NULL) AS open_cancelled"
    };
}

/// A completion's result stored for the run `finished` marks (`$10` summary, `$11` trace,
/// `$12` rows), between [`finish_claim!`] and [`count_finished!`].
macro_rules! store_result {
    () => {
        ", stored AS ( \
           INSERT INTO run_results (job_seq, run_index, summary, trace, trace_rows) \
           SELECT job_seq, run_index, $10, $11, $12 FROM finished), "
    };
}

/// A completion in one durable statement: the run marked, its result stored (`$10`
/// summary, `$11` trace, `$12` rows) and counted; returns 1 when the claim held, else 0
/// and nothing changed.
const COMPLETE: &str = concat!(
    "WITH ",
    finish_claim!(),
    store_result!(),
    count_finished!(),
    finish_result!()
);

/// A completion and the worker's next claim in one durable statement ([`COMPLETE`], then
/// [`claim_next!`] at `$5` with the lease's end `$13`): one round trip per run instead of
/// two. Returns [`COMPLETE`]'s two columns and the claim's (null when nothing was
/// claimable); the claim is made whether or not the completion's claim held.
///
/// Why the two parts never touch one row twice (which a statement may not do: only one of
/// the updates would take effect):
/// - The run completed is `running` under a lease that has not expired, so neither
///   `expired` nor `queued` picks it. When its lease has expired, `finished` matches
///   nothing and the claim may take the run again, as any claimer would.
/// - `started` writes a job only on its first claim (`queued`, or no `started_at`), while
///   the job `counted` writes has a run that was claimed: its `started_at` is set. The
///   guard on `$1` states it in the statement.
///
/// Locks: runs before their jobs as everywhere (module doc); the two job rows a fold may
/// lock are the completed run's job and, on its first claim only, another one. A deadlock
/// would need two folds each holding the other's job, one of them still queued: PostgreSQL
/// then aborts one statement and the worker's retry stores it again.
const COMPLETE_AND_CLAIM: &str = concat!(
    "WITH ",
    finish_claim!(),
    store_result!(),
    count_finished!(),
    ", ",
    claim_next!(
        "$5",
        "$13",
        " AND NOT (j.seq = $1 AND EXISTS (SELECT 1 FROM finished))"
    ),
    finish_result!(),
    ", n.job_seq, n.run_index, n.attempt, n.work, n.id \
     FROM (SELECT 1) AS one LEFT JOIN ( \
       SELECT c.job_seq, c.run_index, c.attempt, c.work, j.id \
       FROM claimed c JOIN jobs j ON j.seq = c.job_seq) AS n ON true"
);

/// [`COMPLETE`] or [`COMPLETE_AND_CLAIM`] with a succeeded run's parameters `$1`–`$12` bound
/// (the latter's `$13` is the caller's).
fn completion(
    sql: &'static str,
    claim: &ClaimedRun,
    output: RunOutput,
    now: i64,
) -> sqlx::query::Query<'static, Postgres, sqlx::postgres::PgArguments> {
    sqlx::query(sql)
        .bind(claim.job_key)
        .bind(i64::from(claim.index))
        .bind(claim.attempt)
        .bind("succeeded")
        .bind(now)
        .bind(None::<String>)
        .bind(1_i64)
        .bind(0_i64)
        .bind(None::<String>)
        .bind(output.summary)
        .bind(output.trace_gz)
        .bind(i64::try_from(output.trace_rows).unwrap_or(i64::MAX))
}

/// A failure in one durable statement, as [`COMPLETE`] without a result.
const FAIL: &str = concat!(
    "WITH ",
    finish_claim!(),
    ", ",
    count_finished!(),
    finish_result!()
);

/// Finish cancelled job `$1` at `$2` if no run of it is in flight, in a statement of its
/// own after the commit that may have ended its last run (the module doc's race).
const CLOSE_IF_IDLE: &str = "UPDATE jobs SET finished_at = $2 \
    WHERE seq = $1 AND status = 'cancelled' AND finished_at IS NULL \
      AND NOT EXISTS (SELECT 1 FROM job_runs WHERE job_seq = $1 AND status = 'running')";

/// A heartbeat's renewal, without waiting for the disk (see the module doc): the claim's
/// lease moved to `$4` if the claim holds; returns its job's status, or no row.
const RENEW: &str = "UPDATE job_runs r SET lease_until = $4 \
    WHERE r.job_seq = $1 AND r.run_index = $2 AND r.attempt = $3 AND r.status = 'running' \
    RETURNING (SELECT j.status FROM jobs j WHERE j.seq = r.job_seq) AS job_status, \
      set_config('synchronous_commit', 'off', true) AS commit_mode";

/// A heartbeat that found its job cancelled, durably: the run ends cancelled at `$4` if the
/// claim still holds. Whether the job is then finished is [`CLOSE_IF_IDLE`]'s, after this
/// commit.
const DROP_CANCELLED: &str = "UPDATE job_runs SET status = 'cancelled', finished_at = $4, \
      lease_until = NULL \
    WHERE job_seq = $1 AND run_index = $2 AND attempt = $3 AND status = 'running'";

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

    /// Finish cancelled job `seq` if no run of it is in flight ([`CLOSE_IF_IDLE`]).
    async fn close_if_idle(&self, seq: i64) -> Result<(), QueueError> {
        sqlx::query(CLOSE_IF_IDLE)
            .bind(seq)
            .bind(now_ms())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// What a completion's or a failure's row says: whether the claim held; closes a
    /// cancelled job it may have left idle.
    async fn finished(
        &self,
        claim: &ClaimedRun,
        row: &sqlx::postgres::PgRow,
    ) -> Result<bool, QueueError> {
        let finished: i64 = row.try_get("finished")?;
        let open_cancelled: bool = row.try_get("open_cancelled")?;
        if open_cancelled {
            self.close_if_idle(claim.job_key).await?;
        }
        Ok(finished == 1)
    }

    fn lease_ms(&self) -> i64 {
        i64::try_from(self.lease.as_millis()).unwrap_or(i64::MAX)
    }
}

/// The claim a [`CLAIM`] or [`COMPLETE_AND_CLAIM`] row holds, if any (null columns: none).
fn claim_in(row: &sqlx::postgres::PgRow) -> Result<Option<ClaimedRun>, QueueError> {
    let Some(job_seq) = row.try_get::<Option<i64>, _>("job_seq")? else {
        return Ok(None);
    };
    let index: i64 = row.try_get("run_index")?;
    let attempt: i64 = row.try_get("attempt")?;
    let work: String = row.try_get("work")?;
    let id: String = row.try_get("id")?;
    claim_of(&id, job_seq, index, attempt, &work).map(Some)
}

async fn job_by_seq(
    tx: &mut Transaction<'static, Postgres>,
    seq: i64,
) -> Result<Option<JobRecord>, QueueError> {
    let sql = concat!("SELECT ", job_columns!(), " FROM jobs WHERE seq = $1");
    let row = sqlx::query(sql).bind(seq).fetch_optional(&mut **tx).await?;
    row.as_ref().map(job_of).transpose()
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
            let row = sqlx::query(CLAIM)
                .bind(now)
                .bind(now.saturating_add(self.lease_ms()))
                .fetch_optional(&self.pool)
                .await?;
            match row {
                Some(row) => claim_in(&row),
                None => Ok(None),
            }
        })
    }

    fn complete_run<'a>(
        &'a self,
        claim: &'a ClaimedRun,
        output: RunOutput,
    ) -> QueueFuture<'a, bool> {
        Box::pin(async move {
            let row = completion(COMPLETE, claim, output, now_ms())
                .fetch_one(&self.pool)
                .await?;
            self.finished(claim, &row).await
        })
    }

    fn complete_and_claim<'a>(
        &'a self,
        claim: &'a ClaimedRun,
        output: RunOutput,
    ) -> QueueFuture<'a, (bool, Option<ClaimedRun>)> {
        Box::pin(async move {
            let now = now_ms();
            let row = completion(COMPLETE_AND_CLAIM, claim, output, now)
                .bind(now.saturating_add(self.lease_ms()))
                .fetch_one(&self.pool)
                .await?;
            let stored = self.finished(claim, &row).await?;
            Ok((stored, claim_in(&row)?))
        })
    }

    fn fail_run<'a>(&'a self, claim: &'a ClaimedRun, error: &'a str) -> QueueFuture<'a, bool> {
        Box::pin(async move {
            let message = format!("run {}: {error}", claim.index);
            let row = sqlx::query(FAIL)
                .bind(claim.job_key)
                .bind(i64::from(claim.index))
                .bind(claim.attempt)
                .bind("failed")
                .bind(now_ms())
                .bind(error)
                .bind(0_i64)
                .bind(1_i64)
                .bind(message)
                .fetch_one(&self.pool)
                .await?;
            self.finished(claim, &row).await
        })
    }

    fn cancel(&self, id: Uuid) -> QueueFuture<'_, Option<JobRecord>> {
        Box::pin(async move {
            let now = now_ms();
            let mut tx = self.pool.begin().await?;
            // No lock on the job yet: its queued runs are locked first, as a claim does
            // (the module doc's lock order). A job that turns final meanwhile has no queued
            // run left to drop.
            let row: Option<(i64, String)> =
                sqlx::query_as("SELECT seq, status FROM jobs WHERE id = $1")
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
            match job {
                Some(j) if j.status == Status::Cancelled && j.finished_at_ms.is_none() => {
                    // A run that ended while this cancel was open was read as in flight.
                    self.close_if_idle(seq).await?;
                    let mut tx = self.pool.begin().await?;
                    let job = job_by_seq(&mut tx, seq).await?;
                    tx.commit().await?;
                    Ok(job)
                }
                other => Ok(other),
            }
        })
    }

    fn delete(&self, id: Uuid) -> QueueFuture<'_, bool> {
        Box::pin(async move {
            // The runs before the job (the module doc's lock order); their results go with
            // them (ON DELETE CASCADE).
            let mut tx = self.pool.begin().await?;
            sqlx::query(
                "DELETE FROM job_runs WHERE job_seq = (SELECT seq FROM jobs WHERE id = $1)",
            )
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?;
            let n = sqlx::query("DELETE FROM jobs WHERE id = $1")
                .bind(id.to_string())
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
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
            let row = sqlx::query(RENEW)
                .bind(claim.job_key)
                .bind(i64::from(claim.index))
                .bind(claim.attempt)
                .bind(now.saturating_add(self.lease_ms()))
                .fetch_optional(&self.pool)
                .await?;
            let Some(row) = row else {
                return Ok(false);
            };
            let job_status: String = row.try_get("job_status")?;
            if status_of(&job_status)? != Status::Cancelled {
                return Ok(true);
            }
            // The job was cancelled: this run ends cancelled, and the job is finished when
            // it was the last one in flight.
            sqlx::query(DROP_CANCELLED)
                .bind(claim.job_key)
                .bind(i64::from(claim.index))
                .bind(claim.attempt)
                .bind(now)
                .execute(&self.pool)
                .await?;
            self.close_if_idle(claim.job_key).await?;
            Ok(false)
        })
    }
}
