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
    Serve(Box<tdsteer::service::Config>),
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
    /// API keys.
    Keys {
        /// What to do.
        #[command(subcommand)]
        command: KeysCommand,
    },
    #[command(flatten)]
    Other(tdsteer::cli::CliCommand),
}

#[derive(Debug, Subcommand)]
enum KeysCommand {
    /// Print a new random key (first line; give it to the client) and the line that admits
    /// it (second line; append it to the keys file or `TDSTEER_API_KEYS`).
    New {
        /// What the key may do.
        #[arg(long, value_enum, default_value = "read")]
        scope: tdsteer::service::auth::Scope,
        /// A label kept on the line (who holds the key).
        #[arg(long, default_value = "")]
        label: String,
    },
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
        // A failed write of a log line is dropped. By default the subscriber reports it with
        // `eprintln!`, which panics when stderr is gone (a log collector that exited, a
        // closed pipe), and the panic ended the request's connection: every request was
        // answered with nothing once the log's reader had gone.
        .log_internal_errors(false)
        // Colour codes only for a terminal: a log redirected to a file stays plain text.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match Cli::parse().command {
        Command::Serve(config) => {
            let runtime = tokio::runtime::Runtime::new()?;
            let result = runtime.block_on(tdsteer::service::serve(*config));
            // Dropping a runtime waits for its blocking threads without bound (a fit in
            // progress); the shutdown bound has been spent already.
            runtime.shutdown_timeout(std::time::Duration::from_secs(5));
            result
        }
        Command::Worker(config) => {
            tokio::runtime::Runtime::new()?.block_on(tdsteer::service::worker::run(config))
        }
        Command::Openapi => {
            println!("{}", tdsteer::service::openapi::document_json());
            Ok(())
        }
        Command::Healthcheck { addr } => tdsteer::service::probe::check_ready(addr),
        Command::Keys {
            command: KeysCommand::New { scope, label },
        } => {
            let (key, line) = tdsteer::service::auth::new_key(scope, &label);
            println!("{key}\n{line}");
            Ok(())
        }
        Command::Other(command) => tdsteer::cli::run(command),
    }
}
