//! Stored evaluations on PostgreSQL (migrations/postgres/0003): the batching writer, reads
//! by id and by session with the SQLite store's cursors, retention.
//!
//! As with SQLite, an evaluation's response is sent after its row has committed, and
//! `synchronous_commit` is on for every connection ([`super::postgres::connect`]), so the
//! commit has reached the server's WAL on disk. The handlers queue rows to one writer task,
//! which takes whatever is queued (up to [`MAX_BATCH`]) and inserts it with one statement,
//! `INSERT … SELECT FROM unnest($1, …, $9)`: nine array parameters whatever the batch size,
//! so the statement is prepared once per connection and a batch is one round trip and one
//! commit. Up to [`IN_FLIGHT`] batches commit at once, each on a connection the writer keeps
//! for itself (taken from the pool once and detached, so a process has up to the pool's
//! size plus [`IN_FLIGHT`] connections): a commit waits for the WAL flush, and the next batch
//! gathers and goes meanwhile (the server flushes concurrent commits together). Several
//! `serve` processes insert into the same table; their ids are UUID v7 and unique, and `seq`
//! is drawn from one identity sequence.

use std::time::{Duration, Instant};

use sqlx::Connection;
use sqlx::postgres::{PgConnection, PgPool};
use tokio::sync::mpsc;
use uuid::Uuid;

use super::postgres::IDLE_PING;
use super::shared::{
    WriteJob, after_or_start, evaluation_columns, evaluation_of, original_of, v7_lower_bound,
};
use super::{Cursor, EvaluationRow, NewEvaluation, Original, Retention, StoreError};
use crate::service::clock::now_ms;

/// Most rows in one statement.
const MAX_BATCH: usize = 1024;
/// Batches committing at once.
const IN_FLIGHT: usize = 4;
/// Depth of the writer's queue; handlers wait (back-pressure) when it is full.
const WRITE_QUEUE: usize = 8192;
/// Most rows deleted in one retention statement.
const PRUNE_CHUNK: i64 = 5000;

const INSERT: &str = "INSERT INTO evaluations \
     (id, session, time, created_at, model_version, request, response, original, \
     original_media_type) \
     SELECT * FROM unnest($1::bytea[], $2::text[], $3::float8[], $4::int8[], $5::text[], \
     $6::bytea[], $7::bytea[], $8::bytea[], $9::text[])";

/// The evaluations of a PostgreSQL database; cheap to clone.
#[derive(Debug, Clone)]
pub struct PgStore {
    pool: PgPool,
    writer: mpsc::Sender<WriteJob>,
}

impl PgStore {
    /// Start the writer on `pool` (connected and migrated by [`super::postgres::connect`]).
    /// Needs a Tokio runtime.
    pub fn start(pool: PgPool) -> Self {
        let (writer, jobs) = mpsc::channel(WRITE_QUEUE);
        tokio::spawn(writer_task(pool.clone(), jobs));
        Self { pool, writer }
    }

    /// The pool.
    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    /// `SELECT 1`: is the database reachable?
    pub async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// Store `row`; returns once its batch has committed.
    pub async fn insert(&self, row: NewEvaluation) -> Result<(), StoreError> {
        WriteJob::queue(&self.writer, row).await
    }

    /// The evaluation `id`, if stored.
    pub async fn get(&self, id: Uuid) -> Result<Option<EvaluationRow>, StoreError> {
        let sql = concat!(
            "SELECT ",
            evaluation_columns!(),
            " FROM evaluations WHERE id = $1"
        );
        let row = sqlx::query(sql)
            .bind(id.as_bytes().as_slice())
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(evaluation_of).transpose()
    }

    /// The body of evaluation `id` as received: its original when it was not tdsteer's
    /// JSON, else the request JSON; `None` when no such evaluation is stored.
    pub async fn get_original(&self, id: Uuid) -> Result<Option<Original>, StoreError> {
        let row = sqlx::query(
            "SELECT original_media_type, coalesce(original, request) AS body \
             FROM evaluations WHERE id = $1",
        )
        .bind(id.as_bytes().as_slice())
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(original_of).transpose()
    }

    /// Up to `limit` evaluations of `session` after `after`, in time order (ties by
    /// insertion).
    pub async fn session_page(
        &self,
        session: &str,
        after: Option<Cursor>,
        limit: u32,
    ) -> Result<Vec<EvaluationRow>, StoreError> {
        let after = after_or_start(after);
        let sql = concat!(
            "SELECT ",
            evaluation_columns!(),
            " FROM evaluations WHERE session = $1 AND (time, seq) > ($2, $3) \
             ORDER BY time, seq LIMIT $4"
        );
        let rows = sqlx::query(sql)
            .bind(session)
            .bind(after.time)
            .bind(after.seq)
            .bind(i64::from(limit))
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(evaluation_of).collect()
    }

    /// Delete what `retention` does not keep, in chunks; returns the number deleted.
    pub async fn apply_retention(&self, retention: Retention) -> Result<u64, StoreError> {
        prune(&self.pool, retention).await
    }
}

/// One of the writer's [`IN_FLIGHT`] slots: the connection its last batch committed on,
/// kept out of the pool, and when that batch ended; `None` before the first batch and
/// after a failed one.
type Slot = Option<(PgConnection, Instant)>;

/// The writer: takes what is queued, up to [`MAX_BATCH`] rows, and inserts it on one of
/// its connections, at most [`IN_FLIGHT`] batches at once; each job is answered after its
/// batch commits or fails. A lost database fails the batches in flight (the handlers
/// answer 503) and the next batch tries a new connection. Ends when every [`PgStore`] is
/// dropped.
///
/// The writer keeps its connections instead of returning them to the pool after each
/// batch: sqlx pings a connection as it goes back (a round trip to a server busy with the
/// other batches), so a pooled batch was two round trips; a kept one is one.
async fn writer_task(pool: PgPool, mut jobs: mpsc::Receiver<WriteJob>) {
    // The free slots; a batch takes one and gives it back when it has committed or failed.
    let (free, mut slots) = mpsc::channel::<Slot>(IN_FLIGHT);
    for _ in 0..IN_FLIGHT {
        // Room for IN_FLIGHT, and nothing else sends yet.
        let _ = free.try_send(None);
    }
    loop {
        // A free slot first, so that rows queue up (and batch) while every slot commits.
        let Some(slot) = slots.recv().await else {
            return;
        };
        let mut batch = Vec::with_capacity(64);
        if jobs.recv_many(&mut batch, MAX_BATCH).await == 0 {
            return;
        }
        let pool = pool.clone();
        let free = free.clone();
        tokio::spawn(async move {
            let (result, slot) = write_batch(&pool, slot, &batch).await;
            // The channel has room for every slot, and the writer holds its receiver
            // until it ends (then nothing needs the slot).
            let _ = free.try_send(slot);
            let result = result.map_err(|e| e.to_string());
            if let Err(error) = &result {
                tracing::error!(%error, rows = batch.len(), "failed to store a batch of evaluations");
            }
            for job in batch {
                // The handler may have gone (client disconnected); nothing to tell then.
                let _ = job.done.send(result.clone());
            }
        });
    }
}

/// The connection for a batch: the slot's, pinged first if it has been idle for
/// [`IDLE_PING`] (as the pool does with its own) and dropped if that fails; else one taken
/// from the pool and detached from it (the pool may open another in its place). Fails when
/// the pool is closed, as the pool's own statements do.
async fn connection(pool: &PgPool, slot: Slot) -> Result<PgConnection, sqlx::Error> {
    if pool.is_closed() {
        return Err(sqlx::Error::PoolClosed);
    }
    if let Some((mut connection, since)) = slot {
        if since.elapsed() < IDLE_PING || connection.ping().await.is_ok() {
            return Ok(connection);
        }
    }
    Ok(pool.acquire().await?.detach())
}

/// One `INSERT … SELECT FROM unnest(…)` for the batch on the slot's connection: atomic on
/// its own (autocommit), one round trip. Returns the slot to keep: the connection after a
/// commit, nothing after a failure (a connection whose statement failed is not reused).
async fn write_batch(
    pool: &PgPool,
    slot: Slot,
    batch: &[WriteJob],
) -> (Result<(), sqlx::Error>, Slot) {
    let mut connection = match connection(pool, slot).await {
        Ok(connection) => connection,
        Err(error) => return (Err(error), None),
    };
    match insert(&mut connection, batch).await {
        Ok(()) => (Ok(()), Some((connection, Instant::now()))),
        Err(error) => (Err(error), None),
    }
}

/// The batch's rows as the nine arrays of [`INSERT`], inserted on `connection`.
async fn insert(connection: &mut PgConnection, batch: &[WriteJob]) -> Result<(), sqlx::Error> {
    let n = batch.len();
    let mut ids = Vec::with_capacity(n);
    let mut sessions = Vec::with_capacity(n);
    let mut times = Vec::with_capacity(n);
    let mut created = Vec::with_capacity(n);
    let mut versions = Vec::with_capacity(n);
    let mut requests = Vec::with_capacity(n);
    let mut responses = Vec::with_capacity(n);
    let mut originals = Vec::with_capacity(n);
    let mut media_types = Vec::with_capacity(n);
    for WriteJob { row, .. } in batch {
        ids.push(row.id.as_bytes().as_slice());
        sessions.push(row.session.as_deref());
        times.push(row.time.unwrap_or(f64::INFINITY));
        created.push(row.created_at_ms);
        versions.push(row.model_version.as_str());
        requests.push(row.request.as_slice());
        responses.push(row.response.as_slice());
        originals.push(row.original.as_ref().map(|o| o.bytes.as_slice()));
        media_types.push(row.original.as_ref().map(|o| o.media_type.as_str()));
    }
    sqlx::query(INSERT)
        .bind(ids)
        .bind(sessions)
        .bind(times)
        .bind(created)
        .bind(versions)
        .bind(requests)
        .bind(responses)
        .bind(originals)
        .bind(media_types)
        .execute(connection)
        .await
        .map(drop)
}

/// Delete what `retention` does not keep, [`PRUNE_CHUNK`] rows a statement.
async fn prune(pool: &PgPool, retention: Retention) -> Result<u64, StoreError> {
    let mut deleted = 0;
    match retention {
        Retention::MaxCount(keep) => {
            let offset = i64::try_from(keep.saturating_sub(1)).unwrap_or(i64::MAX);
            let oldest_kept: Option<i64> = sqlx::query_scalar(
                "SELECT seq FROM evaluations ORDER BY seq DESC LIMIT 1 OFFSET $1",
            )
            .bind(offset)
            .fetch_optional(pool)
            .await?;
            let Some(oldest_kept) = oldest_kept else {
                return Ok(0);
            };
            loop {
                let n = sqlx::query(
                    "DELETE FROM evaluations WHERE seq IN \
                     (SELECT seq FROM evaluations WHERE seq < $1 ORDER BY seq LIMIT $2)",
                )
                .bind(oldest_kept)
                .bind(PRUNE_CHUNK)
                .execute(pool)
                .await?
                .rows_affected();
                deleted += n;
                if n == 0 {
                    break;
                }
            }
        }
        Retention::MaxAge(age) => {
            let cutoff =
                now_ms().saturating_sub(i64::try_from(age.as_millis()).unwrap_or(i64::MAX));
            let bound = v7_lower_bound(cutoff);
            loop {
                let n = sqlx::query(
                    "DELETE FROM evaluations WHERE seq IN \
                     (SELECT seq FROM evaluations WHERE id < $1 LIMIT $2)",
                )
                .bind(bound.as_slice())
                .bind(PRUNE_CHUNK)
                .execute(pool)
                .await?
                .rows_affected();
                deleted += n;
                if n == 0 {
                    break;
                }
            }
        }
    }
    Ok(deleted)
}

/// Run [`PgStore::apply_retention`] every `interval`, forever (spawn it). Every `serve`
/// process on the database runs one; their deletes of the same rows simply find fewer.
pub async fn retention_task(store: PgStore, retention: Retention, interval: Duration) {
    let mut ticker = tokio::time::interval(interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticker.tick().await;
        match store.apply_retention(retention).await {
            Ok(0) => {}
            Ok(deleted) => tracing::info!(deleted, ?retention, "retention pruned evaluations"),
            Err(error) => tracing::warn!(%error, "retention failed; retrying next interval"),
        }
    }
}
