//! The integration tests, one binary: the real router over a real SQLite file, the real
//! binary for the CLI and crash tests, the model end to end. One binary links once (ten
//! used to link ten times, each with the whole dependency tree); each file is a module,
//! `common` the shared helpers. A new test file is a new `mod` line here.

mod common;

mod assess;
mod crash_restart;
mod examples;
mod fidelity;
mod fitting;
mod fitting_logs;
mod fitting_recovery;
mod http;
mod http_drivers;
mod http_jobs;
mod model_snapshot;
mod osi;
mod scenario;
mod stream;
mod surprises;
mod validation;
mod vehicle;
