//! tdsteer: the Task-Difficulty Homeostasis steering model (Mozaffari & Nahvi) as a service.
//!
//! [`model`] is the paper, pure; [`fit`] the fit pipeline over it (no HTTP); [`report`]
//! renders results; [`cli`] holds the command-line subcommands; [`service`] is the HTTP
//! surface, the store and the jobs.
pub mod cli;
pub mod fit;
pub mod model;
pub mod report;
pub mod service;
