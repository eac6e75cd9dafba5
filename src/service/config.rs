//! The service's configuration, parsed once from the command line and the environment.
//!
//! It depends on the store for plain values only (the [`Retention`] type, the default
//! PostgreSQL schema); neither the store nor the jobs engine depends on it for theirs:
//! the jobs engine takes its [`JobsConfig`] from here, the store takes plain values.

use std::net::SocketAddr;
use std::str::FromStr;
use std::time::Duration;

pub use crate::service::store::Retention;

/// Default request body limit, bytes: room for the largest valid snapshot (1000 obstacles
/// and road edges of many points) with margin.
pub const DEFAULT_MAX_BODY_BYTES: usize = 2 * 1024 * 1024;

/// Default body limit of a fit (`POST /v1/drivers/{id}/fits`), bytes: a 100 Hz log of
/// about three hours as CSV.
pub const DEFAULT_MAX_FIT_BODY_BYTES: usize = 128 * 1024 * 1024;

/// Default number of fits running at once (each holds its parsed log, about 90 bytes a
/// row, and its resampled copies).
pub const DEFAULT_MAX_CONCURRENT_FITS: usize = 2;

/// Default memory budget of the fits running at once, bytes (`--fit-memory-budget`): room
/// for one fit of a 128 MiB JSON body (about 1.9 bytes of the server's memory per body byte,
/// docs/performance.md "Tenth stop") beside small ones, but not for two large ones.
pub const DEFAULT_FIT_MEMORY_BUDGET: usize = 256 * 1024 * 1024;

/// Default number of assessments (`POST /v1/snapshots/assess`) admitted at once, running or
/// waiting for a thread: four per core, at least four. An assessment costs 5–20 ms of one
/// core (docs/performance.md), so a full queue waits at most tens of milliseconds; beyond it
/// the service answers 503 at once instead of letting requests queue for seconds.
pub fn default_max_pending_assessments() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get() * 4)
        .unwrap_or(4)
        .max(4)
}

/// Configuration of `tdsteer serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Config {
    /// Address to listen on.
    #[arg(long, env = "TDSTEER_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,

    /// Where everything is stored: a SQLite URL (`sqlite://tdsteer.db`, the file created if
    /// missing) or a PostgreSQL one (`postgres://user:password@host/db`: evaluations,
    /// assessments, driver profiles and jobs in `--database-schema`, shared by every
    /// `serve` and `tdsteer worker` process on it).
    #[arg(
        long,
        env = "TDSTEER_DATABASE_URL",
        default_value = "sqlite://tdsteer.db"
    )]
    pub database: String,

    /// Retention of stored evaluations: by age (`30d`, `12h`, `15m`, `90s`) or by count
    /// (`1000000`, the newest kept). Unset: keep everything.
    #[arg(long, env = "TDSTEER_RETAIN_EVALUATIONS")]
    pub retain_evaluations: Option<Retention>,

    /// How often the retention task runs (`60s`, `5m`, ...).
    #[arg(long, env = "TDSTEER_RETENTION_INTERVAL", default_value = "60s", value_parser = parse_duration)]
    pub retention_interval: Duration,

    /// Largest accepted request body, bytes (413 beyond).
    #[arg(long, env = "TDSTEER_MAX_BODY_BYTES", default_value_t = DEFAULT_MAX_BODY_BYTES)]
    pub max_body_bytes: usize,

    /// Largest accepted fit body (`POST /v1/drivers/{id}/fits`, JSON or multipart), bytes:
    /// a declared `Content-Length` over it is refused (413) before the body is read, a
    /// streamed body as soon as it passes it.
    #[arg(long, env = "TDSTEER_MAX_FIT_BODY_BYTES", default_value_t = DEFAULT_MAX_FIT_BODY_BYTES)]
    pub max_fit_body_bytes: usize,

    /// Fits running at once; a fit over the cap is answered 503 with `Retry-After` before
    /// its body is read.
    #[arg(long, env = "TDSTEER_MAX_CONCURRENT_FITS", default_value_t = DEFAULT_MAX_CONCURRENT_FITS,
          value_parser = parse_positive)]
    pub max_concurrent_fits: usize,

    /// Memory budget of the fits running at once, bytes; 0: none (only
    /// `--max-concurrent-fits`). Each fit is estimated from its declared `Content-Length`
    /// (`--max-fit-body-bytes` when none is declared) times the measured memory per body byte
    /// of its kind (JSON or multipart CSV), at most the whole budget; a fit that would take the
    /// running fits' estimates over the budget is answered 503 with `Retry-After` before its
    /// body is read, so two large fits never run together while small ones still do.
    #[arg(long, env = "TDSTEER_FIT_MEMORY_BUDGET", default_value_t = DEFAULT_FIT_MEMORY_BUDGET)]
    pub fit_memory_budget: usize,

    /// Assessments admitted at once, running or waiting for a thread (default four per
    /// core); one over it is answered 503 `assessments-busy` with `Retry-After` at once.
    /// Assessments asked for by a stream are not counted: a stream waits for its own.
    #[arg(long, env = "TDSTEER_MAX_PENDING_ASSESSMENTS",
          default_value_t = default_max_pending_assessments(), value_parser = parse_positive)]
    pub max_pending_assessments: usize,

    /// A WebSocket stream that receives no message for this long is closed (`30s`, `5m`).
    #[arg(long, env = "TDSTEER_STREAM_IDLE_TIMEOUT", default_value = "60s", value_parser = parse_duration)]
    pub stream_idle_timeout: Duration,

    /// Worker threads for the jobs engine; default: cores − 1, at least 1. `0` serves the
    /// API only (runs are left to `tdsteer worker` processes on the shared job database).
    #[arg(long, env = "TDSTEER_WORKERS", default_value_t = default_workers())]
    pub workers: usize,

    /// PostgreSQL URL (`postgres://user:password@host/db`) of a job queue shared with other
    /// `serve` and `tdsteer worker` processes, when `--database` is SQLite. Unset: jobs
    /// live in `--database`.
    #[arg(long, env = "TDSTEER_JOBS_DATABASE_URL")]
    pub jobs_database: Option<String>,

    /// The PostgreSQL schema of tdsteer's tables (created if missing).
    #[arg(long, env = "TDSTEER_DATABASE_SCHEMA", default_value = crate::service::store::postgres::DEFAULT_SCHEMA)]
    pub database_schema: String,

    /// The jobs engine: queue bound, retention.
    #[command(flatten)]
    pub jobs: JobsConfig,

    /// File of admitted API keys, one `<scope> <sha256-hex> [label]` a line
    /// (`tdsteer keys new` prints one). With keys, every request but the probes and the
    /// docs needs `Authorization: Bearer <key>`.
    #[arg(long, env = "TDSTEER_API_KEYS_FILE")]
    pub api_keys_file: Option<std::path::PathBuf>,

    /// Admitted API keys as the file's lines, separated by newlines or `;`.
    #[arg(long, env = "TDSTEER_API_KEYS", hide_env_values = true)]
    pub api_keys: Option<String>,

    /// Serve without keys on an address other than loopback (anyone who reaches the port
    /// may read and delete everything).
    #[arg(long, env = "TDSTEER_INSECURE_NO_AUTH")]
    pub insecure_no_auth: bool,

    /// Host names the service answers for (`Host` header, port ignored), comma-separated;
    /// `*` for any. Default: `localhost`, `127.0.0.1`, `::1` and the `--addr` host.
    #[arg(long, env = "TDSTEER_ALLOWED_HOSTS", value_delimiter = ',')]
    pub allowed_hosts: Vec<String>,

    /// Longest wait for a whole request head, new or on a kept-alive connection (so also
    /// the keep-alive idle timeout): `10s`, `500ms`.
    #[arg(long, env = "TDSTEER_HEADER_READ_TIMEOUT", default_value = "10s", value_parser = parse_duration)]
    pub header_read_timeout: Duration,

    /// Longest wait for the next piece of a request body (408 beyond).
    #[arg(long, env = "TDSTEER_BODY_READ_TIMEOUT", default_value = "10s", value_parser = parse_duration)]
    pub body_read_timeout: Duration,

    /// Longest time from a request's head to its response's head (a body still arriving:
    /// 408; a handler still working: 503).
    #[arg(long, env = "TDSTEER_REQUEST_TIMEOUT", default_value = "120s", value_parser = parse_duration)]
    pub request_timeout: Duration,

    /// Most connections open at once; 0: the open-descriptor limit less 128. At the cap the
    /// longest-idle connection is closed for a new one.
    #[arg(long, env = "TDSTEER_MAX_CONNECTIONS", default_value_t = 0)]
    pub max_connections: usize,

    /// Longest graceful shutdown after SIGTERM or Ctrl-C; what is left is then dropped.
    #[arg(long, env = "TDSTEER_SHUTDOWN_TIMEOUT", default_value = "30s", value_parser = parse_duration)]
    pub shutdown_timeout: Duration,

    /// Browser origins allowed besides the service's own (`https://app.example`),
    /// comma-separated.
    #[arg(long, env = "TDSTEER_ALLOWED_ORIGINS", value_delimiter = ',')]
    pub allowed_origins: Vec<String>,
}

impl Config {
    /// A configuration with every default and the given database URL (tests, embedding).
    pub fn with_database(database: impl Into<String>) -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            database: database.into(),
            retain_evaluations: None,
            retention_interval: Duration::from_secs(60),
            max_body_bytes: DEFAULT_MAX_BODY_BYTES,
            max_fit_body_bytes: DEFAULT_MAX_FIT_BODY_BYTES,
            max_concurrent_fits: DEFAULT_MAX_CONCURRENT_FITS,
            fit_memory_budget: DEFAULT_FIT_MEMORY_BUDGET,
            max_pending_assessments: default_max_pending_assessments(),
            stream_idle_timeout: Duration::from_secs(60),
            workers: default_workers(),
            jobs_database: None,
            database_schema: crate::service::store::postgres::DEFAULT_SCHEMA.to_owned(),
            jobs: JobsConfig::default(),
            api_keys_file: None,
            api_keys: None,
            insecure_no_auth: false,
            allowed_hosts: Vec::new(),
            allowed_origins: Vec::new(),
            header_read_timeout: Duration::from_secs(10),
            body_read_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(120),
            max_connections: 0,
            shutdown_timeout: Duration::from_secs(30),
        }
    }
}

/// Default bound on queued runs.
pub const DEFAULT_MAX_QUEUED_RUNS: u64 = 100_000;

/// Default lease of a run claimed from a PostgreSQL queue (the `--lease` default).
pub const DEFAULT_LEASE: Duration = Duration::from_secs(30);
/// Default heartbeat period (the `--heartbeat` default): a third of the lease, so two
/// heartbeats may be lost.
pub const DEFAULT_HEARTBEAT: Duration = Duration::from_secs(10);

/// Configuration of the jobs engine (flattened into the service's configuration).
#[derive(Debug, Clone, clap::Args)]
pub struct JobsConfig {
    /// Most runs waiting in the queue; a submission past it is answered 429.
    #[arg(long, env = "TDSTEER_MAX_QUEUED_RUNS", default_value_t = DEFAULT_MAX_QUEUED_RUNS)]
    pub max_queued_runs: u64,

    /// Delete finished jobs (and their results) this long after they finished (`7d`,
    /// `12h`, ...). Unset: keep them.
    #[arg(long, env = "TDSTEER_RETAIN_JOBS", value_parser = parse_duration)]
    pub retain_jobs: Option<Duration>,

    /// Lease of a run claimed from a PostgreSQL queue (`30s`, `1500ms`): a run whose worker
    /// stops renewing it for this long is claimed again by another.
    #[arg(long, env = "TDSTEER_LEASE", default_value = "30s", value_parser = parse_duration)]
    pub lease: Duration,

    /// How often a worker renews its leases, and how soon a cancel reaches a run in flight.
    #[arg(long, env = "TDSTEER_HEARTBEAT", default_value = "10s", value_parser = parse_duration)]
    pub heartbeat: Duration,
}

impl Default for JobsConfig {
    fn default() -> Self {
        Self {
            max_queued_runs: DEFAULT_MAX_QUEUED_RUNS,
            retain_jobs: None,
            lease: DEFAULT_LEASE,
            heartbeat: DEFAULT_HEARTBEAT,
        }
    }
}

/// A count of at least 1.
fn parse_positive(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(_) => Err("must be at least 1".to_owned()),
        Err(e) => Err(format!("not a count: {e}")),
    }
}

/// Cores − 1, at least 1.
pub fn default_workers() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get().saturating_sub(1))
        .unwrap_or(1)
        .max(1)
}

/// Parsed here, from `30d` (an age) or `1000000` (a count); the type is the store's, which
/// takes it as a plain value and knows nothing of the configuration.
impl FromStr for Retention {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
            let count: u64 = s.parse().map_err(|e| format!("invalid count {s:?}: {e}"))?;
            if count == 0 {
                return Err("a retention count must be at least 1".to_owned());
            }
            return Ok(Self::MaxCount(count));
        }
        let age = parse_duration(s)?;
        if age.is_zero() {
            return Err("a retention age must be positive".to_owned());
        }
        Ok(Self::MaxAge(age))
    }
}

/// Parse `<integer><unit>` with unit `ms`, `s`, `m`, `h` or `d` into a duration.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let split = s
        .find(|c: char| !c.is_ascii_digit())
        .ok_or_else(|| format!("{s:?} has no unit (use ms, s, m, h or d)"))?;
    let (digits, unit) = s.split_at(split);
    let value: u64 = digits
        .parse()
        .map_err(|_| format!("{s:?} does not start with a whole number"))?;
    let millis_per_unit = match unit {
        "ms" => 1,
        "s" => 1000,
        "m" => 60_000,
        "h" => 3_600_000,
        "d" => 86_400_000,
        _ => {
            return Err(format!(
                "unknown unit {unit:?} in {s:?} (use ms, s, m, h or d)"
            ));
        }
    };
    value
        .checked_mul(millis_per_unit)
        .map(Duration::from_millis)
        .ok_or_else(|| format!("{s:?} is too long"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retention_by_age_and_by_count() {
        assert_eq!(
            "30d".parse::<Retention>(),
            Ok(Retention::MaxAge(Duration::from_secs(30 * 86_400)))
        );
        assert_eq!(
            "12h".parse::<Retention>(),
            Ok(Retention::MaxAge(Duration::from_secs(12 * 3600)))
        );
        assert_eq!(
            "1000000".parse::<Retention>(),
            Ok(Retention::MaxCount(1_000_000))
        );
        assert!("0".parse::<Retention>().is_err());
        assert!("0h".parse::<Retention>().is_err());
        assert!("12x".parse::<Retention>().is_err());
        assert_eq!(parse_duration("1500ms"), Ok(Duration::from_millis(1500)));
        assert!("h".parse::<Retention>().is_err());
        assert!("".parse::<Retention>().is_err());
        assert_eq!(parse_duration("250ms"), Ok(Duration::from_millis(250)));
        assert_eq!(parse_duration("5m"), Ok(Duration::from_secs(300)));
    }

    #[test]
    fn workers_at_least_one() {
        assert!(default_workers() >= 1);
    }
}
