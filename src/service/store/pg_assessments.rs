//! Stored assessments on PostgreSQL (migrations/postgres/0005): the four statements of
//! [`super::assessments`] for the other backend, which dispatches here.

use sqlx::postgres::PgPool;
use uuid::Uuid;

use super::assessments::{AssessmentRow, NewAssessment};
use super::codec::decompress;
use super::shared::{assessment_columns, assessment_of};
use super::{Cursor, StoreError};

pub(crate) async fn insert(pool: &PgPool, row: &NewAssessment) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO assessments \
         (id, session, time, created_at, model_version, request, response, input) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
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

pub(crate) async fn get(pool: &PgPool, id: Uuid) -> Result<Option<AssessmentRow>, StoreError> {
    let sql = concat!(
        "SELECT ",
        assessment_columns!(),
        " FROM assessments WHERE id = $1"
    );
    let row = sqlx::query(sql)
        .bind(id.as_bytes().as_slice())
        .fetch_optional(pool)
        .await?;
    row.as_ref().map(assessment_of).transpose()
}

pub(crate) async fn get_input(pool: &PgPool, id: Uuid) -> Result<Option<Vec<u8>>, StoreError> {
    let input: Option<Vec<u8>> = sqlx::query_scalar("SELECT input FROM assessments WHERE id = $1")
        .bind(id.as_bytes().as_slice())
        .fetch_optional(pool)
        .await?;
    input.map(|b| decompress(&b)).transpose()
}

pub(crate) async fn session_page(
    pool: &PgPool,
    session: &str,
    after: Cursor,
    limit: u32,
) -> Result<Vec<AssessmentRow>, StoreError> {
    let sql = concat!(
        "SELECT ",
        assessment_columns!(),
        " FROM assessments WHERE session = $1 AND (time, seq) > ($2, $3) \
         ORDER BY time, seq LIMIT $4"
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
