//! Driver profiles, fits and logs on PostgreSQL (migrations/postgres/0004): the statements
//! of [`super::drivers`] for the other backend, which dispatches here. Same rows, same
//! encodings (the logs' samples are encoded by [`super::drivers`]).
//!
//! A fit is stored in one transaction that first takes a share lock on its profile's row,
//! so a profile deleted by another process meanwhile either waits for the fit (and then
//! deletes it by the cascade) or is gone before it (and nothing is stored).

use sqlx::Row;
use sqlx::postgres::{PgPool, PgRow};

use super::codec::{compress, decompress};
use super::drivers::{DriverRow, FitRow, NewFit};
use super::{StoreError, shared};

/// A fit's row, its `plausible` stored as a boolean.
fn fit_of(row: &PgRow) -> Result<FitRow, StoreError> {
    shared::fit_of(row, row.try_get("plausible")?)
}

pub(crate) async fn create_driver(
    pool: &PgPool,
    id: &str,
    name: &str,
    notes: Option<&str>,
    created_at_ms: i64,
) -> Result<DriverRow, StoreError> {
    let sql = concat!(
        "INSERT INTO drivers (id, name, notes, created_at) VALUES ($1, $2, $3, $4) RETURNING ",
        shared::driver_columns!()
    );
    let row = sqlx::query(sql)
        .bind(id)
        .bind(name)
        .bind(notes)
        .bind(created_at_ms)
        .fetch_one(pool)
        .await?;
    shared::driver_of(&row)
}

pub(crate) async fn get_driver(pool: &PgPool, id: &str) -> Result<Option<DriverRow>, StoreError> {
    let sql = concat!(
        "SELECT ",
        shared::driver_columns!(),
        " FROM drivers WHERE id = $1"
    );
    let row = sqlx::query(sql).bind(id).fetch_optional(pool).await?;
    row.as_ref().map(shared::driver_of).transpose()
}

/// The name filter compares ASCII case-insensitively, as SQLite's `lower` does: `lower`
/// here would fold other letters too, so only A–Z are translated.
pub(crate) async fn list_drivers(
    pool: &PgPool,
    name: Option<&str>,
    after_seq: i64,
    limit: u32,
) -> Result<Vec<DriverRow>, StoreError> {
    let sql = concat!(
        "SELECT ",
        shared::driver_columns!(),
        " FROM drivers WHERE seq > $1 AND ($2::text IS NULL OR \
         strpos(translate(name, 'ABCDEFGHIJKLMNOPQRSTUVWXYZ', 'abcdefghijklmnopqrstuvwxyz'), \
         translate($2::text, 'ABCDEFGHIJKLMNOPQRSTUVWXYZ', 'abcdefghijklmnopqrstuvwxyz')) > 0) \
         ORDER BY seq LIMIT $3"
    );
    let rows = sqlx::query(sql)
        .bind(after_seq)
        .bind(name)
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?;
    rows.iter().map(shared::driver_of).collect()
}

pub(crate) async fn delete_driver(pool: &PgPool, id: &str) -> Result<bool, StoreError> {
    let done = sqlx::query("DELETE FROM drivers WHERE id = $1")
        .bind(id)
        .execute(pool)
        .await?;
    Ok(done.rows_affected() > 0)
}

/// The PostgreSQL side of [`super::drivers::insert_fit`].
pub(crate) async fn insert_fit(pool: &PgPool, fit: NewFit) -> Result<bool, StoreError> {
    let mut tx = pool.begin().await?;
    let exists = sqlx::query("SELECT 1 FROM drivers WHERE id = $1 FOR SHARE")
        .bind(&fit.driver_id)
        .fetch_optional(&mut *tx)
        .await?
        .is_some();
    if !exists {
        return Ok(false);
    }
    sqlx::query(
        "INSERT INTO driver_fits (id, driver_id, created_at, plausible, result, series) \
         VALUES ($1, $2, $3, $4, $5, $6)",
    )
    .bind(&fit.id)
    .bind(&fit.driver_id)
    .bind(fit.created_at_ms)
    .bind(fit.plausible)
    .bind(compress(&fit.result))
    .bind(fit.series)
    .execute(&mut *tx)
    .await?;
    for (position, log) in fit.logs.into_iter().enumerate() {
        let seq: i64 = sqlx::query_scalar(
            "INSERT INTO driver_logs (fit_id, position, rows, environment, columns, samples) \
             VALUES ($1, $2, $3, $4, $5, ''::bytea) RETURNING seq",
        )
        .bind(&fit.id)
        .bind(i64::try_from(position).unwrap_or(i64::MAX))
        .bind(log.rows)
        .bind(log.environment)
        .bind(log.columns)
        .fetch_one(&mut *tx)
        .await?;
        for (piece, bytes) in log.pieces.into_iter().enumerate() {
            sqlx::query(
                "INSERT INTO driver_log_pieces (log_seq, piece, bytes) VALUES ($1, $2, $3)",
            )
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
            "UPDATE drivers SET sensitivity_gain = $1, min_difficulty = $2, \
             max_steering_wheel_rate = $3, current_fit = $4, preview_time = $5, \
             preview_time_reason = $6 WHERE id = $7",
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

pub(crate) async fn list_fits(pool: &PgPool, driver_id: &str) -> Result<Vec<FitRow>, StoreError> {
    let rows = sqlx::query(concat!(
        "SELECT ",
        shared::fit_columns!(),
        " FROM driver_fits WHERE driver_id = $1 ORDER BY seq DESC"
    ))
    .bind(driver_id)
    .fetch_all(pool)
    .await?;
    rows.iter().map(fit_of).collect()
}

pub(crate) async fn get_fit(pool: &PgPool, id: &str) -> Result<Option<FitRow>, StoreError> {
    let row = sqlx::query(concat!(
        "SELECT ",
        shared::fit_columns!(),
        " FROM driver_fits WHERE id = $1"
    ))
    .bind(id)
    .fetch_optional(pool)
    .await?;
    row.as_ref().map(fit_of).transpose()
}

pub(crate) async fn get_fit_series(pool: &PgPool, id: &str) -> Result<Option<Vec<u8>>, StoreError> {
    let series: Option<Vec<u8>> =
        sqlx::query_scalar("SELECT series FROM driver_fits WHERE id = $1")
            .bind(id)
            .fetch_optional(pool)
            .await?;
    series.map(|s| decompress(&s)).transpose()
}

pub(crate) async fn log_samples(
    pool: &PgPool,
    fit_id: &str,
    position: i64,
) -> Result<Option<Vec<u8>>, StoreError> {
    let log: Option<(i64, Vec<u8>)> =
        sqlx::query_as("SELECT seq, samples FROM driver_logs WHERE fit_id = $1 AND position = $2")
            .bind(fit_id)
            .bind(position)
            .fetch_optional(pool)
            .await?;
    let Some((seq, mut samples)) = log else {
        return Ok(None);
    };
    let pieces: Vec<Vec<u8>> =
        sqlx::query_scalar("SELECT bytes FROM driver_log_pieces WHERE log_seq = $1 ORDER BY piece")
            .bind(seq)
            .fetch_all(pool)
            .await?;
    samples.extend(pieces.into_iter().flatten());
    Ok(Some(samples))
}
