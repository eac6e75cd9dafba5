//! Stored driver profiles, their fits and the logs behind the fits (migrations 0003, 0004,
//! 0006, 0010).
//!
//! Writes here are rare (a profile, a fit) and go straight through the pool, each in its own
//! transaction; SQLite's busy timeout orders them with the evaluations' writer. Each function
//! takes either backend's [`Pool`] and hands a PostgreSQL one to [`super::pg_drivers`]. Deleting a
//! profile deletes its fits and logs by the foreign keys' cascades (personal data); jobs
//! that copied a profile's parameters at submission keep their copy.

use std::collections::HashMap;

use flate2::Compression;
use flate2::write::DeflateEncoder;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

pub use super::codec::compress_json;
use super::database::Pool;
pub use super::evaluations::compress;
use super::evaluations::decompress;
use super::{StoreError, pg_drivers as pg, shared};
use crate::model::fitting::{Column, Log};
use crate::model::types::DriverParameters;

/// A stored driver profile.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverRow {
    /// Insertion order (the listing's page token).
    pub seq: i64,
    /// The public id.
    pub id: String,
    /// Display name.
    pub name: String,
    /// Free text.
    pub notes: Option<String>,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
    /// The latest plausible fit's parameters; `None` before any.
    pub parameters: Option<DriverParameters>,
    /// The fit those parameters come from.
    pub current_fit: Option<String>,
    /// The current fit's preview time T_p, s; `None` when the fit could not tell it (then
    /// `parameters` carry T_p = 0) or before any fit.
    pub preview_time: Option<f64>,
    /// Why `preview_time` is `None`, when a fit said so.
    pub preview_time_reason: Option<String>,
}

/// A stored fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitRow {
    /// The public id.
    pub id: String,
    /// The profile it belongs to.
    pub driver_id: String,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
    /// Whether the fit passed §4.1's bounding conditions.
    pub plausible: bool,
    /// The fit's response JSON.
    pub result: Vec<u8>,
}

/// A log to store with its fit, already encoded ([`NewLog::encode`]), so that the samples
/// need not be held while the row is written.
#[derive(Debug, Clone)]
pub struct NewLog {
    /// The environment spec as posted (JSON text).
    pub environment: String,
    /// The log's rows.
    pub rows: i64,
    /// f64 per row in the samples (8, or 11 with the accelerations).
    pub columns: i64,
    /// The samples as stored: deflated little-endian f64, row-major (migration 0004), in
    /// pieces of at most [`LOG_PIECE_BYTES`] (migration 0010), each its own row.
    pub pieces: Vec<Vec<u8>>,
}

/// The largest piece of a stored log's deflated samples (migration 0010): binding a piece
/// copies it, and writing it builds a record as large, so a piece, not the log, is what the
/// database holds twice more while a fit is stored.
pub const LOG_PIECE_BYTES: usize = 1 << 20;

impl NewLog {
    /// Encode a validated log for storage (CPU-bound: about a second for a million rows).
    pub fn encode(environment: String, log: &Log) -> Self {
        let (columns, pieces) = encode_log(log);
        Self {
            environment,
            rows: i64::try_from(log.len()).unwrap_or(i64::MAX),
            columns,
            pieces,
        }
    }
}

/// A fit to store.
#[derive(Debug, Clone)]
pub struct NewFit {
    /// The public id.
    pub id: String,
    /// The profile.
    pub driver_id: String,
    /// Milliseconds since the Unix epoch, UTC.
    pub created_at_ms: i64,
    /// The fitted parameters; they become the profile's when `plausible` (T_p = 0 in them
    /// when `preview_time` is `None`).
    pub parameters: DriverParameters,
    /// The fitted preview time; `None` when the logs cannot tell it.
    pub preview_time: Option<f64>,
    /// Why `preview_time` is `None`.
    pub preview_time_reason: Option<String>,
    /// Whether the fit passed the bounding conditions.
    pub plausible: bool,
    /// The fit's response JSON.
    pub result: Vec<u8>,
    /// The plot's series JSON, already deflated by [`compress`] (done beside the logs'
    /// encoding, so the JSON text need not be held while the row is written).
    pub series: Vec<u8>,
    /// The logs, in the order posted.
    pub logs: Vec<NewLog>,
}

/// A fit's row, its `plausible` stored as an integer.
fn fit_of(row: &SqliteRow) -> Result<FitRow, StoreError> {
    let plausible: i64 = row.try_get("plausible")?;
    shared::fit_of(row, plausible != 0)
}

/// Insert a new profile.
pub async fn create_driver(
    pool: &Pool,
    id: &str,
    name: &str,
    notes: Option<&str>,
    created_at_ms: i64,
) -> Result<DriverRow, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => {
            return pg::create_driver(pool, id, name, notes, created_at_ms).await;
        }
    };
    let row = sqlx::query(concat!(
        "INSERT INTO drivers (id, name, notes, created_at) VALUES (?, ?, ?, ?) RETURNING ",
        shared::driver_columns!()
    ))
    .bind(id)
    .bind(name)
    .bind(notes)
    .bind(created_at_ms)
    .fetch_one(pool)
    .await?;
    shared::driver_of(&row)
}

/// One profile by id.
pub async fn get_driver(pool: &Pool, id: &str) -> Result<Option<DriverRow>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::get_driver(pool, id).await,
    };
    let row = sqlx::query(concat!(
        "SELECT ",
        shared::driver_columns!(),
        " FROM drivers WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(pool)
    .await?;
    row.as_ref().map(shared::driver_of).transpose()
}

/// Up to `limit` profiles after `after_seq` in insertion order, those whose name contains
/// `name` (case-insensitive for ASCII) when given.
pub async fn list_drivers(
    pool: &Pool,
    name: Option<&str>,
    after_seq: i64,
    limit: u32,
) -> Result<Vec<DriverRow>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::list_drivers(pool, name, after_seq, limit).await,
    };
    let rows = sqlx::query(concat!(
        "SELECT ",
        shared::driver_columns!(),
        " FROM drivers WHERE seq > ? AND (? IS NULL OR instr(lower(name), lower(?)) > 0) \
         ORDER BY seq LIMIT ?"
    ))
    .bind(after_seq)
    .bind(name)
    .bind(name)
    .bind(i64::from(limit))
    .fetch_all(pool)
    .await?;
    rows.iter().map(shared::driver_of).collect()
}

/// Delete a profile with its fits and logs; whether it existed.
pub async fn delete_driver(pool: &Pool, id: &str) -> Result<bool, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::delete_driver(pool, id).await,
    };
    let done = sqlx::query("DELETE FROM drivers WHERE id = ?")
        .bind(id)
        .execute(pool)
        .await?;
    Ok(done.rows_affected() > 0)
}

/// The samples as little-endian f64, row-major, deflated as they are written (the
/// uncompressed bytes never exist whole: a 1,000,000-row log is 64 MB of them): the eight
/// columns of [`Column::ALL`], then `ax, ay, yaw_acceleration` when the log has them.
/// Returns (f64 per row, the deflate stream in pieces of [`LOG_PIECE_BYTES`], the last one
/// shorter); migrations 0004 and 0010.
fn encode_log(log: &Log) -> (i64, Vec<Vec<u8>>) {
    use std::io::Write as _;
    let columns: Vec<&[f64]> = Column::ALL.iter().map(|c| log.column(*c)).collect();
    let per_row = columns.len() + if log.has_accelerations() { 3 } else { 0 };
    let mut encoder = DeflateEncoder::new(Pieces::default(), Compression::fast());
    let mut row = Vec::with_capacity(per_row * 8);
    for i in 0..log.len() {
        row.clear();
        for c in &columns {
            row.extend_from_slice(&c[i].to_le_bytes());
        }
        for v in log.acceleration(i).into_iter().flatten() {
            row.extend_from_slice(&v.to_le_bytes());
        }
        encoder
            .write_all(&row)
            .expect("deflating into memory cannot fail");
    }
    let pieces = encoder
        .finish()
        .expect("deflating into memory cannot fail")
        .into_pieces();
    (i64::try_from(per_row).unwrap_or(i64::MAX), pieces)
}

/// A byte sink that keeps what is written in pieces of [`LOG_PIECE_BYTES`], each allocated
/// at its full size once: no buffer grows by doubling (a 49 MB blob grown so had held up to
/// 64 MB, and shrinking it copied it).
#[derive(Debug, Default)]
struct Pieces {
    full: Vec<Vec<u8>>,
    current: Vec<u8>,
}

impl Pieces {
    fn into_pieces(mut self) -> Vec<Vec<u8>> {
        if !self.current.is_empty() {
            self.current.shrink_to_fit();
            self.full.push(self.current);
        }
        self.full
    }
}

impl std::io::Write for Pieces {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        if self.current.capacity() == 0 {
            self.current.reserve_exact(LOG_PIECE_BYTES);
        }
        let n = bytes.len().min(LOG_PIECE_BYTES - self.current.len());
        self.current.extend_from_slice(&bytes[..n]);
        if self.current.len() == LOG_PIECE_BYTES {
            self.full.push(std::mem::take(&mut self.current));
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The deflated samples of log `position` of fit `fit_id` as stored, the pieces joined
/// (migration 0010) or the whole blob of a log stored before; `None` when there is no such
/// log. Decompressed, they are the log's f64 rows ([`NewLog::pieces`]).
pub async fn log_samples(
    pool: &Pool,
    fit_id: &str,
    position: i64,
) -> Result<Option<Vec<u8>>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::log_samples(pool, fit_id, position).await,
    };
    let log: Option<(i64, Vec<u8>)> =
        sqlx::query_as("SELECT seq, samples FROM driver_logs WHERE fit_id = ? AND position = ?")
            .bind(fit_id)
            .bind(position)
            .fetch_optional(pool)
            .await?;
    let Some((seq, mut samples)) = log else {
        return Ok(None);
    };
    let pieces: Vec<Vec<u8>> =
        sqlx::query_scalar("SELECT bytes FROM driver_log_pieces WHERE log_seq = ? ORDER BY piece")
            .bind(seq)
            .fetch_all(pool)
            .await?;
    samples.extend(pieces.into_iter().flatten());
    Ok(Some(samples))
}

/// Store a fit with its logs; when plausible, its parameters become the profile's. `false`
/// when the profile no longer exists (deleted meanwhile): nothing is stored then. The fit is
/// taken whole so that its blobs move into the statements' arguments rather than being
/// copied there (SQLite still copies each once more as it binds and writes it).
pub async fn insert_fit(pool: &Pool, fit: NewFit) -> Result<bool, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::insert_fit(pool, fit).await,
    };
    let mut tx = pool.begin().await?;
    let exists = sqlx::query("SELECT 1 FROM drivers WHERE id = ?")
        .bind(&fit.driver_id)
        .fetch_optional(&mut *tx)
        .await?
        .is_some();
    if !exists {
        return Ok(false);
    }
    // Not cached (`persistent(false)`): a cached statement keeps its last bound values until
    // it is next used on its connection, so each of the pool's connections would hold the
    // last blob it wrote (a 765,000-row log is 37 MB deflated, and SQLite copies it).
    sqlx::query(
        "INSERT INTO driver_fits (id, driver_id, created_at, plausible, result, series) \
         VALUES (?, ?, ?, ?, ?, ?)",
    )
    .persistent(false)
    .bind(&fit.id)
    .bind(&fit.driver_id)
    .bind(fit.created_at_ms)
    .bind(i64::from(fit.plausible))
    .bind(compress(&fit.result))
    .bind(fit.series)
    .execute(&mut *tx)
    .await?;
    for (position, log) in fit.logs.into_iter().enumerate() {
        let seq: i64 = sqlx::query_scalar(
            "INSERT INTO driver_logs (fit_id, position, rows, environment, columns, samples) \
             VALUES (?, ?, ?, ?, ?, X'') RETURNING seq",
        )
        .bind(&fit.id)
        .bind(i64::try_from(position).unwrap_or(i64::MAX))
        .bind(log.rows)
        .bind(log.environment)
        .bind(log.columns)
        .fetch_one(&mut *tx)
        .await?;
        // Each piece dropped once written: the log's memory goes as it is stored.
        for (piece, bytes) in log.pieces.into_iter().enumerate() {
            sqlx::query("INSERT INTO driver_log_pieces (log_seq, piece, bytes) VALUES (?, ?, ?)")
                .persistent(false)
                .bind(seq)
                .bind(i64::try_from(piece).unwrap_or(i64::MAX))
                .bind(bytes)
                .execute(&mut *tx)
                .await?;
        }
    }
    if fit.plausible {
        let p = fit.parameters;
        sqlx::query(
            "UPDATE drivers SET sensitivity_gain = ?, min_difficulty = ?, \
             max_steering_wheel_rate = ?, current_fit = ?, preview_time = ?, \
             preview_time_reason = ? WHERE id = ?",
        )
        .bind(p.sensitivity_gain)
        .bind(p.min_difficulty)
        .bind(p.max_steering_wheel_rate)
        .bind(&fit.id)
        .bind(fit.preview_time)
        .bind(fit.preview_time_reason.as_deref())
        .bind(&fit.driver_id)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    Ok(true)
}

/// A profile's fits, newest first.
pub async fn list_fits(pool: &Pool, driver_id: &str) -> Result<Vec<FitRow>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::list_fits(pool, driver_id).await,
    };
    let rows = sqlx::query(concat!(
        "SELECT ",
        shared::fit_columns!(),
        " FROM driver_fits WHERE driver_id = ? ORDER BY seq DESC"
    ))
    .bind(driver_id)
    .fetch_all(pool)
    .await?;
    rows.iter().map(fit_of).collect()
}

/// One fit by id.
pub async fn get_fit(pool: &Pool, id: &str) -> Result<Option<FitRow>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::get_fit(pool, id).await,
    };
    let row = sqlx::query(concat!(
        "SELECT ",
        shared::fit_columns!(),
        " FROM driver_fits WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(pool)
    .await?;
    row.as_ref().map(fit_of).transpose()
}

/// One fit's plot series JSON.
pub async fn get_fit_series(pool: &Pool, id: &str) -> Result<Option<Vec<u8>>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::get_fit_series(pool, id).await,
    };
    let row = sqlx::query("SELECT series FROM driver_fits WHERE id = ?")
        .bind(id)
        .fetch_optional(pool)
        .await?;
    match row {
        None => Ok(None),
        Some(row) => {
            let series: Vec<u8> = row.try_get("series")?;
            Ok(Some(decompress(&series)?))
        }
    }
}

/// The current parameters of each of `ids` that exists; a profile without a plausible fit
/// yet has the ideal driver's.
pub async fn lookup_parameters(
    pool: &Pool,
    ids: &[String],
) -> Result<HashMap<String, DriverParameters>, StoreError> {
    let mut out = HashMap::with_capacity(ids.len());
    for id in ids {
        if out.contains_key(id) {
            continue;
        }
        if let Some(d) = get_driver(pool, id).await? {
            out.insert(
                d.id.clone(),
                d.parameters.unwrap_or_else(DriverParameters::ideal),
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fitting::LogSample;

    /// A log of `rows` rows whose values (but time) are pseudo-random mantissas: deflate
    /// cannot shrink them much, so the stream is several pieces long.
    fn noisy_log(rows: usize) -> Log {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            f64::from_bits((state >> 12) | 0x3ff0_0000_0000_0000) - 1.0
        };
        Log::from_samples((0..rows).map(|i| LogSample {
            t: i as f64 * 0.01,
            x: next(),
            y: next(),
            yaw: next(),
            vx: 10.0 + next(),
            vy: next(),
            yaw_rate: next(),
            steering_wheel_angle: next(),
        }))
        .expect("a valid log")
    }

    /// The rows as [`encode_log`] lays them out before deflating.
    fn raw_rows(log: &Log) -> Vec<u8> {
        let mut raw = Vec::new();
        for i in 0..log.len() {
            for c in Column::ALL {
                raw.extend_from_slice(&log.column(c)[i].to_le_bytes());
            }
        }
        raw
    }

    #[test]
    fn a_log_is_deflated_into_full_pieces_and_a_shorter_last_one() {
        let log = noisy_log(40_000);
        let (columns, pieces) = encode_log(&log);
        assert_eq!(columns, 8);
        assert!(pieces.len() >= 2, "{} pieces", pieces.len());
        let (last, full) = pieces.split_last().expect("pieces");
        assert!(full.iter().all(|p| p.len() == LOG_PIECE_BYTES));
        assert!(!last.is_empty() && last.len() <= LOG_PIECE_BYTES);
        assert!(
            pieces.iter().all(|p| p.capacity() == p.len()),
            "no spare capacity"
        );
        let stream: Vec<u8> = pieces.concat();
        assert_eq!(
            decompress(&stream).expect("one deflate stream"),
            raw_rows(&log)
        );
        // A short log is one piece.
        let (_, one) = encode_log(&noisy_log(10));
        assert_eq!(one.len(), 1);
    }

    /// Stored in pieces, read back joined; a row stored before migration 0010 (its samples
    /// whole, no pieces) reads back as it was; deleting the profile deletes the pieces.
    #[tokio::test]
    async fn a_log_stored_in_pieces_reads_back_whole_and_goes_with_its_profile() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let url = format!("sqlite://{}", dir.path().join("pieces.db").display());
        let store = super::super::Store::open(&url).await.expect("opens");
        let pool = Pool::Sqlite(store.pool().clone());
        create_driver(&pool, "d1", "Pieces", None, 0)
            .await
            .expect("a profile");
        let log = noisy_log(40_000);
        let new = NewLog::encode("{}".to_owned(), &log);
        let pieces = new.pieces.len();
        assert!(pieces >= 2);
        let fit = NewFit {
            id: "f1".to_owned(),
            driver_id: "d1".to_owned(),
            created_at_ms: 0,
            parameters: DriverParameters::default(),
            preview_time: None,
            preview_time_reason: None,
            plausible: false,
            result: b"{}".to_vec(),
            series: compress(b"[]"),
            logs: vec![new],
        };
        assert!(insert_fit(&pool, fit).await.expect("stored"));
        let stream = log_samples(&pool, "f1", 0)
            .await
            .expect("a read")
            .expect("the log");
        assert_eq!(decompress(&stream).expect("deflated"), raw_rows(&log));
        assert!(log_samples(&pool, "f1", 1).await.expect("a read").is_none());
        let count = |sql: &'static str| {
            let pool = store.pool().clone();
            async move {
                sqlx::query_scalar::<_, i64>(sql)
                    .fetch_one(&pool)
                    .await
                    .expect("a count")
            }
        };
        assert_eq!(
            count("SELECT count(*) FROM driver_log_pieces").await,
            pieces as i64
        );
        // A log as stored before the pieces: the whole stream in `samples`.
        let old = compress(b"eight bytes, twice");
        sqlx::query(
            "INSERT INTO driver_logs (fit_id, position, rows, environment, columns, samples) \
             VALUES ('f1', 1, 0, '{}', 8, ?)",
        )
        .bind(&old)
        .execute(store.pool())
        .await
        .expect("an old row");
        assert_eq!(
            log_samples(&pool, "f1", 1).await.expect("a read"),
            Some(old)
        );
        assert!(delete_driver(&pool, "d1").await.expect("deleted"));
        assert_eq!(count("SELECT count(*) FROM driver_log_pieces").await, 0);
        assert_eq!(count("SELECT count(*) FROM driver_logs").await, 0);
    }
}
