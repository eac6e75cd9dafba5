//! Persistence: SQLite through sqlx with runtime queries (no live database or offline data
//! is needed to build). Writes go through one writer task that commits them in batches
//! ([`evaluations`]); reads use a small pool.

pub mod drivers;
pub mod evaluations;
pub mod jobs;

use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::ConnectOptions;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use tokio::sync::mpsc;

pub use evaluations::{Cursor, EvaluationRow, NewEvaluation};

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
        // The writer never checkpoints: an automatic checkpoint runs inside the commit that
        // crosses the threshold (1000 pages), copying the WAL into the database and syncing
        // it, and every evaluation queued behind that commit waits for it (the p99 tail at
        // half rate). `checkpoint_task` does it beside the writer instead: a passive
        // checkpoint takes no writer lock, so commits go on while it copies.
        let connection = options
            .clone()
            .pragma("wal_autocheckpoint", "0")
            .connect()
            .await
            .context("failed to open the writer's database connection")?;
        let (writer, jobs) = mpsc::channel(WRITE_QUEUE);
        tokio::spawn(evaluations::writer(connection, jobs));
        tokio::spawn(checkpoint_task(pool.clone(), CHECKPOINT_INTERVAL));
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

/// How often [`checkpoint_task`] copies the WAL into the database.
const CHECKPOINT_INTERVAL: Duration = Duration::from_millis(500);

/// `PRAGMA wal_checkpoint(PASSIVE)` every `interval` on a pool connection, until the pool
/// closes (spawn it): the writer's connection has automatic checkpoints off. A passive
/// checkpoint copies what no reader still needs and never blocks the writer; the WAL is
/// rewound from its start by the first commit after a checkpoint that copied everything.
pub async fn checkpoint_task(pool: SqlitePool, interval: Duration) {
    let mut ticker = tokio::time::interval(interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticker.tick().await;
        if pool.is_closed() {
            return;
        }
        if let Err(error) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .execute(&pool)
            .await
        {
            tracing::warn!(%error, "WAL checkpoint failed; retrying next interval");
        }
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
