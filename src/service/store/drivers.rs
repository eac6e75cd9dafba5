//! Stored driver profiles, their fits and the logs behind the fits (migrations 0003, 0004,
//! 0006).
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
    /// f64 per row in `samples` (8, or 11 with the accelerations).
    pub columns: i64,
    /// The samples as stored: deflated little-endian f64, row-major (migration 0004).
    pub samples: Vec<u8>,
}

impl NewLog {
    /// Encode a validated log for storage (CPU-bound: about a second for a million rows).
    pub fn encode(environment: String, log: &Log) -> Self {
        let (columns, samples) = encode_log(log);
        Self {
            environment,
            rows: i64::try_from(log.len()).unwrap_or(i64::MAX),
            columns,
            samples,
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
/// Returns (f64 per row, blob); migration 0004.
fn encode_log(log: &Log) -> (i64, Vec<u8>) {
    use std::io::Write as _;
    let columns: Vec<&[f64]> = Column::ALL.iter().map(|c| log.column(*c)).collect();
    let per_row = columns.len() + if log.has_accelerations() { 3 } else { 0 };
    let mut encoder = DeflateEncoder::new(Vec::new(), Compression::fast());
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
    let mut blob = encoder.finish().expect("deflating into memory cannot fail");
    // The output grew by doubling: the spare capacity is up to the blob's size again.
    blob.shrink_to_fit();
    (i64::try_from(per_row).unwrap_or(i64::MAX), blob)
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
        sqlx::query(
            "INSERT INTO driver_logs (fit_id, position, rows, environment, columns, samples) \
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .persistent(false)
        .bind(&fit.id)
        .bind(i64::try_from(position).unwrap_or(i64::MAX))
        .bind(log.rows)
        .bind(log.environment)
        .bind(log.columns)
        .bind(log.samples)
        .execute(&mut *tx)
        .await?;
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
