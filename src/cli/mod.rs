//! Command-line subcommands other than `serve` (scenario runs, Table 1, sweeps, fits).

use clap::Subcommand;

/// Subcommands flattened into the `tdsteer` binary's command list beside `serve`.
#[derive(Debug, Subcommand)]
pub enum CliCommand {
    /// Print the model version.
    ModelVersion,
}

/// Run one of the [`CliCommand`]s.
pub fn run(command: CliCommand) -> anyhow::Result<()> {
    match command {
        CliCommand::ModelVersion => {
            println!("{}", crate::model::MODEL_VERSION);
            Ok(())
        }
    }
}
