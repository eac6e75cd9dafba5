//! The integration tests, one binary: the real router over a real SQLite file, the CLI,
//! the model end to end. One binary links once (ten used to link ten times, each with the
//! whole dependency tree); each file is a module.

#[path = "../common/mod.rs"]
mod common;

mod examples;
mod surprises;
mod validation;
