//! Stored assessments (migration 0009): insert, one by id, a session's page, the model
//! input of one. Plain statements on the pool, each its own transaction; nothing else in
//! the service writes this table. The bodies are compressed with
//! [`super::evaluations::compress`].
//!
//! The interface is four functions over either backend's [`Pool`] and two row types; a
//! PostgreSQL pool is handed to [`super::pg_assessments`], which implements the same four.

use sqlx::Row;
use sqlx::sqlite::SqliteRow;
use uuid::Uuid;

use super::database::Pool;
use super::evaluations::decompress;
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

const COLUMNS: &str = "seq, id, session, time, created_at, model_version, request, response";

fn decode(row: &SqliteRow) -> Result<AssessmentRow, StoreError> {
    let id: Vec<u8> = row.try_get("id")?;
    let id = Uuid::from_slice(&id).map_err(|e| StoreError::Corrupt(format!("bad id: {e}")))?;
    let time: f64 = row.try_get("time")?;
    let seq: i64 = row.try_get("seq")?;
    let request: Vec<u8> = row.try_get("request")?;
    let response: Vec<u8> = row.try_get("response")?;
    Ok(AssessmentRow {
        id,
        session: row.try_get("session")?,
        time: time.is_finite().then_some(time),
        created_at_ms: row.try_get("created_at")?,
        model_version: row.try_get("model_version")?,
        request: decompress(&request)?,
        response: decompress(&response)?,
        cursor: Cursor { time, seq },
    })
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
    let sql = format!("SELECT {COLUMNS} FROM assessments WHERE id = ?");
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id.as_bytes().as_slice())
        .fetch_optional(pool)
        .await?;
    row.as_ref().map(decode).transpose()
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
    let after = after.unwrap_or(Cursor {
        time: f64::NEG_INFINITY,
        seq: -1,
    });
    let pool = match pool {
        Pool::Sqlite(pool) => pool,
        Pool::Postgres(pool) => return pg::session_page(pool, session, after, limit).await,
    };
    let sql = format!(
        "SELECT {COLUMNS} FROM assessments WHERE session = ? AND (time, seq) > (?, ?) \
         ORDER BY time, seq LIMIT ?"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(session)
        .bind(after.time)
        .bind(after.seq)
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?;
    rows.iter().map(decode).collect()
}
