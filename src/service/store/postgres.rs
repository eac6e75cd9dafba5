//! Connecting to PostgreSQL: tdsteer's own schema (created if missing), its own migrations
//! (migrations/postgres), `synchronous_commit = on` on every connection, so an acknowledged
//! write has reached the server's WAL on disk, as a SQLite commit has reached its file.
//!
//! Queries are runtime queries (`sqlx::query`), so the build needs no database.

use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::Connection;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};

/// The schema tdsteer's tables live in unless configured otherwise.
pub const DEFAULT_SCHEMA: &str = "tdsteer";

/// How long opening the database may take before the process gives up (unreachable host,
/// server not accepting connections): `serve` and `worker` exit well within 10 s.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A pooled connection idle at least this long is pinged before it is handed out; one used
/// more recently is handed out as it is. sqlx's default pings every connection on every
/// acquire, a round trip before each statement (4.5–5.4 ms of a batch's 16 ms at
/// saturation, docs/performance.md). A connection that a lost server broke while it was in
/// use fails its statement (503) and is dropped by the ping sqlx still sends when a
/// connection goes back to the pool; one broken while idle fails the first statement
/// handed it within this time, and is found by the ping after it.
pub const IDLE_PING: Duration = Duration::from_secs(1);

/// Whether `url` names a PostgreSQL database.
pub fn is_postgres_url(url: &str) -> bool {
    url.starts_with("postgres://") || url.starts_with("postgresql://")
}

/// `url` with its password replaced by `***`, for messages and logs.
pub fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let (authority, tail) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{tail}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

/// A schema name tdsteer accepts: a lowercase SQL identifier (`[a-z_][a-z0-9_]*`, at most
/// 63 bytes), so it can be written into statements unquoted and unescaped.
pub fn valid_schema(schema: &str) -> Result<(), String> {
    let mut bytes = schema.bytes();
    let first_ok = bytes
        .next()
        .is_some_and(|b| b.is_ascii_lowercase() || b == b'_');
    if first_ok
        && schema.len() <= 63
        && bytes.all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
    {
        Ok(())
    } else {
        Err(format!(
            "invalid schema {schema:?}: use lowercase letters, digits and _ (not first), \
             at most 63 characters"
        ))
    }
}

/// Open a pool of at most `connections` on `url` with `schema` first on the search path;
/// create the schema if missing and apply the migrations. Fails within about
/// [`CONNECT_TIMEOUT`] when the server cannot be reached or refuses the credentials.
pub async fn connect(url: &str, schema: &str, connections: u32) -> anyhow::Result<PgPool> {
    valid_schema(schema).map_err(anyhow::Error::msg)?;
    let shown = redact(url);
    let options = PgConnectOptions::from_str(url)
        .with_context(|| format!("invalid PostgreSQL URL {shown}"))?
        .application_name("tdsteer")
        .options([("search_path", schema), ("synchronous_commit", "on")]);
    let pool = PgPoolOptions::new()
        .max_connections(connections.max(1))
        .acquire_timeout(CONNECT_TIMEOUT)
        .test_before_acquire(false)
        .before_acquire(|connection, meta| {
            Box::pin(async move {
                if meta.idle_for >= IDLE_PING {
                    connection.ping().await?;
                }
                Ok(true)
            })
        })
        .connect_with(options)
        .await
        .map_err(|e| anyhow::anyhow!("cannot connect to PostgreSQL at {shown}: {e}"))?;
    // Two processes starting at once: the advisory lock orders their CREATE SCHEMA (an
    // `IF NOT EXISTS` alone can still collide on the catalog's unique index).
    let mut tx = pool.begin().await?;
    sqlx::query("SELECT pg_advisory_xact_lock(7242031)")
        .execute(&mut *tx)
        .await?;
    // A schema that has tables but no migration history is not one tdsteer made: refused
    // before the migrations touch it.
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT c.relname::text FROM pg_class c \
         JOIN pg_namespace n ON n.oid = c.relnamespace \
         WHERE n.nspname = $1 AND c.relkind IN ('r', 'p', 'v', 'm', 'f') ORDER BY 1",
    )
    .bind(schema)
    .fetch_all(&mut *tx)
    .await
    .with_context(|| format!("cannot list the tables of the schema {schema}"))?;
    if !tables.is_empty() && !tables.iter().any(|t| t == "_sqlx_migrations") {
        anyhow::bail!(
            "refusing to use the schema {schema} at {shown}: it has tables ({}) but no \
             migration history of tdsteer's (no _sqlx_migrations table), so tdsteer did not \
             make it; nothing in it was changed. Give another --database-schema",
            tables.join(", ")
        );
    }
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "CREATE SCHEMA IF NOT EXISTS {schema}"
    )))
    .execute(&mut *tx)
    .await
    .with_context(|| format!("cannot create the schema {schema}"))?;
    tx.commit().await?;
    sqlx::migrate!("./migrations/postgres")
        .run(&pool)
        .await
        .context("failed to apply the PostgreSQL migrations")?;
    Ok(pool)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_password_never_shows() {
        assert_eq!(
            redact("postgres://tdsteer:s3cret@db:5432/app"),
            "postgres://tdsteer:***@db:5432/app"
        );
        assert_eq!(redact("postgres://db/app"), "postgres://db/app");
        assert_eq!(redact("postgres://me@db/app"), "postgres://me@db/app");
        assert!(is_postgres_url("postgresql://x/y"));
        assert!(!is_postgres_url("sqlite://x.db"));
    }

    #[test]
    fn schemas_are_plain_identifiers() {
        assert!(valid_schema("tdsteer").is_ok());
        assert!(valid_schema("_t2").is_ok());
        assert!(valid_schema("").is_err());
        assert!(valid_schema("2x").is_err());
        assert!(valid_schema("a;drop").is_err());
        assert!(valid_schema("Tdsteer").is_err());
    }
}
