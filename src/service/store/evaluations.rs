//! Stored evaluations: the group-commit writer, reads by id and by session, retention.
//!
//! Every evaluation is committed before its response is sent. One writer task owns one
//! connection and drains its queue into one transaction per batch: while a batch commits,
//! the next one gathers, so under load each commit carries many rows and the per-commit cost
//! (WAL append, locking) is shared. The bodies are raw-deflate compressed JSON at the fast
//! level, spent in the handlers (all cores) rather than the single writer; JSON keeps them
//! readable by any tool after decompression, and the bytes are exactly what was received and
//! sent. A row's request, response and original are deflated together as one pack
//! ([`packed_bodies`]); rows stored before the packs have one deflated body a column, and
//! both read back alike.

use sqlx::Connection;
use sqlx::sqlite::{SqliteConnection, SqlitePool};
use tokio::sync::mpsc;
use uuid::Uuid;

pub use super::codec::{compress, decompress, pack};
use super::shared::{
    WriteJob, after_or_start, evaluation_columns, evaluation_of, original_of, v7_lower_bound,
};
use super::{Retention, Store, StoreError, TailCheckpoint};
pub use crate::service::clock::now_ms;

/// Most times the writer yields to the handlers to let a batch grow before it commits
/// (see [`writer`]).
const GATHER_YIELDS: usize = 4;
/// Most rows in one transaction.
const MAX_BATCH: usize = 1024;
/// Most rows deleted in one retention statement, so the writer never waits long.
const PRUNE_CHUNK: i64 = 5000;

const INSERT: &str = "INSERT INTO evaluations \
     (id, session, time, created_at, model_version, request, response, original, \
     original_media_type) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)";
/// Parameters of one row of [`INSERT`].
const ROW_PARAMETERS: &str = ", (?, ?, ?, ?, ?, ?, ?, ?, ?)";

/// An evaluation to store; the bodies are already compressed: packed ([`packed_bodies`]),
/// or one [`compress`]ed body a column as rows were stored before the packs (both read).
#[derive(Debug, Clone)]
pub struct NewEvaluation {
    /// The public id.
    pub id: Uuid,
    /// The drive it belongs to.
    pub session: Option<String>,
    /// Seconds within the session.
    pub time: Option<f64>,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
    /// Version of the model.
    pub model_version: String,
    /// Compressed request JSON, or the pack of the row's bodies, or empty when the pack is
    /// in `original`.
    pub request: Vec<u8>,
    /// Compressed response JSON, or empty when the row's bodies are packed.
    pub response: Vec<u8>,
    /// The body as received when it was not tdsteer's JSON (then `request` is the JSON it
    /// was mapped to): its compressed bytes and media type (migration 0008).
    pub original: Option<Original>,
}

/// A body as received, beside the JSON snapshot it was mapped to.
#[derive(Debug, Clone)]
pub struct Original {
    /// Its media type, e.g. `application/x-protobuf; proto=osi3.GroundTruth`.
    pub media_type: String,
    /// Compressed when stored (a [`pack`] of the row's bodies, or [`compress`]ed alone in
    /// rows stored before the packs); decompressed when read.
    pub bytes: Vec<u8>,
}

/// A body as received, to store beside the JSON it was mapped to.
#[derive(Debug, Clone, Copy)]
pub struct Received<'a> {
    /// Its media type.
    pub media_type: &'a str,
    /// The bytes as received.
    pub bytes: &'a [u8],
}

/// The `request`, `response` and `original` of a new row, its bodies deflated as one
/// [`pack`]: in `original` beside its media type when there is an original (`request` and
/// `response` empty), else in `request` (`response` empty). Either way
/// `coalesce(original, request)`, which [`Store::get_original`] reads, is the pack.
pub fn packed_bodies(
    request: &[u8],
    response: &[u8],
    original: Option<Received<'_>>,
) -> (Vec<u8>, Vec<u8>, Option<Original>) {
    match original {
        Some(received) => (
            Vec::new(),
            Vec::new(),
            Some(Original {
                media_type: received.media_type.to_owned(),
                bytes: pack(request, response, Some(received.bytes)),
            }),
        ),
        None => (pack(request, response, None), Vec::new(), None),
    }
}

/// A stored evaluation, bodies decompressed.
#[derive(Debug, Clone)]
pub struct EvaluationRow {
    /// The public id.
    pub id: Uuid,
    /// The drive it belongs to.
    pub session: Option<String>,
    /// Seconds within the session.
    pub time: Option<f64>,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
    /// Version of the model.
    pub model_version: String,
    /// The request JSON as received.
    pub request: Vec<u8>,
    /// The response JSON as sent.
    pub response: Vec<u8>,
    /// The media type of the body as received, when it was not tdsteer's JSON.
    pub original_media_type: Option<String>,
    /// Position in its session's order.
    pub cursor: Cursor,
}

/// A position in a session's order (time, then insertion); its page token is in
/// [`crate::service::paging`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cursor {
    /// The evaluation's session time (NaN-free; absent times sort as +∞).
    pub(crate) time: f64,
    /// The evaluation's insertion sequence number.
    pub(crate) seq: i64,
}

/// The writer task: one transaction per batch of queued rows; each job is answered after
/// its batch commits (or fails). Ends when every [`Store`] is dropped, or once `stop` is
/// set ([`Store::close`]) and the rows queued by then are written.
///
/// Before committing, the writer yields to the scheduler and takes whatever the handlers
/// queued meanwhile, until a yield brings nothing new (at most [`GATHER_YIELDS`] times). A
/// yield only lets tasks that are already runnable go first, so it never waits idle, and at
/// 7,000 evaluations/s it doubled the rows a commit (3.4 → 6.5), halving the commits, their
/// WAL pages and the thread hand-overs (docs/performance.md).
pub(crate) async fn writer(
    mut connection: SqliteConnection,
    mut jobs: mpsc::Receiver<WriteJob>,
    mut stop: tokio::sync::watch::Receiver<bool>,
    tail: TailCheckpoint,
    mut count_bound: Option<CountBound>,
) {
    let mut batch = Vec::with_capacity(MAX_BATCH);
    let mut stopping = false;
    loop {
        let received = tokio::select! {
            // `recv_many` is cancel safe: a row it had not taken stays queued.
            received = jobs.recv_many(&mut batch, MAX_BATCH) => received,
            // Set, or every `Store` dropped: no new rows; those queued are still received.
            _ = stop.wait_for(|stop| *stop), if !stopping => {
                stopping = true;
                jobs.close();
                continue;
            }
        };
        if received == 0 {
            break;
        }
        for _ in 0..GATHER_YIELDS {
            tokio::task::yield_now().await;
            let before = batch.len();
            while batch.len() < MAX_BATCH {
                match jobs.try_recv() {
                    Ok(job) => batch.push(job),
                    Err(_) => break,
                }
            }
            if batch.len() == before {
                break;
            }
        }
        let result = write_batch(&mut connection, &batch)
            .await
            .map_err(|e| e.to_string());
        if let Err(error) = &result {
            tracing::error!(%error, rows = batch.len(), "failed to store a batch of evaluations");
        }
        let inserted = if result.is_ok() { batch.len() } else { 0 };
        for job in batch.drain(..) {
            // The handler may have gone (client disconnected); nothing to tell then.
            let _ = job.done.send(result.clone());
        }
        // Right after the acknowledgements, before the next batch: the table holds at most
        // the bound plus the batch just acknowledged.
        if let Some(bound) = count_bound.as_mut().filter(|_| inserted > 0) {
            bound.after_batch(&mut connection, inserted).await;
        }
        if tail.take() {
            let started = std::time::Instant::now();
            match super::passive_checkpoint(&mut connection).await {
                Ok((busy, frames, copied)) => {
                    // Busy: the background checkpoint was still running; it returns at once,
                    // so try again after the next batch.
                    if busy != 0 {
                        tail.request();
                    }
                    tracing::debug!(
                        busy,
                        frames,
                        copied,
                        micros = started.elapsed().as_micros(),
                        "tail checkpoint"
                    );
                }
                Err(error) => tracing::warn!(%error, "tail checkpoint failed"),
            }
        }
    }
    if let Err(error) = connection.close().await {
        tracing::warn!(%error, "closing the writer's connection failed");
    }
}

/// Retention by count kept by the writer: after each batch of `k` rows it deletes the `k`
/// oldest beyond the bound (and at most [`PRUNE_CATCH_UP`] more, should the table hold more
/// than the bound plus the batch), so the table never holds more than the bound plus one
/// batch ([`MAX_BATCH`]) and no pass ever finds a backlog to delete.
///
/// Finding the oldest row kept costs one step per row skipped, so it is found once, with an
/// `OFFSET` of the bound, and then moved forward by each batch's size (`k` steps); while the
/// table holds fewer rows than the bound only a count is kept. The rows' sequence numbers
/// are the rowid, so "oldest" is the insertion order (migration 0001).
#[derive(Debug)]
pub(crate) struct CountBound {
    /// The bound.
    keep: i64,
    /// Rows stored, while they are fewer than `keep` (nothing to find yet).
    below: Option<i64>,
    /// The oldest row kept, once known.
    oldest_kept: Option<i64>,
}

/// Most rows a batch's pruning deletes beyond the batch's own size.
const PRUNE_CATCH_UP: i64 = MAX_BATCH as i64;

impl CountBound {
    /// The bound `keep` on the table as it is now (after the first pass of retention).
    pub(crate) async fn start(pool: &SqlitePool, keep: u64) -> Result<Self, sqlx::Error> {
        let keep = i64::try_from(keep).unwrap_or(i64::MAX).max(1);
        let count: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluations")
            .fetch_one(pool)
            .await?;
        Ok(Self {
            keep,
            below: (count < keep).then_some(count),
            oldest_kept: None,
        })
    }

    /// Delete the oldest rows beyond the bound after `inserted` rows were committed. A
    /// failure is logged and the oldest row kept is looked for again after the next batch.
    async fn after_batch(&mut self, connection: &mut SqliteConnection, inserted: usize) {
        let inserted = i64::try_from(inserted).unwrap_or(i64::MAX);
        if let Some(count) = self.below {
            let count = count.saturating_add(inserted);
            if count <= self.keep {
                self.below = Some(count);
                return;
            }
            self.below = None;
        }
        let started = std::time::Instant::now();
        match self.prune(connection, inserted).await {
            Ok(deleted) => tracing::trace!(
                deleted,
                micros = started.elapsed().as_micros(),
                "retention by count after a batch"
            ),
            Err(error) => {
                self.oldest_kept = None;
                tracing::warn!(%error, "retention by count failed; retried after the next batch");
            }
        }
    }

    async fn prune(
        &mut self,
        connection: &mut SqliteConnection,
        inserted: i64,
    ) -> Result<u64, sqlx::Error> {
        let moved: Option<i64> = match self.oldest_kept {
            // The bound's rows were those from `oldest` on; `inserted` more came after them.
            Some(oldest) => {
                sqlx::query_scalar(
                    "SELECT seq FROM evaluations WHERE seq >= ? ORDER BY seq LIMIT 1 OFFSET ?",
                )
                .bind(oldest)
                .bind(inserted)
                .fetch_optional(&mut *connection)
                .await?
            }
            None => None,
        };
        let oldest = match moved {
            Some(oldest) => oldest,
            // Not known yet, or rows went missing under it (deleted by another connection):
            // counted from the newest.
            None => {
                let found: Option<i64> = sqlx::query_scalar(
                    "SELECT seq FROM evaluations ORDER BY seq DESC LIMIT 1 OFFSET ?",
                )
                .bind(self.keep - 1)
                .fetch_optional(&mut *connection)
                .await?;
                match found {
                    Some(oldest) => oldest,
                    None => {
                        // Fewer rows than the bound: count them again.
                        let count: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluations")
                            .fetch_one(&mut *connection)
                            .await?;
                        self.below = Some(count);
                        self.oldest_kept = None;
                        return Ok(0);
                    }
                }
            }
        };
        self.oldest_kept = Some(oldest);
        let deleted = sqlx::query(
            "DELETE FROM evaluations WHERE seq IN \
             (SELECT seq FROM evaluations WHERE seq < ? ORDER BY seq LIMIT ?)",
        )
        .bind(oldest)
        .bind(inserted.saturating_add(PRUNE_CATCH_UP))
        .execute(&mut *connection)
        .await?
        .rows_affected();
        Ok(deleted)
    }
}

/// `INSERT ... VALUES (...), (...)` for `rows` rows: nine parameters a row, so a whole
/// batch ([`MAX_BATCH`] rows, 9216 parameters) fits SQLite's limit of 32766.
fn insert_sql(rows: usize) -> String {
    let mut sql = String::with_capacity(INSERT.len() + rows * ROW_PARAMETERS.len());
    sql.push_str(INSERT);
    for _ in 1..rows {
        sql.push_str(ROW_PARAMETERS);
    }
    sql
}

/// One statement for the whole batch, outside an explicit transaction: a single `INSERT` is
/// atomic on its own (SQLite's autocommit), and every statement is a round trip to sqlx's
/// SQLite worker thread, which at a few rows a commit cost more than SQLite's own work.
/// `BEGIN` and `COMMIT` around it were two more round trips a batch.
async fn write_batch(
    connection: &mut SqliteConnection,
    batch: &[WriteJob],
) -> Result<(), sqlx::Error> {
    let sql = insert_sql(batch.len());
    let mut query = sqlx::query(sqlx::AssertSqlSafe(sql));
    for WriteJob { row, .. } in batch {
        query = query
            .bind(row.id.as_bytes().as_slice())
            .bind(row.session.as_deref())
            .bind(row.time.unwrap_or(f64::INFINITY))
            .bind(row.created_at_ms)
            .bind(row.model_version.as_str())
            .bind(row.request.as_slice())
            .bind(row.response.as_slice())
            .bind(row.original.as_ref().map(|o| o.bytes.as_slice()))
            .bind(row.original.as_ref().map(|o| o.media_type.as_str()));
    }
    query.execute(&mut *connection).await.map(drop)
}

impl Store {
    /// Store `row`; returns once its transaction has committed.
    pub async fn insert(&self, row: NewEvaluation) -> Result<(), StoreError> {
        WriteJob::queue(&self.writer, row).await
    }

    /// The evaluation `id`, if stored.
    pub async fn get(&self, id: Uuid) -> Result<Option<EvaluationRow>, StoreError> {
        let sql = concat!(
            "SELECT ",
            evaluation_columns!(),
            " FROM evaluations WHERE id = ?"
        );
        let row = sqlx::query(sql)
            .bind(id.as_bytes().as_slice())
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(evaluation_of).transpose()
    }

    /// The body of evaluation `id` as received: its original (media type and bytes,
    /// decompressed) when it was not tdsteer's JSON, else the request JSON as posted.
    /// `None` when no such evaluation is stored.
    pub async fn get_original(&self, id: Uuid) -> Result<Option<Original>, StoreError> {
        let row = sqlx::query(
            "SELECT original_media_type, coalesce(original, request) AS body \
             FROM evaluations WHERE id = ?",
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
            " FROM evaluations WHERE session = ? AND (time, seq) > (?, ?) \
             ORDER BY time, seq LIMIT ?"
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
}

/// Delete what `retention` does not keep, in chunks; returns the number deleted.
pub(crate) async fn prune(pool: &SqlitePool, retention: Retention) -> Result<u64, StoreError> {
    let mut deleted = 0;
    match retention {
        Retention::MaxCount(keep) => {
            // The oldest evaluation kept; everything inserted before it goes.
            let offset = i64::try_from(keep.saturating_sub(1)).unwrap_or(i64::MAX);
            let oldest_kept: Option<i64> = sqlx::query_scalar(
                "SELECT seq FROM evaluations ORDER BY seq DESC LIMIT 1 OFFSET ?",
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
                     (SELECT seq FROM evaluations WHERE seq < ? ORDER BY seq LIMIT ?)",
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
            loop {
                let bound = v7_lower_bound(cutoff);
                let n = sqlx::query(
                    "DELETE FROM evaluations WHERE seq IN \
                     (SELECT seq FROM evaluations WHERE id < ? LIMIT ?)",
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: usize) -> NewEvaluation {
        NewEvaluation {
            id: Uuid::now_v7(),
            session: Some("close".to_owned()),
            time: Some(i as f64),
            created_at_ms: now_ms(),
            model_version: "test".to_owned(),
            request: compress(format!("{{\"n\":{i}}}").as_bytes()),
            response: compress(b"{}"),
            original: None,
        }
    }

    /// Rows queued when the store is closed are committed; later ones are refused; the
    /// last connection's close leaves the database as one file with every row in it.
    #[tokio::test]
    async fn closing_commits_the_queued_rows_and_leaves_one_file() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let url = format!("sqlite://{}", dir.path().join("close.db").display());
        let store = Store::open(&url).await.expect("the store opens");
        const QUEUED: usize = 300;
        let inserts: Vec<_> = (0..QUEUED)
            .map(|i| {
                let store = store.clone();
                tokio::spawn(async move { store.insert(row(i)).await })
            })
            .collect();
        // On the current-thread runtime each task queues its row at its first poll; the
        // writer has committed at most a batch of them when the stop is set.
        tokio::task::yield_now().await;
        assert!(
            store.close(std::time::Duration::from_secs(10)).await,
            "closed in time"
        );
        for insert in inserts {
            insert
                .await
                .expect("the task")
                .expect("a queued row commits");
        }
        assert!(matches!(
            store.insert(row(QUEUED)).await,
            Err(StoreError::WriterGone)
        ));
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .expect("the directory")
            .map(|e| {
                e.expect("an entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        names.sort();
        assert_eq!(names, ["close.db"], "no WAL and no index after the close");
        drop(store);
        let again = Store::open(&url).await.expect("reopens");
        let stored: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluations")
            .fetch_one(again.pool())
            .await
            .expect("a count");
        assert_eq!(stored, QUEUED as i64);
    }

    #[tokio::test]
    async fn hundreds_of_queued_rows_go_in_as_one_statement_a_batch() {
        // On the current-thread runtime the inserts below are queued in hundreds before the
        // writer runs (640 and 896 rows a batch when this was written): thousands of
        // parameters in one statement.
        let dir = tempfile::tempdir().expect("a temporary directory");
        let url = format!("sqlite://{}", dir.path().join("batch.db").display());
        let store = Store::open(&url).await.expect("the store opens");
        let rows = MAX_BATCH + MAX_BATCH / 2;
        let ids: Vec<Uuid> = (0..rows).map(|_| Uuid::now_v7()).collect();
        let inserts = ids.iter().enumerate().map(|(i, &id)| {
            store.insert(NewEvaluation {
                id,
                session: Some("batch".to_owned()),
                time: Some(i as f64),
                created_at_ms: now_ms(),
                model_version: "test".to_owned(),
                request: compress(format!("{{\"n\":{i}}}").as_bytes()),
                response: compress(b"{}"),
                original: (i % 2 == 1).then(|| Original {
                    media_type: "application/x-test".to_owned(),
                    bytes: compress(&[i as u8, 0, 255]),
                }),
            })
        });
        for result in futures::future::join_all(inserts).await {
            result.expect("every row commits");
        }
        let stored: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluations")
            .fetch_one(store.pool())
            .await
            .expect("a count");
        assert_eq!(stored, rows as i64);
        let last = store
            .get(ids[rows - 1])
            .await
            .expect("a read")
            .expect("stored");
        assert_eq!(last.request, format!("{{\"n\":{}}}", rows - 1).into_bytes());
        assert_eq!(last.time, Some((rows - 1) as f64));
        // Odd rows carry an original body, even ones answer with their request.
        let odd = rows - 1;
        assert_eq!(odd % 2, 1);
        assert_eq!(
            last.original_media_type.as_deref(),
            Some("application/x-test")
        );
        let original = store
            .get_original(ids[odd])
            .await
            .expect("a read")
            .expect("stored");
        assert_eq!(
            (original.media_type.as_str(), original.bytes),
            ("application/x-test", vec![odd as u8, 0, 255])
        );
        let even = store
            .get_original(ids[odd - 1])
            .await
            .expect("a read")
            .expect("stored");
        assert_eq!(even.media_type, "application/json");
        assert_eq!(even.bytes, format!("{{\"n\":{}}}", odd - 1).into_bytes());
        assert!(
            store
                .get_original(Uuid::now_v7())
                .await
                .expect("a read")
                .is_none()
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_wal_restarts_under_a_steady_stream_of_commits() {
        // A background checkpoint never sees every frame while commits keep arriving, so
        // without the writer's tail checkpoint the WAL holds every page ever written.
        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().join("wal.db");
        let url = format!("sqlite://{}", path.display());
        let wal = super::super::WalTuning {
            checkpoint_interval: std::time::Duration::from_millis(20),
            tail_frames: 256,
        };
        let store = Store::open_with(&url, wal, None)
            .await
            .expect("the store opens");
        const TASKS: usize = 8;
        const ROWS_PER_TASK: usize = 3000;
        const BODY: usize = 3000;
        let writers = (0..TASKS).map(|task| {
            let store = store.clone();
            tokio::spawn(async move {
                // Incompressible bodies (xorshift bytes): each row takes its own WAL space.
                let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ task as u64;
                for i in 0..ROWS_PER_TASK {
                    let body: Vec<u8> = (0..BODY)
                        .map(|_| {
                            state ^= state << 13;
                            state ^= state >> 7;
                            state ^= state << 17;
                            state as u8
                        })
                        .collect();
                    store
                        .insert(NewEvaluation {
                            id: Uuid::now_v7(),
                            session: Some(format!("drive-{task}")),
                            time: Some(i as f64),
                            created_at_ms: now_ms(),
                            model_version: "test".to_owned(),
                            request: body,
                            response: Vec::new(),
                            original: None,
                        })
                        .await
                        .expect("every row commits");
                }
            })
        });
        for writer in futures::future::join_all(writers).await {
            writer.expect("the writing task ends");
        }
        let written = (TASKS * ROWS_PER_TASK * BODY) as u64;

        let wal_bytes = std::fs::metadata(dir.path().join("wal.db-wal"))
            .expect("the WAL file")
            .len();
        // Without the tail checkpoint the WAL came to 3.5 times the rows' bytes (every page
        // appended, the indexes' too). With it the WAL stays bounded whatever is written:
        // 7.6 MB for these 72 MB of rows, 10–12 MB with both cores kept busy by others. Run
        // by `cargo test` right after the test binaries were linked (the disk flushing
        // them, so each checkpoint's fsync waits), it reached 48 MB and 74 MB (tenth stop):
        // the restarts came later, but they came. The bound lies between that and 3.5×,
        // nearer the never-restarted WAL than the slowest restarting one seen: 2.5×.
        assert!(
            wal_bytes < written * 5 / 2,
            "the WAL grew to {wal_bytes} bytes for {written} bytes of rows: it never restarted"
        );
    }

    #[test]
    fn compression_round_trips() {
        let body = br#"{"ego":{"position":{"x":0,"y":0}},"obstacles":[]}"#.repeat(20);
        let packed = compress(&body);
        assert!(packed.len() < body.len() / 3);
        assert_eq!(decompress(&packed).expect("valid deflate"), body);
        assert!(decompress(b"\xff\xff\xff").is_err());
    }
}
