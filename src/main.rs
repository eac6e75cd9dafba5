//! The `tdsteer` binary: `serve`, `openapi`, and the model's command-line subcommands.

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
    /// Print the OpenAPI document (`cargo run -- openapi > openapi/openapi.json`).
    Openapi,
    #[command(flatten)]
    Other(tdsteer::cli::CliCommand),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Serve(config) => {
            tokio::runtime::Runtime::new()?.block_on(tdsteer::service::serve(config))
        }
        Command::Openapi => {
            println!("{}", tdsteer::service::openapi::document_json());
            Ok(())
        }
        Command::Other(command) => {
            if let Err(e) = tdsteer::cli::run(command) {
                eprintln!("error: {e:#}");
                std::process::exit(tdsteer::cli::exit_code(&e));
            }
            Ok(())
        }
    }
}
