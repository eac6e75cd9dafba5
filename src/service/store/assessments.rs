//! Stored assessments (migration 0009): insert, one by id, a session's page, the model
//! input of one. Plain statements on the pool, each its own transaction; nothing else in
//! the service writes this table. The bodies are compressed with
//! [`super::evaluations::compress`].
//!
//! The interface is four functions over either backend's [`Pool`] and two row types; a
//! PostgreSQL pool is handed to [`super::pg_assessments`], which implements the same four
//! with its own SQL; both read their rows with [`super::shared::assessment_of`].

use uuid::Uuid;

use super::codec::decompress;
use super::database::Pool;
use super::shared::{after_or_start, assessment_columns, assessment_of};
use super::{Cursor, StoreError, pg_assessments as pg};

/// An assessment to store; the bodies already compressed.
#[derive(Debug, Clone)]
pub struct NewAssessment {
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
    /// Compressed request JSON.
    pub request: Vec<u8>,
    /// Compressed response JSON.
    pub response: Vec<u8>,
    /// Compressed JSON of the model's input ([`crate::model::assess::AssessmentInput`]).
    pub input: Vec<u8>,
}

/// A stored assessment, bodies decompressed (not the input: [`get_input`]).
#[derive(Debug, Clone)]
pub struct AssessmentRow {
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
    /// Position in its session's order.
    pub cursor: Cursor,
}

/// Store `row`; returns once committed.
pub async fn insert(pool: &Pool, row: &NewAssessment) -> Result<(), StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::insert(pool, row).await,
    };
    sqlx::query(
        "INSERT INTO assessments \
         (id, session, time, created_at, model_version, request, response, input) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(row.id.as_bytes().as_slice())
    .bind(row.session.as_deref())
    .bind(row.time.unwrap_or(f64::INFINITY))
    .bind(row.created_at_ms)
    .bind(row.model_version.as_str())
    .bind(row.request.as_slice())
    .bind(row.response.as_slice())
    .bind(row.input.as_slice())
    .execute(pool)
    .await?;
    Ok(())
}

/// The assessment `id`, if stored.
pub async fn get(pool: &Pool, id: Uuid) -> Result<Option<AssessmentRow>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::get(pool, id).await,
    };
    let sql = concat!(
        "SELECT ",
        assessment_columns!(),
        " FROM assessments WHERE id = ?"
    );
    let row = sqlx::query(sql)
        .bind(id.as_bytes().as_slice())
        .fetch_optional(pool)
        .await?;
    row.as_ref().map(assessment_of).transpose()
}

/// The model input of assessment `id` (JSON, decompressed), if stored.
pub async fn get_input(pool: &Pool, id: Uuid) -> Result<Option<Vec<u8>>, StoreError> {
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::get_input(pool, id).await,
    };
    let input: Option<Vec<u8>> = sqlx::query_scalar("SELECT input FROM assessments WHERE id = ?")
        .bind(id.as_bytes().as_slice())
        .fetch_optional(pool)
        .await?;
    input.map(|b| decompress(&b)).transpose()
}

/// Up to `limit` assessments of `session` after `after`, in time order (ties by insertion).
pub async fn session_page(
    pool: &Pool,
    session: &str,
    after: Option<Cursor>,
    limit: u32,
) -> Result<Vec<AssessmentRow>, StoreError> {
    let after = after_or_start(after);
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::session_page(pool, session, after, limit).await,
    };
    let sql = concat!(
        "SELECT ",
        assessment_columns!(),
        " FROM assessments WHERE session = ? AND (time, seq) > (?, ?) \
         ORDER BY time, seq LIMIT ?"
    );
    let rows = sqlx::query(sql)
        .bind(session)
        .bind(after.time)
        .bind(after.seq)
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?;
    rows.iter().map(assessment_of).collect()
}
