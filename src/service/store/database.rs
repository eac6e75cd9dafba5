//! The service's database, SQLite or PostgreSQL, behind one handle.
//!
//! [`Database`] is what the application state holds; [`Pool`] is what the stored concerns'
//! functions (drivers, fits and logs in [`super::drivers`], assessments in
//! [`super::assessments`]) take. Both are enums over the two backends rather than a trait
//! per concern with two implementations:
//!
//! - every concern of one process lives in the same database, so one value chooses the
//!   backend once, at start, and each call is a `match` the compiler checks for both arms; a
//!   trait object per concern would let a process mix backends that cannot share a
//!   transaction and would box every future (async trait methods are not object safe);
//! - the row types (`EvaluationRow`, `DriverRow`, …) are the same for both backends, so the
//!   handlers and their tests do not change with the backend;
//! - each backend's statements stay in their own files (`evaluations.rs`, `drivers.rs`,
//!   `assessments.rs` for SQLite, `pg_*.rs` for PostgreSQL); the dispatch is the first lines
//!   of each public function.
//!
//! The job queue stays a trait (`JobQueue`): its SQLite and PostgreSQL implementations
//! differ in kind (in-process wake-ups against leases shared by processes), and the
//! `worker` process uses it without the rest of the store.

use sqlx::postgres::PgPool;
use sqlx::sqlite::SqlitePool;
use uuid::Uuid;

use super::pg_evaluations::PgStore;
use super::{Cursor, EvaluationRow, NewEvaluation, Original, Retention, Store, StoreError};

/// A connection pool of either backend; cheap to clone.
#[derive(Debug, Clone)]
pub enum Pool {
    /// The embedded SQLite file.
    Sqlite(SqlitePool),
    /// A PostgreSQL server, tdsteer's schema first on the search path.
    Postgres(PgPool),
}

impl Pool {
    /// Close every connection; later queries fail (tests of a lost database).
    pub async fn close(&self) {
        match self {
            Self::Sqlite(pool) => pool.close().await,
            Self::Postgres(pool) => pool.close().await,
        }
    }

    /// Whether this is PostgreSQL.
    pub fn is_postgres(&self) -> bool {
        matches!(self, Self::Postgres(_))
    }
}

/// The database of a `serve` process; cheap to clone.
#[derive(Debug, Clone)]
pub struct Database {
    pool: Pool,
    evaluations: Evaluations,
}

/// The evaluation store of either backend (each has its own batching writer).
#[derive(Debug, Clone)]
enum Evaluations {
    Sqlite(Store),
    Postgres(PgStore),
}

impl From<Store> for Database {
    fn from(store: Store) -> Self {
        Self {
            pool: Pool::Sqlite(store.pool().clone()),
            evaluations: Evaluations::Sqlite(store),
        }
    }
}

impl From<PgStore> for Database {
    fn from(store: PgStore) -> Self {
        Self {
            pool: Pool::Postgres(store.pool().clone()),
            evaluations: Evaluations::Postgres(store),
        }
    }
}

impl Database {
    /// The pool, for the drivers' and assessments' functions.
    pub fn pool(&self) -> &Pool {
        &self.pool
    }

    /// Close the database for a clean stop, waiting at most `limit` (see [`Store::close`]);
    /// whether everything closed in time.
    pub async fn close(&self, limit: std::time::Duration) -> bool {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.close(limit).await,
            Evaluations::Postgres(store) => tokio::time::timeout(limit, store.pool().close())
                .await
                .is_ok(),
        }
    }

    /// `SELECT 1`: is the database reachable?
    pub async fn ping(&self) -> Result<(), StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.ping().await,
            Evaluations::Postgres(store) => store.ping().await,
        }
    }

    /// Store `row`; returns once its transaction has committed.
    pub async fn insert(&self, row: NewEvaluation) -> Result<(), StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.insert(row).await,
            Evaluations::Postgres(store) => store.insert(row).await,
        }
    }

    /// The evaluation `id`, if stored.
    pub async fn get(&self, id: Uuid) -> Result<Option<EvaluationRow>, StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.get(id).await,
            Evaluations::Postgres(store) => store.get(id).await,
        }
    }

    /// The body of evaluation `id` as received (see [`Store::get_original`]).
    pub async fn get_original(&self, id: Uuid) -> Result<Option<Original>, StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.get_original(id).await,
            Evaluations::Postgres(store) => store.get_original(id).await,
        }
    }

    /// Up to `limit` evaluations of `session` after `after`, in time order (ties by
    /// insertion).
    pub async fn session_page(
        &self,
        session: &str,
        after: Option<Cursor>,
        limit: u32,
    ) -> Result<Vec<EvaluationRow>, StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.session_page(session, after, limit).await,
            Evaluations::Postgres(store) => store.session_page(session, after, limit).await,
        }
    }

    /// Delete what `retention` does not keep; returns how many evaluations were deleted.
    pub async fn apply_retention(&self, retention: Retention) -> Result<u64, StoreError> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => store.apply_retention(retention).await,
            Evaluations::Postgres(store) => store.apply_retention(retention).await,
        }
    }

    /// Spawn the retention task of either backend: [`Database::apply_retention`] every
    /// `interval`.
    pub fn spawn_retention(&self, retention: Retention, interval: std::time::Duration) {
        match &self.evaluations {
            Evaluations::Sqlite(store) => {
                tokio::spawn(super::retention_task(store.clone(), retention, interval));
            }
            Evaluations::Postgres(store) => {
                tokio::spawn(super::pg_evaluations::retention_task(
                    store.clone(),
                    retention,
                    interval,
                ));
            }
        }
    }

    /// The SQLite store, when that is the backend (its job queue shares the file).
    pub fn sqlite(&self) -> Option<&Store> {
        match &self.evaluations {
            Evaluations::Sqlite(store) => Some(store),
            Evaluations::Postgres(_) => None,
        }
    }
}
