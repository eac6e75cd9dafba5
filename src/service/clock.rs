//! The wall clock, in the form every stored timestamp uses.

/// Milliseconds since the Unix epoch, UTC, now.
pub fn now_ms() -> i64 {
    let nanos = time::OffsetDateTime::now_utc().unix_timestamp_nanos();
    i64::try_from(nanos / 1_000_000).unwrap_or(i64::MAX)
}
