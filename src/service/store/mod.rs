//! Persistence: SQLite through sqlx with runtime queries (no live database or offline data
//! is needed to build). Writes go through one writer task that commits them in batches
//! ([`evaluations`]); reads use a small pool. The same concerns on PostgreSQL are in the
//! `pg_*` modules; [`database`] chooses between the two.

pub mod assessments;
pub mod codec;
pub mod database;
pub mod drivers;
pub mod evaluations;
pub mod jobs;
pub mod pg_assessments;
pub mod pg_drivers;
pub mod pg_evaluations;
pub mod pg_jobs;
pub mod postgres;

use std::collections::HashMap;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::Duration;

use anyhow::Context;
use sqlx::ConnectOptions;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use tokio::sync::mpsc;

pub use database::{Database, Pool};
pub use evaluations::{Cursor, EvaluationRow, NewEvaluation, Original};

use super::config::Retention;

/// How long a connection waits for a lock held by another before failing.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);
/// Depth of the writer's queue; handlers wait (back-pressure) when it is full.
const WRITE_QUEUE: usize = 8192;
/// Connections for reads.
const READ_CONNECTIONS: u32 = 4;

/// Failure of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite or sqlx failed.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// The writer task is gone (shutting down or crashed).
    #[error("the database writer is not running")]
    WriterGone,
    /// A stored row could not be decoded.
    #[error("corrupt stored evaluation: {0}")]
    Corrupt(String),
}

/// Handle to the database; cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    writer: mpsc::Sender<evaluations::WriteJob>,
}

/// Connection options for `url`: file created if missing, WAL, synchronous=NORMAL (a commit
/// survives a crash of the process; only an OS crash or power loss may lose the last
/// commits), a busy timeout, foreign keys on.
fn connect_options(url: &str) -> anyhow::Result<SqliteConnectOptions> {
    Ok(SqliteConnectOptions::from_str(url)
        .with_context(|| format!("invalid database URL {url:?}"))?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(BUSY_TIMEOUT)
        .foreign_keys(true))
}

impl Store {
    /// Open (creating if missing) the database at `url`, apply the migrations and start the
    /// writer task.
    pub async fn open(url: &str) -> anyhow::Result<Self> {
        Self::open_with(url, WalTuning::default()).await
    }

    /// [`Store::open`] with other checkpoint settings (tests use small ones).
    pub(crate) async fn open_with(url: &str, wal: WalTuning) -> anyhow::Result<Self> {
        let options = connect_options(url)?;
        let pool = SqlitePoolOptions::new()
            .max_connections(READ_CONNECTIONS)
            .connect_with(options.clone())
            .await
            .with_context(|| format!("failed to open the database {url:?}"))?;
        sqlx::migrate!("./migrations")
            .run(&pool)
            .await
            .context("failed to apply the database migrations")?;
        // The writer never checkpoints on its own: an automatic checkpoint runs inside the
        // commit that crosses the threshold (1000 pages), copying the WAL into the database
        // and syncing it, and every evaluation queued behind that commit waits for it (the
        // p99 tail at half rate). `checkpoint_task` does the bulk beside the writer instead,
        // and the writer finishes only the tail (see `TailCheckpoint`). The WAL file is cut
        // back to `WAL_SIZE_LIMIT` when it restarts after a burst.
        let connection = options
            .clone()
            .pragma("wal_autocheckpoint", "0")
            .pragma("journal_size_limit", WAL_SIZE_LIMIT.to_string())
            .connect()
            .await
            .context("failed to open the writer's database connection")?;
        let (writer, jobs) = mpsc::channel(WRITE_QUEUE);
        let tail = TailCheckpoint::default();
        tokio::spawn(evaluations::writer(connection, jobs, tail.clone()));
        tokio::spawn(checkpoint_task(
            pool.clone(),
            database_file(&options),
            wal.checkpoint_interval,
            tail,
            wal.tail_frames,
        ));
        Ok(Self { pool, writer })
    }

    /// `SELECT 1`: is the database reachable?
    pub async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// The pool for reads.
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Delete what `retention` does not keep; returns how many evaluations were deleted.
    pub async fn apply_retention(&self, retention: Retention) -> Result<u64, StoreError> {
        evaluations::prune(&self.pool, retention).await
    }
}

/// How often [`checkpoint_task`] copies the WAL into the database. A pass copies what was
/// committed since the last one; at 500 ms that was about 4,000 frames (16 MB) at 5,000
/// evaluations/s, 30–50 ms of reading, writing and syncing during which the writer's
/// batches slowed to 10–18 ms. At 200 ms, after a saturation run, p99 at 5,000/s was 2.4–3.1 ms
/// and p99.9 6.2–9.9 ms, against 3.3–16.0 and 15–34 ms at 500 ms (100 ms: 2.1–2.3 and
/// 6.0–35 ms; three interleaved runs each, docs/performance.md, fifth stop).
const CHECKPOINT_INTERVAL: Duration = Duration::from_millis(200);
/// WAL frames (4 kB pages: 64 MB) a background checkpoint must find before it asks the
/// writer for the tail, about every 2.5 s at 5,000 evaluations/s (7,500 frames/s). The tail
/// holds the writer for its two syncs: 12–72 ms when the database's sync carried every page
/// the background passes had copied, 3–6 ms since [`checkpoint_task`] flushes the file after
/// each pass. Chosen (third stop, before that flush) against 1,000 frames (a tail every
/// 500 ms) and 65,536 (every 10 s, but p99.9 43–90 ms: longer stalls) (docs/performance.md).
const TAIL_CHECKPOINT_FRAMES: i64 = 16384;
/// Bytes the WAL file is cut back to when it restarts (SQLite's `journal_size_limit`).
const WAL_SIZE_LIMIT: i64 = 128 << 20;

/// Checkpoint settings of [`Store::open_with`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct WalTuning {
    /// How often the background checkpoint runs.
    pub checkpoint_interval: Duration,
    /// WAL frames past which the writer checkpoints the tail.
    pub tail_frames: i64,
}

impl Default for WalTuning {
    fn default() -> Self {
        Self {
            checkpoint_interval: CHECKPOINT_INTERVAL,
            tail_frames: TAIL_CHECKPOINT_FRAMES,
        }
    }
}

/// A request from [`checkpoint_task`] to the writer: checkpoint what the background
/// checkpoint could not reach, so that the WAL restarts from its beginning.
///
/// SQLite rewinds the WAL only when a write transaction starts and every frame in it has
/// been copied into the database. A passive checkpoint copies the frames that were committed
/// when it began; under a steady stream of commits new ones always arrive while it copies
/// (20–40 ms at 7,000 evaluations/s), so the condition never held and the WAL grew without
/// bound: 1.1 GB after 33 s at 7,000/s, every commit extending the file (block allocation,
/// journal updates) instead of overwriting blocks already allocated. The writer is the only
/// connection that writes, so a checkpoint on its own connection between two batches copies
/// the tail, a few hundred frames, and its next commit restarts the log. A tail checkpoint
/// that finds the background one still running is asked for again after the next batch.
#[derive(Debug, Clone, Default)]
pub(crate) struct TailCheckpoint(Arc<AtomicBool>);

impl TailCheckpoint {
    pub(crate) fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether a tail checkpoint is due; clears the request.
    pub(crate) fn take(&self) -> bool {
        self.0.swap(false, Ordering::Relaxed)
    }
}

/// `PRAGMA wal_checkpoint(PASSIVE)` on `executor`: (busy, frames in the WAL, frames
/// checkpointed), as SQLite reports them. Used by [`checkpoint_task`] on a pool connection and
/// by the writer for the tail ([`TailCheckpoint`]).
pub(crate) async fn passive_checkpoint<'c, E>(executor: E) -> Result<(i64, i64, i64), sqlx::Error>
where
    E: sqlx::SqliteExecutor<'c>,
{
    sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
        .fetch_one(executor)
        .await
}

/// The database file itself, opened read-only for [`checkpoint_task`] to flush; `None` for
/// an in-memory database or one that cannot be opened (nothing is flushed then).
///
/// The descriptor is never closed before the process exits: SQLite holds POSIX advisory
/// locks on the database file, and closing any descriptor of a file drops every such lock
/// the process holds on it, so another process could then take the database for unused
/// (and, closing its last connection, checkpoint and delete the WAL). One descriptor per
/// database path is kept in a process-wide table.
fn database_file(options: &SqliteConnectOptions) -> Option<Arc<std::fs::File>> {
    static FILES: OnceLock<Mutex<HashMap<PathBuf, Arc<std::fs::File>>>> = OnceLock::new();
    let path = std::fs::canonicalize(options.get_filename()).ok()?;
    let mut files = FILES
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(PoisonError::into_inner);
    if let Some(file) = files.get(&path) {
        return Some(Arc::clone(file));
    }
    let file = Arc::new(std::fs::File::open(&path).ok()?);
    files.insert(path, Arc::clone(&file));
    Some(file)
}

/// `PRAGMA wal_checkpoint(PASSIVE)` every `interval` on a pool connection, until the pool
/// closes (spawn it): the writer's connection has automatic checkpoints off. A passive
/// checkpoint copies what no reader still needs and never blocks the writer. When it finds
/// a large WAL, it asks the writer for the tail ([`TailCheckpoint`]).
///
/// After each pass that copied frames, the task flushes the database file (`fdatasync`).
/// SQLite syncs the database only when a checkpoint reaches the end of the WAL, which under
/// a stream of commits only the writer's tail checkpoint does, so that one sync carried
/// every page the passes had copied since the previous tail: 26–72 ms every 2.5 s at
/// 5,000 evaluations/s, with every evaluation queued behind it (docs/performance.md, fifth
/// stop). Flushed here, beside the writer, the tail's sync finds only its own pages. An extra
/// sync changes nothing about what survives a crash; SQLite still makes its own.
pub(crate) async fn checkpoint_task(
    pool: SqlitePool,
    database: Option<Arc<std::fs::File>>,
    interval: Duration,
    tail: TailCheckpoint,
    tail_frames: i64,
) {
    let mut ticker = tokio::time::interval(interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut copied_before = 0;
    loop {
        ticker.tick().await;
        if pool.is_closed() {
            return;
        }
        // (busy, frames in the WAL, frames checkpointed), both counted up to the last commit
        // this checkpoint saw; -1 when not in WAL mode. Frames committed since are not
        // counted, so a large WAL is the sign that it has not restarted for a while.
        match passive_checkpoint(&pool).await {
            Ok((_, frames, copied)) => {
                // `copied` counts from the WAL's start; a change (up, or down after the WAL
                // restarted) means this pass wrote pages into the database.
                let new_pages = copied != copied_before;
                copied_before = copied;
                if let Some(file) = database.as_ref().filter(|_| new_pages) {
                    flush(Arc::clone(file)).await;
                }
                if frames >= tail_frames {
                    tail.request();
                }
            }
            Err(error) => {
                tracing::warn!(%error, "WAL checkpoint failed; retrying next interval");
            }
        }
    }
}

/// `fdatasync` of `file` on the blocking pool; a failure is logged (SQLite's own syncs still
/// run).
async fn flush(file: Arc<std::fs::File>) {
    match tokio::task::spawn_blocking(move || file.sync_data()).await {
        Ok(Ok(())) => {}
        Ok(Err(error)) => tracing::warn!(%error, "flushing the database file failed"),
        Err(error) => tracing::warn!(%error, "the database flush task failed"),
    }
}

/// Run [`Store::apply_retention`] every `interval`, forever (spawn it).
pub async fn retention_task(store: Store, retention: Retention, interval: Duration) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_flush_descriptor_per_database_kept_for_the_process() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().join("flush.db");
        std::fs::write(&path, b"").expect("the file");
        let url = format!("sqlite://{}", path.display());
        let options = connect_options(&url).expect("options");
        let first = database_file(&options).expect("the file opens");
        // The same file by another spelling of its path: the same descriptor.
        let other = format!("sqlite://{}/./flush.db", dir.path().display());
        let second =
            database_file(&connect_options(&other).expect("options")).expect("the file opens");
        assert!(Arc::ptr_eq(&first, &second));
        // Dropping every handle given out leaves the table's: the descriptor stays open.
        drop((first, second));
        let again = database_file(&options).expect("the file opens");
        assert!(Arc::strong_count(&again) >= 2);
        let missing = connect_options("sqlite://no/such/dir/x.db").expect("options");
        assert!(database_file(&missing).is_none());
    }
}
