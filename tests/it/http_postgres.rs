//! The evaluations API suite (tests/it/http.rs) with everything stored in a real PostgreSQL
//! server (`serve --database postgres://…`), one server per test.

const STORE_ON_POSTGRES: bool = true;

// The one file is compiled twice on purpose, once per backend (tests/it/main.rs).
#[allow(clippy::duplicate_mod)]
#[path = "http.rs"]
mod suite;
