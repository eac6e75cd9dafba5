//! Persistence: SQLite through sqlx with runtime queries (no live database or offline data
//! is needed to build). Writes go through one writer task that commits them in batches
//! ([`evaluations`]); reads use a small pool. The same concerns on PostgreSQL are in the
//! `pg_*` modules; [`database`] chooses between the two.
//!
//! Each backend writes its own SQL (placeholders, locking and batching differ); reading a
//! row into the store's types is written once, for a row of either backend, in [`shared`],
//! with the column lists those reads expect. The job queue's two backends use the same
//! pools but live with the jobs engine (`crate::service::jobs`), which depends on the
//! store; the store depends on neither the jobs engine nor the configuration.

pub mod assessments;
pub mod codec;
pub mod database;
pub mod drivers;
pub mod evaluations;
pub mod pg_assessments;
pub mod pg_drivers;
pub mod pg_evaluations;
pub mod postgres;
pub mod shared;

use std::collections::HashMap;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::Duration;

use anyhow::Context;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{ConnectOptions, Connection};
use tokio::sync::mpsc;

pub use database::{Database, Pool};
pub use evaluations::{Cursor, EvaluationRow, NewEvaluation, Original};

/// How long a connection waits for a lock held by another before failing.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);
/// Depth of the writer's queue; handlers wait (back-pressure) when it is full.
const WRITE_QUEUE: usize = 8192;
/// Connections for reads.
const READ_CONNECTIONS: u32 = 4;

/// How long stored evaluations are kept (`--retain-evaluations`, parsed by the
/// configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retention {
    /// Delete evaluations created longer ago than this.
    MaxAge(Duration),
    /// Keep only the newest this many evaluations.
    MaxCount(u64),
}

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
    writer: mpsc::Sender<shared::WriteJob>,
    writer_task: Arc<WriterTask>,
}

/// The writer task's stop signal and its handle, for [`Store::close`].
#[derive(Debug)]
struct WriterTask {
    /// Set once: the writer takes no more rows, writes those queued and closes.
    stop: tokio::sync::watch::Sender<bool>,
    /// Taken by the first [`Store::close`].
    handle: tokio::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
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
        Self::open_with(url, WalTuning::default(), None).await
    }

    /// [`Store::open`] keeping `retention`: its first pass runs here, before the writer
    /// starts, and a bound by count is then kept by the writer itself, after every batch
    /// ([`evaluations::CountBound`]). A bound by age is left to [`retention_task`].
    pub async fn open_retaining(url: &str, retention: Option<Retention>) -> anyhow::Result<Self> {
        Self::open_with(url, WalTuning::default(), retention).await
    }

    /// [`Store::open`] with other checkpoint settings (tests use small ones).
    pub(crate) async fn open_with(
        url: &str,
        wal: WalTuning,
        retention: Option<Retention>,
    ) -> anyhow::Result<Self> {
        supported_scheme(url)?;
        let options = connect_options(url)?;
        // Read only, and before anything else: a file that is not tdsteer's is refused as
        // it was found (no switch to WAL, no migration table).
        refuse_foreign(&options, url).await?;
        // A database on a full disk is refused whatever SQLite would make of it: a file
        // whose WAL and index a previous process left opens, migrates and serves with no
        // byte to spare, and then fails every write.
        let path = options.get_filename();
        if path != std::path::Path::new(":memory:") && file_system_full(path) {
            anyhow::bail!(
                "failed to open the database {url:?}: {} (less than {} kB free on its file \
                 system)",
                Fault::DiskFull.describe(),
                FULL_BELOW / 1024
            );
        }
        // The pool's connections write too (assessments, profiles, jobs). SQLite's default
        // has the commit that leaves 1,000 frames in the WAL checkpoint it inline, with two
        // syncs; at 200 stored assessments/s (12 kB a row) that was one commit every 1.5 s
        // held 3-6 ms. `checkpoint_task` copies the WAL every `checkpoint_interval` anyway,
        // so a pool commit checkpoints only what it leaves past the writer's tail threshold,
        // which rewinds a WAL that only the pool writes to (the writer's tail needs a batch).
        let pool = SqlitePoolOptions::new()
            .max_connections(READ_CONNECTIONS)
            .connect_with(
                options
                    .clone()
                    .pragma("wal_autocheckpoint", wal.tail_frames.to_string()),
            )
            .await
            .map_err(|e| open_error(&options, "failed to open the database", url, &e))?;
        sqlx::migrate!("./migrations")
            .run(&pool)
            .await
            .map_err(|e| open_error(&options, "failed to apply the migrations to", url, &e))?;
        let mut count_bound = None;
        if let Some(retention) = retention {
            let started = std::time::Instant::now();
            let deleted = evaluations::prune(&pool, retention)
                .await
                .map_err(|e| open_error(&options, "failed to apply retention to", url, &e))?;
            if deleted > 0 {
                tracing::info!(
                    deleted,
                    ?retention,
                    millis = started.elapsed().as_millis(),
                    "retention's first pass pruned evaluations"
                );
            }
            if let Retention::MaxCount(keep) = retention {
                count_bound = Some(evaluations::CountBound::start(&pool, keep).await.map_err(
                    |e| open_error(&options, "failed to count the evaluations in", url, &e),
                )?);
            }
        }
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
            .map_err(|e| {
                open_error(
                    &options,
                    "failed to open the writer's connection to",
                    url,
                    &e,
                )
            })?;
        let (writer, jobs) = mpsc::channel(WRITE_QUEUE);
        let (stop, stopped) = tokio::sync::watch::channel(false);
        let tail = TailCheckpoint::default();
        let handle = tokio::spawn(evaluations::writer(
            connection,
            jobs,
            stopped,
            tail.clone(),
            count_bound,
        ));
        tokio::spawn(checkpoint_task(
            pool.clone(),
            database_file(&options),
            wal.checkpoint_interval,
            tail,
            wal.tail_frames,
        ));
        Ok(Self {
            pool,
            writer,
            writer_task: Arc::new(WriterTask {
                stop,
                handle: tokio::sync::Mutex::new(Some(handle)),
            }),
        })
    }

    /// Close the database for a clean stop, waiting at most `limit`: the writer takes no
    /// more rows (a later insert fails with [`StoreError::WriterGone`]), commits those
    /// queued and closes its connection, then the pool closes its own. SQLite checkpoints
    /// the WAL into the database when its last connection closes and removes the WAL and
    /// its index, so a stopped service leaves the database as one file. Without this the
    /// connections closed on sqlx's threads as the process exited, which they could lose,
    /// leaving both behind (and a restart on a full disk then found its index already
    /// allocated). Returns whether everything closed within `limit`: a pool connection
    /// still held (a run's last write) keeps its pool open until then.
    pub async fn close(&self, limit: Duration) -> bool {
        let closing = async {
            self.writer_task.stop.send_replace(true);
            if let Some(handle) = self.writer_task.handle.lock().await.take()
                && let Err(error) = handle.await
            {
                tracing::warn!(%error, "the writer task failed");
            }
            self.pool.close().await;
        };
        tokio::time::timeout(limit, closing).await.is_ok()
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

/// Run [`Store::apply_retention`] every `interval`, forever (spawn it), for a bound by age.
/// A bound by count returns at once: the writer keeps it after every batch, and its first
/// pass ran when the store opened ([`Store::open_retaining`]); a pass here, on another
/// connection, would only contend with the writer for the write lock.
pub async fn retention_task(store: Store, retention: Retention, interval: Duration) {
    if let Retention::MaxCount(_) = retention {
        return;
    }
    let mut ticker = tokio::time::interval(interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The first tick is immediate and the store's opening has just pruned.
    ticker.tick().await;
    loop {
        ticker.tick().await;
        match store.apply_retention(retention).await {
            Ok(0) => {}
            Ok(deleted) => tracing::info!(deleted, ?retention, "retention pruned evaluations"),
            Err(error) => tracing::warn!(%error, "retention failed; retrying next interval"),
        }
    }
}

/// What a failing database means, told without SQLite's or sqlx's own text (which names
/// internals and is logged instead): the kind of failure, read from SQLite's result code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// `SQLITE_FULL`, or `ENOSPC` from the file system.
    DiskFull,
    /// `SQLITE_BUSY` or `SQLITE_LOCKED`: another connection holds the lock past the busy
    /// timeout.
    Locked,
    /// No pooled connection came free in time: every one busy, or (PostgreSQL) none could
    /// be opened to the server.
    PoolTimeout,
    /// `SQLITE_READONLY`: the file or its directory cannot be written.
    ReadOnly,
    /// `SQLITE_IOERR`: reading or writing the file failed.
    Io,
    /// `SQLITE_CANTOPEN`: the file cannot be opened.
    CannotOpen,
    /// `SQLITE_CORRUPT` or `SQLITE_NOTADB`.
    Corrupt,
    /// The server cannot be reached (PostgreSQL) or the connection broke.
    Unreachable,
    /// Anything else.
    Other,
}

impl Fault {
    /// The kind of failure an error's text names: the `(code: N)` sqlx writes for SQLite
    /// (the writer reports its failures as text), else a few words of the OS's.
    pub fn of_message(text: &str) -> Self {
        if let Some(code) = text
            .split("(code: ")
            .nth(1)
            .and_then(|rest| rest.split(')').next())
            .and_then(|code| code.parse::<i32>().ok())
        {
            return Self::of_sqlite_code(code);
        }
        let lower = text.to_ascii_lowercase();
        if lower.contains("no space left") || lower.contains("os error 28") {
            Self::DiskFull
        } else if lower.contains("pool timed out") {
            Self::PoolTimeout
        } else if lower.contains("connection refused") || lower.contains("broken pipe") {
            Self::Unreachable
        } else {
            Self::Other
        }
    }

    /// By the primary result code (the low byte of an extended one).
    fn of_sqlite_code(code: i32) -> Self {
        match code & 0xff {
            13 => Self::DiskFull,
            5 | 6 => Self::Locked,
            8 => Self::ReadOnly,
            10 => Self::Io,
            14 => Self::CannotOpen,
            11 | 26 => Self::Corrupt,
            _ => Self::Other,
        }
    }

    /// What a client or an operator is told.
    pub fn describe(self) -> &'static str {
        match self {
            Self::DiskFull => "disk full: no space left for the database",
            Self::Locked => "the database is locked by another connection",
            Self::PoolTimeout => {
                "no database connection came free in time (the database is busy, or its \
                 server cannot be reached)"
            }
            Self::ReadOnly => "the database cannot be written (read-only file or directory)",
            Self::Io => "the database file could not be read or written (I/O error)",
            Self::CannotOpen => "the database file cannot be opened",
            Self::Corrupt => "the database file is corrupt or not a database",
            Self::Unreachable => "the database cannot be reached",
            Self::Other => "the database failed",
        }
    }
}

/// Only SQLite URLs (`sqlite://…`, `sqlite:…`) are opened here: any other scheme is named
/// in the error, rather than taken for a file name ("unable to open database file").
fn supported_scheme(url: &str) -> anyhow::Result<()> {
    if url.starts_with("sqlite:") {
        return Ok(());
    }
    if let Some((scheme, _)) = url.split_once("://") {
        if postgres::is_postgres_url(url) {
            anyhow::bail!(
                "--database {}: evaluations and driver profiles are stored in SQLite; give \
                 the PostgreSQL URL as --jobs-database and a sqlite://… URL as --database",
                postgres::redact(url)
            );
        }
        anyhow::bail!(
            "--database: unsupported scheme {scheme:?} in {}: use sqlite://PATH",
            postgres::redact(url)
        );
    }
    Ok(())
}

/// Refuse, without writing anything to it, a database file that has tables but no
/// migration history of tdsteer's (another program's file, perhaps with an `evaluations`
/// table of its own), or one whose history names migrations this build does not have. A
/// missing or empty file, or tdsteer's own, passes. The file is read on a read-only
/// connection with no journal-mode change, so a rollback-journal file stays one.
async fn refuse_foreign(options: &SqliteConnectOptions, url: &str) -> anyhow::Result<()> {
    let path = options.get_filename();
    if path == std::path::Path::new(":memory:")
        || std::fs::metadata(path).map_or(true, |m| m.len() == 0)
    {
        return Ok(());
    }
    let mut connection = SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .busy_timeout(BUSY_TIMEOUT)
        .connect()
        .await
        .map_err(|e| open_error(options, "failed to open the database", url, &e))?;
    let tables: Result<Vec<String>, sqlx::Error> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' \
         ORDER BY name",
    )
    .fetch_all(&mut connection)
    .await;
    let tables = match tables {
        Ok(tables) => tables,
        Err(e) => {
            let _ = connection.close().await;
            return Err(open_error(options, "failed to read the database", url, &e));
        }
    };
    let history = if tables.iter().any(|t| t == "_sqlx_migrations") {
        sqlx::query_scalar::<_, i64>("SELECT version FROM _sqlx_migrations ORDER BY version")
            .fetch_all(&mut connection)
            .await
            .ok()
    } else {
        None
    };
    let _ = connection.close().await;
    let shown = path.display();
    match history {
        None if !tables.is_empty() => anyhow::bail!(
            "refusing to use {shown} as tdsteer's database: it has tables ({}) but no \
             migration history of tdsteer's (no _sqlx_migrations table), so it is not a \
             database tdsteer made; nothing in it was changed. Give --database a new file, \
             or tdsteer's own",
            tables.join(", ")
        ),
        Some(versions) => {
            let known: Vec<i64> = sqlx::migrate!("./migrations")
                .iter()
                .map(|m| m.version)
                .collect();
            let unknown: Vec<String> = versions
                .iter()
                .filter(|v| !known.contains(v))
                .map(i64::to_string)
                .collect();
            if !unknown.is_empty() {
                anyhow::bail!(
                    "refusing to use {shown}: its migration history has migrations this \
                     tdsteer does not know ({}): a newer tdsteer's database, or another \
                     program's; nothing in it was changed",
                    unknown.join(", ")
                );
            }
            Ok(())
        }
        None => Ok(()),
    }
}

/// An error opening the database at `url`, told as its [`Fault`] first (with "disk full"
/// whenever the database's file system has no space left, whatever SQLite reported: a
/// write of the shared-memory index on a full disk is `SQLITE_IOERR_SHMSIZE`, "disk I/O
/// error"), then the underlying error.
fn open_error(
    options: &SqliteConnectOptions,
    what: &str,
    url: &str,
    error: &dyn std::fmt::Display,
) -> anyhow::Error {
    let text = error.to_string();
    let mut fault = Fault::of_message(&text);
    if fault != Fault::DiskFull && file_system_full(options.get_filename()) {
        fault = Fault::DiskFull;
    }
    anyhow::anyhow!("{what} {url:?}: {} ({text})", fault.describe())
}

/// Whether the file system holding `path` (or its directory, for a file not yet created)
/// has less than 64 kB left for this process (root may use the reserved blocks).
#[cfg(unix)]
pub(crate) fn file_system_full(path: &std::path::Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let dir = match path.parent() {
        Some(parent) if !path.exists() && !parent.as_os_str().is_empty() => parent,
        _ if path.exists() => path,
        _ => std::path::Path::new("."),
    };
    let Ok(c_path) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: `c_path` is a valid NUL-terminated string and `stat` a zeroed out-parameter
    // that statvfs fills; nothing is kept past the call.
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c_path.as_ptr(), &mut stat) } != 0 {
        return false;
    }
    // SAFETY: geteuid has no preconditions.
    let blocks = if unsafe { libc::geteuid() } == 0 {
        stat.f_bfree
    } else {
        stat.f_bavail
    };
    blocks.saturating_mul(stat.f_frsize) < FULL_BELOW
}

/// Free bytes below which [`file_system_full`] calls a file system full: less than a WAL
/// index (32 kB) and a few pages.
const FULL_BELOW: u64 = 64 * 1024;

/// Never known to be full where statvfs is not available.
#[cfg(not(unix))]
pub(crate) fn file_system_full(_path: &std::path::Path) -> bool {
    false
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

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn commits_of_the_pool_alone_checkpoint_at_the_tail_threshold_and_rewind_the_wal() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let url = format!("sqlite://{}", dir.path().join("pool.db").display());
        // No background pass during the run (its first tick is at the start): only the
        // commits' own checkpoints are under test, and a pass holding the checkpoint lock
        // through a slow sync would make them find it busy and the WAL grow past the bound.
        let wal = WalTuning {
            checkpoint_interval: Duration::from_secs(3600),
            tail_frames: 256,
        };
        let store = Store::open_with(&url, wal, None)
            .await
            .expect("the store opens");
        let pool = store.pool().clone();
        // Every connection of the pool holds the threshold, not SQLite's 1,000.
        for _ in 0..READ_CONNECTIONS {
            let mut connection = pool.acquire().await.expect("a connection");
            let (frames,): (i64,) = sqlx::query_as("PRAGMA wal_autocheckpoint")
                .fetch_one(&mut *connection)
                .await
                .expect("the pragma");
            assert_eq!(frames, 256);
        }
        sqlx::query("CREATE TABLE scratch (body BLOB NOT NULL)")
            .execute(&pool)
            .await
            .expect("a table");
        // 4 MB of incompressible rows, one commit each, from one task through the pool: the
        // evaluations' writer never runs, so it never checkpoints a tail. (Four tasks at
        // once rewind it less often: a rewind needs a moment without readers, and a
        // connection waiting for the write lock reads. 16 MB that way left a WAL of 10.5 MB
        // at this threshold and 15.2 MB at SQLite's default 1,000, against 32 MB without
        // rewinding.)
        const TASKS: u64 = 1;
        const ROWS: usize = 1000;
        const BODY: usize = 4000;
        let tasks = (0..TASKS).map(|task| {
            let pool = pool.clone();
            tokio::spawn(async move {
                for row in 0..ROWS as u64 {
                    sqlx::query("INSERT INTO scratch (body) VALUES (?)")
                        .bind(codec::noise(BODY, task << 32 | row))
                        .execute(&pool)
                        .await
                        .expect("every row commits");
                }
            })
        });
        for task in futures::future::join_all(tasks).await {
            task.expect("the writing task ends");
        }
        let written = TASKS * (ROWS * BODY) as u64;
        let wal_bytes = std::fs::metadata(dir.path().join("pool.db-wal"))
            .expect("the WAL file")
            .len();
        // 256 frames are 1 MB; the commit past them checkpoints and the next one rewinds, so
        // the WAL stays near the threshold (1.1 MB seen); without rewinds it would hold the
        // 8 MB of pages written, and at SQLite's 1,000 frames about 4 MB.
        let bound = 2 * 256 * 4096;
        assert!(
            wal_bytes <= bound,
            "the WAL grew to {wal_bytes} bytes for {written} bytes of rows (bound {bound})"
        );
    }
}
