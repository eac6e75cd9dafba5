//! The jobs API suite (tests/it/http_jobs.rs) with the jobs in a real PostgreSQL server
//! (`serve --jobs-database postgres://…`), one server per test.

const JOBS_ON_POSTGRES: bool = true;

#[path = "http_jobs.rs"]
mod suite;
