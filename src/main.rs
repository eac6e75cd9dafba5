//! The `tdsteer` binary: `serve`, `openapi`, and the model's command-line subcommands.

use std::io::IsTerminal;

use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

/// Task-Difficulty Homeostasis steering model: HTTP service and command line.
#[derive(Debug, Parser)]
#[command(name = "tdsteer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the HTTP service.
    Serve(tdsteer::service::Config),
    /// Run the runs of a shared PostgreSQL job queue (no HTTP); as many processes as wanted.
    Worker(tdsteer::service::worker::WorkerConfig),
    /// Print the OpenAPI document (`cargo run --release -- openapi > openapi/openapi.json`).
    Openapi,
    /// Exit 0 when the service at `--addr` answers `GET /readyz` with 200 (the container's
    /// health check: the image has no curl).
    Healthcheck {
        /// The service's address (a wildcard address is probed on loopback).
        #[arg(long, env = "TDSTEER_ADDR", default_value = "127.0.0.1:8080")]
        addr: std::net::SocketAddr,
    },
    #[command(flatten)]
    Other(tdsteer::cli::CliCommand),
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(tdsteer::cli::exit_code(&e));
    }
}

fn run() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal: a log redirected to a file stays plain text.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match Cli::parse().command {
        Command::Serve(config) => {
            tokio::runtime::Runtime::new()?.block_on(tdsteer::service::serve(config))
        }
        Command::Worker(config) => {
            tokio::runtime::Runtime::new()?.block_on(tdsteer::service::worker::run(config))
        }
        Command::Openapi => {
            println!("{}", tdsteer::service::openapi::document_json());
            Ok(())
        }
        Command::Healthcheck { addr } => tdsteer::service::probe::check_ready(addr),
        Command::Other(command) => tdsteer::cli::run(command),
    }
}
