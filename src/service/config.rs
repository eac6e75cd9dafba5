//! The service's configuration, parsed once from the command line and the environment.

use std::net::SocketAddr;
use std::str::FromStr;
use std::time::Duration;

/// Default request body limit, bytes: room for the largest valid snapshot (1000 obstacles
/// and road edges of many points) with margin.
pub const DEFAULT_MAX_BODY_BYTES: usize = 2 * 1024 * 1024;

/// Default body limit of a fit (`POST /v1/drivers/{id}/fits`), bytes: a 100 Hz log of
/// about three hours as CSV.
pub const DEFAULT_MAX_FIT_BODY_BYTES: usize = 128 * 1024 * 1024;

/// Default number of fits running at once (each holds its parsed log, about 90 bytes a
/// row, and its resampled copies).
pub const DEFAULT_MAX_CONCURRENT_FITS: usize = 2;

/// Configuration of `tdsteer serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Config {
    /// Address to listen on.
    #[arg(long, env = "TDSTEER_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,

    /// SQLite database URL; the file is created if missing.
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

    /// A WebSocket stream that receives no message for this long is closed (`30s`, `5m`).
    #[arg(long, env = "TDSTEER_STREAM_IDLE_TIMEOUT", default_value = "60s", value_parser = parse_duration)]
    pub stream_idle_timeout: Duration,

    /// Worker threads for the jobs engine; default: cores − 1, at least 1.
    #[arg(long, env = "TDSTEER_WORKERS", default_value_t = default_workers())]
    pub workers: usize,

    /// The jobs engine: queue bound, retention.
    #[command(flatten)]
    pub jobs: crate::service::jobs::JobsConfig,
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
            stream_idle_timeout: Duration::from_secs(60),
            workers: default_workers(),
            jobs: crate::service::jobs::JobsConfig::default(),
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

/// How long stored evaluations are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retention {
    /// Delete evaluations created longer ago than this.
    MaxAge(Duration),
    /// Keep only the newest this many evaluations.
    MaxCount(u64),
}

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

/// Parse `<integer><unit>` with unit `s`, `m`, `h` or `d` into a duration.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let split = s
        .find(|c: char| !c.is_ascii_digit())
        .ok_or_else(|| format!("{s:?} has no unit (use s, m, h or d)"))?;
    let (digits, unit) = s.split_at(split);
    let value: u64 = digits
        .parse()
        .map_err(|_| format!("{s:?} does not start with a whole number"))?;
    let seconds_per_unit = match unit {
        "s" => 1,
        "m" => 60,
        "h" => 3600,
        "d" => 86_400,
        _ => return Err(format!("unknown unit {unit:?} in {s:?} (use s, m, h or d)")),
    };
    value
        .checked_mul(seconds_per_unit)
        .map(Duration::from_secs)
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
        assert!("h".parse::<Retention>().is_err());
        assert!("".parse::<Retention>().is_err());
    }

    #[test]
    fn workers_at_least_one() {
        assert!(default_workers() >= 1);
    }
}
