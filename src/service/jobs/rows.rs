//! Reading the job queue's rows, the same for the SQLite queue ([`super::sqlite_queue`])
//! and the PostgreSQL one ([`super::pg_queue`]): both keep the same columns (migrations
//! 0002 and postgres/0002) and read them through the store's [`Columns`]. Their SQL stays
//! apart (placeholders, locking, leases); see [`crate::service::store::shared`].

use uuid::Uuid;

use super::plan::RunWork;
use super::queue::{ClaimedRun, JobRecord, QueueError, RunRecord, Status, StoredTrace};
use crate::service::store::shared::Columns;

/// The job's columns, with the count of its cancelled runs (the primary key of `job_runs`
/// starts with `job_seq`, so the count reads one job's rows); what [`job_of`] reads. A run
/// is cancelled only with its job (in the cancel's transaction, or by a heartbeat after
/// it), so only a cancelled job's runs are counted: reading the progress of a job that was
/// not cancelled does not scan its runs.
macro_rules! job_columns {
    () => {
        "seq, id, status, total, completed, failed, \
         CASE WHEN jobs.status = 'cancelled' THEN \
           (SELECT count(*) FROM job_runs r \
            WHERE r.job_seq = jobs.seq AND r.status = 'cancelled') \
         ELSE 0 END AS cancelled, created_at, started_at, finished_at, error"
    };
}
pub(crate) use job_columns;

/// Stored data that does not decode.
pub(crate) fn corrupt(what: impl std::fmt::Display) -> QueueError {
    QueueError::Corrupt(what.to_string())
}

/// A stored status name.
pub(crate) fn status_of(s: &str) -> Result<Status, QueueError> {
    Status::parse(s).ok_or_else(|| corrupt(format!("unknown status {s:?}")))
}

/// A run's stored work (JSON text).
pub(crate) fn work_of(text: &str) -> Result<RunWork, QueueError> {
    serde_json::from_str(text).map_err(|e| corrupt(format!("a stored run: {e}")))
}

/// A row of [`job_columns`].
pub(crate) fn job_of(row: &impl Columns) -> Result<JobRecord, QueueError> {
    let id = row.text("id")?;
    let count = |name: &str| -> Result<u64, QueueError> {
        let n = row.int(name)?;
        u64::try_from(n).map_err(corrupt)
    };
    Ok(JobRecord {
        id: Uuid::parse_str(&id).map_err(corrupt)?,
        status: status_of(&row.text("status")?)?,
        total: count("total")?,
        completed: count("completed")?,
        failed: count("failed")?,
        cancelled: count("cancelled")?,
        created_at_ms: row.int("created_at")?,
        started_at_ms: row.opt_int("started_at")?,
        finished_at_ms: row.opt_int("finished_at")?,
        error: row.opt_text("error")?,
        cursor: row.int("seq")?,
    })
}

/// A claim from the `job_seq, run_index, attempt, work` its `UPDATE … RETURNING` gave
/// (read before the claim commits) and the job's public id.
pub(crate) fn claim_of(
    job_id: &str,
    job_seq: i64,
    index: i64,
    attempt: i64,
    work: &str,
) -> Result<ClaimedRun, QueueError> {
    Ok(ClaimedRun {
        job_id: Uuid::parse_str(job_id).map_err(corrupt)?,
        job_key: job_seq,
        index: u32::try_from(index).map_err(corrupt)?,
        attempt,
        work: work_of(work)?,
    })
}

/// A row of `run_index, status, work, error, summary` (the summary from `run_results`,
/// null until the run succeeded).
pub(crate) fn run_of(row: &impl Columns) -> Result<RunRecord, QueueError> {
    let index = row.int("run_index")?;
    Ok(RunRecord {
        index: u32::try_from(index).map_err(corrupt)?,
        status: status_of(&row.text("status")?)?,
        work: work_of(&row.text("work")?)?,
        summary: row.opt_text("summary")?,
        error: row.opt_text("error")?,
    })
}

/// A row of `summary, trace, trace_rows` of `run_results`.
pub(crate) fn trace_of(row: &impl Columns) -> Result<StoredTrace, QueueError> {
    let rows = row.int("trace_rows")?;
    Ok(StoredTrace {
        summary: row.text("summary")?,
        trace_gz: row.bytes("trace")?,
        rows: u64::try_from(rows).unwrap_or(0),
    })
}
