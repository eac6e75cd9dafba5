//! The jobs API suite (tests/it/http_jobs.rs) with the jobs in a real PostgreSQL server
//! (`serve --jobs-database postgres://…`), one server per test.

const JOBS_ON_POSTGRES: bool = true;

// The one file is compiled twice on purpose, once per backend (tests/it/main.rs).
#[allow(clippy::duplicate_mod)]
#[path = "http_jobs.rs"]
mod suite;
