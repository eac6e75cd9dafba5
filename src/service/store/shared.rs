//! What the SQLite and PostgreSQL stores share: reading a row into the store's types, the
//! columns those reads expect, the hand-over of an evaluation to a batching writer, the
//! start of a session's order and the UUID v7 bound of retention by age.
//!
//! Both backends keep the same columns under the same names and types (i64, f64, text,
//! blob/bytea), so a row of either is decoded by one function here, through [`Columns`]
//! (implemented for any `sqlx` row whose database decodes those types). Where the two store
//! a value differently (a fit's `plausible` is an integer in SQLite and a boolean in
//! PostgreSQL) the backend reads that value and passes it in.
//!
//! The SQL itself stays with each backend (`evaluations.rs` beside `pg_evaluations.rs`, and
//! so on): the placeholders differ (`?` and `$n`), and so do the statements where the two
//! databases do a thing differently (SQLite's `json_each` and `BEGIN IMMEDIATE`,
//! PostgreSQL's `unnest`, `FOR UPDATE SKIP LOCKED`, advisory locks, leases). Only the
//! column lists, which both dialects read alike, are here, as macros so that each backend
//! still builds its statements as `&'static str` with `concat!`.

use sqlx::{ColumnIndex, Decode, Row, Type};
use tokio::sync::{mpsc, oneshot};
use uuid::Uuid;

use super::StoreError;
use super::codec::{decompress, is_packed, unpack};
use super::drivers::{DriverRow, FitRow};
use super::evaluations::{Cursor, EvaluationRow, NewEvaluation, Original};
use crate::model::types::DriverParameters;

/// The columns of a stored row, by name, in the types both backends store. Errors are
/// sqlx's (a missing column, a type that does not match).
pub trait Columns {
    /// A `TEXT` column.
    fn text(&self, column: &str) -> Result<String, sqlx::Error>;
    /// A nullable `TEXT` column.
    fn opt_text(&self, column: &str) -> Result<Option<String>, sqlx::Error>;
    /// An integer column (64 bits).
    fn int(&self, column: &str) -> Result<i64, sqlx::Error>;
    /// A nullable integer column.
    fn opt_int(&self, column: &str) -> Result<Option<i64>, sqlx::Error>;
    /// A floating-point column (64 bits).
    fn real(&self, column: &str) -> Result<f64, sqlx::Error>;
    /// A nullable floating-point column.
    fn opt_real(&self, column: &str) -> Result<Option<f64>, sqlx::Error>;
    /// A `BLOB` (SQLite) or `bytea` (PostgreSQL) column.
    fn bytes(&self, column: &str) -> Result<Vec<u8>, sqlx::Error>;
    /// A nullable `BLOB` or `bytea` column.
    fn opt_bytes(&self, column: &str) -> Result<Option<Vec<u8>>, sqlx::Error>;
}

impl<R> Columns for R
where
    R: Row,
    for<'c> &'c str: ColumnIndex<R>,
    for<'r> String: Decode<'r, R::Database>,
    String: Type<R::Database>,
    for<'r> i64: Decode<'r, R::Database>,
    i64: Type<R::Database>,
    for<'r> f64: Decode<'r, R::Database>,
    f64: Type<R::Database>,
    for<'r> Vec<u8>: Decode<'r, R::Database>,
    Vec<u8>: Type<R::Database>,
{
    fn text(&self, column: &str) -> Result<String, sqlx::Error> {
        self.try_get(column)
    }

    fn opt_text(&self, column: &str) -> Result<Option<String>, sqlx::Error> {
        self.try_get(column)
    }

    fn int(&self, column: &str) -> Result<i64, sqlx::Error> {
        self.try_get(column)
    }

    fn opt_int(&self, column: &str) -> Result<Option<i64>, sqlx::Error> {
        self.try_get(column)
    }

    fn real(&self, column: &str) -> Result<f64, sqlx::Error> {
        self.try_get(column)
    }

    fn opt_real(&self, column: &str) -> Result<Option<f64>, sqlx::Error> {
        self.try_get(column)
    }

    fn bytes(&self, column: &str) -> Result<Vec<u8>, sqlx::Error> {
        self.try_get(column)
    }

    fn opt_bytes(&self, column: &str) -> Result<Option<Vec<u8>>, sqlx::Error> {
        self.try_get(column)
    }
}

/// The columns [`evaluation_of`] reads (`original` for the rows whose bodies are packed
/// there).
macro_rules! evaluation_columns {
    () => {
        "seq, id, session, time, created_at, model_version, request, response, original, \
         original_media_type"
    };
}
pub(crate) use evaluation_columns;

/// The columns [`assessment_of`] reads.
macro_rules! assessment_columns {
    () => {
        "seq, id, session, time, created_at, model_version, request, response"
    };
}
pub(crate) use assessment_columns;

/// The columns [`driver_of`] reads.
macro_rules! driver_columns {
    () => {
        "seq, id, name, notes, created_at, sensitivity_gain, min_difficulty, \
         max_steering_wheel_rate, current_fit, preview_time, preview_time_reason"
    };
}
pub(crate) use driver_columns;

/// The columns [`fit_of`] reads.
macro_rules! fit_columns {
    () => {
        "id, driver_id, created_at, plausible, result"
    };
}
pub(crate) use fit_columns;

/// A stored id (16 bytes).
fn id_of(row: &impl Columns) -> Result<Uuid, StoreError> {
    let id = row.bytes("id")?;
    Uuid::from_slice(&id).map_err(|e| StoreError::Corrupt(format!("bad id: {e}")))
}

/// The fields an evaluation and an assessment both have, bodies decompressed.
struct Stored {
    id: Uuid,
    session: Option<String>,
    time: Option<f64>,
    created_at_ms: i64,
    model_version: String,
    request: Vec<u8>,
    response: Vec<u8>,
    cursor: Cursor,
}

/// The stored fields of `row`, its request and response read by the caller.
fn stored_of(
    row: &impl Columns,
    (request, response): (Vec<u8>, Vec<u8>),
) -> Result<Stored, StoreError> {
    let id = id_of(row)?;
    // An absent time is stored as +∞ (it sorts last); it reads back as absent.
    let time = row.real("time")?;
    let seq = row.int("seq")?;
    Ok(Stored {
        id,
        session: row.opt_text("session")?,
        time: time.is_finite().then_some(time),
        created_at_ms: row.int("created_at")?,
        model_version: row.text("model_version")?,
        request,
        response,
        cursor: Cursor { time, seq },
    })
}

/// The request and response of an evaluation row, inflated. A row of either layout reads
/// (see [`super::evaluations::NewEvaluation`]): its bodies packed in `request`, or in
/// `original` (then `request` and `response` are empty), or one deflated body a column
/// (rows stored before the packs).
fn evaluation_bodies(row: &impl Columns) -> Result<(Vec<u8>, Vec<u8>), StoreError> {
    let request = row.bytes("request")?;
    let packed = if is_packed(&request) {
        unpack(&request)?
    } else if request.is_empty() {
        match row.opt_bytes("original")? {
            Some(original) if is_packed(&original) => unpack(&original)?,
            _ => {
                return Err(StoreError::Corrupt(
                    "an evaluation with an empty request and no packed original".to_owned(),
                ));
            }
        }
    } else {
        return Ok((decompress(&request)?, decompress(&row.bytes("response")?)?));
    };
    Ok((packed.request, packed.response))
}

/// A row of [`evaluation_columns`].
pub(crate) fn evaluation_of(row: &impl Columns) -> Result<EvaluationRow, StoreError> {
    let s = stored_of(row, evaluation_bodies(row)?)?;
    Ok(EvaluationRow {
        id: s.id,
        session: s.session,
        time: s.time,
        created_at_ms: s.created_at_ms,
        model_version: s.model_version,
        request: s.request,
        response: s.response,
        original_media_type: row.opt_text("original_media_type")?,
        cursor: s.cursor,
    })
}

/// A row of [`assessment_columns`].
pub(crate) fn assessment_of(
    row: &impl Columns,
) -> Result<super::assessments::AssessmentRow, StoreError> {
    let bodies = (
        decompress(&row.bytes("request")?)?,
        decompress(&row.bytes("response")?)?,
    );
    let s = stored_of(row, bodies)?;
    Ok(super::assessments::AssessmentRow {
        id: s.id,
        session: s.session,
        time: s.time,
        created_at_ms: s.created_at_ms,
        model_version: s.model_version,
        request: s.request,
        response: s.response,
        cursor: s.cursor,
    })
}

/// A row of `original_media_type, coalesce(original, request) AS body`: the body as
/// received, JSON when no original was stored. A pack (in `original` when the row has an
/// original, else in `request`) gives its original, or else its request.
pub(crate) fn original_of(row: &impl Columns) -> Result<Original, StoreError> {
    let media_type = row.opt_text("original_media_type")?;
    let body = row.bytes("body")?;
    let bytes = if is_packed(&body) {
        let packed = unpack(&body)?;
        packed.original.unwrap_or(packed.request)
    } else {
        decompress(&body)?
    };
    Ok(Original {
        media_type: media_type.unwrap_or_else(|| "application/json".to_owned()),
        bytes,
    })
}

/// `after`, or the start of a session's order.
pub(crate) fn after_or_start(after: Option<Cursor>) -> Cursor {
    after.unwrap_or(Cursor {
        time: f64::NEG_INFINITY,
        seq: -1,
    })
}

/// A row of [`driver_columns`].
pub(crate) fn driver_of(row: &impl Columns) -> Result<DriverRow, StoreError> {
    let k = row.opt_real("sensitivity_gain")?;
    let td = row.opt_real("min_difficulty")?;
    let rate = row.opt_real("max_steering_wheel_rate")?;
    let preview = row.opt_real("preview_time")?;
    let parameters = match (k, td) {
        (Some(sensitivity_gain), Some(min_difficulty)) => Some(DriverParameters {
            sensitivity_gain,
            min_difficulty,
            max_steering_wheel_rate: rate,
            // A fit that could not tell T_p drives without preview.
            preview_time: preview.unwrap_or(0.0),
        }),
        _ => None,
    };
    Ok(DriverRow {
        seq: row.int("seq")?,
        id: row.text("id")?,
        name: row.text("name")?,
        notes: row.opt_text("notes")?,
        created_at_ms: row.int("created_at")?,
        parameters,
        current_fit: row.opt_text("current_fit")?,
        preview_time: preview,
        preview_time_reason: row.opt_text("preview_time_reason")?,
    })
}

/// A row of [`fit_columns`], its `plausible` read by the backend (an integer in SQLite, a
/// boolean in PostgreSQL).
pub(crate) fn fit_of(row: &impl Columns, plausible: bool) -> Result<FitRow, StoreError> {
    let result = row.bytes("result")?;
    Ok(FitRow {
        id: row.text("id")?,
        driver_id: row.text("driver_id")?,
        created_at_ms: row.int("created_at")?,
        plausible,
        result: decompress(&result)?,
    })
}

/// An evaluation queued to a backend's batching writer task, and the channel on which
/// its commit (or the batch's failure) is reported.
#[derive(Debug)]
pub(crate) struct WriteJob {
    /// The row.
    pub(crate) row: NewEvaluation,
    /// Told once the row's batch committed or failed.
    pub(crate) done: oneshot::Sender<Result<(), String>>,
}

impl WriteJob {
    /// Queue `row` to `writer` (waiting while its queue is full) and wait for its commit.
    pub(crate) async fn queue(
        writer: &mpsc::Sender<WriteJob>,
        row: NewEvaluation,
    ) -> Result<(), StoreError> {
        let (done, committed) = oneshot::channel();
        writer
            .send(WriteJob { row, done })
            .await
            .map_err(|_| StoreError::WriterGone)?;
        committed
            .await
            .map_err(|_| StoreError::WriterGone)?
            .map_err(|e| StoreError::Database(sqlx::Error::Protocol(e)))
    }
}

/// The smallest UUID v7 created at `ms` (Unix milliseconds): its 48-bit big-endian time
/// prefix, then zeros. Every id created before `ms` sorts below it, as a SQLite blob
/// (migration 0005) and as a PostgreSQL bytea alike.
pub(crate) fn v7_lower_bound(ms: i64) -> [u8; 16] {
    let ms = u64::try_from(ms.max(0)).unwrap_or(0).min((1 << 48) - 1);
    let mut bytes = [0u8; 16];
    bytes[..6].copy_from_slice(&ms.to_be_bytes()[2..]);
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_v7_bound_orders_ids_by_their_creation_millisecond() {
        let at = |ms: u64| {
            let ts = uuid::Timestamp::from_unix(
                uuid::NoContext,
                ms / 1000,
                (ms % 1000) as u32 * 1_000_000,
            );
            *Uuid::new_v7(ts).as_bytes()
        };
        let ms = 1_765_500_000_123u64;
        let bound = v7_lower_bound(ms as i64);
        assert!(at(ms - 1) < bound, "an id a millisecond older sorts below");
        assert!(at(ms) >= bound && at(ms + 1) > bound);
        assert!(at(ms + 1) < v7_lower_bound(ms as i64 + 2));
        assert_eq!(v7_lower_bound(-5), [0u8; 16]);
    }
}
