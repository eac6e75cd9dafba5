//! The integration tests, one binary: the real router over a real SQLite file, the real
//! binary for the CLI and crash tests, the model end to end. One binary links once (ten
//! used to link ten times, each with the whole dependency tree); each file is a module,
//! `common` the shared helpers. A new test file is a new `mod` line here.

mod common;

/// The suites run twice read this: here, at the crate's root, the SQLite instance
/// (`http_jobs_postgres` sets its own).
const JOBS_ON_POSTGRES: bool = false;
/// Likewise for the evaluation and driver suites (`http_postgres`, `http_drivers_postgres`
/// set their own).
const STORE_ON_POSTGRES: bool = false;

mod access;
mod assess;
mod assess_admission;
mod bodies;
mod crash_restart;
mod examples;
mod fidelity;
mod fit_limits;
mod fitting;
mod fitting_logs;
mod fitting_recovery;
// Also compiled as `http_postgres::suite` and `http_drivers_postgres::suite`, on purpose.
#[allow(clippy::duplicate_mod)]
mod http;
#[allow(clippy::duplicate_mod)]
mod http_drivers;
mod http_drivers_postgres;
// Also compiled as `http_jobs_postgres::suite`, on purpose.
#[allow(clippy::duplicate_mod)]
mod http_jobs;
mod http_jobs_postgres;
mod http_postgres;
mod long_drive;
mod model_snapshot;
mod operability;
mod osi;
mod postgres_jobs;
mod postgres_store;
mod retention_bound;
mod scenario;
mod store_errors;
mod stream;
mod stream_storage;
mod surprises;
mod timeouts;
mod validation;
mod vehicle;
